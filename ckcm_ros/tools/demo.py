"""ckcm-demo: the main job. Both slave arms, the paper's ellipse, a teleop segment, a recorded bag and a report.

    ckcm-demo --out DIR [--arms left right] [--task ellipse|teleop|both] [--vmax 0.17] [--duration S]

Per arm it starts the three nodes as separate processes exactly as ``ros2 run`` would (see
:mod:`ckcm_ros.tools.procs`), plus one ``recorder -o DIR/bag -a`` for the whole graph, then

1. **ellipse** (autonomous): ``mode := autonomous`` through the node's standard ``set_parameters`` service,
   ``~/run_ellipse`` (std_srvs/Trigger) queues the paper's eq (55) ellipse at peak actuator speed ``--vmax``;
   the demo waits for the node's ``reached`` status event;
2. **teleop**: starts a simulated master arm (:mod:`ckcm_ros.tools.master_sim`) per arm, ``mode := teleop``,
   follows it for ``--duration`` seconds of simulated time, then stops the master: the kinematics node reports
   the stale stream and brings the platform to a smooth stop; ``mode := hold``;

stops every process (SIGINT, wait, escalate), and writes ``DIR/report.md`` with
:func:`ckcm_ros.tools.analyze.analyze_bag` (tracking error, peak actuator force per term, loop timing) plus the
demo's own run log (and the figures as JSON in ``DIR/summary.json``). All ROS traffic stays on
loopback (the Fast DDS profile ``config/fastdds_loopback.xml``, docs/networking.md) in the caller's
``ROS_DOMAIN_ID`` (57 if unset). Logs of every process are in ``DIR/logs/``.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Optional

from ckcm_ros.tools.procs import (ARMS, DEFAULT_DOMAIN, ProcessGroup, arm_ros_args, bin_dir,
                                  config_dir, confine_to_loopback, ros_env)

#: Wall-clock allowance for start-up (discovery, first platform/pose) [s].
STARTUP_TIMEOUT = 60.0


def parse_args(argv: Optional[list[str]] = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="ckcm-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory (bag/, logs/, report.md, plots)")
    ap.add_argument("--arms", nargs="+", default=list(ARMS), metavar="ARM",
                    help="arm namespaces (default: left right)")
    ap.add_argument("--task", choices=("ellipse", "teleop", "both"), default="both")
    ap.add_argument("--vmax", type=float, default=0.17, help="peak actuator speed of the ellipse [m/s] (paper: 0.17)")
    ap.add_argument("--duration", type=float, default=2.0, help="length of the teleop segment [s of sim time]")
    ap.add_argument("--master-rate", type=float, default=250.0, help="rate of the simulated master arm [Hz]")
    ap.add_argument("--separate", action="store_true",
                    help="run each arm as three node processes instead of one composed ckcm_arm process")
    ap.add_argument("--no-record", action="store_true", help="do not start the recorder")
    ap.add_argument("--no-plots", action="store_true", help="report without PNG plots")
    args = ap.parse_args(argv)
    for arm in args.arms:
        if not arm.replace("_", "").isalnum() or arm[0].isdigit():
            ap.error(f"--arms: {arm!r} is not a valid ROS namespace name")
    if len(set(args.arms)) != len(args.arms):
        ap.error("--arms: each arm once")
    if not 0.0 < args.vmax <= 1.0:
        ap.error("--vmax must be in (0, 1] m/s")
    if not 0.0 < args.duration <= 600.0:
        ap.error("--duration must be in (0, 600] s")
    return args


#: topics the recorder must have subscribed before the first task starts
RECORDED_FIRST = ("actuator/state", "actuator/command", "actuator/force_terms", "setpoint", "platform/pose")
#: How long the recorder may take to write its backlog after SIGINT [s]
RECORDER_STOP_TIMEOUT = 60.0


class Log:
    """The run log: printed as it happens and kept for the report."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.lines: list[str] = []

    def __call__(self, text: str) -> None:
        line = f"[{time.monotonic() - self.t0:6.1f} s] {text}"
        self.lines.append(line)
        print(line, flush=True)


def recorder_available() -> bool:
    return (bin_dir() / "recorder").is_file() and importlib.util.find_spec("ckcm_ros.bag.recorder") is not None


def analyzer_available() -> bool:
    return importlib.util.find_spec("ckcm_ros.tools.analyze") is not None


def prepare_bag_dir(bag: Path) -> None:
    """The recorder, like ``ros2 bag record -o``, refuses an existing directory: remove an old demo bag only."""
    if not bag.exists():
        return
    if not bag.is_dir() or any(p.suffix not in (".mcap", ".yaml", ".zstd") for p in bag.iterdir()):
        raise SystemExit(f"error: {bag} exists and does not look like a bag of an earlier demo; remove it first")
    shutil.rmtree(bag)


class Demo:
    """One demo run: the processes, the ROS client node, the steps."""

    def __init__(self, args: argparse.Namespace, log: Log) -> None:
        self.args, self.log = args, log
        self.out: Path = args.out
        self.group = ProcessGroup(ros_env(), self.out / "logs")
        self.masters = []
        self.probe = None
        self.node = None
        self.clock_ns: dict[str, int] = {}
        self.status = None

    # -- processes ----------------------------------------------------------------------------------
    def start(self) -> None:
        a = self.args
        if not a.no_record:
            if recorder_available():
                prepare_bag_dir(self.out / "bag")
                self.group.start("recorder", [str(bin_dir() / "recorder"), "-o", str(self.out / "bag"), "-a"])
                self.log(f"recorder -> {self.out / 'bag'}")
            else:
                self.log("recorder not available yet (ckcm_ros.bag.recorder): this run is not recorded")
        for arm in a.arms:
            self.group.start_arm(arm, {"kinematics_node": {"ellipse_v_max": a.vmax}}, composed=not a.separate)
            self.log(f"started /{arm}: actuator_sim_node, inverse_dynamics_node, kinematics_node"
                     + (" (separate processes)" if a.separate else " (composed: ckcm_arm)"))

    def start_masters(self) -> None:
        for arm in self.args.arms:
            cmd = [sys.executable, "-m", "ckcm_ros.tools.master_sim"] + arm_ros_args(
                arm, "master_sim", {"rate": self.args.master_rate})
            self.masters.append(self.group.start(f"{arm}_master_sim", cmd))
        self.log(f"simulated master arms publishing master/pose at {self.args.master_rate:g} Hz")

    def check_alive(self) -> None:
        dead = [c for c in self.group.dead() if c not in self.masters or c.proc.returncode not in (0, None)]
        if dead:
            for c in dead:
                self.log(f"process {c.name} exited with {c.proc.returncode}; last log lines:\n{c.log_tail()}")
            raise RuntimeError("a process died: " + ", ".join(c.name for c in dead))

    # -- ROS side -----------------------------------------------------------------------------------
    def connect(self) -> None:
        from rosgraph_msgs.msg import Clock
        from rclpy.qos import qos_profile_sensor_data

        from ckcm_ros.tools.client import Probe, StatusLog

        self.probe = Probe(int(os.environ["ROS_DOMAIN_ID"]), "ckcm_demo")
        self.node = self.probe.node
        targets = [f"/{arm}/{n}" for arm in self.args.arms
                   for n in ("kinematics_node", "inverse_dynamics_node", "actuator_sim_node")]
        self.status = StatusLog(self.node, targets)
        for arm in self.args.arms:
            self.node.create_subscription(Clock, f"/{arm}/clock",
                                          lambda m, arm=arm: self.clock_ns.__setitem__(
                                              arm, m.clock.sec * 1_000_000_000 + m.clock.nanosec),
                                          qos_profile_sensor_data)

    def wait(self, predicate, timeout: float, what: str) -> None:
        from ckcm_ros.tools.client import spin_until

        deadline = time.monotonic() + timeout
        while not spin_until(self.node, predicate, min(1.0, max(0.0, deadline - time.monotonic()))):
            self.check_alive()
            if time.monotonic() >= deadline:
                raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")

    def wait_ready(self) -> None:
        """Every node answers on its parameter service, every arm's clock ticks, every kinematics node is initialised."""
        from rcl_interfaces.srv import SetParameters
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from ckcm_ros.ros import qos

        arms = self.args.arms
        clients = [self.node.create_client(SetParameters, f"/{arm}/{n}/set_parameters") for arm in arms
                   for n in ("kinematics_node", "inverse_dynamics_node", "actuator_sim_node")]
        self.wait(lambda: all(c.service_is_ready() for c in clients), STARTUP_TIMEOUT, "the nodes' parameter services")
        for c in clients:
            self.node.destroy_client(c)
        self.wait(lambda: all(a in self.clock_ns for a in arms), STARTUP_TIMEOUT, "the simulated clocks")
        flowing: set[str] = set()     # a setpoint proves initialisation too, should the event be missed
        subs = [self.node.create_subscription(MultiDOFJointTrajectory, f"/{a}/setpoint",
                                              lambda m, a=a: flowing.add(a), qos.CONTROL) for a in arms]
        self.wait(lambda: all(a in flowing or self.status.find(f"/{a}/kinematics_node", "initialised")
                              for a in arms), STARTUP_TIMEOUT, "kinematics_node initialised from platform/pose")
        for sub in subs:
            self.node.destroy_subscription(sub)
        if not self.args.no_record:      # the recording must hold the start at rest, before any task
            topics = [f"/{a}/{t}" for a in arms for t in RECORDED_FIRST]
            self.wait(lambda: all(any(i.node_name == "recorder" for i in self.node.get_subscriptions_info_by_topic(t))
                                  for t in topics), STARTUP_TIMEOUT, "the recorder to subscribe to the loop topics")
        self.log("all nodes up: " + ", ".join(f"/{a} clock at {self.clock_ns[a] * 1e-9:.3f} s" for a in arms))

    def set_mode(self, mode: str) -> None:
        from ckcm_ros.tools.client import set_parameters

        for arm in self.args.arms:
            (ok, reason), = set_parameters(self.node, f"/{arm}/kinematics_node", {"mode": mode})
            if not ok:
                raise RuntimeError(f"/{arm}: mode {mode} refused: {reason}")
        self.log(f"mode := {mode} (rcl_interfaces/srv/SetParameters on <arm>/kinematics_node/set_parameters)")

    def sleep_sim(self, seconds: float, timeout: float) -> None:
        """Wait until every arm's simulated clock advanced by ``seconds``."""
        start = dict(self.clock_ns)
        ns = int(seconds * 1e9)
        self.wait(lambda: all(self.clock_ns[a] - start[a] >= ns for a in self.args.arms), timeout,
                  f"{seconds:g} s of simulated time")

    # -- tasks --------------------------------------------------------------------------------------
    def ellipse(self) -> None:
        from ckcm_ros.tools.client import trigger

        since = time.time()
        self.set_mode("autonomous")
        for arm in self.args.arms:
            ok, message = trigger(self.node, f"/{arm}/kinematics_node/run_ellipse")
            if not ok:
                raise RuntimeError(f"/{arm}: run_ellipse refused: {message}")
            self.log(f"/{arm}: {message}")
        t_wall = time.monotonic()
        self.wait(lambda: all(self.status.find(f"/{a}/kinematics_node", "reached", since, goal="ellipse")
                              for a in self.args.arms), 300.0, "the ellipse to be reached")
        self.log(f"ellipse reached on every arm ({time.monotonic() - t_wall:.1f} s wall)")

    def teleop(self) -> None:
        start = time.time()
        self.start_masters()
        self.set_mode("teleop")
        self.wait(lambda: all(self.status.find(f"/{a}/kinematics_node", "resumed", start) for a in self.args.arms),
                  STARTUP_TIMEOUT, "kinematics_node to follow master/pose")
        self.log(f"following the master arms for {self.args.duration:g} s of simulated time")
        self.sleep_sim(self.args.duration, timeout=max(120.0, 60 * self.args.duration))
        codes = self.group.stop(self.masters)
        self.log(f"master arms stopped ({codes}): the stream goes stale")
        # the stream is stale once the newest of the kinematics node's stale / resumed events is a stale one
        # (it may have gone stale just before the master stopped: a lagging master in a fast lockstep run)
        def stale(a: str) -> bool:
            e = self.status.last(f"/{a}/kinematics_node", ("stale", "resumed"), start)
            return e is not None and e.kind == "stale"
        self.wait(lambda: all(stale(a) for a in self.args.arms), 30.0,
                  "kinematics_node to report the stale master stream")
        self.sleep_sim(0.5, timeout=60.0)          # the smooth stop (braking at the actuator limits)
        self.set_mode("hold")
        self.sleep_sim(0.2, timeout=60.0)

    def run(self) -> None:
        self.start()
        self.connect()
        self.wait_ready()
        if self.args.task in ("ellipse", "both"):
            self.ellipse()
        if self.args.task in ("teleop", "both"):
            self.teleop()
        self.check_alive()

    def shutdown(self) -> dict[str, int]:
        if self.probe is not None:
            self.probe.close()
        # the arms first; then the recorder, which writes what DDS still holds for it (a lockstep arm
        # runs faster than the wall clock, so that backlog can take the recorder seconds to write)
        recorders = [c for c in self.group.children if c.name == "recorder"]
        codes = self.group.stop([c for c in reversed(self.group.children) if c not in recorders])
        codes.update(self.group.stop(recorders, timeout=RECORDER_STOP_TIMEOUT))
        bad = {k: v for k, v in codes.items() if v not in (0, None)}
        self.log("stopped every process" + (f"; non-zero exit codes: {bad}" if bad else " (all exit codes 0)"))
        return codes


def summary_lines(result: dict) -> list[str]:
    """A compact text summary of :func:`analyze_bag`'s result, one block per arm."""
    def f(x, scale=1.0, fmt=".3g"):
        try:
            return format(float(x) * scale, fmt)
        except (TypeError, ValueError):
            return "-"

    lines = []
    for ns, s in result.get("arms", {}).items():
        lines.append(f"{ns}:")
        tr = s.get("tracking") or {}
        if tr.get("matched"):
            lines.append(f"  tracking  position RMS {f(tr['position_m']['rms'], 1e6)} um, peak "
                         f"{f(tr['position_m']['peak'], 1e6)} um; orientation RMS {f(tr['orientation_rad']['rms'], 1e6)} "
                         f"urad, peak {f(tr['orientation_rad']['peak'], 1e6)} urad ({tr['matched']} samples)")
        forces = (s.get("forces") or {}).get("peak_N") or {}
        if forces:
            lines.append("  peak |force| per term [N]: " + ", ".join(
                f"{term} {max(abs(v) for v in vals):.1f}" for term, vals in forces.items()))
        tim = s.get("timing") or {}
        for key in ("command_period", "setpoint_to_command", "master_to_command"):
            t = tim.get(key)
            if not t:
                continue
            if key == "command_period":
                lines.append(f"  loop      step {f(t['nominal_s'], 1e3)} ms, received every {f(t['receive_mean_s'], 1e3)} "
                             f"ms, jitter p99 {f(t['receive_jitter_p99_ms'])} ms, {t['stamp_gaps']} stamp gaps")
            else:
                lines.append(f"  latency   {key.replace('_', ' ')}: p50 {f(t['p50_ms'])} ms, p99 {f(t['p99_ms'])} ms")
    return lines


def write_report(args: argparse.Namespace, log: Log, codes: dict, error: Optional[str]) -> int:
    """Analyse the bag into DIR/report.md and append the run log; returns the exit status."""
    out: Path = args.out
    report = out / "report.md"
    bag = out / "bag"
    result = None
    if (bag / "metadata.yaml").is_file() and analyzer_available():
        from ckcm_ros.tools.analyze import analyze_bag
        try:
            result = analyze_bag(bag, out, plots=not args.no_plots, params=config_dir() / "ckcm_params.yaml")
        except Exception as exc:   # the report must still say what happened
            log(f"analysis of {bag} failed: {type(exc).__name__}: {exc}")
    elif not (bag / "metadata.yaml").is_file():
        log("no recorded bag: the report holds the run log only")
    else:
        log("ckcm_ros.tools.analyze not available yet: the report holds the run log only")
    head = "" if result is not None else "# ckcm-demo run\n\nNo metrics: the run was not recorded or not analysed.\n"
    body = report.read_text() if result is not None and report.is_file() else head
    cmd = "ckcm-demo " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("ckcm-demo") else "ckcm-demo"
    body += "\n## Demo run log\n\n" + f"`{cmd}` (arms {', '.join(args.arms)}, task {args.task}, " \
            f"Vmax {args.vmax} m/s, teleop {args.duration} s, ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID')})\n\n"
    body += "```\n" + "\n".join(log.lines) + "\n```\n\n"
    body += "Exit codes: " + ", ".join(f"{k} {v}" for k, v in codes.items()) + "\n"
    if error:
        body += f"\n**The demo failed:** {error}\n"
    report.write_text(body)
    if result is not None:
        (out / "summary.json").write_text(json.dumps(result, indent=1, default=str))
        print("\n".join(summary_lines(result)))
    print(f"report: {report}")
    bad = [k for k, v in codes.items() if v not in (0, None)]
    return 1 if error or bad else 0


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(argv)
    confine_to_loopback(os.environ)
    os.environ.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN))
    args.out.mkdir(parents=True, exist_ok=True)
    log = Log()
    log(f"ckcm-demo: arms {' '.join(args.arms)}, task {args.task}, ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}, "
        f"out {args.out}")
    demo = Demo(args, log)
    error = None
    try:
        demo.run()
    except KeyboardInterrupt:
        error = "interrupted"
    except (RuntimeError, TimeoutError) as exc:
        error = str(exc)
        log(f"error: {error}")
    finally:
        codes = demo.shutdown()
    return write_report(args, log, codes, error)


if __name__ == "__main__":
    sys.exit(main())
