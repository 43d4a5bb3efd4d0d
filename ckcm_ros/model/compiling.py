"""Eager compilation at import, shared with other processes when numba's cache is cold.

Every Python entry point of the model's compiled code (the kernels of `kernels`, `wire`, `payload`,
`payload_estimator` and `teleop`: 16 functions) is declared with `eager`. Each compiles for its
explicit signatures when its module is imported, or loads from numba's cache, and then refuses
any other signature, so no control step ever compiles (``njit(signature)`` does the same).

With a cold cache, one process compiles these functions one after another: about 30 s of CPU at
this machine's slow hours, against the 20 s a node may take to start. Two things share the work:

* **One lock per function**, an exclusive ``flock`` on a file in the function's cache directory,
  held while the function compiles or loads. Processes that start together on a cold cache (the
  nodes of a launch, say) compile each function once between them; the others wait for the lock
  and load it from the cache. The operating system releases a lock when its process dies, so no
  lock is left behind.
* **A partner process.** When the first function of a process misses the cache (numba's
  ``numba:compile`` event fires only on a miss) and the process may use two cores, it starts one
  partner. The partner imports `MODULES` without compiling and then compiles the functions in the
  reverse order, skipping any that another process holds. So the two meet in the middle.

The partner is only an accelerator. If it cannot start or dies, the importing process compiles the
rest itself; if it imported another copy of the package, it exits at once. It is stopped when the
process that started it exits (numba writes a cache entry to a temporary file and then renames it,
so a stopped partner leaves at most a stray temporary file, never a half-written entry), and it
stops by itself before its next function if that process was killed. ``CKCM_COMPILE_JOBS=1``
turns the partner off; the locks stay.
"""

from __future__ import annotations

import atexit
import fcntl
import importlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from contextlib import nullcontext
from typing import Any

from numba import njit
from numba.core import event

#: the modules that hold `eager` functions, in the order a node imports them
MODULES = (
    "ckcm_ros.model.kernels",
    "ckcm_ros.model.payload",
    "ckcm_ros.model.payload_estimator",
    "ckcm_ros.model.wire",
    "ckcm_ros.model.teleop",
)
#: "1" in the partner's environment
PARTNER_ENV = "CKCM_COMPILE_PARTNER"
#: "1": no partner process
JOBS_ENV = "CKCM_COMPILE_JOBS"
_POLL_S = 0.01
#: the longest wait for another process's compile of one function before compiling it here too
_WAIT_S = 300.0

#: True in the partner process
_IS_PARTNER = os.environ.get(PARTNER_ENV) == "1"
#: the partner: its functions, in import order, to compile when all of MODULES are imported
_pending: list[tuple[Any, tuple]] = []
_SERVE = "import sys; from ckcm_ros.model import compiling; compiling.serve(sys.argv[1])"


class _Partner:
    """The partner process of this one."""

    def __init__(self) -> None:
        # the same interpreter and the same copy of this package: its root first on the path,
        # and -P keeps the working directory off it
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
        self.process = subprocess.Popen(
            [sys.executable, "-P", "-c", _SERVE, os.path.abspath(__file__)],
            env=dict(os.environ, PYTHONPATH=path, **{PARTNER_ENV: "1"}),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
        )
        # collect its exit status as soon as it ends: no zombie beside a long-running node
        threading.Thread(
            target=self.process.wait, name="ckcm-compile-partner", daemon=True
        ).start()
        atexit.register(self._stop, os.getpid())

    def _stop(self, pid: int) -> None:
        """At this process's exit (not a forked child's), stop a partner still compiling."""
        if os.getpid() == pid and self.process.poll() is None:
            self.process.terminate()
            self.process.wait()


#: this process's partner, once started
_partner: _Partner | None = None
#: True until the first `eager` function of this process has compiled or loaded
_first = True


def eager(*signatures: Any, **options: Any) -> Callable:
    """Decorator: ``njit(list(signatures), cache=True, **options)``, compiled as said above."""
    options = {**options, "cache": True}

    def decorate(f):
        dispatcher = njit(**options)(f)
        if _IS_PARTNER:
            _pending.append((dispatcher, signatures))
        else:
            _compile_here(dispatcher, signatures)
        return dispatcher

    return decorate


def _compile(dispatcher, signatures: tuple) -> None:
    for signature in signatures:
        dispatcher.compile(signature)
    dispatcher.disable_compile()


class _StartPartnerOnMiss(event.Listener):
    """Starts the partner at the first cache miss (``numba:compile``) of the first function."""

    def on_start(self, event) -> None:
        global _partner
        if _partner is None:
            try:
                _partner = _Partner()
            except OSError:  # no partner: this process compiles everything itself
                pass

    def on_end(self, event) -> None:
        pass


def _jobs() -> int:
    """The processes that compile: ``CKCM_COMPILE_JOBS`` (default 2), at most the usable cores."""
    value = os.environ.get(JOBS_ENV, "2")
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"{JOBS_ENV} must be a whole number of processes (1 or 2), not {value!r}")
    return min(int(value), len(os.sched_getaffinity(0)))


def lock_path(dispatcher) -> str:
    """The lock file of a compiled function: in its numba cache directory, one per cache."""
    f = dispatcher.py_func
    return os.path.join(dispatcher.stats.cache_path, f"{f.__module__}.{f.__qualname__}.ckcm-lock")


def lock(path: str, wait: bool) -> int | None:
    """The descriptor of ``path`` with an exclusive ``flock`` on it (closing it unlocks).

    None if the file cannot be opened, or if another process holds the lock and ``wait`` is
    False, or still holds it after `_WAIT_S`.
    """
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return None
    deadline = time.monotonic() + _WAIT_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            if not wait or time.monotonic() > deadline:
                os.close(fd)
                return None
            time.sleep(_POLL_S)


def _compile_here(dispatcher, signatures: tuple) -> None:
    """Compile or load one function in the importing process, under its lock."""
    global _first
    first, _first = _first, False
    fd = lock(lock_path(dispatcher), wait=True)
    try:
        with (
            event.install_listener("numba:compile", _StartPartnerOnMiss())
            if first and _jobs() >= 2
            else nullcontext()
        ):
            _compile(dispatcher, signatures)
    finally:
        if fd is not None:
            os.close(fd)


def serve(expected: str) -> None:
    """The partner's main: import `MODULES`, then compile their functions from the last back.

    ``expected`` is this module's file in the importing process; any other copy exits at once. A
    function that another process holds is skipped; one that is in the cache by now is loaded.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a Ctrl-C to the group ends it without a trace
    if not _IS_PARTNER:
        sys.exit(f"ckcm_ros compile partner: {PARTNER_ENV} is not set")
    if os.path.realpath(expected) != os.path.realpath(__file__):
        sys.exit(f"ckcm_ros compile partner: imported {__file__}, not {expected}")
    parent = os.getppid()
    for module in MODULES:
        importlib.import_module(module)
    for dispatcher, signatures in reversed(_pending):
        if os.getppid() != parent:
            return  # the importing process has exited
        fd = lock(lock_path(dispatcher), wait=False)
        if fd is None:
            continue
        try:
            _compile(dispatcher, signatures)
        finally:
            os.close(fd)
