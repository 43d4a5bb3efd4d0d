"""The take loop serves its subscriptions in order, under its lock; the executor never does."""

import threading
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Int64

from ckcm_ros.ros import qos
from ckcm_ros.ros.node import Ticker
from ckcm_ros.ros.take_loop import TakeLoop

N = 200


def _served(node, loop, executor, topic: str, take, on_executor):
    """A subscription of ``loop`` on ``topic`` and a publisher it matched (spinning ``executor``).

    ``on_executor`` is the subscription's callback: what an executor would run (it must not).
    """
    sub = node.create_subscription(
        Int64, topic, on_executor, qos.CONTROL_OUT, callback_group=loop.group
    )
    loop.add(sub, take)
    pub = node.create_publisher(Int64, topic, qos.CONTROL_OUT)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1:
        assert time.monotonic() < deadline, "the subscription was never matched"
        executor.spin_once(timeout_sec=0.01)
    return pub


def test_take_loop_serves_its_subscriptions_and_the_executor_does_not(context):
    node = rclpy.create_node("take_loop_test", context=context)
    lock = threading.Lock()
    got: list[int] = []
    held: list[bool] = []
    done = threading.Event()
    ticks = threading.Event()
    failures: list[Exception] = []

    def take(sub) -> None:
        held.append(lock.locked())
        while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            got.append(taken[0].data)
        if len(got) >= N:
            done.set()

    ticker = Ticker(0.001, ticks.set)
    loop = TakeLoop(context, "test-take", failures.append, lock, [ticker])
    executor_ran: list[object] = []
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        pub = _served(node, loop, executor, "numbers", take, executor_ran.append)
        deadline = time.monotonic() + 30
        for k in range(N):
            pub.publish(Int64(data=k))
        while not done.is_set():  # the executor spins all along: it must leave them alone
            assert time.monotonic() < deadline, f"the take loop took {len(got)} of {N}"
            executor.spin_once(timeout_sec=0.01)
        assert got == list(range(N))
        assert executor_ran == []
        assert held and all(held)  # every take ran under the lock
        assert ticks.wait(30)  # the ticker ran in the loop's thread
        assert not failures
    finally:
        loop.stop()
        executor.shutdown()
        node.destroy_node()
    assert not loop._thread.is_alive()


def test_a_gathering_loop_takes_a_stream_in_batches_and_misses_nothing(context):
    """After each turn that found data it waits ``gather_s``: at most one such turn per period."""
    node = rclpy.create_node("take_loop_gather", context=context)
    gather_s = 0.05
    got: list[int] = []
    turns = [0]

    def take(sub) -> None:
        turns[0] += 1
        while (taken := sub.handle.take_message(sub.msg_type, sub.raw)) is not None:
            got.append(taken[0].data)

    loop = TakeLoop(context, "test-gather", lambda exc: None, gather_s=gather_s)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        pub = _served(node, loop, executor, "stream", take, lambda m: None)
        deadline = time.monotonic() + 30
        start = time.monotonic()
        for k in range(N):  # a stream over at least 0.4 s
            pub.publish(Int64(data=k))
            time.sleep(0.002)
        while len(got) < N:
            assert time.monotonic() < deadline, f"the take loop took {len(got)} of {N}"
            time.sleep(0.01)
        elapsed = time.monotonic() - start
        assert got == list(range(N))
        # one turn with data per gather period at most (plus the first and the last)
        assert turns[0] >= 1
        assert turns[0] <= elapsed / gather_s + 2, (turns[0], elapsed)
        stopping = time.monotonic()
        loop.stop()  # a stop cuts a gathering wait short
        assert time.monotonic() - stopping < 5 * gather_s + 1.0
    finally:
        loop.stop()
        executor.shutdown()
        node.destroy_node()


def test_adopt_moves_an_existing_subscription_out_of_the_executor(context):
    node = rclpy.create_node("take_loop_adopt", context=context)
    sub = node.create_subscription(Int64, "numbers", lambda _m: None, 10)
    loop = TakeLoop(context, "test-adopt", lambda exc: None)
    try:
        loop.adopt(sub, lambda s: None)
        assert sub.callback_group is loop.group
        assert all(h.callback_group is loop.group for h in sub.event_handlers)
        assert not SingleThreadedExecutor(context=context).can_execute(sub)
    finally:
        loop.stop()
        node.destroy_node()


def test_a_node_process_takes_its_control_path_and_its_remapped_clock(context):
    """``run`` gives the control subscriptions and ``/clock`` (remapped per arm) to a take loop."""
    from ckcm_ros.nodes.kinematics import KinematicsNode
    from ckcm_ros.ros.node import _control_take_loop

    node = KinematicsNode(
        context=context,
        cli_args=["--ros-args", "-r", "/clock:=/left/clock", "-p", "use_sim_time:=true"],
    )
    loop, _lock = _control_take_loop([node], context, [], [])
    try:
        taken = {s.topic_name for s in node.subscriptions if s.callback_group is loop.group}
        assert taken == {"/left/clock", "/platform/pose", "/master/pose"}
    finally:
        loop.stop()
        node.destroy_node()
