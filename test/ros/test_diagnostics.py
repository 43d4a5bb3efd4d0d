"""`ckcm_ros.ros.diagnostics.log`: the lines of rclpy's own logger, without its caller lookup."""

import sys
import time


def test_log_reaches_rosout_like_rclpys_logger(context):
    """A line of `log` on /rosout is one of rclpy's logger.

    The same name, function and file as rclpy's own line from the same function, the line of its
    call; DEBUG below the logger's level is not sent; a status event goes out as one such line.
    """
    import rclpy
    from rcl_interfaces.msg import Log
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.logging import LoggingSeverity
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from ckcm_ros.ros.diagnostics import WARN, Reporter, log

    node = rclpy.create_node("logging_node", context=context)
    listener = rclpy.create_node("listener", context=context)
    seen: list[Log] = []
    qos = QoSProfile(
        depth=100,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    listener.create_subscription(Log, "/rosout", seen.append, qos)
    executor = SingleThreadedExecutor(context=context)
    for n in (node, listener):
        executor.add_node(n)
    try:
        logger = node.get_logger()
        logger.info("by rclpy")
        line = sys._getframe().f_lineno + 1
        log(logger, LoggingSeverity.WARN, "by log")
        log(logger, LoggingSeverity.DEBUG, "below the level")
        Reporter(node).event("test", "an event", WARN)
        deadline = time.monotonic() + 20.0
        while len([m for m in seen if m.name == logger.name]) < 3 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        executor.spin_once(timeout_sec=0.2)  # a DEBUG line, if one was sent, arrives too
    finally:
        executor.shutdown()
        node.destroy_node()
        listener.destroy_node()
    mine = {m.msg: m for m in seen if m.name == logger.name}
    assert set(mine) == {"by rclpy", "by log", "[test] an event"}, list(mine)
    ours, theirs = mine["by log"], mine["by rclpy"]
    assert (ours.function, ours.file) == (theirs.function, theirs.file)
    assert ours.function == "test_log_reaches_rosout_like_rclpys_logger"
    assert ours.line == line and ours.level == Log.WARN and theirs.level == Log.INFO
    event = mine["[test] an event"]
    assert event.level == Log.WARN and event.function == "event"
    assert event.file.endswith("diagnostics.py")
