"""How a ckcm_ros process stops on SIGINT / SIGTERM: status 0, at any moment, no traceback.

An executable installs `stop_quietly` before its heavy imports (``ckcm_ros.nodes`` entry points).
While the imports run and rclpy starts, a signal ends the process at once with status 0; once
:func:`ckcm_ros.ros.node.run` spins, rclpy's own handler shuts the context down and this one only
notes that a stop was requested, so that an executor call which fails under the shutdown is known
to be the shutdown. This module imports nothing heavy. What remains uncovered is the interpreter's
own start (about 0.1 s before the entry point's first line), where Python's default handlers act.
"""

from __future__ import annotations

import os
import signal
import sys

#: Signals that end a node: Ctrl-C and SIGTERM.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopState:
    """Whether a stop signal arrived, and whether the spin loop runs (then rclpy stops it)."""

    requested = False
    spinning = False


def stop_quietly(signum, frame) -> None:
    """The Python handler of SIGINT / SIGTERM (see the module docstring).

    Before the spin loop runs nothing needs cleaning up, and an exception could be swallowed where
    the signal lands (a ``__del__``, a library's compile step): the process ends with ``os._exit``.
    """
    StopState.requested = True
    if not StopState.spinning:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed or broken stream: nothing left to flush
                pass
        os._exit(0)


def install() -> None:
    """Make `stop_quietly` the handler of every stop signal (call from the main thread)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, stop_quietly)
