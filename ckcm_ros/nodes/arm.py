"""ckcm_arm: the three nodes of one arm composed in one process.

The control path is handed over in-process. The same nodes, names, topics, parameters and services
as the three separate executables (``ckcm_actuator_sim``, ``ckcm_inverse_dynamics``,
``ckcm_kinematics``), started with the same ``--ros-args`` (one namespace, the machine's params
file and the nodes' params files; a value for one node only goes in a params-file section named
by the node's full name, ``/<namespace>/<node>:``, because rcl's ``-p <node>:<name>:=<value>``
does not reach a node in a namespace; see docs/nodes.md). Inside the process, ``actuator/state``,
``platform/pose``, ``setpoint`` and ``actuator/command`` go from node to node as their serialized
bytes (:mod:`ckcm_ros.ros.handover`) and the simulation sets the nodes' clocks; every topic is
still published over DDS for observers and the recorder. What it costs a user: publishers of those
four topics outside the process are not heard by the arm (the loop is closed inside it), so fault
injection on them needs the separate executables.

Publication: rmw_fastrtps's default, synchronous (the control thread sends each message itself),
as every other process of the package. ``RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`` hands the
sends to a Fast DDS thread instead; measured on two cores, that gave fewer steps per second and a
longer state -> command latency, with the arm recording itself and with a recorder process reading
its topics (docs/loop_bench.md, "The composed arm publishes synchronously").

Recording: ``ckcm_arm -o BAG [--topics T ...] --ros-args ...`` records the topics the arm's nodes
publish (all of them, or those named) into the rosbag2 MCAP bag ``BAG``, in-process
(:mod:`ckcm_ros.bag.feed`): the messages still go out over DDS, but no recorder has to receive
them, which takes those sends out of the control step. Topics from other processes (the master
arm's ``master/pose``, ``/rosout``) need ``ckcm_recorder``; the two bags read together.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rclpy.utilities import remove_ros_args

from ckcm_ros.bag.feed import Feed
from ckcm_ros.bag.metadata import BagError
from ckcm_ros.bag.recording import Recording
from ckcm_ros.nodes.actuator_sim import ActuatorSimNode
from ckcm_ros.nodes.inverse_dynamics import InverseDynamicsNode
from ckcm_ros.nodes.kinematics import KinematicsNode
from ckcm_ros.ros.handover import Handover
from ckcm_ros.ros.node import run


def build_arm(handover: Handover) -> list:
    """The three nodes of one arm on one handover.

    The simulation is constructed last, since its first step is published from its constructor and
    must reach the other two.
    """
    controller = InverseDynamicsNode(handover=handover)
    kinematics = KinematicsNode(handover=handover)
    return [ActuatorSimNode(handover=handover), controller, kinematics]


def parse_options(argv: list[str]) -> argparse.Namespace:
    """The options of ``ckcm_arm`` before ``--ros-args`` (``argv`` without the program name)."""
    ap = argparse.ArgumentParser(
        prog="ckcm_arm",
        description="The three nodes of one arm in one process (then --ros-args, as the nodes).",
    )
    ap.add_argument(
        "-o",
        "--output",
        type=Path,
        help="record the topics the arm publishes to this rosbag2 MCAP bag (must not exist), "
        "in-process: no recorder needs them over DDS",
    )
    ap.add_argument(
        "--topics",
        nargs="+",
        default=[],
        help="with -o: only these topics (relative names are in the arm's namespace)",
    )
    opts = ap.parse_args(argv)
    if opts.topics and opts.output is None:
        ap.error("--topics needs -o")
    return opts


def main(args: list[str] | None = None) -> None:
    """Run the composed arm (console script ``ckcm_arm``); exits with its status."""
    argv = sys.argv if args is None else args
    opts = parse_options(remove_ros_args(argv)[1:])
    recording = None
    if opts.output is not None:
        try:
            recording = Recording(Feed(opts.output), opts.topics)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
    handover = Handover(recording=recording)
    try:
        status = run(lambda: build_arm(handover), args, handover, executor="events")
    finally:
        if recording is not None:
            recording.feed.close()
    raise SystemExit(status)


if __name__ == "__main__":
    main()
