"""Start the nodes of one or more arms as separate processes and stop them cleanly.

Each process is started exactly as ``ros2 run`` would.

Used by ``ckcm_demo``, the node tests and the benchmarks. What each process is (executable,
``--ros-args``, params files) comes from :mod:`ckcm_ros.ros.startup`, which the launch file uses
too; this module adds the directory of the console scripts (``<bin>``: next to ``sys.executable``
in a venv, or ``install/ckcm_ros/lib/ckcm_ros`` after ``colcon build``) and the child processes.

No rclpy import here: this module only builds command lines and manages child processes.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ckcm_ros.ros.signals import STACKS_SIGNAL, STOP_DEADLINE
from ckcm_ros.ros.startup import (
    ARM_EXECUTABLE,
    EXECUTABLES,
    NODES,
    NodeSpec,
    arm_ros_args,
    composed_spec,
    config_dir,
    node_spec,
    shared_node_parameters,
)

#: With the names of :mod:`ckcm_ros.ros.startup`, re-exported for the callers that start processes.
__all__ = [
    "ARM_EXECUTABLE",
    "ARMS",
    "DEFAULT_DOMAIN",
    "EXECUTABLES",
    "NODES",
    "Child",
    "NodeSpec",
    "ProcessGroup",
    "arm_ros_args",
    "bin_dir",
    "composed_spec",
    "config_dir",
    "kill_hung",
    "native_stacks",
    "native_stacks_report",
    "node_command",
    "node_spec",
    "rest_of_graph",
    "ros_env",
    "shared_node_parameters",
    "wait_for_line",
]

#: The default arm namespaces of a dual-arm set-up.
ARMS: tuple[str, ...] = ("left", "right")
#: Domain used when the caller has no ROS_DOMAIN_ID.
DEFAULT_DOMAIN = 57
#: Fast DDS 2.x (Jazzy) reads its default XML profiles from the file this variable names.
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The loopback-only profile in the config directory.
LOOPBACK_PROFILE = "fastdds_loopback.xml"


def wait_for_line(
    proc: subprocess.Popen, word: str, timeout: float = 30.0, stream: str = "stdout"
) -> None:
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


def rest_of_graph(arms: Sequence[str]) -> list[str]:
    """``ckcm_recorder``'s topic options beside arms that record themselves (``ckcm_arm -o``).

    Every topic except those the arms publish and record in-process: everything in their
    namespaces but ``master/pose`` (the master arm's), and ``/diagnostics``.
    """
    names = "|".join(arms)
    return ["-a", "-x", f"^/({names})/(?!master/pose$)|^/diagnostics$"]


def bin_dir() -> Path:
    """Directory of the console scripts of the running interpreter (``<venv>/bin``)."""
    return Path(sys.executable).parent


def confine_to_loopback(
    env: MutableMapping[str, str], force: bool = False
) -> MutableMapping[str, str]:
    """Point ``env`` at the loopback-only Fast DDS profile (``config/fastdds_loopback.xml``).

    With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.

    The profile binds the discovery and user sockets to 127.0.0.1 and discovers by unicast to
    127.0.0.1 (docs/networking.md). A profile the caller already names in
    ``FASTRTPS_DEFAULT_PROFILES_FILE`` (a robot network's) is kept unless ``force``. Every process
    the project starts keeps the discovery range LOCALHOST; under it rmw_fastrtps adds two sockets
    of its own beside the profile's (docs/networking.md says which).
    """
    if force or not env.get(PROFILE_ENV):
        profile = config_dir() / LOOPBACK_PROFILE
        if not profile.is_file():
            raise FileNotFoundError(f"{profile}: the loopback Fast DDS profile is not installed")
        env[PROFILE_ENV] = str(profile)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def ros_env(domain: int | None = None, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for child processes.

    The loopback profile (:func:`confine_to_loopback`), the given (or the caller's, or a fixed)
    domain.
    """
    env = dict(os.environ if base is None else base)
    confine_to_loopback(env)
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("ROS_DOMAIN_ID", str(DEFAULT_DOMAIN))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def node_command(
    arm: str,
    node: str,
    params: Mapping[str, object] | None = None,
    bindir: Path | None = None,
    config: Path | None = None,
    sim_time: bool = True,
) -> list[str]:
    """Full command line of node ``node``, as ``ros2 run ckcm_ros <executable> --ros-args ...``."""
    exe = Path(bindir or bin_dir()) / EXECUTABLES[node]
    return [str(exe)] + arm_ros_args(arm, node, params, config, sim_time)


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    """Child-side: SIGTERM when the parent dies, so a killed demo leaves no stragglers (Linux)."""
    os.setsid()
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    """One started process with its log file."""

    name: str
    cmd: list[str]
    proc: subprocess.Popen
    log: Path | None = None
    native_stacks: str | None = None

    @property
    def alive(self) -> bool:
        """Whether the process is still running."""
        return self.proc.poll() is None

    def log_tail(self, lines: int = 20) -> str:
        """The last ``lines`` lines of the process's log file (empty without one).

        After them, the native stack of the main thread if a stop took the native stacks
        (`keep_native_stacks`): the Python stacks that the process writes at its own stop deadline
        end in one line inside rclpy when the hang is in its C code or in DDS.
        """
        tail = ""
        if self.log is not None and self.log.is_file():
            tail = "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        if self.native_stacks:
            tail += f"\n[native stack of the main thread, {_LATE}]\n"
            tail += main_thread_stack(self.native_stacks, self.proc.pid)
        return tail

    def keep_native_stacks(self, stacks: str) -> None:
        """Keep the native stacks a stop took, and append them to the log (else to stderr)."""
        self.native_stacks = stacks
        text = native_stacks_report(self.name, self.proc.pid, stacks)
        if self.log is None:
            print(text, file=sys.stderr)
            return
        with open(self.log, "a", errors="replace") as log:  # the child's own writes append too
            log.write(text)


#: How long a hung child gets to write its stacks (`STACKS_SIGNAL`) before it is killed.
STACKS_GRACE = 1.0


#: A child still running this long after its stop signal is one second from its own stop deadline
#: (`STOP_DEADLINE`: it then writes its Python stacks and ends with status 1). ``trace`` takes its
#: native stacks first, because a hang in rclpy's C code or in DDS shows in Python as one line.
NATIVE_STACKS_AFTER = STOP_DEADLINE - 1.0
#: What the native stacks in a log are (a process may be slow rather than hung, a recorder
#: closing a large bag).
_LATE = f"still running {NATIVE_STACKS_AFTER:.0f} s after its stop signal"
#: Longest gdb may take to read a process's native stacks (2-3 s on this machine) [s].
NATIVE_STACKS_TIMEOUT = 60.0


def signal_and_wait(
    procs: Iterable[subprocess.Popen], sig: int, wait: float, trace: bool = False
) -> dict[subprocess.Popen, str]:
    """Send ``sig`` to those of ``procs`` still running; wait up to ``wait`` s for them to end.

    ``trace``: those still running `NATIVE_STACKS_AFTER` s after the signal (if ``wait`` is
    longer) get their native stacks taken (`native_stacks`); returned by process.
    """
    running = [p for p in procs if p.poll() is None]
    for p in running:
        try:
            p.send_signal(sig)
        except ProcessLookupError:  # ended in between
            pass
    start = time.monotonic()
    traces: dict[subprocess.Popen, str] = {}
    if trace and wait > NATIVE_STACKS_AFTER:
        _wait_until(running, start + NATIVE_STACKS_AFTER)
        for p in running:
            stacks = native_stacks(p.pid) if p.poll() is None else None
            if stacks:
                traces[p] = stacks
    _wait_until(running, start + wait)
    return traces


def _wait_until(procs: Sequence[subprocess.Popen], deadline: float) -> None:
    """Wait until every one of ``procs`` has ended or ``deadline`` (`time.monotonic`) passed."""
    for p in procs:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass


def native_stacks(pid: int) -> str | None:
    """The native stack of every thread of process ``pid``, read by gdb; None if gdb cannot.

    gdb (when installed) stops the process while it reads them, then lets it go on. None without
    gdb, when it may not attach (ptrace), or when the process ended first.
    """
    gdb = shutil.which("gdb")
    if gdb is None:
        return None
    try:
        done = subprocess.run(
            [gdb, "-p", str(pid), "-batch", "-nx", "-ex", "thread apply all bt"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            errors="replace",
            timeout=NATIVE_STACKS_TIMEOUT,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout if f"(LWP {pid})" in done.stdout else None


def native_stacks_report(name: str, pid: int, stacks: str) -> str:
    """The native stacks of process ``name`` as they go into its log, with a header line."""
    return f"\n[native stacks of {name} (pid {pid}), {_LATE}]\n{stacks}"


def main_thread_stack(stacks: str, pid: int) -> str:
    """The main thread's part of gdb's ``thread apply all bt`` for process ``pid``."""
    lines = [line for line in stacks.splitlines() if not line.startswith("[Inferior ")]
    head = [k for k, line in enumerate(lines) if line.startswith("Thread ")]
    for start, end in zip(head, [*head[1:], len(lines)], strict=True):
        if f"(LWP {pid})" in lines[start]:
            return "\n".join(lines[start:end]).rstrip()
    return ""


def kill_hung(procs: Iterable[subprocess.Popen]) -> None:
    """Kill those of ``procs`` that a stop left running, after they wrote their threads' stacks.

    A ckcm_ros executable writes them to its stderr on `STACKS_SIGNAL`
    (:mod:`ckcm_ros.ros.signals`), so the log of a process that hung says where.
    """
    procs = list(procs)
    signal_and_wait(procs, STACKS_SIGNAL, STACKS_GRACE)
    signal_and_wait(procs, signal.SIGKILL, 3.0)


@dataclass
class ProcessGroup:
    """Children started together and stopped together: SIGINT, wait, SIGTERM, then `kill_hung`."""

    env: dict[str, str]
    log_dir: Path | None = None
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, cmd: Sequence[str]) -> Child:
        """Start ``cmd`` as child ``name``, its output to ``log_dir/<name>.log`` if set."""
        log = None
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log = self.log_dir / f"{name}.log"
            log.write_bytes(b"")
            out = open(log, "ab")  # appending: `Child.keep_native_stacks` is not overwritten
        try:
            proc = subprocess.Popen(
                list(cmd),
                env=self.env,
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )
        finally:
            if out is not subprocess.DEVNULL:
                out.close()
        child = Child(name, list(cmd), proc, log)
        self.children.append(child)
        return child

    def start_arm(
        self,
        arm: str,
        params: Mapping[str, Mapping[str, object]] | None = None,
        nodes: Iterable[str] = NODES,
        bindir: Path | None = None,
        config: Path | None = None,
        composed: bool = False,
        options: Sequence[str] = (),
    ) -> list[Child]:
        """Start the nodes of one arm; ``params[node]`` adds ``-p`` overrides for that node.

        ``composed``: one ``ckcm_arm`` process instead of one process per node, with ``options``
        (``ckcm_arm``'s own, such as ``-o BAG``) before its ``--ros-args``.
        """
        params = params or {}
        if composed:
            spec = composed_spec(arm, params, config)
            return [
                self.start(
                    f"{arm or 'root'}_{ARM_EXECUTABLE}",
                    [str(Path(bindir or bin_dir()) / ARM_EXECUTABLE), *options] + spec.ros_args(),
                )
            ]
        if options:
            raise ValueError("options are ckcm_arm's: they need composed=True")
        return [
            self.start(f"{arm or 'root'}_{n}", node_command(arm, n, params.get(n), bindir, config))
            for n in nodes
        ]

    def dead(self) -> list[Child]:
        """Children that have exited."""
        return [c for c in self.children if not c.alive]

    def stop(
        self, children: Iterable[Child] | None = None, timeout: float = 10.0
    ) -> dict[str, int]:
        """Stop children (default: all, in reverse start order): SIGINT, wait, escalate.

        A child still running `NATIVE_STACKS_AFTER` s after its SIGINT gets its native stacks
        taken into its log (`Child.keep_native_stacks`). Returns the exit codes.
        """
        todo = list(reversed(self.children)) if children is None else list(children)
        procs = [c.proc for c in todo]
        traces = signal_and_wait(procs, signal.SIGINT, timeout, trace=True)
        for child in todo:
            if child.proc in traces:
                child.keep_native_stacks(traces[child.proc])
        signal_and_wait(procs, signal.SIGTERM, 3.0)
        kill_hung(procs)
        return {c.name: c.proc.returncode for c in todo}

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
