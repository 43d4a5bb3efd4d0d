"""How a ckcm_ros process stops on SIGINT / SIGTERM: status 0, at any moment, no traceback.

An executable runs through :func:`start`, which installs `stop_quietly` before it imports the
executable's module (rclpy, numpy and the compiled kernels take about a second). While the imports
run and rclpy starts, a signal ends the process at once with status 0; once
:func:`ckcm_ros.ros.node.run` spins, rclpy's own handler shuts the context down and this one only
notes that a stop was requested, so that an executor call which fails under the shutdown is known
to be the shutdown. When ``main`` returns, everything ROS is released (nodes destroyed, context
shut down, a bag closed), and the process ends at once with its status: the interpreter's own
teardown of numpy, numba and rclpy would take another 0.3 s on an idle machine and more than 1 s
on a loaded one, beyond the 2 s a stop may take. This module imports nothing heavy.

A process that a stop signal reached while it spins and that is still running STOP_DEADLINE
seconds later writes the Python stack of every thread to stderr and ends with status 1
(:func:`faulthandler.dump_traceback_later`, a watchdog thread of its own that needs no Python
code to run): a stop that hangs somewhere in the shutdown of rclpy or DDS still ends, and says
where. :func:`ckcm_ros.ros.node.run` lifts the deadline (`ros_released`) once everything ROS is
released, so that closing a bag afterwards is not cut short.

SIGUSR1 writes the Python stack of every thread to stderr and the process goes on
(:mod:`faulthandler`, from the signal handler itself, so it works while the main thread is stuck in
C code): ``ckcm_ros.tools.procs`` sends it to a child that a stop left running, before it kills
the child, so that the child's log says where it hung. faulthandler reads the other threads'
frames without the GIL: a SIGUSR1 that lands while a thread is being started can crash the process
(SIGSEGV, seen once on a loaded machine while a node started its take loop's thread), so it is a
tool for a process that is stuck, not for one that is running well.

What remains uncovered is the interpreter's own start, before the first line of the entry point
(about 45 ms from the exec on an idle machine, most of it the site packages): Python's default
actions apply there (SIGINT: killed by the signal, or a KeyboardInterrupt traceback once Python's
own handler is in; SIGTERM: killed by the signal).
"""

from __future__ import annotations

import faulthandler
import importlib
import os
import signal
import sys
from typing import NoReturn

#: Signals that end a node: Ctrl-C and SIGTERM.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: The signal that makes a process write the stacks of its threads to stderr.
STACKS_SIGNAL = signal.SIGUSR1
#: Longest a process may take to end after a stop signal reached its spin loop [s].
STOP_DEADLINE = 5.0


class StopState:
    """Whether a stop signal arrived, and whether the spin loop runs (then rclpy stops it)."""

    requested = False
    spinning = False


def stop_quietly(signum, frame) -> None:
    """The Python handler of SIGINT / SIGTERM (see the module docstring).

    Before the spin loop runs nothing needs cleaning up, and an exception could be swallowed where
    the signal lands (a ``__del__``, a library's compile step): the process ends with ``os._exit``.
    Once it runs, the first stop signal starts the STOP_DEADLINE watchdog.
    """
    if not StopState.spinning:
        exit_now(0)
    if not StopState.requested:  # the first stop signal starts the deadline
        faulthandler.dump_traceback_later(STOP_DEADLINE, exit=True)
    StopState.requested = True


def ros_released() -> None:
    """Everything ROS is released: the STOP_DEADLINE watchdog, if a stop started it, is lifted."""
    faulthandler.cancel_dump_traceback_later()


def exit_now(status: int) -> NoReturn:
    """End the process with ``status`` now: stdout and stderr flushed, no interpreter teardown."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed or broken stream: nothing left to flush
            pass
    os._exit(status)


def install() -> None:
    """Make `stop_quietly` the handler of every stop signal, and `STACKS_SIGNAL` dump the stacks.

    Call from the main thread.
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, stop_quietly)
    faulthandler.register(STACKS_SIGNAL, all_threads=True)


def start(module: str) -> NoReturn:
    """Run the ``main()`` of ``module`` as an executable (a console script's entry point).

    The quiet stop is installed before ``module`` is imported; the status ``main`` returns or
    raises (SystemExit) ends the process at once (`exit_now`, see the module docstring). Any other
    exception keeps its traceback and status 1, as Python gives them.
    """
    install()
    try:
        status = importlib.import_module(module).main()
    except SystemExit as done:
        status = done.code
    if status is None or isinstance(status, int):
        exit_now(status or 0)
    raise SystemExit(status)  # a message instead of a status: Python prints it, status 1


def default_actions() -> None:
    """Give every stop signal its default action back: the process ends, killed by the signal.

    For work that must not report success when it is cut short (``ckcm_recorder --reindex``).
    """
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
