"""Helpers for the node tests.

Real node processes (the console scripts) and a real rclpy probe node.

``Arm`` starts the three executables as ``ros2 run`` would (``.venv/bin/ckcm_* --ros-args``) on the
test's own ROS domain; ``Probe`` is an rclpy node in the test process, spun by a background
executor, that records every message of the topics it is asked to watch and can publish and set
parameters; it can also host a node of the package in its executor (``Probe.host``).
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile

from ckcm_ros.ros import qos
from ckcm_ros.tools.procs import (
    EXECUTABLES,
    composed_spec,
    kill_hung,
    native_stacks_report,
    signal_and_wait,
)

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
CONFIG = ROOT / "config"


def exe(name: str) -> str:
    """The console script of node ``name`` (kinematics_node: ``ckcm_kinematics``), or ``name``."""
    name = EXECUTABLES.get(name, name)
    return str(BIN / name) if (BIN / name).exists() else name


def wait_until(
    predicate: Callable[[], Any],
    timeout: float = 20.0,
    what: str = "condition",
    poll: float = 0.02,
) -> Any:
    """The first true value of ``predicate``, polled every ``poll`` s.

    AssertionError after ``timeout`` s: an event, not a sleep, decides, so a loaded machine only
    takes longer.
    """
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Proc:
    """One node process; its output goes to a file so that a full pipe can never block it."""

    def __init__(
        self, name: str, args: list[str], env: dict, logdir: Path, options: Iterable[str] = ()
    ) -> None:
        self.name = name
        self.log_path = logdir / f"{name}.log"
        self.log = open(self.log_path, "w")
        self.popen = subprocess.Popen(
            [exe(name), *options, "--ros-args", *args],
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )

    def text(self) -> str:
        if not self.log.closed:
            self.log.flush()
        return self.log_path.read_text()

    def pause(self) -> None:
        self.popen.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        self.popen.send_signal(signal.SIGCONT)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGCONT)
            # native stacks in the log if it nears its own stop deadline
            for stacks in signal_and_wait([self.popen], sig, timeout, trace=True).values():
                self.log.write(native_stacks_report(self.name, self.popen.pid, stacks))
                self.log.flush()
            if self.popen.poll() is None:
                kill_hung([self.popen])  # its Python stacks in the log, then SIGKILL
        self.log.close()
        return self.popen.returncode


def node_args(
    extra: Iterable[str] = (), sim_time: bool = True, node_yaml: str | None = None
) -> list[str]:
    args = ["--params-file", str(CONFIG / "ckcm_params.yaml")]
    if node_yaml:
        args += ["--params-file", str(CONFIG / node_yaml)]
    if sim_time:
        args += ["-p", "use_sim_time:=true"]
    return args + list(extra)


NODE_YAMLS = (
    ("actuator_sim_node", "actuator_sim_node.yaml"),
    ("inverse_dynamics_node", "inverse_dynamics_node.yaml"),
    ("kinematics_node", "kinematics_node.yaml"),
)


def node_specific(node: str, extra: Iterable[str]) -> list[str]:
    """``-p name:=value`` arguments of one node as rcl's node-specific ``-p node:name:=value``."""
    extra = list(extra)
    return [f"{node}:{a}" if i > 0 and extra[i - 1] == "-p" else a for i, a in enumerate(extra)]


class Arm:
    """The three nodes of one arm as separate processes.

    Or (``composed``) as one ``ckcm_arm`` process, with ``options`` before its ``--ros-args``.
    """

    def __init__(
        self,
        env: dict,
        logdir: Path,
        sim: Iterable[str] = (),
        kin: Iterable[str] = (),
        idyn: Iterable[str] = (),
        ns: str = "",
        composed: bool = False,
        options: Iterable[str] = (),
    ) -> None:
        self.procs: dict[str, Proc] = {}
        remap = ["-r", f"__ns:={ns}", "-r", f"/clock:={ns}/clock"] if ns else []
        extras = dict(zip((n for n, _ in NODE_YAMLS), (sim, idyn, kin), strict=True))
        if composed:
            args = remap + composed_spec("", config=CONFIG).ros_args()[1:]
            for name, _ in NODE_YAMLS:
                args += node_specific(name, extras[name])
            self.procs["ckcm_arm"] = Proc("ckcm_arm", args, env, logdir, options)
            return
        for name, yaml_file in NODE_YAMLS:
            self.procs[name] = Proc(
                name, remap + node_args(extras[name], node_yaml=yaml_file), env, logdir
            )

    def __getitem__(self, name: str) -> Proc:
        return self.procs[name]

    def stop(self) -> dict[str, int]:
        return {name: p.stop() for name, p in reversed(list(self.procs.items()))}

    def assert_clean_exit(self) -> None:
        codes = self.stop()
        for name, code in codes.items():
            text = self.procs[name].text()
            assert code == 0, f"{name} exited with {code}:\n{text[-3000:]}"
            assert "Traceback" not in text, f"{name} printed a traceback:\n{text[-3000:]}"


class Probe:
    """An rclpy node in the test process that records topics, publishes, and sets parameters."""

    def __init__(self, domain: int, name: str = "probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.msgs: dict[str, list] = {}
        self.pubs: dict[str, Any] = {}
        self.hosted: list[Node] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001 - context shut down under us
            pass

    def watch(self, topic: str, msg_type, profile=qos.CONTROL) -> list:
        box: list = []
        self.msgs[topic] = box

        def cb(msg, box=box):
            box.append((time.monotonic(), msg))

        deep = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100000,
            reliability=profile.reliability,
            durability=profile.durability,
        )  # the probe must not lose what it records
        with self._lock:
            self.node.create_subscription(msg_type, topic, cb, deep)
        return box

    def publisher(self, topic: str, msg_type, profile=qos.INPUT):
        if topic not in self.pubs:
            with self._lock:
                self.pubs[topic] = self.node.create_publisher(msg_type, topic, profile)
        return self.pubs[topic]

    def publish(self, topic: str, msg, profile=qos.INPUT) -> None:
        """Publish a message.

        The first time on a topic, wait until a subscriber has matched (volatile QoS).
        """
        new = topic not in self.pubs
        pub = self.publisher(topic, type(msg), profile)
        if new:
            self.wait_subscribers(topic)
        pub.publish(msg)

    def wait_for(
        self, predicate: Callable[[], Any], timeout: float = 20.0, what: str = "condition"
    ) -> Any:
        return wait_until(predicate, timeout, what)

    def wait_subscribers(self, topic: str, n: int = 1, timeout: float = 20.0) -> None:
        pub = self.pubs[topic]
        self.wait_for(
            lambda: pub.get_subscription_count() >= n, timeout, f"a subscriber on {topic}"
        )

    def set_parameters(self, node_name: str, values: dict, timeout: float = 10.0):
        """Call <node>/set_parameters through the standard service; returns the list of results."""
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"{node_name}/set_parameters")
        assert client.wait_for_service(timeout), f"no parameter service for {node_name}"
        req = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        future = client.call_async(req)
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.01)
        assert future.done(), "set_parameters timed out"
        return future.result().results

    def call_trigger(self, service: str, timeout: float = 10.0):
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout), f"no service {service}"
        future = client.call_async(Trigger.Request())
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.01)
        assert future.done(), f"{service} timed out"
        return future.result()

    def host(self, factory: Callable[[rclpy.Context], Node]) -> Node:
        """Build a node in the probe's context (``factory(context)``), spun by its executor.

        A node of the package under test then runs in a real executor, its callbacks called by
        rclpy for real messages.
        """
        with self._lock:
            node = factory(self.context)
            self.hosted.append(node)
        self.executor.add_node(node)
        return node

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(2.0)
        for node in self.hosted:
            node.destroy_node()


def events(box: list, event: str | None = None) -> list[dict]:
    """The ~/status messages of a recorded box as dicts of their values (+ 'level', 'message')."""
    out = []
    for _, msg in box:
        d = {kv.key: kv.value for kv in msg.values}
        d["level"], d["message"] = msg.level, msg.message
        if event is None or d.get("event") == event:
            out.append(d)
    return out


def stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def finite_msg(msg) -> bool:
    """True if every float field of a (nested) message is finite."""
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if isinstance(v, float):
            if not np.isfinite(v):
                return False
        elif hasattr(v, "get_fields_and_field_types"):
            if not finite_msg(v):
                return False
        elif isinstance(v, (list, tuple)) or (
            hasattr(v, "__len__") and not isinstance(v, (str, bytes))
        ):
            for item in v:
                if isinstance(item, float):
                    if not np.isfinite(item):
                        return False
                elif hasattr(item, "get_fields_and_field_types") and not finite_msg(item):
                    return False
    return True
