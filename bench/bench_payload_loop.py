"""Payload identification free-running through the nodes: tracking with ``use`` against ``hold``.

    python bench/bench_payload_loop.py [--arm-cmd composed|separate] [--json FILE]

The part of docs/benchmarks.md (10 kg at c = (0.05, 0.02, -0.03) m, non-diagonal inertia;
``bench_payload.PART``) is carried by the simulation (``payload.*`` parameters of
``actuator_sim_node``); the controller is configured with no payload. One arm per case, started as
a user does (``bench_realtime.Bench``: config/*.yaml, ``lockstep:=false``, a recorder on the loop
topics): ``~/run_excitation``, then the paper's ellipse at 0.17 m/s. Judged from the bag with
``bench_realtime.analyze``: the ellipse's tracking RMS (setpoint vs measured pose at equal stamps)
with ``payload_adapt:=hold`` (the wrong payload: none) and with ``use`` (the estimate fed into the
inverse dynamics). Target (issue "payload identification"): ``use`` at least 10 x smaller.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

from bench_payload import PART
from bench_realtime import Bench, analyze


def run_case(adapt: str, arm_cmd: str, logs: Path) -> dict:
    """One arm with the part carried and ``payload_adapt:=adapt``: the figures of its windows."""
    bag = Path(tempfile.mkdtemp(prefix="bench_payload_loop_")) / "bag"
    args = argparse.Namespace(arms=["left"], record="four", arm_cmd=arm_cmd, python_m=False)
    bench = Bench(args, bag, logs / adapt)
    bench.arm_params = {
        "actuator_sim_node": {
            "lockstep": False,
            "payload.mass": PART.mass,
            "payload.com": list(PART.com),
            "payload.inertia": list(PART.inertia),
        },
        "inverse_dynamics_node": {"payload_adapt": adapt},
    }
    try:
        bench.start()
        bench.ellipse("excitation")
        bench.ellipse("ellipse")
    finally:
        codes = bench.stop()
    res = analyze(bag, bench.windows)["arms"]["/left"]["windows"]
    return {"exit_codes": codes, "windows": res}


def main() -> int:
    """Run hold and use; print the tracking of each and their ratio."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arm-cmd", choices=("composed", "separate"), default="composed")
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    ap.add_argument("--logs", type=Path, default=Path("out/bench_payload_loop_logs"))
    args = ap.parse_args()

    from ckcm_ros.tools.procs import confine_to_loopback

    confine_to_loopback(os.environ)
    cases = {adapt: run_case(adapt, args.arm_cmd, args.logs) for adapt in ("hold", "use")}
    print("| payload_adapt | window | steps/s | own command | tracking RMS / peak [um] |")
    print("|---|---|---|---|---|")
    for adapt, case in cases.items():
        for task, w in case["windows"].items():
            own = 100 * w["own_command_fraction"]
            print(
                f"| {adapt} | {task} | {w['steps_per_s']:.0f} | {own:.2f} % "
                f"| {w['tracking_rms_um']:.4g} / {w['tracking_peak_um']:.4g} |"
            )
    hold = cases["hold"]["windows"]["ellipse"]["tracking_rms_um"]
    use = cases["use"]["windows"]["ellipse"]["tracking_rms_um"]
    print(
        f"\nellipse tracking RMS: hold {hold:.4g} um, use {use:.4g} um: {hold / use:.1f} x smaller"
    )
    if args.json:
        args.json.write_text(json.dumps(cases, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
