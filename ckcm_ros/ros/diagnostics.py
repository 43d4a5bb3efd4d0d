"""Status events on ``~/status`` and a 1 Hz ``/diagnostics`` summary of the node's current health.

``~/status`` carries one ``diagnostic_msgs/DiagnosticStatus`` per event (a mode change, a rejected
input, a stale stream, ...): ``name`` = the node's fully qualified name, ``message`` = human text,
``values`` = key ``event`` plus event-specific keys such as ``mode``, ``reason``, ``input``. The
same text goes to the log (WARN for WARN/ERROR events, INFO otherwise). ``~/status`` is
transient-local with a history (``qos.STATUS``): a late joiner first receives the *oldest* retained
events, so ``ros2 topic echo --once ~/status`` shows history, not the present. The present is on
``/diagnostics``.

``/diagnostics`` is the current health, in the style of ``diagnostic_updater``: published on a
steady (wall-clock) timer, so that it keeps reporting when the simulated clock stops; its level and
message describe the node *now*:

* a **condition** is opened by a WARN/ERROR event and closed by its counterpart (`CLOSED_BY`:
  ``stale`` by ``resumed`` of the same input, ``endstop`` by ``endstop_cleared``, ``clamped`` by
  ``unclamped``, ...); it counts while it is open;
* any other WARN/ERROR event (a rejected input or parameter, an error in a callback) is **recent**
  for `RECENT_S` seconds of wall time and then no longer lowers the level;
* level = the worst open condition or recent event (OK if none), message = what they say ("ok" if
  none).

Its key-values: the node's summary values (mode, sim time, ...), every counter
(``rejected/<topic>``, ``event/<kind>``, ...), ``conditions`` (the open ones), ``last_fault`` /
``last_fault_age_s`` (the newest WARN/ERROR event, however old) and ``last_event``. A late joiner
therefore gets the current mode and the last fault from the next ``/diagnostics`` message, at most
one period later.
"""

from __future__ import annotations

import os
import sys
import time
from collections import Counter
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from ckcm_ros.ros import qos
from ckcm_ros.ros.vocabulary import Event

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR

#: event that opens a condition -> the events that close it (matched on the ``input``, if any)
CLOSED_BY = {
    Event.STALE: (Event.RESUMED,),
    Event.LOCKSTEP_TIMEOUT: (Event.RESUMED,),
    Event.ENDSTOP: (Event.ENDSTOP_CLEARED,),
    Event.SPEED_LIMIT: (Event.SPEED_LIMIT_CLEARED,),
    Event.SATURATED: (Event.SATURATED_CLEARED,),
    Event.CLAMPED: (Event.UNCLAMPED,),
}
#: how long a one-off WARN/ERROR event (rejected input, callback error) keeps the level up
#: [s, wall clock]
RECENT_S = 3.0


def _int(level) -> int:
    """A level as an int (the message constants are bytes)."""
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def _kv(values: dict) -> list[KeyValue]:
    return [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]


class Health:
    """The current health of a node from its events (no ROS).

    It is made of the open conditions and the recent one-off events.

    >>> h = Health(recent_s=3.0)
    >>> h.event("rejected", WARN, "parameter change rejected", {}, now=0.0); h.level(1.0)
    1
    >>> h.level(4.0), h.message(4.0)
    (0, 'ok')
    """

    def __init__(self, recent_s: float = RECENT_S) -> None:
        self.recent_s = recent_s
        #: (event, input) -> (level, message) of the open conditions
        self.conditions: dict[tuple[str, str], tuple[int, str]] = {}
        self.recent: list[tuple[float, int, str]] = []  # (wall time, level, message)
        self.last_fault: tuple[float, str] | None = None
        self.last_event = ""

    def event(self, event: str, level: int, message: str, values: dict, now: float) -> None:
        """Take an event: it closes conditions, opens one (WARN or worse) or is a recent fault."""
        self.last_event = event
        level = _int(level)
        key = values.get("input", "")
        closes = [c for c, closers in CLOSED_BY.items() if event in closers]
        for c in closes:
            for k in [k for k in self.conditions if k[0] == c and (not key or k[1] == key)]:
                del self.conditions[k]
        if level >= _int(WARN):
            self.last_fault = (now, f"{event}: {message}")
            if event in CLOSED_BY:
                self.conditions[(event, key)] = (level, message)
            else:
                self.recent.append((now, level, message))

    def _active(self, now: float) -> list[tuple[int, str]]:
        self.recent = [r for r in self.recent if now - r[0] < self.recent_s]
        out = list(self.conditions.values())
        if self.recent:
            worst = max(level for _, level, _ in self.recent)
            out.append(
                (
                    worst,
                    f"{len(self.recent)} fault event(s) in the last "
                    f"{self.recent_s:g} s, newest: {self.recent[-1][2]}",
                )
            )
        return out

    def level(self, now: float) -> int:
        """The worst level of the open conditions and recent faults (OK if none)."""
        return max((level for level, _ in self._active(now)), default=_int(OK))

    def message(self, now: float) -> str:
        """The open conditions and recent faults, worst first; ``'ok'`` if none."""
        active = sorted(self._active(now), key=lambda a: -a[0])
        return "; ".join(m for _, m in active) if active else "ok"

    def values(self, now: float) -> dict:
        """Key values for /diagnostics: open conditions, the last fault and its age, last event."""
        fault = "none" if self.last_fault is None else self.last_fault[1]
        age = "-" if self.last_fault is None else f"{now - self.last_fault[0]:.1f}"
        conditions = ", ".join(f"{e}({i})" if i else e for e, i in self.conditions)
        return {
            "conditions": conditions or "none",
            "last_fault": fault,
            "last_fault_age_s": age,
            "last_event": self.last_event or "none",
        }


class Reporter:
    """Owns a node's ``~/status`` publisher, counters, `Health` and ``/diagnostics`` timer."""

    def __init__(
        self, node: Node, summary: Callable[[], dict] | None = None, period: float = 1.0
    ) -> None:
        self.node = node
        self.counters: Counter[str] = Counter()
        self.health = Health()
        #: the text of the newest event (introspection; /diagnostics reports the health instead)
        self.last_message = ""
        self._summary = summary or (lambda: {})
        self._name = node.get_fully_qualified_name()
        self._status_pub = node.create_publisher(DiagnosticStatus, "~/status", qos.STATUS)
        self._diag_pub = node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self._timer = node.create_timer(
            period, self.publish_diagnostics, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def event(self, event: str, message: str, level: int = OK, **values) -> None:
        """Publish one status event, log it, count it as ``event/<event>``, update the health."""
        self.counters[f"event/{event}"] += 1
        self.last_message = message
        self.health.event(event, level, message, values, time.monotonic())
        msg = DiagnosticStatus(
            level=level,
            name=self._name,
            message=message,
            hardware_id=self.node.get_namespace(),
            values=_kv({"event": event, **values}),
        )
        self._status_pub.publish(msg)
        severity = LoggingSeverity.WARN if level >= WARN else LoggingSeverity.INFO
        log(self.node.get_logger(), severity, f"[{event}] {message}")

    def rejected(self, topic: str, reason: str, **values) -> None:
        """An input was rejected: WARN log, ``rejected/<topic>`` counter, ``rejected`` event."""
        self.counters[f"rejected/{topic}"] += 1
        self.event(
            Event.REJECTED,
            f"rejected {topic}: {reason}",
            WARN,
            input=topic,
            reason=reason,
            **values,
        )

    def count(self, key: str, n: int = 1) -> None:
        """Add ``n`` to the counter ``key`` (published with every 1 Hz summary)."""
        self.counters[key] += n

    def publish_diagnostics(self) -> None:
        """The 1 Hz health summary: level and message of now, the summary values, every counter."""
        now = time.monotonic()
        values = {
            **self._summary(),
            **self.health.values(now),
            **dict(sorted(self.counters.items())),
        }
        status = DiagnosticStatus(
            level=bytes([self.health.level(now)]),
            name=self._name,
            message=self.health.message(now),
            hardware_id=self.node.get_namespace(),
            values=_kv(values),
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self._diag_pub.publish(arr)


def log(logger, severity: LoggingSeverity, message: str) -> None:
    """``logger``'s line at ``severity``, from the caller's call site: console, /rosout, log file.

    What rclpy's ``RcutilsLogger.log`` does at its end (the same rcutils call, with the function,
    file and line of the calling frame), without the caller lookup it runs first on every call:
    three ``inspect.getframeinfo``, each of which reads the source file and walks ``sys.modules``
    with a ``realpath`` per module file it has not seen. Measured in a node process of 950
    modules: the first call 47 ms (100 ms under cProfile, a third of building an arm's nodes), each
    later one 0.45 ms, on every event of a control loop. No filter (``once``, ``throttle``) is
    offered here.
    """
    if logger.is_enabled_for(severity):
        caller = sys._getframe(1)
        code = caller.f_code
        _rclpy.rclpy_logging_rcutils_log(
            severity,
            logger.name,
            message,
            code.co_name,
            os.path.abspath(code.co_filename),
            caller.f_lineno,
        )
