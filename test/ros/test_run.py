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


def test_a_chain_that_never_ends_still_gives_the_executor_a_turn_per_step(context):
    """A lockstep arm's handover is never empty; the executor's events must keep up with it.

    A chain of four messages per "step" runs for ever, and a message arrives every other step
    (a 500 Hz master stream beside a lockstep arm at 1 kHz of simulated time: each arrival is an
    event of its own). After 100 steps a probe message arrives: its callback must run within a
    few steps. The executor gets two turns per delivery of two steps, so nothing queues up. When
    a delivery covered 16 steps, the turns fell behind the arrivals, the probe waited behind
    their backlog for hundreds of steps, and in a lockstep demo a service request waited seconds.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Int32

    from ckcm_ros.ros.handover import Handover
    from ckcm_ros.ros.node import spin
    from ckcm_ros.tools.client import spin_until

    probe_at, max_steps = 100, 2000
    node = rclpy.create_node("turns", context=context)
    steps = [0]
    got: list[int] = []
    handled: list[int] = []

    def on_probe(_msg) -> None:
        handled.append(steps[0])
        context.try_shutdown()

    node.create_subscription(Int32, "stream", lambda m: got.append(m.data), 10)
    node.create_subscription(Int32, "probe", on_probe, 10)
    stream = node.create_publisher(Int32, "stream", 10)
    probe = node.create_publisher(Int32, "probe", 10)
    topics = ("a", "b", "c", "d")
    handover = Handover(topics=topics)

    def relay(k: int):
        def on_message(msg) -> None:
            if k == len(topics) - 1:  # the end of a step
                steps[0] += 1
                if steps[0] % 2 == 0:
                    stream.publish(Int32(data=steps[0]))
                if steps[0] == probe_at:
                    probe.publish(Int32(data=0))
                if steps[0] >= max_steps:
                    context.try_shutdown()
                    return
            handover.post(topics[(k + 1) % len(topics)], msg)

        return on_message

    for k, topic in enumerate(topics):
        handover.subscribe(topic, relay(k))
    assert spin_until(
        node,
        lambda: stream.get_subscription_count() == 1 and probe.get_subscription_count() == 1,
        10.0,
    )
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    handover.post("a", b"")
    try:
        spin(executor, context, handover)
    except ExternalShutdownException:  # shut down under a turn
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
    assert got, "no stream message was taken"
    assert handled, f"the probe sent at step {probe_at} was not handled in {steps[0]} steps"
    assert handled[0] - probe_at <= 10, f"the probe sent at step {probe_at} ran at {handled[0]}"
