"""Eager compilation at import, shared with a second process when numba's cache is cold.

Every Python entry point of the model's compiled code (the kernels of `kernels`, `wire`, `payload`,
`payload_estimator` and `teleop`: 14 functions) is declared with `eager`. Each compiles for its
explicit signatures when its module is imported, or loads from numba's cache, and then refuses
any other signature, so no control step ever compiles (``njit(signature)`` does the same).

With a cold cache, one process compiles these functions one after another: about 30 s of CPU at
this machine's slow hours, against the 20 s a node may take to start. So when the first of them
misses the cache (numba's ``numba:compile`` event fires only on a miss) and this process may use
two cores, it starts one partner process. The partner imports `MODULES` without compiling and then
compiles the functions in the reverse order, each into the cache. Each function is claimed by the
first process that reaches it, with a file created exclusively (``O_EXCL``) in a temporary
directory that the two share. A process that finds a function claimed by the other waits until
it is done, then loads it from the cache. So the two meet in the middle, and each function is
compiled once.

The partner is only an accelerator. If it cannot start, dies, or its directory is gone, the
importing process compiles the rest itself. The partner stops when its list ends; it is stopped
when the process that started it exits (numba writes a cache entry to a temporary file and then
renames it, so a stopped partner leaves at most a stray temporary file, never a half-written
entry), and it stops by itself before its next function if that process was killed.
``CKCM_COMPILE_JOBS=1`` turns the partner off.
"""

from __future__ import annotations

import atexit
import importlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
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
#: set in the partner's environment: the directory of the claims
CLAIMS_ENV = "CKCM_COMPILE_CLAIMS"
#: "1": compile in this process only
JOBS_ENV = "CKCM_COMPILE_JOBS"
_DONE = ".done"
_POLL_S = 0.01

#: the partner's directory of claims, if this process is the partner
_PARTNER_OF = os.environ.get(CLAIMS_ENV)
#: the partner: its functions, in import order, to compile when all of MODULES are imported
_pending: list[tuple[str, Any, tuple]] = []


_SERVE = "import sys; from ckcm_ros.model import compiling; compiling.serve(sys.argv[1])"


class _Partner:
    """The partner process of this one, and the directory of claims the two share."""

    def __init__(self, first: str) -> None:
        self.dir = tempfile.TemporaryDirectory(prefix="ckcm_compile_")
        claim(self.dir.name, first)
        # the same interpreter and the same copy of this package: its root first on the path,
        # and -P keeps the working directory off it
        root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
        self.process = subprocess.Popen(
            [sys.executable, "-P", "-c", _SERVE, os.path.abspath(__file__)],
            env=dict(os.environ, PYTHONPATH=path, **{CLAIMS_ENV: self.dir.name}),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
        )
        threading.Thread(target=self._reap, name="ckcm-compile-partner", daemon=True).start()
        atexit.register(self._stop, os.getpid())

    def _reap(self) -> None:
        """Collect the partner's exit status, then remove the claims (no zombie, no leftover)."""
        self.process.wait()
        self.dir.cleanup()

    def _stop(self, pid: int) -> None:
        """At this process's exit (not a forked child's), stop a partner still compiling."""
        if os.getpid() == pid and self.running():
            self.process.terminate()
            self.process.wait()

    def running(self) -> bool:
        return self.process.poll() is None


#: this process's partner, once started
_partner: _Partner | None = None
#: True until the first `eager` function of this process has compiled or loaded
_first = True


def eager(*signatures: Any, **options: Any) -> Callable:
    """Decorator: ``njit(list(signatures), cache=True, **options)``, compiled as said above."""
    options = {**options, "cache": True}

    def decorate(f):
        dispatcher = njit(**options)(f)
        name = f"{f.__module__}.{f.__qualname__}"
        if _PARTNER_OF is not None:
            _pending.append((name, dispatcher, signatures))
        else:
            _compile_here(name, dispatcher, signatures)
        return dispatcher

    return decorate


def _compile(dispatcher, signatures: tuple) -> None:
    for signature in signatures:
        dispatcher.compile(signature)
    dispatcher.disable_compile()


class _StartPartnerOnMiss(event.Listener):
    """Starts the partner at the first cache miss (``numba:compile``) of the first function."""

    def __init__(self, name: str) -> None:
        self.name = name

    def on_start(self, event) -> None:
        global _partner
        if _partner is None:
            try:
                _partner = _Partner(self.name)
            except OSError:
                return

    def on_end(self, event) -> None:
        pass


def _jobs() -> int:
    """The processes that compile: ``CKCM_COMPILE_JOBS`` (default 2), at most the usable cores."""
    value = os.environ.get(JOBS_ENV, "2")
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"{JOBS_ENV} must be a whole number of processes (1 or 2), not {value!r}")
    return min(int(value), len(os.sched_getaffinity(0)))


def _compile_here(name: str, dispatcher, signatures: tuple) -> None:
    """Compile or load one function in the importing process, with the partner if there is one."""
    global _first
    if _first:
        _first = False
        if _jobs() >= 2:
            with event.install_listener("numba:compile", _StartPartnerOnMiss(name)):
                _compile(dispatcher, signatures)
            return
    partner = _partner
    if partner is not None and partner.running() and claim(partner.dir.name, name) is False:
        wait_done(partner.dir.name, name, partner.running)
    _compile(dispatcher, signatures)


def claim(directory: str, name: str) -> bool | None:
    """True if this process claimed ``name`` first, False if the other did, None: no directory."""
    try:
        os.close(os.open(os.path.join(directory, name), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    except OSError:
        return None
    return True


def wait_done(directory: str, name: str, running: Callable[[], bool]) -> None:
    """Return when the other process has compiled ``name``, or is no longer ``running()``."""
    done = os.path.join(directory, name + _DONE)
    while not os.path.exists(done) and running():
        time.sleep(_POLL_S)


def serve(expected: str) -> None:
    """The partner's main: import `MODULES`, then compile their functions from the last back.

    ``expected`` is this module's file in the importing process; any other copy exits at once.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a Ctrl-C to the group ends it without a trace
    directory = _PARTNER_OF
    if directory is None:
        sys.exit(f"ckcm_ros compile partner: {CLAIMS_ENV} is not set")
    if os.path.realpath(expected) != os.path.realpath(__file__):
        sys.exit(f"ckcm_ros compile partner: imported {__file__}, not {expected}")
    parent = os.getppid()
    for module in MODULES:
        importlib.import_module(module)
    for name, dispatcher, signatures in reversed(_pending):
        if os.getppid() != parent:
            return  # the importing process has exited
        claimed = claim(directory, name)
        if claimed is None:
            return
        if claimed:
            _compile(dispatcher, signatures)
            claim(directory, name + _DONE)
