"""A thread that takes the messages of chosen subscriptions itself, outside any executor.

rclpy's ``SingleThreadedExecutor`` costs about 300 us of CPU per message that arrives alone: each
turn rebuilds its wait set from every entity of the node and dispatches through generators. At
1 kHz that is a third of a core per subscription. A :class:`TakeLoop` keeps one wait set of the
subscriptions it serves, and of their events (message lost), and calls a ``take`` function for
each subscription that has data. The executor skips those subscriptions: they belong to the
loop's callback group, which never lets an executor run them. (An executor must not even wait on
them: rmw wakes the waiters of a subscription's events on every sample, so an executor waiting on
the events while this thread takes the messages spins at 100 % CPU. The events are served here.)

Two users:

* the recorder (:mod:`ckcm_ros.bag.recorder`) takes ``(CDR bytes, message info)`` of every recorded
  topic and queues them for its writer thread;
* a node process without an in-process control path (``ros/node.py`` ``run``) takes its
  control-path subscriptions and ``/clock`` here and runs their callbacks under the process's
  callback lock, which the executor thread holds for every other callback: callbacks stay
  serialized, as under a single-threaded executor.

Subscriptions added later join the wait set within ``WAIT_NS``; DDS holds their messages meanwhile.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, ExitStack, nullcontext

from rclpy.callback_groups import CallbackGroup


class TakenElsewhere(CallbackGroup):
    """The callback group of a :class:`TakeLoop`: executors run nothing of it."""

    def can_execute(self, entity) -> bool:
        """Never: the executor leaves the entity out of its wait set."""
        return False

    def beginning_execution(self, entity) -> bool:
        """Never."""
        return False

    def ending_execution(self, entity) -> None:
        """Nothing began."""


#: ``take(subscription)``: take what waits on a ready subscription (it may be nothing)
Take = Callable[[object], None]


class TakeLoop:
    """One thread, one wait set: the subscriptions added with :meth:`add`, and their events.

    Args:
        context: the rclpy context of the subscriptions.
        name: the thread's name (it shows in profiles and ``top -H``).
        on_error: called with the exception if taking fails while the context is still up; the
            loop has stopped by then. A failure after the context shut down ends the loop quietly
            (a signal stopped the process under a take).
        lock: held around each take, each event callback and each tick (a node's callback lock).
        tickers: periodic wall-clock callbacks (``due_in(now_ns)`` in s, ``run_if_due(now_ns)``,
            see `ckcm_ros.ros.node.Ticker`) run by this thread between takes: a free-running
            simulation steps here, beside the command it takes.
        gather_s: after a turn that found data, let messages gather this long before the next
            wait, so that one wake-up takes many (for a reader that latency does not matter to,
            the recorder; DDS holds them meanwhile). 0: wait again at once (the control path).
    """

    #: longest wait of one turn: how soon a stop or a new subscription is noticed
    WAIT_NS = 50_000_000

    def __init__(
        self,
        context,
        name: str,
        on_error: Callable[[Exception], None],
        lock: AbstractContextManager | None = None,
        tickers: Sequence = (),
        gather_s: float = 0.0,
    ) -> None:
        self.group = TakenElsewhere()
        self._gather_s = gather_s
        self._lock = lock if lock is not None else nullcontext()
        self._tickers = tuple(tickers)
        self._context = context
        self._served: list[tuple[object, Take]] = []
        self._stop = threading.Event()
        self._on_error = on_error
        self._thread = threading.Thread(target=self._guarded, name=name, daemon=True)
        self._thread.start()

    def add(self, sub, take: Take) -> None:
        """Serve ``sub`` from now on: ``take(sub)`` runs whenever it has data.

        ``sub`` must be in :attr:`group`, it and its event handlers (see :meth:`adopt`).
        """
        self._served = [*self._served, (sub, take)]  # replaced, never changed: read lock-free

    def adopt(self, sub, take: Take) -> None:
        """Move an existing subscription and its event handlers into :attr:`group` and serve it.

        For subscriptions created elsewhere (rclpy's ``/clock`` subscription of ``use_sim_time``);
        call it before an executor spins the node.
        """
        sub.callback_group = self.group
        for handler in sub.event_handlers:
            handler.callback_group = self.group
        self.add(sub, take)

    def stop(self) -> None:
        """Stop taking (before the subscriptions are destroyed); returns once the thread ended."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join()

    def _guarded(self) -> None:
        try:
            self._run()
        except Exception as exc:
            if self._context.ok() and not self._stop.is_set():
                self._on_error(exc)

    def _run(self) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        served: list[tuple[object, Take]] = []
        events: list = []
        wait_set = None
        with ExitStack() as held:
            while not self._stop.is_set():
                if self._served is not served:  # a subscription was added: a new wait set
                    held.close()
                    served = self._served
                    events = [h for sub, _ in served for h in sub.event_handlers]
                    for sub, _ in served:
                        held.enter_context(sub.handle)
                    for h in events:
                        held.enter_context(h)
                    held.enter_context(self._context.handle)
                    wait_set = _rclpy.WaitSet(
                        len(served), 0, 0, 0, 0, len(events), self._context.handle
                    )
                timeout = self._timeout_ns()
                if not served:
                    self._stop.wait(timeout * 1e-9)
                    self._tick()
                    continue
                wait_set.clear_entities()
                for sub, _ in served:
                    wait_set.add_subscription(sub.handle)
                for h in events:
                    h.add_to_wait_set(wait_set)
                wait_set.wait(timeout)
                ready = wait_set.get_ready_entities("subscription")
                with self._lock:
                    for sub, take in served:
                        if sub.handle.pointer in ready:
                            take(sub)
                    for h in events:
                        if h.is_ready(wait_set):
                            taken = h.take_data()
                            if taken:
                                h.callback(taken)
                self._tick()
                if ready and self._gather_s:
                    self._stop.wait(self._gather_s)

    def _timeout_ns(self) -> int:
        """How long the next wait may last: until the next tick, WAIT_NS at most."""
        if not self._tickers:
            return self.WAIT_NS
        now = time.monotonic_ns()
        return min(self.WAIT_NS, min(int(t.due_in(now) * 1e9) for t in self._tickers))

    def _tick(self) -> None:
        """Run the due tickers."""
        if self._tickers:
            now = time.monotonic_ns()
            with self._lock:
                for ticker in self._tickers:
                    ticker.run_if_due(now)
