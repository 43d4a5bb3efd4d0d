"""bench/floor_nodes.py: the transport stand-ins close the loop as the three executables do.

The floor figures of docs/loop_bench.md mean something only if the stand-ins exchange the
product's messages: commands stamped as states (the stand-in plant's steps, multiples of the
params file's dt), one per state, and the bench's start-up event and mode switch answered. (The
probe may drop a sample under load, so stamps are compared with the step grid, not with the
states it happened to receive.)
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import JointState

from ckcm_ros.ros import qos
from ckcm_ros.tools.procs import NODES, ProcessGroup, node_spec

from ..bench_scripts import BENCH
from ..nodes.harness import Probe, events, stamp, wait_until


def test_the_stand_ins_answer_each_state_with_a_command_of_its_stamp(
    tmp_path, ros_env, ros_domain
):
    group = ProcessGroup(ros_env, tmp_path)
    with Probe(ros_domain) as probe:
        states = probe.watch("/left/actuator/state", JointState)
        commands = probe.watch("/left/actuator/command", JointState)
        status = probe.watch("/left/kinematics_node/status", DiagnosticStatus, qos.STATUS)
        children = [
            group.start(
                n,
                [
                    sys.executable,
                    str(BENCH / "floor_nodes.py"),
                    n,
                    *node_spec("left", n).ros_args(),
                ],
            )
            for n in NODES
        ]
        try:
            wait_until(lambda: len(commands) >= 200, 60.0, "200 commands")
            assert events(status, "initialised")
            ok = probe.set_parameters("/left/kinematics_node", {"mode": "teleop"})
            assert ok[0].successful
            dt = 1_000_000  # config/actuator_sim_node.yaml: 0.001 s
            got = [stamp(m) for _, m in commands]
            assert all(t % dt == 0 for t in got), "a command stamped off the step grid"
            assert len(set(got)) == len(got), "two commands for one state"
            assert min(got) >= min(stamp(m) for _, m in states)
        finally:
            codes = group.stop(list(reversed(children)), timeout=10.0)
        assert set(codes.values()) == {0}, [c.log_tail(10) for c in children]
