"""The simulation's sensor noise: on the measured rates when asked for, and none by default.

A real actuator_sim_node in a real rclpy executor, in lockstep with no controller: it publishes
step 0 (the platform at rest, so J phidot = 0 exactly) and says it again every 0.2 s until a
command comes. A second node of the same context reads ``actuator/state``.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from .harness import wait_until


def _states_at_rest(ros_domain: int, overrides: dict) -> list:
    """The first two ``actuator/state`` messages of a simulation that no controller answers."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
    from ckcm_ros.ros import qos

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    listener = rclpy.create_node("noise_listener", context=context)
    seen: list = []
    listener.create_subscription(JointState, "actuator/state", seen.append, qos.CONTROL)
    node = ActuatorSimNode(
        context=context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(listener)

    def spin():
        try:
            while context.ok():
                executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    try:
        wait_until(lambda: len(seen) >= 2, 30.0, "step 0 said twice")
        return seen[:2]
    finally:
        context.try_shutdown()
        thread.join(5.0)
        node.destroy_node()
        listener.destroy_node()


@pytest.mark.parametrize("std", [0.0, 1e-4], ids=["none", "noisy"])
def test_rate_noise_at_rest(ros_domain, std):
    first, again = _states_at_rest(ros_domain, {"noise_velocity": std, "noise_seed": 3})
    assert first.header.stamp == again.header.stamp  # step 0, said again
    rates = np.array(first.velocity)
    if std == 0.0:
        assert np.all(rates == 0.0)  # at rest, and nothing added
    else:
        assert np.all(rates != 0.0) and np.abs(rates).max() < 10 * std
    # one draw per step, however often it is said
    np.testing.assert_array_equal(np.array(again.velocity), rates)
