"""Work per control step of one composed arm, as CPU time or as instructions (valgrind).

    python bench/bench_steps.py [--task hold|teleop|ellipse] [--steps 300] [--quick] [--json OUT]
    python bench/bench_steps.py --callgrind [--task teleop] [--steps 300] [--keep DIR] [--json OUT]

The three nodes are built on one handover as ``ckcm_arm`` builds them (config/*.yaml, sim time,
lockstep) and spun in this process with the events executor, as `bench/profile_arm.py` does. A
fourth node in the process streams ``master/pose`` over DDS, one sample per simulated millisecond
(`ckcm_ros.tools.master_sim.MasterStream`, the demo's path, serialized before the run and each
published once the simulation's clock reaches its stamp), so teleop takes its master samples
through the executor as it does beside a real master. Those publishes (about 5 us each) are the
only work of the measuring process in the main thread's count. The stream runs in every task (in
hold the kinematics node keeps the samples and follows none). After a warm-up (0.1 s of hold,
then the task for 0.3 s; the ellipse starts at its trigger) the script measures ``--steps``
steps: the CPU time of this (the main) thread per step, and with ``--callgrind`` the
instructions that thread executed per step.

Why instructions: on this shared two-core machine the CPU time of one step moves by 10-30 %
from run to run, so a change of a few per cent cannot be seen in it. valgrind's callgrind counts
the instructions each thread executes, which do not depend on the machine's load: the same
revision gives the same count to about 1 %. ``--callgrind`` re-runs this script under ``valgrind
--tool=callgrind`` with instrumentation off through the start-up and the warm-up (the import of
the compiled model still takes about half a minute there), turns it on for the measured steps
(``callgrind_control -i on``) and dumps the counts after them; the main thread's count divided by
the steps is reported. It counts work, not time: cache misses, the other threads and the
machine's speed are not in it. The CPU time under valgrind is not the step's cost. valgrind is a
system tool (``apt install valgrind``), not a dependency of the package.
Against another checkout (a ``git worktree`` of the revision before, for an A/B): ``cd <tree> &&
PYTHONPATH=<tree> <venv>/bin/python bench/bench_steps.py ...``; the report names the ckcm_ros it
imported.
Runs on the environment's ROS_DOMAIN_ID (88 if unset), loopback discovery only. Two runs at once
need two domains: each one's arm would take the other's master stream.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

from ckcm_ros.tools.procs import confine_to_loopback

#: set (to the dump directory) in the child that runs under valgrind
CALLGRIND_ENV = "BENCH_STEPS_CALLGRIND"
TASKS = ("hold", "teleop", "ellipse")


def callgrind_summary(path: Path) -> int:
    """The instruction count of one callgrind dump: its ``summary:`` line (events ``Ir``)."""
    for line in path.read_text().splitlines():
        if line.startswith("summary:"):
            return int(line.split()[1])
    raise ValueError(f"{path}: no summary line (not a callgrind dump?)")


def main_thread_dump(directory: Path) -> Path:
    """The main thread's dump of the measured window: ``cg.<pid>.1-01`` (dump 1, thread 1)."""
    found = sorted(glob.glob(str(directory / "cg.*.1-01")))
    if len(found) != 1:
        raise FileNotFoundError(f"expected one main-thread dump in {directory}, found {found}")
    return Path(found[0])


def _callgrind(on: bool) -> None:
    """Instrumentation on (``on``), or a dump of the counts so far, for this process."""
    args = ["-i", "on"] if on else ["-d"]
    subprocess.run(["callgrind_control", *args, str(os.getpid())], check=True, capture_output=True)


def measure(task: str, steps: int) -> float:
    """Run the arm through the warm-up and ``steps`` measured steps; the CPU s per step."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message
    from std_srvs.srv import Trigger

    from ckcm_ros.nodes.arm import build_arm
    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import pose_stamped_to_msg
    from ckcm_ros.ros.handover import Handover
    from ckcm_ros.ros.node import make_executor
    from ckcm_ros.ros.vocabulary import Mode
    from ckcm_ros.tools.master_params import stream_config
    from ckcm_ros.tools.master_sim import MasterStream
    from ckcm_ros.tools.procs import composed_spec

    rclpy.init(args=composed_spec("", {"kinematics_node": {"ellipse_v_max": 0.17}}).ros_args())
    handover = Handover()
    sim, controller, kinematics = build_arm(handover)
    master = rclpy.create_node("bench_steps_master")
    pub = master.create_publisher(PoseStamped, "master/pose", qos.INPUT)
    executor = make_executor("events")
    for node in (sim, controller, kinematics, master):
        executor.add_node(node)
    # the master's samples for the whole run, serialized before it: this thread then only
    # publishes them (a few microseconds each), and the path's cost is not counted as the arm's
    stream = MasterStream(kinematics.model.home_pose(), stream_config(rate=1000.0))
    end_ns = 400_000_000 + (steps + 10) * sim.dt_ns
    samples = deque(
        (stamp, serialize_message(pose_stamped_to_msg(stamp, kinematics.base_frame, phi)))
        for now in range(sim.dt_ns, end_ns, sim.dt_ns)
        for stamp, phi in stream.samples(now)
    )

    def run_until(t_ns: int) -> None:
        """Step to ``t_ns``: each step's chain (four messages), then two executor turns.

        The turns take the step's master sample and any timer; with fewer, the master samples
        queued up behind the lockstep chain and the oldest were dropped (keep-last 10).
        """
        while sim.t_ns < t_ns:
            while samples and samples[0][0] <= sim.t_ns:
                pub.publish(samples.popleft()[1])
            handover.deliver(limit=4)
            for _ in range(2):
                executor.spin_once(timeout_sec=0.0 if handover.pending else 0.1)

    run_until(100_000_000)
    if task == "teleop":
        kinematics.set_parameters([Parameter("mode", value=Mode.TELEOP)])
    elif task == "ellipse":
        kinematics.set_parameters([Parameter("mode", value=Mode.AUTONOMOUS)])
        kinematics.on_run_ellipse(Trigger.Request(), Trigger.Response())
    run_until(sim.t_ns + 300_000_000)
    if kinematics.mode != {"teleop": Mode.TELEOP, "ellipse": Mode.AUTONOMOUS}.get(task, Mode.HOLD):
        raise SystemExit(f"the arm is in mode {kinematics.mode}, not running {task}")
    counted = bool(os.environ.get(CALLGRIND_ENV))
    if counted:
        _callgrind(on=True)
    cpu = time.thread_time()
    run_until(sim.t_ns + steps * sim.dt_ns)
    cpu = time.thread_time() - cpu
    if counted:
        _callgrind(on=False)
    if task == "teleop" and kinematics.master_stale:
        raise SystemExit("the master stream went stale during the measured steps")
    return cpu / steps


def main() -> None:
    """Measure (or, with ``--callgrind``, run the measurement under valgrind) and print it."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=TASKS, default="teleop")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--quick", action="store_true", help="100 steps")
    ap.add_argument("--json", type=Path, metavar="OUT", help="also write the figure as JSON")
    ap.add_argument("--callgrind", action="store_true", help="count instructions (valgrind)")
    ap.add_argument(
        "--keep",
        type=Path,
        metavar="DIR",
        help="with --callgrind: keep the dumps in DIR (new or empty), for callgrind_annotate",
    )
    args = ap.parse_args()
    confine_to_loopback(os.environ)  # the valgrind child inherits it
    os.environ.setdefault("ROS_DOMAIN_ID", "88")
    if args.quick:
        args.steps = 100
    load = os.getloadavg()[0]
    report = {"task": args.task, "steps": args.steps, "load": load}
    if os.environ.get(CALLGRIND_ENV) or not args.callgrind:
        cpu = measure(args.task, args.steps)
        print(f"{args.task}: {args.steps} lockstep steps, main thread {cpu * 1e6:.0f} us CPU/step")
        if args.json and not os.environ.get(CALLGRIND_ENV):
            args.json.write_text(json.dumps(report | {"cpu_us_per_step": cpu * 1e6}, indent=1))
        sys.stdout.flush()
        os._exit(0)  # the executor and the DDS threads need no orderly stop here
    if shutil.which("valgrind") is None or shutil.which("callgrind_control") is None:
        raise SystemExit("--callgrind needs valgrind (with callgrind_control) on the PATH")
    with tempfile.TemporaryDirectory(prefix="bench-steps-") as scratch:
        tmp = str(args.keep) if args.keep else scratch
        os.makedirs(tmp, exist_ok=True)
        cmd = [
            "valgrind",
            "--tool=callgrind",
            "--separate-threads=yes",
            "--instr-atstart=no",
            f"--callgrind-out-file={tmp}/cg.%p",
            sys.executable,
            __file__,
            "--task",
            args.task,
            "--steps",
            str(args.steps),
        ]
        run = subprocess.run(
            cmd, env={**os.environ, CALLGRIND_ENV: tmp}, capture_output=True, text=True
        )
        if run.returncode != 0:
            sys.stderr.write(run.stdout + run.stderr)
            raise SystemExit(f"valgrind run failed ({run.returncode})")
        ir = callgrind_summary(main_thread_dump(Path(tmp)))
    import ckcm_ros

    tree = Path(ckcm_ros.__file__).parent.parent.name
    print(
        f"| {args.task} | {args.steps} | {ir / args.steps / 1e6:.3f} M instructions per step "
        f"(main thread) | load {load:.2f} | {tree} |"
    )
    if args.json:
        report |= {"instructions_per_step": ir / args.steps, "ckcm_ros": tree}
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
