"""Wall time of the demo (``ckcm_demo``: ``make demo`` once the venv exists), from outside.

    python bench/bench_demo.py                       # one run, a table for docs/benchmarks.md
    python bench/bench_demo.py --runs 3 --json out/bench_demo.json

Each run starts ``ckcm_demo --out DIR`` as a child process on its own ROS domain (93 + run,
loopback discovery only) and times it with this process's monotonic clock. The demo's own
timeline lines (``[  12.3 s] ...``) split the run into its phases: start-up until every node is
up, the ellipse (mode change, the paper's ellipse on every arm), the teleop segment (masters,
following, stale stream, hold) until every process stopped, and the analysis of the bag that
writes the report. The CPU of the demo and of everything it started (``RUSAGE_CHILDREN``) and the
load average before and after are reported beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ckcm_ros.tools.procs import bin_dir, confine_to_loopback

#: the demo's timeline line that ends each phase (``ckcm_ros.tools.demo``)
PHASES = (
    ("start-up", "all nodes up"),
    ("ellipse", "ellipse reached on every arm"),
    ("teleop", "stopped every process"),
)
_LINE = re.compile(r"^\[\s*([0-9.]+) s\] (.*)$")


def phases(log: str, wall: float) -> dict[str, float]:
    """Durations [s] of the phases from the demo's timeline, the analysis as the rest of ``wall``.

    A phase whose closing line is missing (the demo failed) is left out.
    """
    times: dict[str, float] = {}
    for line in log.splitlines():
        m = _LINE.match(line)
        if m:
            for name, marker in PHASES:
                if m.group(2).startswith(marker) and name not in times:
                    times[name] = float(m.group(1))
    out, last = {}, 0.0
    for name, _ in PHASES:
        if name in times:
            out[name] = times[name] - last
            last = times[name]
    if "teleop" in times:
        out["analysis"] = wall - last
    return out


def run_once(k: int, out: Path) -> dict:
    """One demo run into ``out``: exit code, wall time, phases, CPU, load average."""
    env = confine_to_loopback(dict(os.environ), force=True)
    env["ROS_DOMAIN_ID"] = str(93 + k)
    load0 = os.getloadavg()
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.monotonic()
    proc = subprocess.run(
        [str(bin_dir() / "ckcm_demo"), "--out", str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    wall = time.monotonic() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    log = proc.stdout + proc.stderr
    (out / "bench_demo.log").parent.mkdir(parents=True, exist_ok=True)
    (out / "bench_demo.log").write_text(log)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    return {
        "returncode": proc.returncode,
        "wall_s": wall,
        "phases_s": phases(log, wall),
        "cpu_s": cpu,
        "loadavg_start": load0,
        "loadavg_end": os.getloadavg(),
    }


def markdown(runs: list[dict], baseline: float) -> str:
    """A table of the runs: wall time, speed-up against ``baseline``, phases, CPU, load."""
    names = [n for n, _ in PHASES] + ["analysis"]
    head = "| run | rc | wall | x faster than {:g} s | {} | CPU (all processes) | load |"
    lines = [
        head.format(baseline, " | ".join(names)),
        "|" + "---|" * (6 + len(names)),
    ]
    for k, r in enumerate(runs, 1):
        ph = " | ".join(f"{r['phases_s'][n]:.1f} s" if n in r["phases_s"] else "-" for n in names)
        lines.append(
            f"| {k} | {r['returncode']} | {r['wall_s']:.1f} s | {baseline / r['wall_s']:.2f} | "
            f"{ph} | {r['cpu_s']:.1f} s | {r['loadavg_start'][0]:.2f} / "
            f"{r['loadavg_end'][0]:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the demo ``--runs`` times; print the table; non-zero if a run failed."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=1, help="demo runs, one after another")
    ap.add_argument("--out", type=Path, help="keep the runs' outputs here (default: a temp dir)")
    ap.add_argument("--baseline", type=float, default=81.0, help="[s] the wall time to compare")
    ap.add_argument("--quick", action="store_true", help="one run (the default already)")
    ap.add_argument("--json", type=Path, help="write the runs as JSON")
    args = ap.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="bench_demo_"))
    runs = []
    for k in range(1 if args.quick else args.runs):
        runs.append(run_once(k, root / f"run{k + 1}"))
        print(f"bench_demo: run {k + 1}: {runs[-1]}", file=sys.stderr, flush=True)
    print(f"Command: `python bench/bench_demo.py {' '.join(argv or sys.argv[1:])}`\n")
    print(markdown(runs, args.baseline))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"runs": runs, "out": str(root)}, indent=1))
    return 0 if all(r["returncode"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
