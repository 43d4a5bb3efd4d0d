"""`CkcmNode`: what every ckcm_ros node shares, so that each node file only holds its own logic.

* parameters: ``frame_prefix`` + the machine parameters ``ckcm.<field>`` + the node's own table,
  declared from the tables of :mod:`ckcm_ros.ros.parameters` and validated in one
  on-set-parameters callback;
* frames ``<prefix>ckcm_base`` / ``<prefix>ckcm_payload``;
* a :class:`~ckcm_ros.ros.diagnostics.Reporter` (``~/status`` events, 1 Hz ``/diagnostics``);
* :func:`guarded`: the fault boundary of every subscription, timer and service callback;
* :func:`run`: init, spin, clean exit (status 0) on Ctrl-C and on SIGTERM / external shutdown at
  any moment; status 2 and one line for a `ConfigError` at start-up.

Parameters at run time: ``ckcm.*`` (the machine) and ``use_sim_time`` are fixed after start-up, so
the nodes of an arm cannot disagree about the machine or the clock; an integer for a double
parameter is taken as that double (``ros2 param set /node kp_linear 100``); every refusal is a
reason on set_parameters and a ``rejected`` event on ``~/status``.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from typing import Any

import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node

from ckcm_ros.model import CkcmParams, kernels
from ckcm_ros.ros import qos
from ckcm_ros.ros.convert import ImplausibleInputError, InputError, bounded
from ckcm_ros.ros.diagnostics import ERROR, WARN, Reporter
from ckcm_ros.ros.handover import Handover, HandoverPublisher
from ckcm_ros.ros.parameters import (
    ConfigError,
    Param,
    ckcm_params_from,
    ckcm_table,
    declare,
    validate_changes,
)
from ckcm_ros.ros.signals import StopState, ros_released
from ckcm_ros.ros.take_loop import TakeLoop
from ckcm_ros.ros.vocabulary import Event

#: Parameters every node has besides ``ckcm.*``.
COMMON_PARAMS: tuple[Param, ...] = (
    Param(
        "frame_prefix",
        str,
        "",
        "prefix of the frames ckcm_base / ckcm_payload (e.g. `left/` for a second arm)",
        read_only=True,
    ),
    Param(
        "stamp_window",
        float,
        1.0,
        "measured and commanded stamps further than this from the node clock are rejected",
        "s",
        0.001,
        3600.0,
        read_only=True,
    ),
)


class CkcmNode(Node):
    """Base class: declares parameters from tables, owns frames and the reporter."""

    def __init__(
        self, name: str, table: tuple[Param, ...], handover: Handover | None = None, **kwargs: Any
    ) -> None:
        super().__init__(name, **kwargs)
        #: the in-process control path of a composed arm (None: every topic over DDS)
        self.handover = handover
        #: control-path subscriptions over DDS: `run` has a take loop serve them (see `spin`)
        self.control_subscriptions: list = []
        #: wall-clock periodic callbacks that the spin loop runs (see `Ticker`)
        self.tickers: list[Ticker] = []
        if handover is not None and self.get_parameter("use_sim_time").value:
            # no /clock subscription: the simulation sets the clock
            self._time_source.detach_node()
            handover.drive_clock(self.get_clock())
        self._tables = COMMON_PARAMS + ckcm_table() + tuple(table)
        self.cfg: dict[str, Any] = declare(self, self._tables)
        try:
            self.machine: CkcmParams = ckcm_params_from(self.cfg)
        except ValueError as err:  # names the bad field
            raise ConfigError(f"invalid machine parameters: {err}") from None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        prefix = self.cfg["frame_prefix"]
        self.base_frame = prefix + "ckcm_base"
        self.payload_frame = prefix + "ckcm_payload"
        self.report = Reporter(self, self.summary)
        self.add_on_set_parameters_callback(self._on_set_parameters)

    # -- every topic: a peer with incompatible QoS is reported (ckcm_ros.ros.qos) -----------------
    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        """rclpy's, with incompatible QoS reported; in a recording composed arm, also recorded.

        rclpy's own publishers (``/parameter_events``), made before the handover is set, are not
        recorded in-process.
        """
        kwargs.setdefault(
            "event_callbacks",
            qos.incompatible_qos_callbacks(self, self.resolve_topic_name(topic), publisher=True),
        )
        publisher = super().create_publisher(msg_type, topic, qos_profile, **kwargs)
        handover = getattr(self, "handover", None)
        if handover is None or handover.recording is None:
            return publisher
        return handover.recording.tap(self, publisher)

    def create_subscription(
        self, msg_type, topic, callback, qos_profile, message_lost=None, **kwargs
    ):
        """rclpy's, with incompatible QoS reported (and ``message_lost``, if given, called)."""
        callbacks = qos.incompatible_qos_callbacks(
            self, self.resolve_topic_name(topic), publisher=False
        )
        if message_lost is not None:
            callbacks.message_lost = message_lost
        kwargs.setdefault("event_callbacks", callbacks)
        return super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)

    # -- the control-path topics: over DDS, and in-process in a composed arm ----------------------
    def control_publisher(self, msg_type, topic: str, qos_profile):
        """A publisher of a control-path topic; in a composed arm it also hands over in-process.

        The control path publishes CDR bytes (`ckcm_ros.ros.convert.JointStateWire` and its
        siblings); its subscribers take raw bytes too.
        """
        publisher = self.create_publisher(msg_type, topic, qos_profile)
        if self.handover is None or not self.handover.carries(topic):
            return publisher
        return HandoverPublisher(publisher, self.handover, topic)

    def control_subscription(self, msg_type, topic: str, callback, qos_profile) -> None:
        """Subscribe a control-path topic.

        In a composed arm from the process itself, else over DDS (lost messages counted, see
        `input_subscription`).
        """
        if self.handover is not None and self.handover.carries(topic):
            self.handover.subscribe(topic, callback)
        else:
            self.control_subscriptions.append(
                self.input_subscription(msg_type, topic, callback, qos_profile, raw=True)
            )

    def input_subscription(self, msg_type, topic: str, callback, qos_profile, raw: bool = False):
        """Subscribe an input topic; messages the middleware reports lost are counted.

        They count as ``dropped/<topic>`` (``raw``: the callback gets the serialized message).
        """

        def lost(status, key=f"dropped/{topic}") -> None:
            self.report.count(key, int(status.total_count_change))

        return self.create_subscription(
            msg_type, topic, callback, qos_profile, raw=raw, message_lost=lost
        )

    # -- checks shared by the nodes --------------------------------------------------------------
    def config_error(self, reason: str) -> None:
        """Refuse to start: ``run`` prints the reason and exits with status 2."""
        raise ConfigError(f"invalid parameters of {self.get_name()}: {reason}")

    def check_stamp(self, t_ns: int, what: str) -> None:
        """Reject a stamp further than ``stamp_window`` from the node clock.

        Not before the clock runs: a simulated clock at 0 has not started.
        """
        now = clock_ns(self.get_clock())
        window = int(self.cfg["stamp_window"] * 1e9)
        if now > 0 and abs(t_ns - now) > window:
            raise ImplausibleInputError(
                f"{what} stamped {(t_ns - now) * 1e-9:+.6f} s from the node clock "
                f"(stamp_window {self.cfg['stamp_window']:g} s)"
            )

    # -- hooks for subclasses ---------------------------------------------------------------------
    def on_fault(self) -> None:
        """A callback raised an unexpected error (already reported): make the platform safe."""

    def summary(self) -> dict:
        """Values added to every /diagnostics message (mode, last stamp, ...)."""
        return {}

    def check_parameters(
        self, new_cfg: Mapping[str, Any], changes: Mapping[str, Any]
    ) -> str | None:
        """Node-specific validation of a parameter change (cross-parameter rules).

        Returns the reason for refusing it, or None.
        """
        return None

    def apply_parameters(self, changes: Mapping[str, Any], machine_changed: bool) -> None:
        """Act on an accepted parameter change.

        ``self.cfg`` / ``self.machine`` are already updated.
        """

    # -- every rejected change is reported, refused by rclpy (type, range, read-only) or by us
    def set_parameters(self, parameter_list):
        """rclpy's, with integers for doubles taken as doubles and every rejection reported."""
        parameter_list = self._as_declared(parameter_list)
        results = super().set_parameters(parameter_list)
        for p, r in zip(parameter_list, results, strict=True):
            self._report_rejection([p], r)
        return results

    def set_parameters_atomically(self, parameter_list):
        """rclpy's, with integers for doubles taken as doubles and a rejection reported."""
        parameter_list = self._as_declared(parameter_list)
        result = super().set_parameters_atomically(parameter_list)
        self._report_rejection(parameter_list, result)
        return result

    def _as_declared(self, parameter_list):
        """An integer (array) for a double (array) parameter of ours becomes a double (array).

        ``ros2 param set`` sends 100 as an integer.
        """
        from rclpy.parameter import Parameter

        kinds = getattr(self, "_kinds", None)
        if kinds is None:
            kinds = self._kinds = {p.name: p.type for p in self._tables}
        out = []
        for p in parameter_list:
            kind = kinds.get(p.name)
            if kind is float and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif kind is list and p.type_ == Parameter.Type.INTEGER_ARRAY:
                p = Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
            out.append(p)
        return out

    def _report_rejection(self, params, result) -> None:
        if not result.successful:
            names = bounded(", ".join(p.name for p in params))
            reason = bounded(result.reason)
            self.report.count("rejected/parameters")
            self.report.event(
                Event.REJECTED,
                f"parameter change rejected ({names}): {reason}",
                WARN,
                input="parameters",
                parameter=names,
                reason=reason,
            )

    # -- the single on-set-parameters callback ----------------------------------------------------
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {
            p.name: (list(p.value) if p.type_.name.endswith("ARRAY") else p.value) for p in params
        }
        ours = {k: v for k, v in changes.items() if k in self.cfg}
        reason = validate_changes(self._tables, ours)
        if "use_sim_time" in changes and changes["use_sim_time"] != self._sim_time:
            reason = (
                "use_sim_time can only be set at start-up (the node's clock and the "
                "simulation's lockstep depend on it)"
            )
        machine = self.machine
        new_cfg = {**self.cfg, **ours}
        if reason is None and any(k.startswith("ckcm.") for k in ours):
            try:
                machine = ckcm_params_from(new_cfg)
            except ValueError as err:
                reason = str(err)
        if reason is None:
            reason = self.check_parameters(new_cfg, ours)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        machine_changed = machine is not self.machine
        self.cfg, self.machine = new_cfg, machine
        if ours:
            self.apply_parameters(ours, machine_changed)
        return SetParametersResult(successful=True)


def clock_ns(clock) -> int:
    """``clock.now().nanoseconds`` of an rclpy ``Clock``, without building a ``Time``.

    1.4 us against 3.5 us (`timeit`); the control step reads a clock three to four times.
    """
    handle = clock.handle
    with handle:
        return handle.get_now().nanoseconds


def guarded(topic: str):
    """Decorate a subscription, timer or service callback (named ``topic``): the fault boundary.

    An InputError is a rejected input (WARN, counter, ``rejected`` event; an
    `ImplausibleInputError` one also counted as ``implausible/<topic>``), any other exception an
    ERROR event followed by the node's `on_fault`; either way the node keeps running. Inputs are
    validated before they modify anything, so a rejected one changes nothing. A service answers a
    failure with ``success = false`` and the reason (for responses that have those fields). Quoted
    reasons are bounded (`convert.bounded`).
    """

    def decorate(fn):
        @functools.wraps(fn)
        def wrapper(self, *args):
            try:
                return fn(self, *args)
            except Exception as err:  # noqa: BLE001 - a node never dies on input
                if not self.context.ok():  # shutting down (Ctrl-C / SIGTERM) mid-callback
                    return None
                if isinstance(err, InputError):
                    reason = bounded(str(err))
                    if isinstance(err, ImplausibleInputError):
                        self.report.count(f"implausible/{topic}")
                    self.report.rejected(topic, reason)
                else:
                    reason = bounded(f"{type(err).__name__}: {err}")
                    self.report.count(f"errors/{topic}")
                    self.report.event(Event.ERROR, f"{topic}: {reason}", ERROR, input=topic)
                    try:
                        self.on_fault()
                    except Exception as inner:  # noqa: BLE001 - reported, the node keeps running
                        self.report.event(
                            Event.ERROR, bounded(f"{topic}: making safe failed: {inner}"), ERROR
                        )
                response = args[1] if len(args) == 2 else None
                if response is not None and hasattr(response, "success"):
                    response.success = False
                    if hasattr(response, "message"):
                        response.message = reason
                return response

        return wrapper

    return decorate


#: ``CKCM_EXECUTOR=single`` or ``events`` selects the executor of every process
#: (see `make_executor`).
EXECUTOR_ENV = "CKCM_EXECUTOR"
#: Longest wait of one executor turn: how soon a shutdown is noticed without a wake-up.
#: executor turns per spin-loop turn while the handover has messages queued (see `spin`)
_BUSY_TURNS = 2
_SPIN_PERIOD = 0.1


def make_executor(kind: str = "single"):
    """The executor a ckcm_ros process spins: ``kind``, unless ``CKCM_EXECUTOR`` says otherwise.

    ``CKCM_EXECUTOR`` is ``single`` or ``events``. ``single``: rclpy's SingleThreadedExecutor, the
    default of the node executables. ``events``: rclpy's experimental EventsExecutor, 3-4 x less
    CPU per message, the default of ``ckcm_arm`` (the real-time set-up). Its ``spin()`` busy-loops
    without dispatching in these wheels (no timer fires, 100 % CPU, deaf to SIGINT), so
    :func:`spin` turns ``spin_once``; and one of four runs of the 10,000-message fuzz test saw a
    separate simulation node stop dispatching under it, which is why the executables, the
    deployment that faces other people's processes, keep the standard executor.
    """
    if os.environ.get(EXECUTOR_ENV, kind) == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return SingleThreadedExecutor()


class Ticker:
    """A wall-clock periodic callback run by :func:`spin` itself, between executor turns.

    An rcl timer that is due again as soon as its callback returns (a step that takes about its
    period) keeps the events executor busy with it and starves services and subscriptions. The spin
    loop instead alternates: one executor turn, then the tick if it is due. A tick that falls more
    than one period behind resumes from now (the missed ones are counted in ``skipped``), so an
    overloaded process runs slower and stays responsive.
    """

    def __init__(self, period_s: float, callback: Callable[[], None]) -> None:
        self.period_ns = int(period_s * 1e9)
        self.callback = callback
        self.next_ns = time.monotonic_ns() + self.period_ns
        self.skipped = 0

    def due_in(self, now_ns: int) -> float:
        """Seconds until the next tick (0 if due)."""
        return max(0.0, (self.next_ns - now_ns) * 1e-9)

    def run_if_due(self, now_ns: int) -> None:
        """Run the callback if it is due; ticks missed by more than a period are skipped."""
        if now_ns < self.next_ns:
            return
        late = (now_ns - self.next_ns) // self.period_ns
        if late:
            self.skipped += late
        self.next_ns += (late + 1) * self.period_ns
        self.callback()


def spin(
    executor,
    context,
    handover: Handover | None = None,
    tickers: Sequence[Ticker] = (),
    lock: AbstractContextManager | None = None,
) -> None:
    """Dispatch callbacks until the context shuts down (Ctrl-C, SIGTERM, rclpy.shutdown).

    Each turn: the handover's deliveries, one executor turn (it waits until the next tick at most),
    the due tickers. The deliveries come first, so a free-running step's chain (state and pose,
    setpoint, command) runs to its end before the executor's events (master samples, timers,
    service requests) get their turn: they no longer sit between a state and its command. While
    in-process messages are still queued (a lockstep loop always has some), the executor gets
    ``_BUSY_TURNS`` turns that do not wait: an events executor takes one event per turn, and with
    one turn per step its events (several hundred per second) piled up behind the control path on
    a loaded machine, so that a ``set_parameters`` request waited up to 20 s.

    ``lock``: a take loop serves the control path and the tickers from another thread (see `run`);
    the executor's callbacks run under this lock, as the take loop's callbacks do.
    """
    while context.ok():
        if handover is not None:
            handover.deliver()
        if handover is not None and handover.pending:
            for _ in range(_BUSY_TURNS):
                executor.spin_once(timeout_sec=0.0)
        else:
            now = time.monotonic_ns()
            timeout = min([t.due_in(now) for t in tickers] + [_SPIN_PERIOD])
            if lock is None:
                executor.spin_once(timeout_sec=timeout)
            else:
                _locked_turn(executor, timeout, lock)
        if tickers:
            now = time.monotonic_ns()
            for ticker in tickers:
                ticker.run_if_due(now)


def _locked_turn(executor, timeout_sec: float, lock: AbstractContextManager) -> None:
    """One turn of a SingleThreadedExecutor whose callback runs under ``lock``.

    rclpy's own ``spin_once`` (wait for a ready callback, run it, raise what it raised), with the
    run under the lock.
    """
    try:
        handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=timeout_sec)
    except (ShutdownException, TimeoutException, ExternalShutdownException):
        return
    with lock:
        handler()
    if handler.exception() is not None:
        raise handler.exception()


#: messages one take of a control-path subscription runs at most (keeps the others served)
_CONTROL_BURST = 16


def _dispatch(sub) -> None:
    """The take loop's work for a control-path subscription: run its callback on what waits."""
    take, msg_type, raw, callback = sub.handle.take_message, sub.msg_type, sub.raw, sub.callback
    for _ in range(_CONTROL_BURST):
        taken = take(msg_type, raw)
        if taken is None:
            return
        callback(taken[0])


def _control_take_loop(
    nodes: Sequence[Node], context, tickers: Sequence[Ticker], failures: list[Exception]
) -> tuple[TakeLoop, AbstractContextManager]:
    """A take loop for the control path of ``nodes``, their ``/clock`` and ``tickers``; its lock.

    rclpy's SingleThreadedExecutor costs about 300 us of CPU per lone message; the separate
    executables receive four to five control messages per step (``/clock`` included), more than
    the step has. The loop takes them for a fraction of that (`ckcm_ros.ros.take_loop`). A failure
    of the loop itself (callbacks are `guarded`) is kept in ``failures`` and shuts the context
    down, so that `run` ends and re-raises it.
    """

    def failed(exc: Exception) -> None:
        failures.append(exc)
        context.try_shutdown()

    lock = threading.Lock()
    loop = TakeLoop(context, "control-take", failed, lock, tickers)
    for node in nodes:
        clock_topic = node.resolve_topic_name("/clock")  # remapped per arm
        clock = [s for s in node.subscriptions if s.topic_name == clock_topic]
        for sub in [*getattr(node, "control_subscriptions", ()), *clock]:
            loop.adopt(sub, _dispatch)
    return loop, lock


#: Longest wait, after an exception in the spin loop, for a signal's shutdown to show on the
#: context.
_SHUTDOWN_GRACE = 0.5


def _stopping(context) -> bool:
    """True if a stop signal arrived or the context shut down, waiting up to _SHUTDOWN_GRACE.

    It waits for either: rclpy shuts the context down from its signal thread, so an executor call
    can fail first (``Unable to convert call argument`` in take_message) while ``context.ok()`` is
    still true.
    """
    end = time.monotonic() + _SHUTDOWN_GRACE
    while not StopState.requested and context.ok():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)  # a pending Python signal handler runs here
    return True


def run(
    factory: Callable[[], Node | Sequence[Node]],
    args: list[str] | None = None,
    handover: Handover | None = None,
    executor: str = "single",
) -> int:
    """Init rclpy, build the node(s), spin; returns the exit status.

    Ctrl-C and SIGTERM end with status 0 at any moment, a `ConfigError` at start-up with 2 and one
    line. An exception from the spin loop that no signal explains is a bug: its traceback is kept
    (callbacks, timers and services are `guarded`).

    ``handover``: the in-process control path the nodes were built with (a composed arm);
    ``executor``: the default kind of :func:`make_executor`.
    """
    # A node process computes every batch (a goal path's checks) in its own thread: the other core
    # belongs to the other arm, DDS and the bag writer, and a split batch would compile the
    # kernels' twins inside the control loop at the first one after an install (0.85 s measured).
    kernels.THREADS = 1
    nodes: list[Node] = []
    status = 0
    context = None
    taker: TakeLoop | None = None
    failures: list[Exception] = []
    try:
        rclpy.init(args=args)
        context = rclpy.get_default_context()
        try:
            built = factory()
        except ConfigError as err:  # invalid parameters at start-up: one line, no traceback
            print(f"error: {err}", file=sys.stderr)
            return 2
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        spinner = make_executor(executor)
        lock = None
        tickers = [t for n in nodes for t in getattr(n, "tickers", ())]
        if handover is None and isinstance(spinner, SingleThreadedExecutor):
            taker, lock = _control_take_loop(nodes, context, tickers, failures)
            tickers = []  # the take loop runs them
        for node in nodes:
            spinner.add_node(node)
        StopState.spinning = True
        spin(spinner, context, handover, tickers, lock)
        if failures:
            raise failures[0]
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if failures or context is None or not _stopping(context):
            raise  # a real bug: keep the traceback
        # else: a signal shut the context down under an executor call
    finally:
        StopState.spinning = False  # a second signal in the clean-up exits at once (status 0)
        if taker is not None:
            taker.stop()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        ros_released()
    return status
