"""The strings of the nodes' interface: the values of their mode parameters and their events.

String enums: a member is equal to its string and prints as it, so the nodes pass members where a
parameter, a ``~/status`` message, the log and the counters (``event/<event>``) take strings, and a
reader (the demo, the analyzer, the tests) compares a received string with a member. The wire
values are the strings. No ROS import and no model import: the analyzer reads them from bags and
the demo's command line starts without the model.

>>> Mode("teleop") is Mode.TELEOP, f"{Mode.TELEOP}", Mode.TELEOP == "teleop"
(True, 'teleop', True)
>>> Event.STALE == "stale", f"event/{Event.STALE}"
(True, 'event/stale')
"""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    """The traded-control modes of an arm (the kinematics node's parameter ``mode``)."""

    #: the setpoint stays where it is
    HOLD = "hold"
    #: the setpoint follows ``master/pose``
    TELEOP = "teleop"
    #: the setpoint follows the planned goal, path or ellipse
    AUTONOMOUS = "autonomous"


class PayloadAdapt(StrEnum):
    """What the controller does with its online payload estimate (parameter ``payload_adapt``)."""

    #: no estimate: the controller uses the configured payload
    HOLD = "hold"
    #: estimate and publish, but keep controlling with the configured payload
    ESTIMATE = "estimate"
    #: estimate and control with the estimate
    USE = "use"


class Event(StrEnum):
    """The ``event`` value of a ``~/status`` message.

    A WARN/ERROR event that opens a condition is closed by its counterpart (``X_CLEARED``,
    ``UNCLAMPED`` or ``RESUMED``: `ckcm_ros.ros.diagnostics.CLOSED_BY`).
    """

    # -- every node (ros/node.py, ros/qos.py)
    #: an input or a parameter change refused (``input``, ``reason``)
    REJECTED = "rejected"
    #: a callback failed, or a non-finite output was suppressed
    ERROR = "error"
    #: a peer with incompatible QoS on one of the node's topics
    INCOMPATIBLE_QOS = "incompatible_qos"
    #: an input stream stopped (``input``) ...
    STALE = "stale"
    #: ... and came back
    RESUMED = "resumed"
    #: the clock or an input stream went back in time (or jumped): plans end, older data is dropped
    TIME_JUMP = "time_jump"
    #: the master pose clamped to the workspace (kinematics), a force clipped to f_max (inverse
    #: dynamics) ...
    CLAMPED = "clamped"
    #: ... and within the limits again
    UNCLAMPED = "unclamped"
    # -- kinematics_node
    #: the traded-control mode at start-up or a change of it (``mode``, ``previous``)
    MODE = "mode"
    #: the setpoint taken from the first ``platform/pose``
    INITIALISED = "initialised"
    #: ``rate`` is below the simulation's step rate (a setpoint at every step instead)
    RATE = "rate"
    #: a goal, path or ellipse accepted (``goal``) ...
    GOAL = "goal"
    #: ... the same goal again, not re-planned
    GOAL_UNCHANGED = "goal_unchanged"
    #: ... and reached (``goal``)
    REACHED = "reached"
    # -- inverse_dynamics_node
    #: the online estimate detected a change of the payload
    PAYLOAD_CHANGE = "payload_change"
    #: the estimate was reset to the configured payload (``~/reset_payload``)
    PAYLOAD_RESET = "payload_reset"
    # -- actuator_sim_node
    #: the simulated payload changed (grasped, released)
    PAYLOAD = "payload"
    #: in lockstep, no command arrived for a measured state in time
    LOCKSTEP_TIMEOUT = "lockstep_timeout"
    #: a leg at a stroke end-stop ...
    ENDSTOP = "endstop"
    #: ... and off it again
    ENDSTOP_CLEARED = "endstop_cleared"
    #: a leg at the speed limit ...
    SPEED_LIMIT = "speed_limit"
    #: ... and below it again
    SPEED_LIMIT_CLEARED = "speed_limit_cleared"
    #: an actuator force saturated at f_max ...
    SATURATED = "saturated"
    #: ... and within it again
    SATURATED_CLEARED = "saturated_cleared"
