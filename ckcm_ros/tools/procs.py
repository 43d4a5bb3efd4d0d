"""Start the nodes of one or more arms as separate processes, exactly as ``ros2 run`` would, and stop them cleanly.

One place for how an arm is started (used by ``ckcm-demo``, the launch file's twin in ``launch/``, the node
tests and the benchmarks)::

    <bin>/kinematics_node --ros-args -r __ns:=/left -r /clock:=/left/clock -p use_sim_time:=true \
        -p frame_prefix:=left/ --params-file <config>/ckcm_params.yaml --params-file <config>/kinematics_node.yaml

``<bin>`` is the directory of the console scripts (next to ``sys.executable`` in a venv, or
``install/ckcm_ros/lib/ckcm_ros`` after ``colcon build``), ``<config>`` the package's share directory
``share/ckcm_ros/config`` when the package is in the ament index, otherwise the repository's ``config/``.

No rclpy import here: this module only builds command lines and manages child processes.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, MutableMapping, Optional, Sequence

#: The three executables of one arm, in start order (the simulation owns the clock, so it comes first).
NODES: tuple[str, ...] = ("actuator_sim_node", "inverse_dynamics_node", "kinematics_node")
#: The composed executable of one arm: the three nodes in one process (ckcm_ros.nodes.arm).
ARM_EXECUTABLE = "ckcm_arm"
#: The default arm namespaces of a dual-arm set-up.
ARMS: tuple[str, ...] = ("left", "right")
#: Domain used when the caller has no ROS_DOMAIN_ID.
DEFAULT_DOMAIN = 57
#: Fast DDS 2.x (Jazzy) reads its default XML profiles from the file this variable names.
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The loopback-only profile in the config directory.
LOOPBACK_PROFILE = "fastdds_loopback.xml"


def wait_for_line(proc: subprocess.Popen, word: str, timeout: float = 30.0, stream: str = "stdout") -> None:
    """Block until a child started with text pipes prints a line containing ``word`` on ``stream``.

    Raises RuntimeError when the child exits first or ``timeout`` seconds pass.
    """
    deadline = time.monotonic() + timeout
    pipe = getattr(proc, stream)
    while time.monotonic() < deadline:
        line = pipe.readline()
        if word in line:
            return
        if not line and proc.poll() is not None:
            raise RuntimeError(f"{proc.args} exited: {proc.stderr.read()}")
    raise RuntimeError(f"no {word!r} from {proc.args} within {timeout} s")


def bin_dir() -> Path:
    """Directory of the console scripts of the running interpreter (``<venv>/bin``)."""
    return Path(sys.executable).parent


def config_dir() -> Path:
    """``share/ckcm_ros/config`` if ckcm_ros is in the ament index, else the repository's ``config/``."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            share = Path(get_package_share_directory("ckcm_ros")) / "config"
            if (share / "ckcm_params.yaml").is_file():
                return share
        except (PackageNotFoundError, OSError):   # not indexed, or no AMENT_PREFIX_PATH at all
            pass
    except ImportError:
        pass
    repo = Path(__file__).resolve().parents[2] / "config"
    if (repo / "ckcm_params.yaml").is_file():
        return repo
    raise FileNotFoundError("cannot find ckcm_params.yaml: ckcm_ros is neither in the ament index nor in a source tree")


def confine_to_loopback(env: MutableMapping[str, str],
                        force: bool = False) -> MutableMapping[str, str]:
    """Point ``env`` at the loopback-only Fast DDS profile (``config/fastdds_loopback.xml``).

    The profile binds every UDP socket to 127.0.0.1 and discovers by unicast to 127.0.0.1
    (docs/networking.md). A profile the caller already names in ``FASTRTPS_DEFAULT_PROFILES_FILE``
    (a robot network's) is kept unless ``force``. ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT``
    lets that profile decide the reach: with ``LOCALHOST`` rmw_fastrtps adds a discovery locator on
    the any-address of its own, which opens sockets on 0.0.0.0 and on the network interface.
    """
    if force or not env.get(PROFILE_ENV):
        profile = config_dir() / LOOPBACK_PROFILE
        if not profile.is_file():
            raise FileNotFoundError(f"{profile}: the loopback Fast DDS profile is not installed")
        env[PROFILE_ENV] = str(profile)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    return env


def ros_env(domain: Optional[int] = None, base: Optional[Mapping[str, str]] = None) -> dict[str, str]:
    """Environment for child processes: the loopback profile (:func:`confine_to_loopback`), the
    given (or the caller's, or a fixed) domain."""
    env = dict(os.environ if base is None else base)
    confine_to_loopback(env)
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _ros_value(value) -> str:
    """A parameter value in the YAML syntax ``-p name:=value`` takes."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    return str(value)


@dataclass(frozen=True)
class NodeSpec:
    """How one node of one arm is started: the single description behind the command line and the launch file."""

    executable: str
    namespace: str                                  #: "/left", or "" for the root namespace
    remappings: tuple[tuple[str, str], ...]         #: (from, to), e.g. ("/clock", "/left/clock")
    params_files: tuple[Path, ...]                  #: ckcm_params.yaml, then <node>.yaml if it exists
    parameters: dict                                #: -p overrides, applied after the files

    def ros_args(self) -> list[str]:
        """``--ros-args`` exactly as ``ros2 run ckcm_ros <exe> --ros-args ...`` takes them."""
        args = ["--ros-args"]
        if self.namespace:
            args += ["-r", f"__ns:={self.namespace}"]
        for src, dst in self.remappings:
            args += ["-r", f"{src}:={dst}"]
        for f in self.params_files:
            args += ["--params-file", str(f)]
        for name, value in self.parameters.items():
            args += ["-p", f"{name}:={_ros_value(value)}"]
        return args


def node_spec(arm: str, node: str, params: Optional[Mapping[str, object]] = None,
              config: Optional[Path] = None, sim_time: bool = True) -> NodeSpec:
    """The start-up of ``node`` in namespace ``/<arm>`` with its own clock ``/<arm>/clock`` and frames ``<arm>/...``.

    An empty ``arm`` means no namespace and no frame prefix.
    """
    config = config_dir() if config is None else Path(config)
    files = [config / "ckcm_params.yaml"]
    if (config / f"{node}.yaml").is_file():
        files.append(config / f"{node}.yaml")
    parameters: dict = {"use_sim_time": sim_time}
    if arm:
        parameters["frame_prefix"] = f"{arm}/"
    parameters.update(params or {})
    return NodeSpec(node, f"/{arm}" if arm else "", (("/clock", f"/{arm}/clock"),) if arm else (),
                    tuple(files), parameters)


def shared_node_parameters(files: Iterable[Path]) -> dict[str, dict[str, object]]:
    """{node: {name: value}} for every parameter that more than one node params file sets.

    The node files are ``/**`` files (they apply to any node that declares a name), so in one process a
    name two nodes declare (``link_model``: the controller's and the plant's) would reach both from the
    last file; :func:`composed_spec` gives those to their own node with rcl's ``-p <node>:<name>:=``.
    """
    import yaml

    values = {}
    for f in files:
        doc = yaml.safe_load(Path(f).read_text()) or {}
        values[Path(f).stem] = next(iter(doc.values()), {}).get("ros__parameters", {})
    counts: dict[str, int] = {}
    for params in values.values():
        for name in params:
            counts[name] = counts.get(name, 0) + 1
    return {node: {k: v for k, v in params.items() if counts[k] > 1} for node, params in values.items()}


def composed_spec(arm: str, params: Optional[Mapping[str, Mapping[str, object]]] = None,
                  config: Optional[Path] = None, sim_time: bool = True) -> NodeSpec:
    """The start-up of ``ckcm_arm``: the machine's and the three nodes' params files; the names several
    nodes share, and every ``params[node]`` override, as ``-p <node>:<name>:=value`` (rcl's
    node-specific form), so that each reaches its own node only."""
    specs = [node_spec(arm, n, None, config, sim_time) for n in NODES]
    files = tuple(dict.fromkeys(f for spec in specs for f in spec.params_files))
    parameters = dict(specs[0].parameters)
    node_files = [f for f in files if f.stem in NODES]
    for node, overrides in shared_node_parameters(node_files).items():
        parameters.update({f"{node}:{name}": value for name, value in overrides.items()})
    for node, overrides in (params or {}).items():
        parameters.update({f"{node}:{name}": value for name, value in overrides.items()})
    return NodeSpec(ARM_EXECUTABLE, specs[0].namespace, specs[0].remappings, files, parameters)


def arm_ros_args(arm: str, node: str, params: Optional[Mapping[str, object]] = None,
                 config: Optional[Path] = None, sim_time: bool = True) -> list[str]:
    """The ``--ros-args`` of ``node`` in namespace ``/<arm>`` (see :func:`node_spec`)."""
    return node_spec(arm, node, params, config, sim_time).ros_args()


def node_command(arm: str, node: str, params: Optional[Mapping[str, object]] = None,
                 bindir: Optional[Path] = None, config: Optional[Path] = None, sim_time: bool = True) -> list[str]:
    """Full command line of one node, as ``ros2 run ckcm_ros <node> --ros-args ...`` would execute it."""
    exe = Path(bindir or bin_dir()) / node
    return [str(exe)] + arm_ros_args(arm, node, params, config, sim_time)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Child-side: get SIGTERM if the parent dies, so a killed demo leaves no stragglers (Linux only)."""
    os.setsid()
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    """One started process with its log file."""

    name: str
    cmd: list[str]
    proc: subprocess.Popen
    log: Optional[Path] = None

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        if self.log is None or not self.log.is_file():
            return ""
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])


@dataclass
class ProcessGroup:
    """Children started together and stopped together: SIGINT, wait, then SIGTERM, then SIGKILL."""

    env: dict[str, str]
    log_dir: Optional[Path] = None
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, cmd: Sequence[str]) -> Child:
        log = None
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = self.log_dir / f"{name}.log"
            out = open(log, "wb")
        try:
            proc = subprocess.Popen(list(cmd), env=self.env, stdin=subprocess.DEVNULL, stdout=out,
                                    stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
        finally:
            if out is not subprocess.DEVNULL:
                out.close()
        child = Child(name, list(cmd), proc, log)
        self.children.append(child)
        return child

    def start_arm(self, arm: str, params: Optional[Mapping[str, Mapping[str, object]]] = None,
                  nodes: Iterable[str] = NODES, bindir: Optional[Path] = None,
                  config: Optional[Path] = None, composed: bool = False) -> list[Child]:
        """Start the nodes of one arm; ``params[node]`` adds ``-p`` overrides for that node.

        ``composed``: one ``ckcm_arm`` process instead of one process per node.
        """
        params = params or {}
        if composed:
            spec = composed_spec(arm, params, config)
            return [self.start(f"{arm or 'root'}_{ARM_EXECUTABLE}",
                               [str(Path(bindir or bin_dir()) / ARM_EXECUTABLE)] + spec.ros_args())]
        return [self.start(f"{arm or 'root'}_{n}", node_command(arm, n, params.get(n), bindir, config))
                for n in nodes]

    def dead(self) -> list[Child]:
        """Children that have exited."""
        return [c for c in self.children if not c.alive]

    def stop(self, children: Optional[Iterable[Child]] = None, timeout: float = 10.0) -> dict[str, int]:
        """Stop children (default: all, in reverse start order): SIGINT, wait, escalate. Returns exit codes."""
        todo = list(reversed(self.children)) if children is None else list(children)
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            running = [c for c in todo if c.alive]
            if not running:
                break
            for c in running:
                try:
                    c.proc.send_signal(sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for c in running:
                try:
                    c.proc.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return {c.name: c.proc.returncode for c in todo}

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
