"""QoS profiles of the ckcm_ros topics, one place for every choice (documented in docs/nodes.md).

* ``CONTROL`` (setpoint, actuator/command, actuator/state, platform/pose, /clock): reliable, keep-last 10,
  volatile. Lockstep must not lose a message; at most one or two messages are in flight per step, so a
  depth of 10 never drops one, and keep-last bounds the memory if a subscriber stalls.
* ``INPUT`` (master/pose, goal_pose, goal_path): reliable, keep-last 10, volatile: matches the default of
  ``ros2 topic pub`` and of most publishers; every message that arrives is validated and counted.
* ``STATUS`` (~/status): reliable, transient-local, keep-last 50: a late joiner (a monitor, the recorder)
  still gets the recent events such as the last mode change or fault.
* ``DIAGNOSTICS`` (/diagnostics): reliable, keep-last 10, volatile (the ROS convention).
* ``MARKERS`` (platform/markers): reliable, keep-last 1: a visualiser only needs the newest picture.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CONTROL = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
INPUT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
MARKERS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
