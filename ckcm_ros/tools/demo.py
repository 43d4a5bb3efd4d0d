"""ckcm_demo: the main job.

Both slave arms, the paper's ellipse, a teleop segment, a recorded bag and a report.

    ckcm_demo --out DIR [--arms left right] [--task ellipse|teleop|both] [--vmax 0.17]
              [--duration S]

Per arm it starts the three nodes composed in one ``ckcm_arm`` process (``--separate``: three
processes) exactly as ``ros2 run`` would (see :mod:`ckcm_ros.tools.procs`). Each composed arm
records its own topics in-process (``ckcm_arm -o DIR/bag_<arm>``) and one ``ckcm_recorder -o
DIR/bag`` records the rest of the graph (:func:`~ckcm_ros.tools.procs.rest_of_graph`; with
``--separate``, every topic), then

1. **ellipse** (autonomous): ``mode := autonomous`` through the node's standard ``set_parameters``
   service, ``~/run_ellipse`` (std_srvs/Trigger) queues the paper's eq (55) ellipse at peak
   actuator speed ``--vmax``; the demo waits for the node's ``reached`` status event;
2. **teleop**: streams a simulated master arm per arm on ``master/pose`` (the path of
   :mod:`ckcm_ros.tools.master_sim`, published by the demo itself on each arm's simulated clock),
   ``mode := teleop``, follows it for ``--duration`` seconds of simulated time, then stops the
   stream: the kinematics node reports it stale and brings the platform to a smooth stop;
   ``mode := hold``;

The plant (``actuator_sim_node``) is **realistic** by default: the physically exact model
(``point_mass`` links, ``body`` platform inertia) while the controller keeps the paper's model, a
payload 3 % heavier than the controller believes, sensor noise of the order of real encoders and
load cells, and one step of command latency (`REALISTIC_PLANT`). Beside the arms, an extra arm
``/nominal`` runs the same ellipse with the **nominal** plant (the controller's own model, no
noise, no latency: the exact-model check), so that the report puts both tracking figures side by
side (``--no-check`` leaves it out). ``--nominal`` runs every arm on the nominal plant.

Then it stops every process (SIGINT, wait, escalate), writes ``DIR/report.md`` from the bags read
together with :func:`ckcm_ros.tools.analysis.cli.analyze_bag` (tracking error, peak actuator force
per term, loop timing) plus the demo's own run log (and the figures as JSON in
``DIR/summary.json``). All ROS traffic stays on loopback (the Fast DDS profile
``config/fastdds_loopback.xml``, docs/networking.md) in the caller's ``ROS_DOMAIN_ID`` (57 if
unset). Logs of every process are in ``DIR/logs/``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.procs import (
    ARMS,
    DEFAULT_DOMAIN,
    NODES,
    ProcessGroup,
    bin_dir,
    config_dir,
    confine_to_loopback,
    rest_of_graph,
    ros_env,
    signal_and_wait,
)

#: Wall-clock period of the demo's look at the arms' clocks for due master samples [s]: a
#: lockstep arm runs slower than the wall clock here, so one look usually finds one sample due
MASTER_TICK = 0.01
#: Wall-clock allowance for start-up (discovery, first platform/pose) [s].
STARTUP_TIMEOUT = 60.0

#: actuator_sim_node parameters of the realistic plant: the exact model (full point-mass link
#: kinematics, body-frame platform inertia), the payload (M, I) 3 % heavier than the controller's,
#: 1 um length noise (a linear encoder), 0.1 mm/s rate noise (a filtered encoder rate), 1 N force
#: noise (a load cell of a few kN, 0.05 % of full scale), one 1 ms control period of command
#: latency
REALISTIC_PLANT = {
    "link_model": "point_mass",
    "platform_inertia": "body",
    "plant_payload_scale": 1.03,
    "noise_position": 1e-6,
    "noise_velocity": 1e-4,
    "noise_force": 1.0,
    "command_latency": 0.001,
}
#: inverse_dynamics_node parameters beside the realistic plant: the controller keeps the paper's
#: model
REALISTIC_CONTROLLER = {"link_model": "paper", "platform_inertia": "paper"}
#: the nominal plant: the actuator_sim_node defaults, i.e. the controller's own model, no noise, no
#: latency
NOMINAL_PLANT: dict = {}
#: namespace of the exact-model check arm that runs the ellipse beside the realistic arms
CHECK_ARM = "nominal"
#: how much of its own time the check arm runs on after its ellipse before it is stopped [s]
CHECK_TAIL = 0.2


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line of ``ckcm_demo``."""
    ap = argparse.ArgumentParser(prog="ckcm_demo", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--out", type=Path, required=True, help="output directory (bag/, logs/, report.md, plots)"
    )
    ap.add_argument(
        "--arms",
        nargs="+",
        default=list(ARMS),
        metavar="ARM",
        help="arm namespaces (default: left right)",
    )
    ap.add_argument("--task", choices=("ellipse", "teleop", "both"), default="both")
    ap.add_argument(
        "--vmax",
        type=float,
        default=0.17,
        help="peak actuator speed of the ellipse [m/s] (paper: 0.17)",
    )
    ap.add_argument(
        "--duration", type=float, default=2.0, help="length of the teleop segment [s of sim time]"
    )
    ap.add_argument(
        "--master-rate", type=float, default=250.0, help="rate of the simulated master arm [Hz]"
    )
    ap.add_argument(
        "--separate",
        action="store_true",
        help="run each arm as three node processes instead of one composed ckcm_arm process",
    )
    ap.add_argument(
        "--nominal",
        action="store_true",
        help="nominal plant for every arm (the controller's own model, no noise, no latency): "
        "the exact-model check; default: the realistic plant",
    )
    ap.add_argument(
        "--no-check",
        action="store_true",
        help=f"without the /{CHECK_ARM} arm that runs the ellipse on the nominal plant beside the "
        "realistic arms",
    )
    ap.add_argument("--no-record", action="store_true", help="do not start the recorder")
    ap.add_argument("--no-plots", action="store_true", help="report without PNG plots")
    args = ap.parse_args(argv)
    for arm in args.arms:
        if not arm.replace("_", "").isalnum() or arm[0].isdigit():
            ap.error(f"--arms: {arm!r} is not a valid ROS namespace name")
    if len(set(args.arms)) != len(args.arms):
        ap.error("--arms: each arm once")
    if CHECK_ARM in args.arms:
        ap.error(f"--arms: {CHECK_ARM!r} is the name of the exact-model check arm")
    if not 0.0 < args.vmax <= 1.0:
        ap.error("--vmax must be in (0, 1] m/s")
    if not 0.0 < args.duration <= 600.0:
        ap.error("--duration must be in (0, 600] s")
    from ckcm_ros.tools.master_params import PARAMS as MASTER_PARAMS

    why = next(p for p in MASTER_PARAMS if p.name == "rate").validate(args.master_rate)
    if why is not None:
        ap.error(f"--master-rate: {why}")
    return args


#: topics the recorder must have subscribed before the first task starts
RECORDED_FIRST = (
    "actuator/state",
    "actuator/command",
    "actuator/force_terms",
    "setpoint",
    "platform/pose",
)
#: How long the recorder may take to write its backlog after SIGINT [s]
RECORDER_STOP_TIMEOUT = 60.0


class Log:
    """The run log: printed as it happens and kept for the report."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.lines: list[str] = []

    def __call__(self, text: str) -> None:
        """Print ``text`` with the time since the start and keep it."""
        line = f"[{time.monotonic() - self.t0:6.1f} s] {text}"
        self.lines.append(line)
        print(line, flush=True)


def plant_of(args: argparse.Namespace, arm: str) -> tuple[str, dict]:
    """(label, actuator_sim_node parameters) of an arm's plant; each arm its own noise seed."""
    if args.nominal or arm == CHECK_ARM:
        return "nominal", dict(NOMINAL_PLANT)
    return "realistic", {**REALISTIC_PLANT, "noise_seed": 1 + args.arms.index(arm)}


def check_arm(args: argparse.Namespace) -> bool:
    """Whether the run has the exact-model check arm (realistic arms, ellipse, not --no-check)."""
    return not (args.nominal or args.no_check) and args.task in ("ellipse", "both")


def arm_config(root: Path, arm: str, overrides: dict) -> Path:
    """A params directory for one arm; returns the directory (``root/<arm>``).

    The package's params files, each node file followed by sections ``/<arm>/<node>`` with that
    node's ``overrides``.

    rcl's node-specific ``-p <node>:<name>:=`` does not reach a node in a namespace, and in the
    composed arm every ``/**`` file reaches every node (the last one loaded wins); a fully
    qualified section in the last file does reach its own node only, in a composed arm as in
    separate processes.
    """
    import yaml

    out = root / arm
    out.mkdir(parents=True, exist_ok=True)
    sections = yaml.safe_dump(
        {
            f"/{arm}/{node}": {"ros__parameters": values}
            for node, values in overrides.items()
            if values
        },
        sort_keys=False,
    )
    for f in sorted(config_dir().glob("*.yaml")):
        text = f.read_text()
        (out / f.name).write_text(text + ("\n" + sections if f.stem in NODES else ""))
    return out


def records_in_arm(args: argparse.Namespace) -> bool:
    """Whether each arm records its own topics: composed arms (no ``--separate``), recording."""
    return not (args.separate or args.no_record)


def run_bags(args: argparse.Namespace) -> list[Path]:
    """Every bag of the run (``bag_dirs`` of its arms, the check arm's included)."""
    arms = list(args.arms) + ([CHECK_ARM] if check_arm(args) else [])
    return bag_dirs(args.out, arms if records_in_arm(args) else [])


def bag_dirs(out: Path, arms: list[str]) -> list[Path]:
    """The run's bags: the recorder's ``out/bag``, then each arm's own ``out/bag_<arm>``."""
    return [out / "bag"] + [out / f"bag_{arm}" for arm in arms]


def prepare_bag_dir(bag: Path) -> None:
    """Remove an old demo bag only.

    The recorder, like ``ros2 bag record -o``, refuses an existing directory.
    """
    if not bag.exists():
        return
    if not bag.is_dir() or any(p.suffix not in (".mcap", ".yaml", ".zstd") for p in bag.iterdir()):
        raise SystemExit(
            f"error: {bag} exists and does not look like a bag of an earlier demo; remove it first"
        )
    shutil.rmtree(bag)


class Demo:
    """One demo run: the processes, the ROS client node, the steps."""

    def __init__(self, args: argparse.Namespace, log: Log) -> None:
        self.args, self.log = args, log
        self.out: Path = args.out
        env = ros_env()
        self.group = ProcessGroup(env, self.out / "logs")
        self.masters: dict = {}  # arm -> (its master/pose publisher, its MasterStream)
        self.master_timer = None
        self.retired = []  # children stopped on purpose before the end (the check arm)
        self.arms = list(args.arms) + ([CHECK_ARM] if check_arm(args) else [])
        self.arm_children: dict = {}
        self.probe = None
        self.node = None
        self.clocks: dict = {}  # arm -> its client.LatestClock
        self.status = None

    # -- processes --------------------------------------------------------------------------------
    def in_arm(self) -> bool:
        """Whether each arm records its own topics (:func:`records_in_arm`)."""
        return records_in_arm(self.args)

    def start(self) -> None:
        """Start the recorder (unless ``--no-record``) and every arm's nodes."""
        a = self.args
        if not a.no_record:
            for bag in run_bags(a):
                prepare_bag_dir(bag)
            topics = rest_of_graph(self.arms) if self.in_arm() else ["-a"]
            recorder = [str(bin_dir() / "ckcm_recorder"), "-o", str(self.out / "bag"), *topics]
            self.group.start("recorder", recorder)
            self.log(
                f"recorder -> {self.out / 'bag'}"
                + (
                    f"; each arm records its own topics in-process -> {self.out}/bag_<arm>"
                    if self.in_arm()
                    else ""
                )
            )
        for arm in self.arms:
            label, plant = plant_of(a, arm)
            controller = REALISTIC_CONTROLLER if label == "realistic" else {}
            config = arm_config(
                self.out / "config",
                arm,
                {
                    "kinematics_node": {"ellipse_v_max": a.vmax},
                    "actuator_sim_node": plant,
                    "inverse_dynamics_node": controller,
                },
            )
            self.arm_children[arm] = self.group.start_arm(
                arm,
                config=config,
                composed=not a.separate,
                options=["-o", str(self.out / f"bag_{arm}")] if self.in_arm() else (),
            )
            self.log(
                f"started /{arm}: actuator_sim_node ({label} plant), inverse_dynamics_node, "
                "kinematics_node"
                + (" (separate processes)" if a.separate else " (composed: ckcm_arm)")
            )

    def start_masters(self) -> None:
        """Stream the simulated master arms: ``--master-rate`` samples per simulated second.

        A timer of the demo's node (every ``MASTER_TICK`` of wall time) reads each arm's
        simulated clock and publishes the samples that fell due since its last look, each
        stamped with its time on the cadence (:class:`~ckcm_ros.tools.master_sim.MasterStream`).
        """

        def tick() -> None:
            from ckcm_ros.ros.convert import pose_stamped_to_msg

            for arm, (pub, stream) in self.masters.items():
                for stamp, phi in stream.samples(self.clock(arm) or 0):
                    pub.publish(pose_stamped_to_msg(stamp, f"{arm}/ckcm_base", phi))

        self.master_timer = self.node.create_timer(MASTER_TICK, tick)
        self.log(f"simulated master arms publishing master/pose at {self.args.master_rate:g} Hz")

    def stop_masters(self) -> None:
        """Stop the master streams (their publishers stay: the stream just ends)."""
        self.node.destroy_timer(self.master_timer)
        sent = ", ".join(f"/{a} {stream.sent}" for a, (_, stream) in self.masters.items())
        self.log(f"master arms stopped after {sent} samples: the stream goes stale")

    def check_alive(self) -> None:
        """Raise if a process died that should still run or exited with an error."""
        dead = [
            c
            for c in self.group.dead()
            if c not in self.retired or c.proc.returncode not in (0, None)
        ]
        if dead:
            for c in dead:
                self.log(
                    f"process {c.name} exited with {c.proc.returncode}; last log "
                    f"lines:\n{c.log_tail()}"
                )
            raise RuntimeError("a process died: " + ", ".join(c.name for c in dead))

    # -- ROS side ---------------------------------------------------------------------------------
    def connect(self) -> None:
        """Create the probe node, its status log and a clock subscription per arm."""
        from ckcm_ros.tools.client import LatestClock, Probe, StatusLog

        self.probe = Probe(int(os.environ["ROS_DOMAIN_ID"]), "ckcm_demo")
        self.node = self.probe.node
        targets = [
            f"/{arm}/{n}"
            for arm in self.arms
            for n in ("kinematics_node", "inverse_dynamics_node", "actuator_sim_node")
        ]
        self.status = StatusLog(self.node, targets)
        self.clocks = {arm: LatestClock(self.node, f"/{arm}/clock") for arm in self.arms}
        if self.args.task in ("teleop", "both"):  # the publishers early: discovered by the task
            self.masters = master_streams(self.node, self.args)

    def clock(self, arm: str) -> int | None:
        """The newest simulated time [ns] of ``arm`` (None before its first step)."""
        return self.clocks[arm].ns()

    def wait(self, predicate, timeout: float, what: str) -> None:
        """Spin until ``predicate()`` holds, watching the processes; TimeoutError after timeout."""
        from ckcm_ros.tools.client import spin_until

        deadline = time.monotonic() + timeout
        while not spin_until(
            self.node, predicate, min(1.0, max(0.0, deadline - time.monotonic()))
        ):
            self.check_alive()
            if time.monotonic() >= deadline:
                raise TimeoutError(
                    f"timed out after {timeout:g} s waiting for {what}; {self.recent_events()}"
                )

    def recent_events(self, n: int = 3) -> str:
        """The last ``n`` status events of each node and the arms' clocks: what a timeout saw."""
        if self.status is None:
            return "no status yet"
        by_node: dict[str, list] = {}
        for e in self.status.events:
            by_node.setdefault(e.node, []).append(e)
        parts = [
            f"{node}: " + "; ".join(f"{e.kind} '{e.message}'" for e in events[-n:])
            for node, events in sorted(by_node.items())
        ]
        clocks = ", ".join(f"/{a} {(self.clock(a) or 0) * 1e-9:.3f} s" for a in self.clocks)
        return "last events: " + " | ".join(parts) + f"; clocks: {clocks}"

    def wait_ready(self) -> None:
        """Wait until the graph is up.

        Every node's parameter service and every ``run_ellipse`` is ready (their clients are kept
        for the tasks), every arm's clock ticks, every kinematics node is initialised.
        """
        from rcl_interfaces.srv import SetParameters
        from std_srvs.srv import Trigger
        from trajectory_msgs.msg import MultiDOFJointTrajectory

        from ckcm_ros.ros import qos
        from ckcm_ros.tools.client import client

        arms = self.arms
        clients = [  # kept: the mode changes and the ellipse go through them
            client(self.node, SetParameters, f"/{arm}/{n}/set_parameters")
            for arm in arms
            for n in ("kinematics_node", "inverse_dynamics_node", "actuator_sim_node")
        ] + [client(self.node, Trigger, f"/{arm}/kinematics_node/run_ellipse") for arm in arms]
        self.wait(
            lambda: all(c.service_is_ready() for c in clients),
            STARTUP_TIMEOUT,
            "the nodes' services",
        )
        self.wait(
            lambda: all(self.clock(a) is not None for a in arms),
            STARTUP_TIMEOUT,
            "the simulated clocks",
        )
        flowing: set[str] = (
            set()
        )  # a setpoint proves initialisation too, should the event be missed
        subs = [
            self.node.create_subscription(
                MultiDOFJointTrajectory,
                f"/{a}/setpoint",
                lambda m, a=a: flowing.add(a),
                qos.CONTROL,
            )
            for a in arms
        ]
        self.wait(
            lambda: all(
                a in flowing or self.status.find(f"/{a}/kinematics_node", Event.INITIALISED)
                for a in arms
            ),
            STARTUP_TIMEOUT,
            "kinematics_node initialised from platform/pose",
        )
        for sub in subs:
            self.node.destroy_subscription(sub)
        if not (self.in_arm() or self.args.no_record):
            # the recording must hold the start at rest, before any task
            topics = [f"/{a}/{t}" for a in arms for t in RECORDED_FIRST]
            self.wait(
                lambda: all(
                    any(
                        i.node_name == "recorder"
                        for i in self.node.get_subscriptions_info_by_topic(t)
                    )
                    for t in topics
                ),
                STARTUP_TIMEOUT,
                "the recorder to subscribe to the loop topics",
            )
        self.log(
            "all nodes up: "
            + ", ".join(f"/{a} clock at {self.clock(a) * 1e-9:.3f} s" for a in arms)
        )

    def set_mode(self, mode: Mode, arms: list[str] | None = None) -> None:
        """Set the kinematics node's ``mode`` of every arm (or of ``arms``)."""
        from ckcm_ros.tools.client import set_parameters

        for arm in arms or self.args.arms:
            ((ok, reason),) = set_parameters(self.node, f"/{arm}/kinematics_node", {"mode": mode})
            if not ok:
                raise RuntimeError(f"/{arm}: mode {mode} refused: {reason}")
        self.log(
            f"mode := {mode} (rcl_interfaces/srv/SetParameters on "
            "<arm>/kinematics_node/set_parameters)"
        )

    def sleep_sim(self, seconds: float, timeout: float, arms: list[str] | None = None) -> None:
        """Wait until the simulated clock of every arm (or of ``arms``) advanced by ``seconds``."""
        arms = arms or self.args.arms
        start = {a: self.clock(a) for a in arms}
        ns = int(seconds * 1e9)
        self.wait(
            lambda: all(self.clock(a) - start[a] >= ns for a in arms),
            timeout,
            f"{seconds:g} s of simulated time",
        )

    # -- tasks ------------------------------------------------------------------------------------
    def ellipse(self) -> None:
        """Task ellipse: run the paper's ellipse autonomously, wait until every arm reached it."""
        from ckcm_ros.tools.client import trigger

        since = time.time()
        self.set_mode(Mode.AUTONOMOUS, self.arms)
        for arm in self.arms:
            ok, message = trigger(self.node, f"/{arm}/kinematics_node/run_ellipse")
            if not ok:
                raise RuntimeError(f"/{arm}: run_ellipse refused: {message}")
            self.log(f"/{arm}: {message}")
        t_wall = time.monotonic()
        self.wait(
            lambda: all(
                self.status.find(f"/{a}/kinematics_node", Event.REACHED, since, goal="ellipse")
                for a in self.arms
            ),
            300.0,
            "the ellipse to be reached",
        )
        self.log(f"ellipse reached on every arm ({time.monotonic() - t_wall:.1f} s wall)")
        if CHECK_ARM in self.arms:  # the check is done: its lockstep loop would only cost CPU
            self.retire_check_arm()

    def retire_check_arm(self) -> None:
        """Stop the check arm once it has run `CHECK_TAIL` more of its time, without waiting.

        A timer of the demo's node sends the SIGINT; the next task starts at once (waiting for the
        tail and the exit held the realistic arms for about 0.6 s of wall time, about 1 s of
        theirs), and the exit code is collected with the others at the end.
        """
        check = self.arm_children[CHECK_ARM]
        self.retired += check
        self.arms.remove(CHECK_ARM)
        due = (self.clock(CHECK_ARM) or 0) + int(CHECK_TAIL * 1e9)

        def tick() -> None:
            alive = all(c.alive for c in check)  # a check arm that died: `check_alive` says so
            if alive and (self.clock(CHECK_ARM) or 0) < due:
                return
            self.node.destroy_timer(timer)
            if alive:
                signal_and_wait([c.proc for c in check], signal.SIGINT, 0.0)
                self.log(f"/{CHECK_ARM} (exact-model check) stopping after its ellipse")

        timer = self.node.create_timer(MASTER_TICK, tick)

    def teleop(self) -> None:
        """Task teleop: follow simulated masters, stop them, wait for the stale stream, hold."""
        start = time.time()
        self.start_masters()
        self.set_mode(Mode.TELEOP)
        self.wait(
            lambda: all(
                self.status.find(f"/{a}/kinematics_node", Event.RESUMED, start)
                for a in self.args.arms
            ),
            STARTUP_TIMEOUT,
            "kinematics_node to follow master/pose",
        )
        self.log(f"following the master arms for {self.args.duration:g} s of simulated time")
        self.sleep_sim(self.args.duration, timeout=max(120.0, 60 * self.args.duration))
        self.stop_masters()

        # the stream is stale once the newest of the kinematics node's stale / resumed events is a
        # stale one (it may have gone stale just before the stream stopped: a lagging stream in a
        # fast lockstep run)
        def stale(a: str) -> bool:
            e = self.status.last(f"/{a}/kinematics_node", (Event.STALE, Event.RESUMED), start)
            return e is not None and e.kind == Event.STALE

        self.wait(
            lambda: all(stale(a) for a in self.args.arms),
            30.0,
            "kinematics_node to report the stale master stream",
        )
        self.sleep_sim(0.5, timeout=60.0)  # the smooth stop (braking at the actuator limits)
        self.set_mode(Mode.HOLD)
        self.sleep_sim(0.2, timeout=60.0)

    def run(self) -> None:
        """Start everything, wait until it is ready and run the tasks of ``--task``."""
        self.start()
        self.connect()
        self.wait_ready()
        if self.args.task in ("ellipse", "both"):
            self.ellipse()
        if self.args.task in ("teleop", "both"):
            self.teleop()
        self.check_alive()

    def shutdown(self) -> dict[str, int]:
        """Stop every process (the recorder last); returns the exit codes by name.

        While they stop, a thread imports what the report needs (`preload_analysis`).
        """
        if not self.args.no_record:
            preload_analysis(plots=not self.args.no_plots)
        if self.probe is not None:
            self.probe.close()
        # the arms first; then the recorder, which writes what DDS still holds for it (a lockstep
        # arm runs faster than the wall clock, so that backlog can take the recorder seconds to
        # write)
        recorders = [c for c in self.group.children if c.name == "recorder"]
        codes = self.group.stop([c for c in reversed(self.group.children) if c not in recorders])
        codes.update(self.group.stop(recorders, timeout=RECORDER_STOP_TIMEOUT))
        bad = {k: v for k, v in codes.items() if v not in (0, None)}
        self.log(
            "stopped every process"
            + (f"; non-zero exit codes: {bad}" if bad else " (all exit codes 0)")
        )
        return codes


def preload_analysis(plots: bool) -> None:
    """Import the analysis (with matplotlib if ``plots``) in a thread of its own.

    Stopping the processes keeps the CPU nearly idle for about half a second (each one writes the
    end of its bag and exits), and the imports take about 1.5 s of CPU; the report's own import of
    the same modules then waits for this one to finish rather than starting over. Not a daemon:
    a run that ends without a report waits for the imports at its exit instead of tearing the
    interpreter down under them.
    """

    def load() -> None:
        import ckcm_ros.tools.analysis.cli  # noqa: F401

        if plots:
            import ckcm_ros.tools.analysis.plots  # noqa: F401

    threading.Thread(target=load, name="preload_analysis").start()


def master_streams(node, args: argparse.Namespace) -> dict:
    """Per arm: its ``master/pose`` publisher and a MasterStream around the home pose."""
    from geometry_msgs.msg import PoseStamped

    from ckcm_ros.model import CkcmModel, CkcmParams
    from ckcm_ros.ros import qos
    from ckcm_ros.tools.master_params import stream_config
    from ckcm_ros.tools.master_sim import MasterStream

    home = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml")).home_pose()
    cfg = stream_config(rate=args.master_rate)
    return {
        arm: (
            node.create_publisher(PoseStamped, f"/{arm}/master/pose", qos.INPUT),
            MasterStream(home, cfg),
        )
        for arm in args.arms
    }


def gains() -> dict:
    """The inverse_dynamics_node gains of the run (the params file; the demo sets none itself)."""
    import yaml

    path = config_dir() / "inverse_dynamics_node.yaml"  # the demo overrides no gain
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    return {k: values[k] for k in ("kp_linear", "kd_linear", "kp_angular", "kd_angular")}


def plant_lines(args: argparse.Namespace) -> list[str]:
    """The report's statement of the plant of every arm and of the controller gains."""
    arms = list(args.arms) + ([CHECK_ARM] if check_arm(args) else [])
    g = gains()
    lines = [
        "## The plant and the controller",
        "",
        "The controller (`inverse_dynamics_node`) of a realistic arm uses the paper's model "
        "(`link_model` paper, `platform_inertia` paper; on a nominal arm it shares the plant's "
        "exact model), the machine parameters of `ckcm_params.yaml` and the gains Kp = "
        f"{g['kp_linear']:g} 1/s^2, Kd = {g['kd_linear']:g} 1/s (linear) and Kp = "
        f"{g['kp_angular']:g} 1/s^2, Kd = {g['kd_angular']:g} 1/s (angular). The simulated plant "
        "(`actuator_sim_node`) per arm:",
        "",
    ]
    for arm in arms:
        label, p = plant_of(args, arm)
        if label == "nominal":
            lines.append(
                f"- `/{arm}`: **nominal plant (model check)**: the controller's own model, no "
                "sensor noise, no command latency. Its tracking error is the numerical error of "
                "the loop, not a performance figure."
            )
        else:
            lines.append(
                f"- `/{arm}`: **realistic plant**: `{p['link_model']}` links and "
                f"`{p['platform_inertia']}` platform inertia (the physically exact model), "
                f"payload mass and inertia x {p['plant_payload_scale']:g} of the controller's, "
                f"sensor noise (std) {p['noise_position'] * 1e3:g} mm on the lengths, "
                f"{p['noise_velocity'] * 1e3:g} mm/s on the rates, {p['noise_force']:g} N on the "
                f"forces, command latency {p['command_latency'] * 1e3:g} ms (one control period); "
                f"noise seed {p['noise_seed']}."
            )
    return lines + [""]


def ellipse_rows(result: dict, args: argparse.Namespace) -> list[tuple[str, str, dict]]:
    """(arm, plant label, tracking of the autonomous segment) of every arm that ran the ellipse."""
    rows = []
    for ns, s in result.get("arms", {}).items():
        arm = ns.strip("/")
        if arm not in args.arms and arm != CHECK_ARM:
            continue
        segs = [seg for seg in s.get("tracking_by_mode", []) if seg["mode"] == Mode.AUTONOMOUS]
        if segs:
            rows.append((arm, plant_of(args, arm)[0], segs[0]))
    return rows


def comparison_lines(result: dict, args: argparse.Namespace) -> list[str]:
    """Nominal (model check) and realistic tracking of the ellipse side by side (report units)."""
    from ckcm_ros.tools.analysis.metrics import UNITS

    (pu, ps), (ou, os_) = UNITS["position"], UNITS["orientation"]
    rows = ellipse_rows(result, args)
    if not rows:
        return []
    g = gains()
    lines = [
        "## Ellipse tracking: nominal and realistic plant side by side",
        "",
        f"The ellipse of eq (55) at Vmax {args.vmax:g} m/s (mode autonomous), gains Kp "
        f"{g['kp_linear']:g} 1/s^2, Kd {g['kd_linear']:g} 1/s. Nominal = the exact-model check; "
        "realistic = what hardware-like tracking looks like with this controller.",
        "",
        f"| arm | plant | position RMS [{pu}] | position peak [{pu}] | orientation RMS [{ou}] | "
        f"orientation peak [{ou}] |",
        "|---|---|---|---|---|---|",
    ]
    for arm, label, seg in sorted(rows, key=lambda r: r[1]):
        lines.append(
            f"| /{arm} | {label} | {seg['position_m']['rms'] * ps:.4g} | "
            f"{seg['position_m']['peak'] * ps:.4g} | {seg['orientation_rad']['rms'] * os_:.4g} | "
            f"{seg['orientation_rad']['peak'] * os_:.4g} |"
        )
    return lines + [""]


def write_report(args: argparse.Namespace, log: Log, codes: dict, error: str | None) -> int:
    """Analyse the bag into DIR/report.md and append the run log; returns the exit status."""
    out: Path = args.out
    report = out / "report.md"
    bags = [b for b in run_bags(args) if (b / "metadata.yaml").is_file()]
    missing = [b.name for b in run_bags(args) if b not in bags]
    if bags and missing:
        log(f"not recorded (no metadata.yaml): {', '.join(missing)}; analysing the rest")
    result = None
    if bags:
        from ckcm_ros.tools.analysis.cli import analyze_bag

        try:
            result = analyze_bag(
                bags,
                out,
                plots=not args.no_plots,
                params=config_dir() / "ckcm_params.yaml",
                preamble=plant_lines(args),
            )
        except Exception as exc:  # the report must still say what happened
            names = ", ".join(b.name for b in bags)
            log(f"analysis of {names} failed: {type(exc).__name__}: {exc}")
    else:
        log("no recorded bag: the report holds the run log only")
    head = (
        "# ckcm_demo run\n\nNo metrics: the run was not recorded or not analysed.\n\n"
        + "\n".join(plant_lines(args))
        + "\n"
    )
    body = report.read_text() if result is not None and report.is_file() else head
    compare = comparison_lines(result, args) if result is not None else []
    if compare:  # after the plant, before the first arm's section
        first, sep, rest = body.partition("\n## Arm ")
        body = first.rstrip("\n") + "\n\n" + "\n".join(compare) + "\n" + sep + rest
    cmd = (
        "ckcm_demo " + " ".join(sys.argv[1:]) if sys.argv[0].endswith("ckcm_demo") else "ckcm_demo"
    )
    plant = (
        "nominal plant"
        if args.nominal
        else "realistic plant" + (f", exact-model check /{CHECK_ARM}" if check_arm(args) else "")
    )
    body += (
        "\n## Demo run log\n\n"
        + f"`{cmd}` (arms {', '.join(args.arms)}, {plant}, task {args.task}, "
        f"Vmax {args.vmax} m/s, teleop {args.duration} s, ROS_DOMAIN_ID "
        f"{os.environ.get('ROS_DOMAIN_ID')})\n\n"
    )
    body += "```\n" + "\n".join(log.lines) + "\n```\n\n"
    body += "Exit codes: " + ", ".join(f"{k} {v}" for k, v in codes.items()) + "\n"
    if error:
        body += f"\n**The demo failed:** {error}\n"
    report.write_text(body)
    if result is not None:
        (out / "summary.json").write_text(json.dumps(result, indent=1, default=str))
        from ckcm_ros.tools.analysis.cli import summary_lines

        print("\n".join(summary_lines(result)))
        print("\n".join(line for line in compare if line.startswith("| /")))
    print(f"report: {report}")
    bad = [k for k, v in codes.items() if v not in (0, None)]
    return 1 if error or bad else 0


def main(argv: list[str] | None = None) -> int:
    """The ``ckcm_demo`` command: run the demo and write its report; returns the exit code."""
    args = parse_args(argv)
    confine_to_loopback(os.environ)
    os.environ.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN))
    args.out.mkdir(parents=True, exist_ok=True)
    log = Log()
    log(
        f"ckcm_demo: arms {' '.join(args.arms)}, task {args.task}, ROS_DOMAIN_ID "
        f"{os.environ['ROS_DOMAIN_ID']}, out {args.out}"
    )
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
