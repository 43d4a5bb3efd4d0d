"""Talking to running ckcm_ros nodes from a tool or a test.

Parameters, services, status events, waiting.

Everything goes through standard interfaces only: ``rcl_interfaces/srv/SetParameters`` on
``<node>/set_parameters`` (what ``ros2 param set`` uses), ``std_srvs/srv/Trigger`` services, and
the node's ``~/status`` events (diagnostic_msgs/DiagnosticStatus, transient-local so a late
subscriber sees the recent history).
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ckcm_ros.ros import qos


def spin_until(
    node: Node, predicate: Callable[[], bool], timeout: float, step: float = 0.01
) -> bool:
    """Spin ``node`` until ``predicate()`` is true or ``timeout`` seconds of wall time have passed.

    The node's executor is used if it has one (see :class:`Probe`), else rclpy's global executor.
    """
    deadline = time.monotonic() + timeout
    executor = node.executor
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        if executor is not None:
            executor.spin_once(timeout_sec=step)
        else:
            rclpy.spin_once(node, timeout_sec=step)


class Probe:
    """A node in a context of its own on a given domain.

    For tests and benchmarks that watch other processes.
    """

    def __init__(self, domain: int, name: str = "ckcm_probe") -> None:
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain))
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Spin the probe until ``predicate()`` holds (True) or ``timeout`` [s] passed (False)."""
        return spin_until(self.node, predicate, timeout)

    def spin_for(self, seconds: float) -> None:
        """Spin the probe for ``seconds`` [s]."""
        spin_until(self.node, lambda: False, seconds)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> Probe:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _call(node: Node, client, request, timeout: float, attempt: float = 1.0):
    """Call a service, re-sending the request every ``attempt`` seconds until ``timeout``.

    A request sent just after discovery can lose its response (the server's reply writer has not
    yet matched the client's reader), so a call that gets no answer is sent again; the services
    used here are idempotent (set a parameter, queue the ellipse).
    """
    deadline = time.monotonic() + timeout
    if not spin_until(node, client.service_is_ready, timeout):
        raise TimeoutError(f"service {client.srv_name} not available after {timeout:g} s")
    while True:
        future = client.call_async(request)
        wait = min(attempt, max(0.0, deadline - time.monotonic()))
        if spin_until(node, future.done, wait):
            return future.result()
        client.remove_pending_request(future)
        if time.monotonic() >= deadline:
            raise TimeoutError(f"service {client.srv_name} did not answer within {timeout:g} s")
        attempt *= 2.0


#: the service clients of each node, kept for its lifetime (see `client`)
_CLIENTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def client(node: Node, srv_type, service: str):
    """The client of ``node`` for ``service``, created on first use and kept with the node.

    A new client must be discovered by the server before a call gets through, and the first
    request after discovery can lose its response (see `_call`), which costs a re-send a second
    later; a kept client is matched once.
    """
    clients = _CLIENTS.setdefault(node, {})
    key = (srv_type, service)
    if key not in clients:
        clients[key] = node.create_client(srv_type, service)
    return clients[key]


def set_parameters(
    node: Node, target: str, values: Mapping[str, Any], timeout: float = 20.0
) -> list[tuple[bool, str]]:
    """Set parameters of the node ``target`` (fully qualified, e.g. ``/left/kinematics_node``).

    Returns one (successful, reason) per parameter, in the order given.
    """
    req = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    )
    res = _call(node, client(node, SetParameters, f"{target}/set_parameters"), req, timeout)
    return [(r.successful, r.reason) for r in res.results]


def trigger(node: Node, service: str, timeout: float = 20.0) -> tuple[bool, str]:
    """Call a std_srvs/Trigger service; returns (success, message)."""
    res = _call(node, client(node, Trigger, service), Trigger.Request(), timeout)
    return res.success, res.message


class LatestClock:
    """The newest time of a clock topic (rosgraph_msgs/Clock), read when asked.

    A simulated clock ticks at the step rate (1 kHz per arm), and rclpy's executor costs about
    300 us of CPU per message that arrives alone: a tool that only needs "how far has the arm's
    time got" would spend a third of a core per arm on it, taken from the arms it watches. This
    subscription belongs to a callback group that no executor runs or waits on
    (`ckcm_ros.ros.take_loop.TakenElsewhere`); DDS keeps the newest samples (best effort, keep
    last 5) and :meth:`ns` takes them.
    """

    def __init__(self, node: Node, topic: str) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock

        from ckcm_ros.ros.take_loop import TakenElsewhere

        self._sub = node.create_subscription(
            Clock, topic, _never_called, qos_profile_sensor_data, callback_group=TakenElsewhere()
        )
        self._ns: int | None = None

    def ns(self) -> int | None:
        """The clock's newest time [ns], or None before its first message."""
        from ckcm_ros.ros.convert import stamp_to_ns

        take, msg_type = self._sub.handle.take_message, self._sub.msg_type
        while (taken := take(msg_type, False)) is not None:
            self._ns = stamp_to_ns(taken[0].clock)
        return self._ns


def _never_called(msg) -> None:  # pragma: no cover - the subscription's group runs nothing
    raise AssertionError("LatestClock's subscription is taken by LatestClock.ns only")


@dataclass
class Event:
    """One ``~/status`` event."""

    node: str
    level: int
    message: str
    values: dict
    wall: float = field(default_factory=time.time)

    @property
    def kind(self) -> str:
        """The ``event`` value: what kind of event this is (an empty string if none)."""
        return self.values.get("event", "")


class StatusLog:
    """Collects the ``~/status`` events of the given nodes (fully qualified names)."""

    def __init__(self, node: Node, targets: list[str]) -> None:
        self.events: list[Event] = []
        self._subs = [
            node.create_subscription(
                DiagnosticStatus, f"{t}/status", lambda m, t=t: self._on(t, m), qos.STATUS
            )
            for t in targets
        ]

    def _on(self, target: str, msg: DiagnosticStatus) -> None:
        self.events.append(
            Event(
                target,
                int.from_bytes(msg.level, "little")
                if isinstance(msg.level, bytes)
                else int(msg.level),
                msg.message,
                {kv.key: kv.value for kv in msg.values},
            )
        )

    def last(self, node: str, kinds: tuple[str, ...], since: float = 0.0) -> Event | None:
        """The newest event of ``node`` of one of these kinds received at or after ``since``.

        ``since`` is a wall time.
        """
        found = [e for e in self.events if e.node == node and e.kind in kinds and e.wall >= since]
        return found[-1] if found else None

    def find(self, node: str, kind: str, since: float = 0.0, **values: str) -> Event | None:
        """The first event of ``node`` of this kind matching values received at or after ``since``.

        ``since`` is a wall time.
        """
        for e in self.events:
            if (
                e.node == node
                and e.kind == kind
                and e.wall >= since
                and all(e.values.get(k) == v for k, v in values.items())
            ):
                return e
        return None
