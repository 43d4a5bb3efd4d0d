"""The nodes of one arm and their executables.

Each entry point runs its node through :func:`ckcm_ros.ros.signals.start`: the quiet stop is
installed before the node's module is imported (rclpy, numpy and the compiled kernels take about a
second), so that a SIGINT or SIGTERM at any moment of start-up ends the process with status 0
and no traceback, and the process ends as soon as the node has shut down.
"""

from __future__ import annotations

from ckcm_ros.ros import signals


def _start(module: str) -> None:
    signals.start(f"ckcm_ros.nodes.{module}")


def kinematics_main() -> None:
    """``ckcm_kinematics``: the kinematics node."""
    _start("kinematics")


def inverse_dynamics_main() -> None:
    """``ckcm_inverse_dynamics``: the inverse-dynamics node."""
    _start("inverse_dynamics")


def actuator_sim_main() -> None:
    """``ckcm_actuator_sim``: the simulated actuators."""
    _start("actuator_sim")


def arm_main() -> None:
    """``ckcm_arm``: the three nodes in one process."""
    _start("arm")
