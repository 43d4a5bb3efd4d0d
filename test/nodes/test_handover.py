"""The in-process control path of a composed arm (ckcm_ros.ros.handover), without processes."""

from ckcm_ros.ros.handover import CONTROL_TOPICS, Handover


def test_only_the_control_topics_are_handed_over():
    h = Handover()
    assert all(h.carries(t) for t in CONTROL_TOPICS)
    assert not h.carries("master/pose") and not h.carries("actuator/force_terms")


def test_messages_reach_every_subscriber_in_order_and_chains_are_bounded_per_turn():
    h = Handover()
    got = []
    h.subscribe("actuator/state", lambda m: got.append(("a", m)))
    h.subscribe("actuator/state", lambda m: got.append(("b", m)))

    def echo(m):  # a lockstep-like chain: every delivery posts the next message
        got.append(("cmd", m))
        h.post("actuator/command", m + 1)

    h.subscribe("actuator/command", echo)
    h.post("actuator/state", 1)
    assert not got and h.pending  # nothing runs inside post()
    h.deliver(limit=2)
    assert got == [("a", 1), ("b", 1)] and not h.pending
    h.post("actuator/command", 10)
    h.deliver(limit=5)
    assert [m for k, m in got if k == "cmd"] == [10, 11, 12, 13, 14]
    assert h.pending  # the chain goes on in the next turn


def test_unsubscribed_topic_queues_nothing():
    h = Handover()
    h.post("setpoint", object())
    assert not h.pending
