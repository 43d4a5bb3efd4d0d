"""Teleop smoothness figures: one arm's nodes in lockstep, a scripted master stream.

    python bench/bench_teleop.py                  # the three cases, a table for docs/benchmarks.md
    python bench/bench_teleop.py --case step --json out/teleop_step.json

The three nodes are built on one handover in this process, as ``ckcm_arm`` builds them
(config/*.yaml, sim time, lockstep; the executor is rclpy's SingleThreadedExecutor). The master
stream is fed to the kinematics node's ``master/pose`` callback from a script: before the node
handles the measured pose of step t_k, every master sample that has arrived by t_k is delivered.
Nothing depends on the wall clock, so a run repeats exactly.

Cases (x is the payload's x coordinate in {B}, from the home pose; the other coordinates stay):

* ``smooth``: x(t) = 2 cm (1 - cos(2 pi 0.25 Hz t)), from rest, samples at 250 Hz stamped with
  their simulated time, 8 s. Figures: d effort, and the setpoint's distance from the master after
  the first second (the start).
* ``step``: the master at home for 0.2 s, then 3 cm further in x, at 250 Hz, 2 s. Figures: d
  effort, the time from the step until the setpoint stays within 1 mm of the master, the overshoot
  beyond it.
* ``jitter``: the ``smooth`` motion sampled at 1 kHz, each sample taken 0-1 ms late (uniform,
  seeded) and stamped with the time it was taken, arriving at the first step at or after that, 1 %
  of the samples dropped (seeded), 8 s.

"d effort" is the largest change of any actuator's ``actuator/command`` effort between consecutive
steps, over the whole case (start included). Also printed: the peak actuator speed, acceleration
and jerk of the setpoints relative to ``ckcm.v_max``, ``a_max``, ``j_max`` (from the setpoints'
phi, phidot and the acceleration held over each step, through the model), and the kinematics node's
time per step in its ``tick``: CPU time of this thread (time.thread_time, so that other processes
on the machine do not count), the p50 and p99 over the case.
Runs on the environment's ROS_DOMAIN_ID (90 if unset), loopback discovery only.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ckcm_ros.ros.vocabulary import Mode

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "90")

MS = 1_000_000


@dataclass
class Case:
    """A scripted master: ``samples`` = (arrival_ns, stamp_ns, phi) in arrival order."""

    name: str
    seconds: float
    samples: list
    master: Callable[[np.ndarray], np.ndarray]  # the true master pose at times t [s] (for errors)
    settle: float = 1.0  # smooth cases: the start [s]
    #: (t_ns, fn(kinematics_node)) run before the node handles step t_ns (a mode change, a goal,
    # ...)
    actions: list = field(default_factory=list)
    mode: Mode = Mode.TELEOP


def smooth_path(home: np.ndarray, amplitude: float = 0.02, frequency: float = 0.25):
    """A master path: home plus a raised cosine in x (``amplitude``, ``frequency`` [Hz])."""
    w = 2.0 * np.pi * frequency

    def path(t):
        t = np.asarray(t, dtype=float)
        out = np.broadcast_to(home, t.shape + (6,)).copy()
        out[..., 0] += amplitude * (1.0 - np.cos(w * t))
        return out

    return path


def step_path(home: np.ndarray, size: float = 0.03, at: float = 0.2):
    """A master path: home, then a step of ``size`` in x at ``at`` seconds."""

    def path(t):
        t = np.asarray(t, dtype=float)
        out = np.broadcast_to(home, t.shape + (6,)).copy()
        out[..., 0] += np.where(t >= at, size, 0.0)
        return out

    return path


def make_case(name: str, home: np.ndarray, seconds: float | None = None, seed: int = 1) -> Case:
    """The case ``name`` (smooth, step or jitter) from ``home``, with its master samples."""
    if name in ("smooth", "step"):
        path = smooth_path(home) if name == "smooth" else step_path(home)
        seconds = seconds or (8.0 if name == "smooth" else 2.0)
        stamps = np.arange(0, int(seconds * 1000), 4) * MS  # 250 Hz
        samples = [(int(t), int(t), path(t * 1e-9)) for t in stamps]
        return Case(name, seconds, samples, path)
    if name == "jitter":
        path = smooth_path(home)
        seconds = seconds or 8.0
        rng = np.random.default_rng(seed)
        n = int(seconds * 1000)
        taken = np.arange(n) * MS + (rng.uniform(0.0, 1.0, n) * MS).astype(np.int64)
        keep = rng.uniform(0.0, 1.0, n) >= 0.01
        samples = [
            (int(-(-t // MS) * MS), int(t), path(t * 1e-9))
            for t, k in zip(taken, keep, strict=True)
            if k
        ]
        return Case(name, seconds, samples, path)
    raise ValueError(f"unknown case {name!r}")


CASES = ("smooth", "step", "jitter")


def run_case(case: Case, kin_params: dict | None = None, domain: int | None = None) -> dict:
    """Run one case in lockstep; returns the recorded setpoints, commands and tick times."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
    from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
    from ckcm_ros.nodes.kinematics import KinematicsNode
    from ckcm_ros.ros import convert as cv
    from ckcm_ros.ros.handover import Handover
    from ckcm_ros.tools.procs import composed_spec

    context = rclpy.Context()
    rclpy.init(
        args=composed_spec("", {"kinematics_node": dict(kin_params or {})}).ros_args(),
        context=context,
        domain_id=int(os.environ["ROS_DOMAIN_ID"]) if domain is None else domain,
    )
    handover = Handover()
    nodes: dict = {}
    feed = list(case.samples)
    fed = [0, 0]
    actions = sorted(case.actions, key=lambda a: a[0])
    events: list = []
    sp_rec: list = []
    cmd_rec: list = []

    def deliver_master(msg) -> None:
        """Deliver the master samples that arrived by t_k.

        Runs before the kinematics node sees platform/pose(t_k).
        """
        kin = nodes["kin"]
        t, _ = kin.pose_wire.decode(msg)
        while fed[1] < len(actions) and actions[fed[1]][0] <= t:
            actions[fed[1]][1](kin)
            fed[1] += 1
        while fed[0] < len(feed) and feed[fed[0]][0] <= t:
            _, stamp, phi = feed[fed[0]]
            kin.on_master(cv.pose_stamped_to_msg(stamp, kin.base_frame, phi))
            fed[0] += 1

    handover.subscribe("platform/pose", deliver_master)  # first in line
    try:
        controller = InverseDynamicsNode(handover=handover, context=context)
        kin = KinematicsNode(handover=handover, context=context)
        nodes["kin"] = kin
        sim = ActuatorSimNode(handover=handover, context=context)
        handover.subscribe(
            "setpoint",
            lambda m: sp_rec.append(kin.setpoint_wire.decode(m)),
        )

        def record_command(data) -> None:
            t, d = controller.joints_wire.decode(data, ("effort",))
            cmd_rec.append((t, d["effort"]))

        handover.subscribe("actuator/command", record_command)
        tick_times: list = []
        tick = kin.tick

        def timed_tick(t):
            t0 = time.thread_time()
            tick(t)
            tick_times.append(time.thread_time() - t0)

        kin.tick = timed_tick
        event = kin.report.event

        def record_event(kind, message, *args, **values):
            events.append((kind, message, values))
            event(kind, message, *args, **values)

        kin.report.event = record_event
        kin.set_parameters([Parameter("mode", value=case.mode)])
        ruckig_times: list = []
        planner = getattr(getattr(kin, "follower", None), "planner", None)
        if planner is not None:  # Ruckig's own update (calculate), timed alone
            planner._otg = _TimedRuckig(planner._otg, ruckig_times)
        executor = SingleThreadedExecutor(context=context)
        for node in (sim, controller, kin):
            executor.add_node(node)
        end = int(case.seconds * 1e9)
        while sim.t_ns < end:
            executor.spin_once(timeout_sec=0.0 if handover.pending else 0.1)
            handover.deliver()
        model = kin.model
        for node in (sim, controller, kin):
            node.destroy_node()
    finally:
        context.try_shutdown()
    return {
        "setpoints": sp_rec,
        "commands": cmd_rec,
        "tick_s": np.array(tick_times),
        "model": model,
        "events": events,
        "counters": dict(kin.report.counters),
        "ruckig_s": np.array(ruckig_times),
    }


class _TimedRuckig:
    """Ruckig with the CPU time of each ``calculate`` recorded (the per-step update of teleop)."""

    def __init__(self, otg, times: list) -> None:
        self._otg, self._times = otg, times

    def calculate(self, inp, trajectory):
        t0 = time.thread_time()
        result = self._otg.calculate(inp, trajectory)
        self._times.append(time.thread_time() - t0)
        return result


def metrics(case: Case, run: dict) -> dict:
    """The figures of one case (see the module docstring)."""
    model = run["model"]
    p = model.params
    sp = {t: (phi, phid, phidd) for t, phi, phid, phidd in run["setpoints"] if t > 0}
    cmds = dict((t, e) for t, e in run["commands"] if t > 0)
    ts = np.array(sorted(set(sp) & set(cmds)))
    effort = np.array([cmds[t] for t in ts])
    consecutive = np.diff(ts) == MS
    d_effort = np.abs(np.diff(effort, axis=0))[consecutive]
    phi, phid, phidd = (np.array([sp[t][i] for t in ts]) for i in range(3))
    ldot, lddot = model.actuator_rates(phi, phid, phidd)
    jerk = np.abs(np.diff(lddot, axis=0))[consecutive] / 1e-3
    t_s = ts * 1e-9
    master = case.master(t_s)
    dist = np.linalg.norm(phi[:, :3] - master[:, :3], axis=1)
    out = {
        "case": case.name,
        "steps": int(len(ts)),
        "samples_fed": len(case.samples),
        "d_effort_max_N": float(d_effort.max()),
        "d_effort_p99_N": float(np.percentile(d_effort, 99)),
        "peak_speed_ratio": float(np.abs(ldot).max() / p.v_max),
        "peak_accel_ratio": float(np.abs(lddot).max() / p.a_max),
        "peak_jerk_ratio": float(jerk.max() / getattr(p, "j_max", np.nan)),  # (nan: before j_max)
        "peak_jerk_m_s3": float(jerk.max()),
        "tick_p50_us": float(np.percentile(run["tick_s"], 50) * 1e6),
        "tick_p99_us": float(np.percentile(run["tick_s"], 99) * 1e6),
    }
    if len(run["ruckig_s"]):
        out["ruckig_p50_us"] = float(np.percentile(run["ruckig_s"], 50) * 1e6)
        out["ruckig_p99_us"] = float(np.percentile(run["ruckig_s"], 99) * 1e6)
        out["ruckig_max_us"] = float(run["ruckig_s"].max() * 1e6)
    if case.name == "step":
        goal = case.master(np.array(case.seconds))
        x = phi[:, 0] - goal[0]
        after = t_s >= 0.2
        far = np.abs(x) > 1e-3
        last_far = t_s[far].max() if far.any() else 0.2
        out["reach_1mm_s"] = float(last_far - 0.2 + 1e-3) if not far[-1] else None
        out["overshoot_mm"] = float(max(0.0, x[after].max()) * 1e3)
        out["final_error_mm"] = float(np.linalg.norm(phi[-1, :3] - goal[:3]) * 1e3)
    else:
        out["tracking_after_start_max_mm"] = float(dist[t_s >= case.settle].max() * 1e3)
        out["tracking_start_max_mm"] = float(dist[t_s < case.settle].max() * 1e3)
    return out


def main() -> None:
    """Run the chosen cases; print their figures, one JSON line each, and a table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=CASES, nargs="+", default=list(CASES))
    ap.add_argument("--seconds", type=float, default=None, help="shorter runs (development)")
    ap.add_argument("--json", default=None, help="write the figures here")
    ap.add_argument(
        "--profile",
        action="store_true",
        help="cProfile the runs: the top functions under the kinematics node's tick",
    )
    ap.add_argument(
        "--profile-callees",
        default="tick|follow|_teleop_target|target|box|move",
        help="with --profile: the functions (regular expression) whose callees to print",
    )
    args = ap.parse_args()
    from ckcm_ros.model import CkcmModel, CkcmParams
    from ckcm_ros.tools.procs import config_dir

    home = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml")).home_pose()
    results = []
    for name in args.case:
        case = make_case(name, home, args.seconds)
        t0 = time.perf_counter()
        if args.profile:
            import cProfile
            import pstats

            profiler = cProfile.Profile()
            run = profiler.runcall(run_case, case)
            pstats.Stats(profiler).sort_stats("cumulative").print_callees(args.profile_callees)
        else:
            run = run_case(case)
        results.append(metrics(case, run))
        results[-1]["wall_s"] = time.perf_counter() - t0
        print(json.dumps(results[-1]), flush=True)
    print(
        "\n| case | d effort max [N] | p99 [N] | tracking / step "
        "| peak speed, accel, jerk / limit "
        "| tick p50, p99 [us] | Ruckig update p50, p99, max [us] |\n|---|---|---|---|---|---|---|"
    )
    for r in results:
        if r["case"] == "step":
            also = (
                f"within 1 mm {r['reach_1mm_s']:.3f} s after the step, overshoot "
                f"{r['overshoot_mm']:.3f} mm"
                if r["reach_1mm_s"] is not None
                else "not reached"
            )
        else:
            also = (
                f"max {r['tracking_after_start_max_mm']:.4f} mm after the first second "
                f"({r['tracking_start_max_mm']:.4f} mm during it)"
            )
        print(
            f"| {r['case']} | {r['d_effort_max_N']:.3f} | {r['d_effort_p99_N']:.3f} | {also} | "
            f"{r['peak_speed_ratio']:.3f}, {r['peak_accel_ratio']:.3f}, "
            f"{r['peak_jerk_ratio']:.3f} | "
            f"{r['tick_p50_us']:.0f}, {r['tick_p99_us']:.0f} | "
            + (
                f"{r['ruckig_p50_us']:.0f}, {r['ruckig_p99_us']:.0f}, {r['ruckig_max_us']:.0f} |"
                if "ruckig_p50_us" in r
                else "- |"
            )
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
