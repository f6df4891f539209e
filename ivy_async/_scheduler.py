"""The scheduler: the public facade over the task group, the tick, ``settle`` and shutdown.

How the pieces fit
------------------
`Scheduler` holds the public operations, the checks of their arguments and the lifecycle of its
``async with`` block; the work is done by its kernel (`ivy_async._kernel`), which owns a run's
whole life: decisions, the job reactor, hooks, the tick, the ledger of owed work that
``settle()`` and the tick wait for, and base exceptions raised in user code. The scheduler
keeps no aliases of the kernel's parts; what other modules need of it is the kernel's door.

Coroutine bodies run in tasks of their own, driven by `drive`. Step programs (built commands,
the synchronous utilities) have no task: the tick calls them inline.
"""

from __future__ import annotations

import contextvars
import math
import threading
from collections.abc import Callable, Hashable
from types import TracebackType
from typing import Literal

import anyio
import anyio.lowlevel

from ._bindings import Binding, Wiring, wiring
from ._clock import Clock, MonotonicClock, start_clock
from ._command import Command, check_command
from ._context import Context
from ._current import closed, current_scheduler, inside, opened, scheduler_var
from ._errors import IvyError, IvyTypeError, IvyValueError, SchedulerNotRunningError
from ._events import Scheduled, reentry_error
from ._kernel import Kernel, Run, kernel_of_run
from ._snapshot import SchedulerStatistics, Snapshot, take_snapshot
from ._validate import check_seconds, user_location
from ._watchdog import UNWATCHED, Watchdog, check_stall_options

__all__ = ["Scheduler", "current_scheduler"]  # the latter re-exported from _current


def _check_period(period: float | None) -> float | None:
    if period is None:
        return None
    if isinstance(period, bool) or not isinstance(period, (int, float)):
        raise IvyTypeError(f"Scheduler: period must be a number or None, got {period!r}")
    if not (0 < period < math.inf):
        raise IvyValueError(f"Scheduler: period must be positive and finite, got {period!r}")
    return float(period)


def _check_clock(clock: Clock | None) -> Clock:
    if clock is None:
        return MonotonicClock()
    if not (
        callable(getattr(clock, "now", None)) and callable(getattr(clock, "sleep_until", None))
    ):
        raise IvyTypeError(
            f"Scheduler: clock must have now() and async sleep_until(), got {clock!r}"
        )
    return clock


def _wrong_thread(what: str) -> IvyError:
    return IvyError(
        f"Scheduler.{what}: called from thread {threading.current_thread().name!r}, but "
        "this scheduler belongs to its event loop's thread; from another thread, go through "
        f"the loop (anyio.from_thread.run_sync(sched.{what}, ...) in a thread started by "
        "anyio.to_thread), or drive commands from a plain thread with ivy_async.sync."
        "SyncScheduler"
    )


def _tick_inside(run: Run) -> IvyError:
    return IvyError(
        f"Scheduler.tick: called from inside command {run.command.name!r} "
        f"(scheduled at {run.scheduled_at}); a command cannot tick its own "
        "scheduler (that is a tick inside a tick): await ctx.tick() to wait for the "
        "next one, or ctx.scheduler.settle() to let other effects happen"
    )


class Scheduler:
    """Runs commands: arbitrates requirements, ticks, suspends and resumes, and shuts down.

    >>> async def main() -> None:
    ...     async with Scheduler(period=0.02) as sched:   # ticks by itself at 50 Hz
    ...         run = sched.schedule(raise_arm)
    ...         await run.wait()

    ``period=None`` means manual ticking (``await sched.tick()``), the usual choice in tests and in
    a robot loop you already have. With ``clock=VirtualClock()`` the periodic loop advances virtual
    time and never sleeps. ``hook_timeout`` bounds every async hook; ``propagate_failures=True``
    re-raises the first command failure from the next ``tick()``/``settle()`` (for tests).

    A stall watchdog names any slice or hook that holds the event loop longer than
    ``stall_threshold`` seconds (``"auto"``: two periods, or 0.1 s when ticked by hand; ``None``
    turns it off), while it does: a WARNING on the ``ivy_async`` logger and a ``Stalled`` event.
    ``stall_action="fail"`` also raises [`StallError`][ivy_async.StallError] inside the stalled
    command's code, so it fails (``end(ERROR)``) and the others carry on:

    >>> async with Scheduler(period=0.02, stall_action="fail") as sched:   # doctest: +SKIP
    ...     run = sched.schedule(spin_forever)        # `while True:` with no await
    ...     await run.wait()                          # FAILED after 40 ms; the robot lives on
    """

    def __init__(
        self,
        *,
        period: float | None = 0.02,
        clock: Clock | None = None,
        hook_timeout: float = 1.0,
        propagate_failures: bool = False,
        stall_threshold: float | Literal["auto"] | None = "auto",
        stall_action: Literal["report", "fail"] = "report",
    ) -> None:
        period = _check_period(period)
        self._period = period
        self._clock = _check_clock(clock)
        # The clock it made for itself (None: the caller's), whose time counts from the entry.
        self._own_clock = (
            self._clock if isinstance(self._clock, MonotonicClock) and clock is None else None
        )
        timeout = check_seconds(hook_timeout, "Scheduler", "hook_timeout")
        # The stall watchdog (None when off): its slice record is written where slices begin and
        # end (the driver, the reactor, step programs, hooks, the tick's own user code).
        stall, fail = check_stall_options(stall_threshold, stall_action, period, "Scheduler")
        watch = self._watch = None if stall is None else Watchdog(self, stall, fail)
        slow = (period / 10) if period is not None else 0.002
        if stall is not None:
            slow = min(slow, stall)  # a stall is a slow slice
        kernel = self._kernel = Kernel.build(
            self,
            propagate=bool(propagate_failures),
            clock=self._clock,
            period=period,
            hook_timeout=timeout,
            slow_threshold=slow,
            watch=watch,
            record=UNWATCHED if watch is None else watch,
            make_context=Context,
        )
        self.events = kernel.events
        """Subscribe to typed events: ``sched.events.subscribe(print)``."""
        self._open = False
        self._used = False
        self._token: contextvars.Token[Scheduler | None] | None = None
        self._thread = threading.get_ident()  # the event loop's thread, from __aenter__ on
        self._unguard_sigint: Callable[[], None] | None = None
        # The bindings, defaults and subsystems of this scheduler (made by _bindings.wiring on
        # first use). Kept here, not in a table keyed by the scheduler, so that a closed
        # scheduler is freed with everything it wired.
        self._wiring: Wiring | None = None

    # -- lifecycle -------------------------------------------------------------------------------

    async def __aenter__(self) -> Scheduler:
        if self._used:
            raise SchedulerNotRunningError("a Scheduler can be entered only once; make a new one")
        self._used = True
        kernel = self._kernel
        self._thread = threading.get_ident()
        if self._own_clock is not None:
            start_clock(self._own_clock)
        # The backend is chosen once, here: the gate, the timers, the spawns and the
        # cancellation are its own.
        backend = await kernel.open()
        self._unguard_sigint = backend.guard_sigint()
        self._open = True
        opened(self)
        self._token = scheduler_var.set(self)
        kernel.start_tasks(self._clock)
        if self._watch is not None:
            self._watch.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        kernel = self._kernel
        fatal = kernel.fatal
        fatal.enter_host()
        try:
            with anyio.CancelScope(shield=True):
                await kernel.shutdown()
        finally:
            self._open = False
            if self._watch is not None:
                self._watch.stop()
                self._watch.flush()
            closed(self)
            self.events.close()  # every run has ended: event streams end too
            try:
                await kernel.close()  # the tasks still ending, then the task group
            finally:
                if self._unguard_sigint is not None:
                    self._unguard_sigint()  # trio's own handler again
            if self._token is not None:
                scheduler_var.reset(self._token)
        undelivered = fatal.take_undelivered()
        if undelivered is not None and exc is not undelivered:
            # Raised in user code while the host was elsewhere (it was cancelled to get here, or
            # it left the block normally): the exception leaves the block unchanged.
            raise undelivered
        if exc is None:
            kernel.lifecycle.raise_failure()
        return False

    def _check_open(self, what: str) -> None:
        if not self._open:
            state = "has stopped" if self._used else "has not started"
            raise SchedulerNotRunningError(
                f"Scheduler.{what}: the scheduler {state}; use it inside "
                "`async with Scheduler() as sched:`"
            )
        self._check_thread(what)
        if self.events.delivering:
            raise reentry_error(what)

    def _check_thread(self, what: str) -> None:
        if threading.get_ident() != self._thread:
            raise _wrong_thread(what)

    def _accepting(self) -> bool:
        """Open and not shutting down: a handle may attach itself (see ``_mirror``)."""
        return self._open and not self._kernel.closing

    def _abort(self, exc: BaseException) -> None:
        """A base exception raised in user code that a host call met (the sync bridge): stop
        everything (`ivy_async._kernel.Kernel.abort`)."""
        self._kernel.abort(exc)

    # -- public operations -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        """The scheduler's clock, in seconds.

        While the clock fails (its ``now()`` raises, or reads NaN or an infinity), this holds at
        its last good reading and the fault is logged once; a ``tick()`` raises a
        ``ClockError`` instead (an ``IvyError``) and does not happen.
        """
        return self._kernel.now()

    @property
    def clock(self) -> Clock:
        """The clock every timer of this scheduler reads."""
        return self._clock

    @property
    def period(self) -> float | None:
        """The periodic loop's period in seconds, or None for manual ticking."""
        return self._period

    @property
    def stall_threshold(self) -> float | None:
        """Seconds a slice or hook may hold the event loop before it is reported; None: off."""
        return None if self._watch is None else self._watch.threshold

    def schedule(self, cmd: Command) -> Run:
        """Ask for ``cmd`` to run; the arbiter decides at once and the returned run says what.

        A command has at most one live run: scheduling it again returns that run unchanged.
        """
        if not self._open or self._thread != threading.get_ident() or self.events.delivering:
            self._check_open("schedule")  # raises (one test on the hot path)
        if not isinstance(cmd, Command):
            check_command(cmd, "Scheduler.schedule")  # raises
        kernel = self._kernel
        existing = kernel.live.get(cmd)
        if existing is not None:
            return existing
        now = kernel.now()
        run = Run(cmd, kernel, user_location(), now)
        # Is anyone listening? Asked once for the whole decision: it runs no user code, so the
        # answer cannot change before it is made.
        observed = bool(self.events)
        if observed:
            self.events.emit(Scheduled(now, run))
        kernel.lifecycle.admit(run, now, observed)
        return run

    def cancel(self, target: Command | Run) -> None:
        """End a command's live run (or the given run): INTERRUPTED, or CANCELLED if queued."""
        self._check_open("cancel")
        if isinstance(target, Run):
            if kernel_of_run(target) is not self._kernel:
                raise IvyValueError(f"Scheduler.cancel: {target!r} belongs to another scheduler")
            run: Run | None = target
        elif isinstance(target, Command):
            run = self._kernel.live.get(target)
        else:
            raise IvyTypeError(
                f"Scheduler.cancel: expected a Command or a Run, got {target!r} "
                f"({type(target).__name__})"
            )
        if run is not None:
            lifecycle = self._kernel.lifecycle
            lifecycle.cancel_run(run)
            lifecycle.serve_freed()

    def cancel_all(self) -> None:
        """End every live run at once; no waiter starts or resumes because of it."""
        self._check_open("cancel_all")
        self._kernel.lifecycle.cancel_everything()

    def is_scheduled(self, cmd: Command) -> bool:
        """True while ``cmd`` has a live (queued, running or suspended) run."""
        check_command(cmd, "Scheduler.is_scheduled")
        return cmd in self._kernel.live

    def run_of(self, cmd: Command) -> Run | None:
        """The live run of ``cmd``, if any."""
        return self._kernel.live.get(cmd)

    def holder(self, requirement: Hashable) -> Run | None:
        """The running run that holds ``requirement`` now, if any."""
        return self._kernel.arbiter.owner.get(requirement)

    def bind(self, pred: Callable[[], object]) -> Binding:
        """Poll ``pred`` at the start of every tick and act on its edges (see
        [`Binding`][ivy_async.Binding]).

        >>> sched.bind(gamepad.a).rise(raise_arm)            # doctest: +SKIP
        """
        self._check_thread("bind")
        return wiring(self).bind(pred)

    def set_default(self, requirement: Hashable, cmd: Command | None) -> None:
        """Schedule ``cmd`` whenever a tick starts with ``requirement`` idle (no holder, no waiter).

        ``cmd`` must require ``requirement``; ``None`` clears the default. Replacing a default
        does not end a running old one.
        """
        self._check_thread("set_default")
        wiring(self).set_default(requirement, cmd)

    def snapshot(self) -> Snapshot:
        """A frozen picture of now: who runs, waits and holds what, and the tick statistics."""
        kernel = self._kernel
        ticks = kernel.ticker.statistics()
        return take_snapshot(
            self.time, list(kernel.live.values()), kernel.arbiter, ticks, facts=kernel
        )

    def statistics(self) -> SchedulerStatistics:
        """Counts of now, for dashboards and tests: ticks, runs, tables and owed work.

        >>> await sched.settle()                            # doctest: +SKIP
        >>> sched.statistics().owed
        0
        """
        wired = self._wiring
        return self._kernel.statistics(
            bindings=0 if wired is None else len(wired), closed=self._used and not self._open
        )

    async def settle(self) -> None:
        """Return once every effect of the calls made so far has taken effect.

        Displaced runs have ended or suspended (hooks returned), started and resumed runs have run
        up to their next await. Foreign awaits (a socket read) are not waited for.
        """
        if not self._open or self._thread != threading.get_ident() or self.events.delivering:
            self._check_open("settle")  # raises (one test on the hot path)
        await self._kernel.settle(inside.get())

    async def tick(self) -> None:
        """One tick: bindings, defaults, release parked runs, wait for their slices."""
        if not self._open or self._thread != threading.get_ident() or self.events.delivering:
            self._check_open("tick")  # raises
        if self._period is not None:
            raise IvyError(
                f"Scheduler.tick: this scheduler ticks itself every {self._period:g} s; "
                "create it with period=None to tick by hand"
            )
        caller = inside.get()
        if caller is not None:
            raise _tick_inside(caller.run)
        kernel = self._kernel
        if kernel.ticker.ticking:
            raise IvyError("Scheduler.tick: a tick is already in progress (do not nest ticks)")
        await kernel.host_tick()
