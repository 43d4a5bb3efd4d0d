"""`ckcm_ros.ros.node.run` and `spin`: what a node process sets up, and the order of its turns."""

import pytest

from ckcm_ros.model import kernels
from ckcm_ros.ros.node import ConfigError, run


@pytest.mark.ros
def test_a_node_process_computes_batches_in_its_own_thread(monkeypatch, ros_domain):
    """No split batch in a node process: its twins would compile inside the control loop."""
    monkeypatch.setattr(kernels, "THREADS", 2)
    seen = []

    def factory():
        seen.append(kernels.THREADS)
        raise ConfigError("stop here")

    monkeypatch.setenv("ROS_DOMAIN_ID", str(ros_domain))
    assert run(factory, ["prog"]) == 2
    assert seen == [1]


def test_the_handover_chain_runs_before_the_executors_events(context):
    """A step's in-process chain is delivered to its end before a ready timer gets its turn."""
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    from ckcm_ros.ros.handover import Handover
    from ckcm_ros.ros.node import spin

    node = rclpy.create_node("order", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    order: list[str] = []

    def on_timer() -> None:
        order.append("timer")
        context.try_shutdown()

    node.create_timer(0.001, on_timer)
    handover = Handover(topics=("a", "b"))
    handover.subscribe("a", lambda msg: (order.append("a"), handover.post("b", msg)))
    handover.subscribe("b", lambda msg: order.append("b"))
    time.sleep(0.01)  # the timer is due before the spin starts
    handover.post("a", b"")
    try:
        spin(executor, context, handover)
    except ExternalShutdownException:  # the timer shut the context down under a turn
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
    assert order == ["a", "b", "timer"]
