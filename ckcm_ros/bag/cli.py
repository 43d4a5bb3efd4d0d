"""Command-line plumbing shared by recorder and player."""

from __future__ import annotations

import os


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into our own options and the ``--ros-args ... [--]`` part for rclpy.

    rclpy's own helper also strips the deprecated bare ``FROM:=TO`` remap syntax, which would eat
    the values of ``--remap FROM:=TO``; here only what follows ``--ros-args`` goes to ROS.
    """
    own: list[str] = []
    ros: list[str] = []
    in_ros = False
    for arg in argv:
        if arg == "--ros-args":
            in_ros = True
            ros.append(arg)
        elif in_ros and arg == "--":
            in_ros = False
        else:
            (ros if in_ros else own).append(arg)
    return own, ros


def set_realtime(priority: int) -> str:
    """Switch this process to SCHED_FIFO before any thread starts (threads inherit the policy)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO priority {priority}"
    except (AttributeError, OSError) as exc:  # OSError includes PermissionError
        return f"normal scheduling (SCHED_FIFO refused: {exc})"


def add_realtime_option(ap, why: str) -> None:
    """The ``--realtime [PRIO]`` option of the recorder and the player; ``why`` ends its help."""
    ap.add_argument(
        "--realtime",
        type=int,
        nargs="?",
        const=10,
        default=None,
        metavar="PRIO",
        help=f"run with SCHED_FIFO priority PRIO (default 10; needs root or CAP_SYS_NICE){why}",
    )


def apply_realtime(priority: int | None) -> str:
    """The scheduling of ``--realtime``: `set_realtime` if it was given, and what it became."""
    return set_realtime(priority) if priority is not None else "normal scheduling"
