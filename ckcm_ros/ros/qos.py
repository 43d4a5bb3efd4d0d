"""QoS profiles of the ckcm_ros topics, one place for every choice (documented in docs/nodes.md).

* ``CONTROL`` (setpoint, actuator/command, actuator/state, platform/pose, /clock): reliable,
  keep-last 10, volatile. Lockstep must not lose a message; at most one or two messages are in
  flight per step, so a depth of 10 never drops one, and keep-last bounds the memory if a
  subscriber stalls.
* ``CONTROL_OUT``: the same for the publishers of those topics (and ``actuator/force_terms``), with
  a history of 1000 messages (1 s of the loop). A reliable writer keeps every message that a reader
  has not acknowledged yet only up to its depth: with 10, a recorder that falls 10 ms behind (a
  disk write, a scheduler hiccup) loses messages. Depth is no part of QoS compatibility, so this
  changes no match; it costs about 0.3 MB per topic.
* ``MASTER`` (master/pose): best-effort, keep-last 10, volatile. A best-effort subscription matches
  both reliable publishers (``ros2 topic pub``, the default of most nodes) and best-effort ones
  (sensor drivers, ``SensorDataQoS``); a reliable one would lock the latter out. The trade-off:
  from a reliable publisher the link is best-effort too, so a lost sample is not re-sent. For a 1
  kHz pose stream that is what a controller wants anyway (a re-sent sample arrives late and a newer
  one supersedes it); the motion generator estimates the master's velocity over a window of
  samples, so a lost sample costs nothing visible, and the stream's age is watched
  (``teleop_timeout``).
* ``INPUT`` (goal_pose, goal_path): reliable, keep-last 10, volatile: matches the default of
  ``ros2 topic pub`` and of most publishers; a goal must not be lost, so a best-effort goal
  publisher is refused by DDS, and reported (below).
* ``STATUS`` (~/status): reliable, transient-local, keep-last 50: a late joiner (a monitor, the
  recorder) still gets the recent events such as the last mode change or fault.
* ``DIAGNOSTICS`` (/diagnostics): reliable, keep-last 10, volatile (the ROS convention).
* ``MARKERS`` (platform/markers): reliable, keep-last 1: a visualiser only needs the newest
  picture.

An incompatible peer on any topic of a node (DDS does not connect them, and neither side would say
so) is reported by :func:`incompatible_qos_callbacks`: a WARN event ``incompatible_qos`` on
``~/status`` naming the topic, the side and the policy, and the counter
``incompatible_qos/<topic>/<POLICY>`` in ``/diagnostics``.
"""

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_policy_name_from_kind,
)

from ckcm_ros.ros.vocabulary import Event


def _keep_last(depth: int, reliable: bool = True, latched: bool = False) -> QoSProfile:
    """A keep-last profile of ``depth``: reliable or best effort, transient-local or volatile."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


CONTROL = _keep_last(10)
CONTROL_OUT = _keep_last(1000)
MASTER = _keep_last(10, reliable=False)
INPUT = _keep_last(10)
STATUS = _keep_last(50, latched=True)
DIAGNOSTICS = _keep_last(10)
MARKERS = _keep_last(1)


def incompatible_qos_callbacks(node, topic: str, publisher: bool):
    """Event callbacks that report a peer with incompatible QoS on ``topic`` (``node.report``).

    ``publisher``: the callbacks of our publisher (a subscriber requests what we do not offer),
    else of our subscription (a publisher offers less than we request).
    """
    side = "subscriber" if publisher else "publisher"

    def report(info) -> None:
        policy = qos_policy_name_from_kind(info.last_policy_kind)
        node.report.count(f"incompatible_qos/{topic}/{policy}", info.total_count_change)
        node.report.event(
            Event.INCOMPATIBLE_QOS,
            f"{topic}: a {side} with incompatible QoS ({policy}) is not connected",
            DiagnosticStatus.WARN,
            topic=topic,
            policy=policy,
            peer=side,
            total=info.total_count,
        )

    if publisher:
        return PublisherEventCallbacks(incompatible_qos=report)
    return SubscriptionEventCallbacks(incompatible_qos=report)
