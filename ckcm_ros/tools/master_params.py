"""The parameters of the simulated master arm (`ckcm_ros.tools.master_sim`), apart from its node.

``ckcm_demo`` checks its ``--master-rate`` against them before it starts anything, and this module
imports neither rclpy nor the compiled model: the node's module takes about 0.8 s of CPU to
import, which the demo spent before its children started.
"""

from __future__ import annotations

from ckcm_ros.ros.parameters import Param


def _pose_or_empty(value) -> str | None:
    return None if len(value) in (0, 6) else "center needs 6 values (x, y, z, alpha, beta, gamma)"


PARAMS: tuple[Param, ...] = (
    Param(
        "rate", float, 500.0, "master/pose rate (node clock)", "Hz", 1.0, 10_000.0, read_only=True
    ),
    Param("frequency", float, 0.2, "base frequency of the path", "Hz", 0.0, 10.0, read_only=True),
    Param("fade", float, 1.0, "fade-in time from rest (0: none)", "s", 0.0, 60.0, read_only=True),
    Param("scale", float, 1.0, "scale of the path's amplitudes", "", 0.0, 10.0, read_only=True),
    Param(
        "center",
        list,
        [],
        "centre of the path (x, y, z, alpha, beta, gamma); empty = the machine's home pose",
        "m, rad",
        read_only=True,
        check=_pose_or_empty,
    ),
)


def stream_config(**values) -> dict:
    """The stream's parameters: the defaults of ``PARAMS``, then ``values``."""
    return {p.name: p.default for p in PARAMS} | values
