"""A recorded setpoint stream replayed through the inverse-dynamics node's setpoint buffer.

    python bench/bench_realtime.py --arms left --arm-cmd separate --task teleop --keep-bag BAG
    python bench/replay_setpoint_buffer.py BAG [--arm left]
    PYTHONPATH=<a worktree of another revision> python bench/replay_setpoint_buffer.py BAG

The bag's ``setpoint`` and ``actuator/state`` messages of one arm, in the order of their
``publish_time`` (the DDS source timestamps, read with the ``mcap`` reader), go through
:class:`~ckcm_ros.model.controller.SetpointBuffer` as the node sees them: each setpoint is added,
each state is answered without waiting (the free-running node answers a state whose setpoint is
late). The same bag replayed through two revisions compares their answers on identical input,
which a live run on this shared machine cannot. Reported: how many answers started a blend and
its time constants, how far the answers are from the stream's own setpoint of the same stamp,
the commanded jumps (a length step beyond 1.05 x v_max over its interval, as ``bench_realtime``
counts them) and the steps of the answers' actuator accelerations (J phidd + Jdot phid, eq 26),
which step the commanded force, beside the stream's own.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.model import controller as law
from ckcm_ros.ros import convert
from ckcm_ros.tools.analysis.metrics import length_steps
from ckcm_ros.tools.procs import config_dir

#: the node's setpoint_timeout (config/inverse_dynamics_node.yaml) [ns]
TIMEOUT_NS = 100_000_000


def read_stream(bag: Path, arm: str) -> list[tuple[int, int, int, law.Setpoint | None]]:
    """(publish_time, 0 setpoint / 1 state, stamp, setpoint or None) of one arm, in that order."""
    from mcap.reader import make_reader

    sp_wire = convert.SetpointWire(f"{arm}/ckcm_base", f"{arm}/ckcm_payload")
    js_wire = convert.JointStateWire()
    out = []
    for f in sorted(bag.rglob("*.mcap")):
        with open(f, "rb") as fh:
            for _, channel, msg in make_reader(fh).iter_messages():
                if channel.topic == f"/{arm}/setpoint":
                    t, phi, phid, phidd = sp_wire.decode(msg.data)
                    out.append((msg.publish_time, 0, t, law.Setpoint(phi, phid, phidd)))
                elif channel.topic == f"/{arm}/actuator/state":
                    out.append((msg.publish_time, 1, js_wire.decode(msg.data)[0], None))
    out.sort(key=lambda e: (e[0], e[1]))
    return out


def accel_steps(model: CkcmModel, sps: list[law.Setpoint]) -> np.ndarray:
    """The largest change of the actuator accelerations from each setpoint to the next."""
    acc = np.array([model.actuator_rates(s.phi, s.phid, s.phidd)[1] for s in sps])
    return np.abs(np.diff(acc, axis=0)).max(axis=1)


def replay(model: CkcmModel, stream) -> dict:
    """The figures of the module docstring for one arm's stream."""
    buf = law.SetpointBuffer(model, model.params.a_max)
    answers: dict[int, law.Setpoint] = {}
    own: dict[int, law.Setpoint] = {}
    taus, blend = [], None
    for _, kind, t, sp in stream:
        if kind == 0:
            buf.add(t, sp)
            own[t] = sp
            continue
        got = buf.lookup(t, TIMEOUT_NS, wait=False).setpoint
        if buf.blend is not None and buf.blend is not blend:
            blend = buf.blend
            taus.append(blend.tau)
        if got is not None:
            answers.setdefault(t, got)
    stamps = sorted(answers)
    off = np.array([np.abs(answers[t].phi[:3] - own[t].phi[:3]).max() for t in stamps if t in own])
    lengths = np.array([model.inverse_kinematics(answers[t].phi) for t in stamps])
    peak, jumps = length_steps(np.array(stamps), lengths, model.params.v_max)
    steps = accel_steps(model, [answers[t] for t in stamps])
    stream_steps = accel_steps(model, [own[t] for t in sorted(own)])
    big = 0.1 * model.params.a_max
    return {
        "answers": len(stamps),
        "blends": len(taus),
        "tau_median_ms": float(np.median(taus)) * 1e3 if taus else None,
        "tau_max_ms": max(taus) * 1e3 if taus else None,
        "off_stream_max_mm": float(off.max()) * 1e3,
        "off_stream_rms_mm": float(np.sqrt(np.mean(off**2))) * 1e3,
        "commanded_jumps": int(jumps),
        "peak_step_ratio": float(peak),
        "accel_step_max": float(steps.max()),
        "accel_steps_over_0.1_a_max": int(np.count_nonzero(steps > big)),
        "stream_accel_step_max": float(stream_steps.max()),
        "stream_accel_steps_over_0.1_a_max": int(np.count_nonzero(stream_steps > big)),
    }


def main() -> None:
    """Replay the bag and print the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path, help="a bag of bench_realtime --keep-bag (or any recording)")
    ap.add_argument("--arm", default="left", help="the arm's namespace, without the slash")
    args = ap.parse_args()
    model = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))
    result = replay(model, read_stream(args.bag, args.arm))
    for key, value in result.items():
        print(f"{key}: {value:.4g}" if isinstance(value, float) else f"{key}: {value}")


if __name__ == "__main__":
    main()
