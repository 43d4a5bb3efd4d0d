"""Status events on ``~/status`` and a 1 Hz ``/diagnostics`` summary with counters.

``~/status`` carries one ``diagnostic_msgs/DiagnosticStatus`` per event (a mode change, a rejected input,
a stale stream, ...): ``name`` = the node's fully qualified name, ``message`` = human text, ``values`` =
key ``event`` plus event-specific keys such as ``mode``, ``reason``, ``input``. The same text goes to the
log (WARN for WARN/ERROR events, INFO otherwise).

``/diagnostics`` is published on a steady (wall-clock) timer so that it keeps reporting when the simulated
clock stops (a paused simulation is exactly when a fault report matters). It carries every counter
(``rejected/<topic>``, ``missed_cycles``, ...) and the node's current summary values.
"""
from __future__ import annotations

from collections import Counter
from typing import Callable, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ckcm_ros.ros import qos

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


def _kv(values: dict) -> list[KeyValue]:
    return [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]


class Reporter:
    """Owns a node's ``~/status`` publisher, its counters and its ``/diagnostics`` timer."""

    def __init__(self, node: Node, summary: Optional[Callable[[], dict]] = None, period: float = 1.0) -> None:
        self.node = node
        self.counters: Counter[str] = Counter()
        self.level = OK
        self.last_message = "running"
        self._summary = summary or (lambda: {})
        self._name = node.get_fully_qualified_name()
        self._status_pub = node.create_publisher(DiagnosticStatus, "~/status", qos.STATUS)
        self._diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self._timer = node.create_timer(period, self.publish_diagnostics,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def event(self, event: str, message: str, level: int = OK, **values) -> None:
        """Publish one status event, log it, and count it as ``event/<event>``."""
        self.counters[f"event/{event}"] += 1
        self.level, self.last_message = level, message
        msg = DiagnosticStatus(level=level, name=self._name, message=message,
                               hardware_id=self.node.get_namespace(),
                               values=_kv({"event": event, **values}))
        self._status_pub.publish(msg)
        log = self.node.get_logger()
        if level >= WARN:   # two call sites: rclpy fixes the severity of each logging call site
            log.warning(f"[{event}] {message}")
        else:
            log.info(f"[{event}] {message}")

    def rejected(self, topic: str, reason: str, **values) -> None:
        """An input was rejected: WARN log, ``rejected/<topic>`` counter, ``rejected`` event."""
        self.counters[f"rejected/{topic}"] += 1
        self.event("rejected", f"rejected {topic}: {reason}", WARN, input=topic, reason=reason, **values)

    def count(self, key: str, n: int = 1) -> None:
        """Add ``n`` to the counter ``key`` (published with every 1 Hz summary)."""
        self.counters[key] += n

    def publish_diagnostics(self) -> None:
        """The 1 Hz summary: every counter plus the node's own summary values."""
        values = {**self._summary(), **dict(sorted(self.counters.items()))}
        status = DiagnosticStatus(level=self.level, name=self._name, message=self.last_message,
                                  hardware_id=self.node.get_namespace(), values=_kv(values))
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self._diag_pub.publish(arr)
