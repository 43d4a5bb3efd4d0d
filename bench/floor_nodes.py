"""The three node processes with nothing but their transport: the floor of the ``ros2 run`` loop.

    python bench/floor_nodes.py actuator_sim_node --ros-args ...   # as bench_realtime.py starts it

``bench_realtime.py --arm-cmd floor`` starts these instead of the three executables, to measure
what the separate-process deployment costs before any computing. Each stand-in keeps, from its
executable: the node name, namespace, ``--ros-args`` and params files (`ckcm_ros.ros.startup`),
the per-step topics, their types and QoS (`ckcm_ros.ros.qos`), ``use_sim_time`` with its ``/clock``
subscription, raw control subscriptions taken by the same take loop under the same shell
(`ckcm_ros.ros.node.run`), and the CDR wires that encode and decode every per-step message
(`ckcm_ros.ros.convert`). It runs no model, no checks and no node logic:

* ``actuator_sim_node``: every ``dt`` of the wall clock publishes ``/clock``, ``actuator/state``
  and ``platform/pose`` of the next step (the rest pose), and decodes each ``actuator/command``;
* ``kinematics_node``: decodes each ``platform/pose`` and answers it with a ``setpoint`` of the
  same stamp; decodes each ``master/pose``; announces itself on ``~/status`` (``initialised``) and
  declares ``mode`` so that the bench's mode switches succeed;
* ``inverse_dynamics_node``: decodes ``actuator/state`` and ``setpoint``; once both of a stamp are
  in, publishes ``actuator/command`` and ``actuator/force_terms`` of that stamp.

Markers (30 Hz of simulated time), diagnostics (1 Hz) and the parameter tables are left out.
"""

from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ckcm_ros.model import ForceSplit
from ckcm_ros.model.names import ACTUATOR_NAMES
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import (
    ClockWire,
    ForceTermsWire,
    JointStateWire,
    PoseStampedWire,
    SetpointWire,
)
from ckcm_ros.ros.node import Ticker, run
from ckcm_ros.ros.vocabulary import Event

ZERO = np.zeros(len(ACTUATOR_NAMES))
#: the rest pose published by the stand-in plant [x, y, z, roll, pitch, yaw]
REST = np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])


class Floor(Node):
    """A stand-in: the product's node name, frames and raw control subscriptions (for `run`)."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        prefix = self.declare_parameter("frame_prefix", "").value
        self.base_frame, self.payload_frame = prefix + "ckcm_base", prefix + "ckcm_payload"
        self.control_subscriptions: list = []
        self.tickers: list[Ticker] = []

    def control(self, msg_type, topic: str, callback, profile) -> None:
        """A raw subscription that `run`'s take loop serves."""
        self.control_subscriptions.append(
            self.create_subscription(msg_type, topic, callback, profile, raw=True)
        )


class FloorSim(Floor):
    """``actuator_sim_node``: the clock, the state and the pose of each step, on the wall clock."""

    def __init__(self) -> None:
        super().__init__("actuator_sim_node")
        self.dt_ns = int(round(self.declare_parameter("dt", 0.001).value * 1e9))
        self.t_ns = 0
        self.clock_wire, self.joints_wire = ClockWire(), JointStateWire()
        self.pose_wire = PoseStampedWire(self.base_frame)
        self.clock_pub = self.create_publisher(Clock, "/clock", qos.CONTROL_OUT)
        self.state_pub = self.create_publisher(JointState, "actuator/state", qos.CONTROL_OUT)
        self.pose_pub = self.create_publisher(PoseStamped, "platform/pose", qos.CONTROL_OUT)
        self.control(JointState, "actuator/command", self.joints_wire.decode, qos.CONTROL)
        self.tickers.append(Ticker(self.dt_ns * 1e-9, self.step))

    def step(self) -> None:
        """Publish the next step, in the product's order: clock, state, pose."""
        self.t_ns += self.dt_ns
        t = self.t_ns
        self.clock_pub.publish(self.clock_wire.encode(t))
        self.state_pub.publish(self.joints_wire.encode(t, ZERO, ZERO, ZERO))
        self.pose_pub.publish(self.pose_wire.encode(t, REST))


class FloorKinematics(Floor):
    """``kinematics_node``: a setpoint for each pose, the master decoded."""

    def __init__(self) -> None:
        super().__init__("kinematics_node")
        self.declare_parameter(
            "mode", "hold", ParameterDescriptor(description="accepted and ignored")
        )
        self.pose_wire = PoseStampedWire(self.base_frame)
        self.setpoint_wire = SetpointWire(self.base_frame, self.payload_frame)
        self.pub = self.create_publisher(MultiDOFJointTrajectory, "setpoint", qos.CONTROL_OUT)
        self.status = self.create_publisher(DiagnosticStatus, "~/status", qos.STATUS)
        self.control(PoseStamped, "platform/pose", self.on_pose, qos.CONTROL)
        self.control(PoseStamped, "master/pose", self.pose_wire.decode, qos.MASTER)
        self.announced = False

    def on_pose(self, data: bytes) -> None:
        """Answer the pose of t_k with the setpoint of t_k."""
        t, phi = self.pose_wire.decode(data)
        self.pub.publish(self.setpoint_wire.encode(t, phi, ZERO, ZERO))
        if not self.announced:  # the event bench_realtime waits for
            self.announced = True
            self.status.publish(
                DiagnosticStatus(
                    name=self.get_fully_qualified_name(),
                    message="floor stand-in: setpoints from platform/pose",
                    values=[KeyValue(key="event", value=Event.INITIALISED)],
                )
            )


class FloorController(Floor):
    """``inverse_dynamics_node``: a command once the state and the setpoint of a stamp are in."""

    def __init__(self) -> None:
        super().__init__("inverse_dynamics_node")
        self.joints_wire, self.terms_wire = JointStateWire(), ForceTermsWire()
        self.setpoint_wire = SetpointWire(self.base_frame, self.payload_frame)
        self.cmd_pub = self.create_publisher(JointState, "actuator/command", qos.CONTROL_OUT)
        self.terms_pub = self.create_publisher(
            Float64MultiArray, "actuator/force_terms", qos.CONTROL_OUT
        )
        self.control(MultiDOFJointTrajectory, "setpoint", self.on_setpoint, qos.CONTROL)
        self.control(JointState, "actuator/state", self.on_state, qos.CONTROL)
        self.state_t = self.setpoint_t = self.commanded_t = -1
        self.terms = ForceSplit(ZERO, ZERO, ZERO, ZERO)

    def on_state(self, data: bytes) -> None:
        """Keep the state's stamp; command if its setpoint is in."""
        self.state_t = self.joints_wire.decode(data)[0]
        self._command()

    def on_setpoint(self, data: bytes) -> None:
        """Keep the setpoint's stamp; command if its state is in."""
        self.setpoint_t = self.setpoint_wire.decode(data)[0]
        self._command()

    def _command(self) -> None:
        t = self.state_t
        if t == self.setpoint_t and t > self.commanded_t:
            self.commanded_t = t
            self.cmd_pub.publish(self.joints_wire.encode(t, ZERO, ZERO, ZERO))
            self.terms_pub.publish(self.terms_wire.encode(self.terms))


STAND_INS = {
    "actuator_sim_node": FloorSim,
    "kinematics_node": FloorKinematics,
    "inverse_dynamics_node": FloorController,
}


def main(argv: list[str] | None = None) -> int:
    """``floor_nodes.py <node> --ros-args ...``: run one stand-in as its executable runs."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in STAND_INS:
        print(f"usage: floor_nodes.py {{{'|'.join(STAND_INS)}}} --ros-args ...", file=sys.stderr)
        return 2
    return run(STAND_INS[argv[0]], ["floor_nodes.py", *argv[1:]])


if __name__ == "__main__":
    sys.exit(main())
