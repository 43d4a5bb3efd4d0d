"""`ckcm_ros.tools.client` against real nodes in one rclpy executor.

`LatestClock` reads the newest time of a clock topic without an executor callback per message;
`set_parameters` and `trigger` keep one client per node and service.
"""

import time

import pytest
import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock

from ckcm_ros.ros.convert import ns_to_stamp
from ckcm_ros.tools import client as cl

pytestmark = pytest.mark.ros


def test_latest_clock_reads_the_newest_time_and_the_executor_never_runs_it(context):
    node = rclpy.create_node("latest_clock_test", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        clock = cl.LatestClock(node, "/arm/clock")
        pub = node.create_publisher(Clock, "/arm/clock", qos_profile_sensor_data)
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "the subscription was never matched"
            executor.spin_once(timeout_sec=0.01)
        assert clock.ns() is None  # nothing published yet
        last = 0
        for k in range(1, 201):  # more than DDS keeps (5): the newest one counts
            last = k * 1_000_000 + 7
            pub.publish(Clock(clock=ns_to_stamp(last)))
        # the executor spins all along: a callback of the subscription would raise in it
        while clock.ns() != last:
            assert time.monotonic() < deadline, f"newest time {clock.ns()}, published {last}"
            executor.spin_once(timeout_sec=0.01)
        assert clock.ns() == last  # and it stays the newest when nothing new came
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_nodes_service_clients_are_kept_across_calls(context):
    target = rclpy.create_node("client_target", context=context)
    target.declare_parameter("gain", 1.0)
    caller = rclpy.create_node("client_caller", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(target)
    executor.add_node(caller)
    try:
        for value in (2.0, 3.0, 4.0):
            assert cl.set_parameters(caller, "/client_target", {"gain": value}) == [(True, "")]
            assert target.get_parameter("gain").value == value
        assert cl.set_parameters(caller, "/client_target", {"gain": "high"})[0][0] is False
        assert len(cl._CLIENTS[caller]) == 1  # one client for every call
        assert cl.client(caller, SetParameters, "/client_target/set_parameters") is next(
            iter(cl._CLIENTS[caller].values())
        )
    finally:
        executor.shutdown()
        caller.destroy_node()
        target.destroy_node()
