"""/diagnostics is the node's current health (issue 12).

A refused parameter raises the level for a while, then the level recovers, while the event stays on
~/status and in the counters. A real actuator_sim_node in a real rclpy executor; its /diagnostics
read by a second node of the same context.
"""

from __future__ import annotations

import threading

import pytest

from ckcm_ros.ros.diagnostics import Health
from ckcm_ros.ros.vocabulary import Event

from ..nodes.harness import wait_until

OK, WARN, ERROR = 0, 1, 2


def test_health_conditions_open_and_close():
    h = Health(recent_s=2.0)
    h.event(Event.STALE, WARN, "actuator/state stale", {"input": "actuator/state"}, now=0.0)
    # another input: the condition stays
    h.event(Event.RESUMED, OK, "setpoint back", {"input": "setpoint"}, now=1.0)
    assert h.level(100.0) == WARN and "actuator/state stale" in h.message(100.0)
    h.event(Event.RESUMED, OK, "actuator/state back", {"input": "actuator/state"}, now=101.0)
    assert h.level(101.0) == OK and h.message(101.0) == "ok"
    h.event(Event.ENDSTOP, WARN, "an actuator is at a stroke end-stop", {}, now=102.0)
    h.event(Event.ERROR, ERROR, "non-finite command suppressed", {}, now=102.5)
    assert h.level(103.0) == ERROR
    assert h.level(105.0) == WARN  # the one-off error is no longer recent
    h.event(Event.ENDSTOP_CLEARED, OK, "endstop cleared", {}, now=106.0)
    assert h.level(106.0) == OK
    assert h.values(106.0)["last_fault"].startswith("error:")  # the last fault is still told


@pytest.fixture
def sim_node(ros_domain):
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    from ckcm_ros.nodes.actuator_sim import ActuatorSimNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = ActuatorSimNode(context=context)
    listener = rclpy.create_node("diag_listener", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener)
    lock = threading.Lock()

    def spin():
        try:
            while context.ok():
                with lock:
                    executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:  # the fixture shut the context down
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        yield node, listener, lock
    finally:
        context.try_shutdown()
        thread.join(5.0)
        node.destroy_node()
        listener.destroy_node()


def test_diagnostics_level_recovers_after_a_refused_parameter(sim_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter

    from ckcm_ros.ros import qos

    node, listener, lock = sim_node
    seen: list = []
    with lock:
        listener.create_subscription(
            DiagnosticArray,
            "/diagnostics",
            lambda m: seen.extend(s for s in m.status if "actuator_sim" in s.name),
            qos.DIAGNOSTICS,
        )

    def wait(predicate, timeout, what):
        try:
            return wait_until(predicate, timeout, what)
        except AssertionError as err:
            raise AssertionError(f"{err}; saw {[(s.level, s.message) for s in seen]}") from None

    wait(lambda: seen, 30.0, "a first /diagnostics message")
    with lock:
        (result,) = node.set_parameters([Parameter("dt", value=0.002)])  # read-only: refused
    assert not result.successful
    mark = len(seen)
    warn = wait(
        lambda: [s for s in seen[mark:] if s.level == bytes([WARN])],
        30.0,
        "the WARN of the refused parameter",
    )
    assert "parameter change rejected" in warn[0].message
    n = len(seen)
    ok = wait(
        lambda: [s for s in seen[n:] if s.level == bytes([OK])], 30.0, "the level to recover to OK"
    )
    values = {kv.key: kv.value for kv in ok[0].values}
    assert ok[0].message == "ok"
    assert values["rejected/parameters"] == "1"  # the counter keeps the event
    assert values["last_fault"].startswith("rejected:")
