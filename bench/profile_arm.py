"""Per-node CPU per control step of one arm, profiled: ``ckcm_arm``'s lockstep loop in-process.

    python bench/profile_arm.py [--top 25] [--executor events|single] [--payload-adapt use]
                                [--record BAG]

The three nodes are built on one handover exactly as ``ckcm_arm`` builds them (config/*.yaml, sim
time, lockstep), mode ``autonomous`` runs the paper's ellipse (0.17 m/s) twice: once for the plain
CPU per step, once under cProfile. Printed: the cumulative time per step of each node's callbacks
(the cost that node adds to a step: conversion, model, publish), the executor's share, and the top
functions. cProfile inflates pure-Python code about 1.5-2x: the plain figure is the cost, the
profiled shares between nodes say where it goes. ``--record BAG``: the arm records every topic
in-process, as ``ckcm_arm -o BAG`` does; the bag writer's CPU (another process) is printed apart.
Runs on the environment's ROS_DOMAIN_ID (89 if unset), loopback discovery only.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time
from pathlib import Path

from ckcm_ros.ros.vocabulary import Mode
from ckcm_ros.tools.procs import confine_to_loopback

confine_to_loopback(os.environ)
os.environ.setdefault("ROS_DOMAIN_ID", "89")

#: the callbacks whose cumulative time is the node's cost per step (on_command steps the
#: simulation)
CALLBACKS = {
    "actuator_sim_node": ("on_command", "free_run", "lockstep_watchdog"),
    "inverse_dynamics_node": ("on_state", "on_setpoint", "watchdog"),
    "kinematics_node": ("on_platform_pose", "on_master", "on_timer"),
}


def main() -> None:
    """Run the ellipse plain and under cProfile; print the CPU per step and per node."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--executor", choices=("events", "single"), default="events")
    ap.add_argument(
        "--payload-adapt",
        choices=("hold", "estimate", "use"),
        default="hold",
        help="inverse_dynamics_node's payload_adapt (estimate, use: the identification runs)",
    )
    ap.add_argument("--record", type=Path, metavar="BAG", help="record in-process to BAG")
    args = ap.parse_args()

    import rclpy
    from rclpy.parameter import Parameter

    from ckcm_ros.bag.feed import Feed
    from ckcm_ros.bag.recording import Recording
    from ckcm_ros.nodes.arm import build_arm
    from ckcm_ros.ros.handover import Handover
    from ckcm_ros.ros.node import make_executor
    from ckcm_ros.tools.procs import composed_spec

    rclpy.init(
        args=composed_spec(
            "",
            {
                "kinematics_node": {"ellipse_v_max": 0.17},
                "inverse_dynamics_node": {"payload_adapt": args.payload_adapt},
            },
        ).ros_args()
    )
    recording = Recording(Feed(args.record)) if args.record else None
    handover = Handover(recording=recording)
    sim, controller, kinematics = build_arm(handover)
    executor = make_executor(args.executor)
    for node in (sim, controller, kinematics):
        executor.add_node(node)
    kinematics.set_parameters([Parameter("mode", value=Mode.AUTONOMOUS)])

    def turn() -> None:
        executor.spin_once(timeout_sec=0.0 if handover.pending else 0.1)
        handover.deliver()

    while sim.t_ns < 50_000_000:  # warm-up: discovery, first steps
        turn()
    from std_srvs.srv import Trigger

    def ellipse() -> tuple[int, float, float]:
        """Run the ellipse to its end: (steps, wall s, CPU s)."""
        kinematics.on_run_ellipse(Trigger.Request(), Trigger.Response())
        t0, wall, cpu = sim.t_ns, time.perf_counter(), time.process_time()
        while not kinematics.plan.done:
            turn()
        return (sim.t_ns - t0) // sim.dt_ns, time.perf_counter() - wall, time.process_time() - cpu

    steps, _, cpu = ellipse()  # first without the profiler
    print(
        f"ellipse, {steps} lockstep steps, executor {args.executor}, payload_adapt "
        f"{args.payload_adapt}: {cpu / steps * 1e6:.0f} us "
        "CPU per step (the three nodes, no profiler)"
    )
    profiler = cProfile.Profile()
    profiler.enable()
    steps, wall, cpu = ellipse()
    profiler.disable()
    stats = pstats.Stats(profiler)
    print(
        f"under cProfile: {wall / steps * 1e6:.0f} us wall and {cpu / steps * 1e6:.0f} us CPU per "
        "step"
    )
    per_name: dict[str, float] = {}
    for (_, _, name), (_, _, _, cum, _) in stats.stats.items():
        per_name[name] = per_name.get(name, 0.0) + cum
    print("\n| node | callbacks | us per step (cumulative, profiled) |\n|---|---|---|")
    for node, names in CALLBACKS.items():
        cost = sum(per_name.get(n, 0.0) for n in names)
        print(f"| {node} | {', '.join(names)} | {cost / steps * 1e6:.0f} |")
    print()
    stats.sort_stats("tottime").print_stats(args.top)
    for node in (sim, controller, kinematics):
        node.destroy_node()
    rclpy.shutdown()
    if recording is not None:
        recording.feed.close()
        t = os.times()
        writer = t.children_user + t.children_system
        print(
            f"the bag writer (all steps, warm-up included): {writer:.2f} s CPU, "
            f"{recording.feed.backlog_max} bytes held back at most"
        )


if __name__ == "__main__":
    main()
