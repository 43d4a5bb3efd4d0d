"""Dual arm: both end-effectors in one ROS graph under /left and /right, no cross-talk.

Six real node processes (three per arm) are started as `ros2 run` would start them. A goal sent to
the left arm moves the left platform to it and leaves the right platform where it was, although the
right arm is in autonomous mode too (so a leaked goal would move it); each arm runs on its own
clock (/left/clock, /right/clock, nobody publishes /clock), every message carries the arm's own
frames, and a goal in the other arm's frame is rejected.
"""

from __future__ import annotations

import numpy as np
import pytest

from ckcm_ros.model import CkcmModel, CkcmParams
from ckcm_ros.ros.vocabulary import Event, Mode
from ckcm_ros.tools.procs import NODES, ProcessGroup, config_dir

ARMS = ("left", "right")


@pytest.fixture
def graph(ros_env, ros_domain, tmp_path):
    """Both arms running, and a probe node on the same domain."""
    from ckcm_ros.tools.client import Probe

    group = ProcessGroup(ros_env, tmp_path / "logs")
    for arm in ARMS:
        group.start_arm(arm)
    probe = Probe(ros_domain, "dual_arm_probe")
    try:
        yield group, probe
    finally:
        probe.close()
        codes = group.stop()
        tails = {c.name: c.log_tail() for c in group.children}
        assert all(v == 0 for v in codes.values()), f"exit codes {codes}\n{tails}"


def test_goal_to_left_moves_only_left_and_clocks_are_separate(graph):
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock

    from ckcm_ros.ros import qos
    from ckcm_ros.ros.convert import pose_stamped_from_msg, pose_stamped_to_msg, stamp_to_ns
    from ckcm_ros.tools.client import StatusLog, set_parameters

    group, probe = graph
    node = probe.node
    poses = {arm: [] for arm in ARMS}
    frames = {arm: set() for arm in ARMS}
    clocks = {arm: [] for arm in ARMS}
    for arm in ARMS:
        node.create_subscription(
            PoseStamped,
            f"/{arm}/platform/pose",
            lambda m, arm=arm: (
                poses[arm].append(pose_stamped_from_msg(m, m.header.frame_id)),
                frames[arm].add(m.header.frame_id),
            ),
            qos.CONTROL,
        )
        node.create_subscription(
            Clock,
            f"/{arm}/clock",
            lambda m, arm=arm: clocks[arm].append(stamp_to_ns(m.clock)),
            qos.CONTROL,
        )
    status = StatusLog(node, [f"/{arm}/kinematics_node" for arm in ARMS])
    ok = probe.spin_until(
        lambda: (
            all(status.find(f"/{a}/kinematics_node", Event.INITIALISED) for a in ARMS)
            and all(poses[a] for a in ARMS)
        ),
        60.0,
    )
    assert ok, f"nodes did not come up: {[c.log_tail() for c in group.children]}"
    assert not group.dead()

    for arm in ARMS:
        assert set_parameters(node, f"/{arm}/kinematics_node", {"mode": Mode.AUTONOMOUS}) == [
            (True, "")
        ]
    model = CkcmModel(CkcmParams.from_yaml(config_dir() / "ckcm_params.yaml"))
    home = model.home_pose()
    right_before = poses["right"][-1][1].copy()
    goal = home + np.array([0.03, -0.01, 0.02, 0.0, 0.0, 0.05])

    pub_left = node.create_publisher(PoseStamped, "/left/goal_pose", qos.INPUT)
    pub_right = node.create_publisher(PoseStamped, "/right/goal_pose", qos.INPUT)
    assert probe.spin_until(
        lambda: pub_left.get_subscription_count() > 0 and pub_right.get_subscription_count() > 0,
        20.0,
    )
    # the left arm's goal, and the same goal sent to the right arm in the LEFT arm's frame (must be
    # rejected)
    pub_left.publish(pose_stamped_to_msg(0, "left/ckcm_base", goal))
    pub_right.publish(pose_stamped_to_msg(0, "left/ckcm_base", goal))
    assert probe.spin_until(
        lambda: status.find("/left/kinematics_node", Event.REACHED, goal="pose"), 120.0
    ), "left arm never reported the goal reached"
    assert probe.spin_until(lambda: status.find("/right/kinematics_node", Event.REJECTED), 10.0), (
        "the right arm did not reject a goal in the left arm's frame"
    )
    # let the left platform settle on the goal and the right one show any drift: half a second of
    # each arm's own time, and enough of its clock samples to see two sims interleave (the probe's
    # readers keep the last 10, so a loaded probe sees a fraction of the 1 kHz clock)
    since = {arm: clocks[arm][-1] if clocks[arm] else 0 for arm in ARMS}
    assert probe.spin_until(
        lambda: all(
            len(clocks[a]) > 100 and clocks[a][-1] >= since[a] + 500_000_000 for a in ARMS
        ),
        120.0,
    ), f"the clocks did not advance: {since} -> " + str({a: clocks[a][-1] for a in ARMS})

    left_now, right_now = poses["left"][-1][1], poses["right"][-1][1]
    assert np.max(np.abs(left_now[:3] - goal[:3])) < 1e-3, f"left at {left_now}, goal {goal}"
    assert np.max(np.abs(left_now[3:] - goal[3:])) < 1e-2
    assert np.max(np.abs(right_now - right_before)) < 1e-4, (
        f"right arm moved: {right_before} -> {right_now}"
    )
    assert not status.find("/right/kinematics_node", Event.GOAL), (
        "the right arm accepted a goal it was never sent"
    )
    assert not status.find("/right/kinematics_node", Event.REACHED)

    # frames: each arm only its own
    assert frames == {"left": {"left/ckcm_base"}, "right": {"right/ckcm_base"}}
    # clocks: each arm's clock advances on its own, strictly increasing (two sims on one topic
    # would interleave)
    for arm in ARMS:
        c = np.asarray(clocks[arm])
        assert len(c) > 100 and np.all(np.diff(c) >= 0), f"/{arm}/clock not monotonic"
        assert c[-1] > c[0]
    assert node.count_publishers("/clock") == 0, "someone publishes the global /clock"
    assert node.count_publishers("/left/clock") == 1 and node.count_publishers("/right/clock") == 1
    assert not group.dead(), [c.name for c in group.dead()]
    # each arm's nodes live in its own namespace
    names = set(node.get_node_names_and_namespaces())
    for arm in ARMS:
        for exe in NODES:
            assert (exe, f"/{arm}") in names
