"""The scheduler: the task group, the tick, the periodic loop, ``settle`` and shutdown.

How the pieces fit
------------------
Decisions are synchronous and never run user code: ``schedule``, ``cancel`` and the end of a run
change states and ownership at once (the `arbiter` decides) and put the
work that follows on a FIFO of *jobs*: begin a run, deliver suspension or end hooks, resume. One
reactor task drains the jobs, so a ``schedule`` called from a hook, a body or a binding is just
another decision followed by more jobs: re-entrancy never recurses.

Coroutine bodies run in tasks of their own, driven by `drive`. Step
programs (built commands, the synchronous utilities) have no task: the tick calls them inline.

Invariants (true between any two lines of user code)
----------------------------------------------------
- ``_busy`` counts the work still owed before the scheduler is quiet: queued jobs, slices a tick
  released that have not reached their next await, start segments not yet at their first await,
  displaced runs not yet stopped, async hooks not yet returned. ``settle()`` and the tick wait for
  it to reach zero; foreign awaits are never counted, so neither ever waits for them.
- A run's state is decided before any of its consequences run; once terminal it is off
  ``_live`` (so scheduling its command again makes a new run) and holds nothing.
- A RUNNING run does not begin or resume until every run it displaced has stopped
  (``_pending_preds`` reaches zero): that is the handover.
- While a tick's slices run (``_in_step``), freed requirements are collected, and the waiting
  line is served once when they have all parked; outside it, right after each operation.
"""

from __future__ import annotations

import contextvars
import inspect
import logging
import math
import threading
from collections import deque
from collections.abc import Awaitable, Callable, Hashable
from time import perf_counter
from types import TracebackType
from typing import Any, Literal

import anyio
import anyio.abc
import anyio.lowlevel

from ._arbiter import Arbiter, Verdict
from ._backends import Backend, current_backend
from ._bindings import Binding, wiring
from ._clock import Clock, MonotonicClock, TickGrid
from ._command import Command, check_command
from ._context import Context
from ._current import Inside, closed, current_scheduler, inside, opened, scheduler_var
from ._driver import Strand, drive
from ._enums import EndCondition, InterruptedBehavior, RunState
from ._errors import (
    HookTimeoutError,
    IvyError,
    IvyTypeError,
    IvyValueError,
    SchedulerNotRunningError,
)
from ._events import (
    ClockStep,
    Ended,
    EventBus,
    Failed,
    HookFailed,
    Queued,
    Rejected,
    Resumed,
    Scheduled,
    Started,
    Suspended,
    Tick,
    TickOverrun,
    reentry_error,
)
from ._park import TickGate, Timers
from ._run import Run
from ._snapshot import SchedulerStatistics, Snapshot, TickStatistics, take_snapshot
from ._validate import check_seconds, user_location
from ._watchdog import UNWATCHED, Watchdog, check_stall_options

__all__ = ["Scheduler", "current_scheduler"]  # the latter re-exported from _current

logger = logging.getLogger("ivy_async")

# Hook calls that belong to a suspension or a resumption. Once the run has ended (a hook earlier
# in the same line cancelled it, say), the ones not yet begun are skipped: only its terminal end
# follows.
_PASSING = frozenset({"suspend", "resume", "end(SUSPENDED)"})

Job = Callable[..., None]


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
        if period is not None:
            if isinstance(period, bool) or not isinstance(period, (int, float)):
                raise IvyTypeError(f"Scheduler: period must be a number or None, got {period!r}")
            if not (0 < period < math.inf):
                raise IvyValueError(
                    f"Scheduler: period must be positive and finite, got {period!r}"
                )
            period = float(period)
        if clock is None:
            clock = MonotonicClock()
        elif not (
            callable(getattr(clock, "now", None)) and callable(getattr(clock, "sleep_until", None))
        ):
            raise IvyTypeError(
                f"Scheduler: clock must have now() and async sleep_until(), got {clock!r}"
            )
        self._period = period
        self._clock = clock
        self._hook_timeout = check_seconds(hook_timeout, "Scheduler", "hook_timeout")
        self._propagate = bool(propagate_failures)
        self.events = EventBus(on_fatal=self._abort)
        """Subscribe to typed events: ``sched.events.subscribe(print)``."""

        self._arbiter = Arbiter()
        self._live: dict[Command, Run] = {}
        self._gate = TickGate()
        self._timers = Timers()
        self._step_active: dict[Run, None] = {}
        self._jobs: deque[tuple[Job, tuple[Any, ...]]] = deque()
        self._busy = 0
        self._quiet_events: list[anyio.Event] = []
        self._body_settlers: list[tuple[Strand, anyio.Event, bool]] = []
        self._reactor_idle: anyio.Event | None = None
        self._freed: list[Hashable] = []
        self._in_step = False
        self._ticking = False
        self._open = False
        self._closing = False
        self._used = False
        self._tg: anyio.abc.TaskGroup | None = None
        self._loop_scope: anyio.CancelScope | None = None
        self._token: contextvars.Token[Scheduler | None] | None = None
        self._failures: list[BaseException] = []
        self._tick_count = 0
        self._tick_total = 0.0
        self._tick_last = 0.0
        self._tick_max = 0.0
        self._overruns = 0
        self._slow_threshold = (period / 10) if period is not None else 0.002
        self._slowest: list[tuple[float, str]] = []
        self._cancelled_exc: type[BaseException] = BaseException
        self._pre_tick: list[Callable[[], None]] = []
        # A KeyboardInterrupt, SystemExit or other BaseException raised in user code stops the
        # program (see _abort): the first one, whether a host call has raised it yet, and how
        # many host calls (tick, settle, the exit) are waiting to.
        self._fatal: BaseException | None = None
        self._fatal_delivered = False
        self._host_calls = 0
        self._last_time = 0.0
        self._thread = threading.get_ident()  # the event loop's thread, from __aenter__ on
        self._unguard_sigint: Callable[[], None] | None = None
        self._backend: Backend | None = None  # chosen on entry (see _backends)
        # The stall watchdog (None when off): its slice record is written where slices begin and
        # end (the driver, _go, _step_programs, hooks, the tick's own user code).
        stall, fail = check_stall_options(stall_threshold, stall_action, period, "Scheduler")
        self._watch = None if stall is None else Watchdog(self, stall, fail)
        self._record = UNWATCHED if self._watch is None else self._watch  # for the rarer sites
        if stall is not None:
            self._slow_threshold = min(self._slow_threshold, stall)  # a stall is a slow slice

    # -- lifecycle -------------------------------------------------------------------------------

    async def __aenter__(self) -> Scheduler:
        if self._used:
            raise SchedulerNotRunningError("a Scheduler can be entered only once; make a new one")
        self._used = True
        self._thread = threading.get_ident()
        self._cancelled_exc = anyio.get_cancelled_exc_class()
        self._tg = anyio.create_task_group()
        await self._tg.__aenter__()
        # The backend is chosen once, here: the gate, the timers and the spawns are its own.
        self._backend = backend = current_backend()
        self._gate = backend.tick_gate()
        self._timers = backend.timers()
        self._unguard_sigint = backend.guard_sigint()
        self._open = True
        opened(self)
        self._token = scheduler_var.set(self)
        self._tg.start_soon(self._reactor, name="ivy_async reactor")
        if self._watch is not None:
            self._watch.start()
        if self._period is not None:
            self._loop_scope = anyio.CancelScope()
            self._tg.start_soon(self._periodic, name="ivy_async periodic loop")
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        assert self._tg is not None
        self._host_calls += 1
        try:
            with anyio.CancelScope(shield=True):
                await self._shutdown()
        finally:
            self._open = False
            if self._watch is not None:
                self._watch.stop()
                self._watch.flush()
            closed(self)
            self.events.close()  # every run has ended: event streams end too
            self._tg.cancel_scope.cancel()
            try:
                await self._tg.__aexit__(None, None, None)
            finally:
                if self._unguard_sigint is not None:
                    self._unguard_sigint()  # trio's own handler again
            if self._token is not None:
                scheduler_var.reset(self._token)
        fatal = self._fatal
        if fatal is not None and not self._fatal_delivered:
            # Raised in user code while the host was elsewhere (it was cancelled to get here, or
            # it left the block normally): the exception leaves the block unchanged.
            self._fatal_delivered = True
            if exc is not fatal:
                raise fatal
        if exc is None and self._failures:
            self._raise_failure()
        return False

    async def _shutdown(self) -> None:
        """End every started run (hooks included), withdraw the queued, start nothing."""
        self._closing = True
        if self._loop_scope is not None:
            self._loop_scope.cancel()
        self._cancel_everything()
        while True:
            self._drain_jobs()
            if self._busy == 0:
                break
            event = anyio.Event()
            self._quiet_events.append(event)
            await event.wait()

    def _check_open(self, what: str) -> None:
        if not self._open:
            state = "has stopped" if self._used else "has not started"
            raise SchedulerNotRunningError(
                f"Scheduler.{what}: the scheduler {state}; use it inside "
                "`async with Scheduler() as sched:`"
            )
        self._check_thread(what)
        if self.events._delivering:
            raise reentry_error(what)

    def _check_thread(self, what: str) -> None:
        if threading.get_ident() != self._thread:
            raise self._wrong_thread(what)

    def _wrong_thread(self, what: str) -> IvyError:
        return IvyError(
            f"Scheduler.{what}: called from thread {threading.current_thread().name!r}, but "
            "this scheduler belongs to its event loop's thread; from another thread, go through "
            f"the loop (anyio.from_thread.run_sync(sched.{what}, ...) in a thread started by "
            "anyio.to_thread), or drive commands from a plain thread with ivy_async.sync."
            "SyncScheduler"
        )

    # -- public operations -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        """The scheduler's clock, in seconds."""
        try:
            now = self._clock.now()
        except BaseException as exc:
            if not self._stops_program(exc):
                raise
            self._abort(exc)  # Ctrl+C inside the clock: stop, with the last time read
            return self._last_time
        self._last_time = now
        return now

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
        self._check_open("schedule")
        check_command(cmd, "Scheduler.schedule")
        existing = self._live.get(cmd)
        if existing is not None:
            return existing
        run = Run(cmd, self, user_location())
        events = self.events
        if events:
            events.emit(Scheduled(self.time, run))
        if self._closing:
            run.state = RunState.REJECTED
            if events:
                events.emit(Rejected(self.time, run, by=None))
            self._finalize(run)
            return run
        verdict, holders = self._arbiter.decide(run)
        if verdict is Verdict.REJECT:
            run.state = RunState.REJECTED
            run.blocked_by = max(holders, key=lambda h: h._priority)
            if events:
                events.emit(Rejected(self.time, run, by=run.blocked_by))
            self._finalize(run)
            return run
        self._live[cmd] = run
        if verdict is Verdict.QUEUE:
            run.blocked_by = max(holders, key=lambda h: h._priority)
            self._arbiter.enqueue(run)
            if events:
                events.emit(Queued(self.time, run, behind=run.blocked_by))
            return run
        for holder in holders:
            if holder.command.interrupted is InterruptedBehavior.SUSPEND:
                self._suspend(holder, by=run)
            else:
                self._end(holder, RunState.INTERRUPTED, EndCondition.INTERRUPTED, by=run)
        self._grant(run)
        self._serve_freed()
        return run

    def cancel(self, target: Command | Run) -> None:
        """End a command's live run (or the given run): INTERRUPTED, or CANCELLED if queued."""
        self._check_open("cancel")
        if isinstance(target, Run):
            if target._sched is not self:
                raise IvyValueError(f"Scheduler.cancel: {target!r} belongs to another scheduler")
            run: Run | None = target
        elif isinstance(target, Command):
            run = self._live.get(target)
        else:
            raise IvyTypeError(
                f"Scheduler.cancel: expected a Command or a Run, got {target!r} "
                f"({type(target).__name__})"
            )
        if run is not None:
            self._cancel_run(run)
            self._serve_freed()

    def cancel_all(self) -> None:
        """End every live run at once; no waiter starts or resumes because of it."""
        self._check_open("cancel_all")
        self._cancel_everything()

    def _cancel_everything(self) -> None:
        runs = list(self._live.values())
        for run in runs:
            if run.state is RunState.QUEUED:
                self._cancel_run(run)
        for run in runs:
            self._cancel_run(run)
        self._serve_freed()

    def is_scheduled(self, cmd: Command) -> bool:
        """True while ``cmd`` has a live (queued, running or suspended) run."""
        check_command(cmd, "Scheduler.is_scheduled")
        return cmd in self._live

    def run_of(self, cmd: Command) -> Run | None:
        """The live run of ``cmd``, if any."""
        return self._live.get(cmd)

    def holder(self, requirement: Hashable) -> Run | None:
        """The running run that holds ``requirement`` now, if any."""
        return self._arbiter.owner.get(requirement)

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
        return take_snapshot(self.time, list(self._live.values()), self._arbiter, self._ticks())

    def statistics(self) -> SchedulerStatistics:
        """Counts of now, for dashboards and tests: ticks, runs, tables and owed work.

        >>> await sched.settle()                            # doctest: +SKIP
        >>> sched.statistics().owed
        0
        """
        running = suspended = queued = 0
        for run in self._live.values():
            state = run.state
            if state is RunState.RUNNING:
                running += 1
            elif state is RunState.SUSPENDED:
                suspended += 1
            else:
                queued += 1
        tables = self._timers.table_sizes()
        return SchedulerStatistics(
            ticks=self._ticks(),
            running=running,
            suspended=suspended,
            queued=queued,
            held=len(self._arbiter.owner),
            owed=self._busy,
            stepped=len(self._step_active),
            parked=len(self._gate),
            sleeping=tables["timers"],
            predicates=tables["predicates"],
            jobs=len(self._jobs),
        )

    def _ticks(self) -> TickStatistics:
        count = self._tick_count
        return TickStatistics(
            count=count,
            last=self._tick_last,
            mean=self._tick_total / count if count else 0.0,
            max=self._tick_max,
            overruns=self._overruns,
            period=self._period,
        )

    async def settle(self) -> None:
        """Return once every effect of the calls made so far has taken effect.

        Displaced runs have ended or suspended (hooks returned), started and resumed runs have run
        up to their next await. Foreign awaits (a socket read) are not waited for.
        """
        self._check_open("settle")
        if self._fatal is not None:  # (no coroutine per call on the hot path)
            await self._raise_fatal()
        caller = inside.get()
        if caller is not None and caller.strand is not None:
            await self._settle_inside(caller.strand)
            return
        self._host_calls += 1
        try:
            self._serve_freed()
            if not await self._quiet():
                await anyio.lowlevel.checkpoint()
        finally:
            self._host_calls -= 1
        if self._fatal is not None:  # (no coroutine per call on the hot path)
            await self._raise_fatal()
        self._raise_failure()

    async def _settle_inside(self, strand: Strand) -> None:
        """``settle()`` from a body: wait for every effect but this very slice.

        The slice cannot end while it waits, so its count is set aside first (the driver must not
        pay it as the wait goes by: on trio that woke the very wait it was about to block on).
        When everything else is quiet, the slice is owed again before it wakes, so a host's
        ``settle()`` or tick waits for the rest of it.
        """
        owed = strand.counted
        if owed:
            strand.counted = False
            self._busy -= 1
        self._serve_freed()
        if not self._busy:
            if owed:
                strand.counted = True
                self._busy += 1
            return
        entry = (strand, anyio.Event(), owed)
        self._body_settlers.append(entry)
        try:
            await entry[1].wait()
        finally:
            if entry in self._body_settlers:  # ended while it waited: nothing to owe
                self._body_settlers.remove(entry)
        self._raise_failure()

    async def tick(self) -> None:
        """One tick: bindings, defaults, release parked runs, wait for their slices."""
        self._check_open("tick")
        if self._period is not None:
            raise IvyError(
                f"Scheduler.tick: this scheduler ticks itself every {self._period:g} s; "
                "create it with period=None to tick by hand"
            )
        caller = inside.get()
        if caller is not None:
            raise IvyError(
                f"Scheduler.tick: called from inside command {caller.run.command.name!r} "
                f"(scheduled at {caller.run._scheduled_at}); a command cannot tick its own "
                "scheduler (that is a tick inside a tick): await ctx.tick() to wait for the "
                "next one, or ctx.scheduler.settle() to let other effects happen"
            )
        if self._ticking:
            raise IvyError("Scheduler.tick: a tick is already in progress (do not nest ticks)")
        if self._fatal is not None:  # (no coroutine per call on the hot path)
            await self._raise_fatal()
        self._host_calls += 1
        try:
            await self._tick()
        finally:
            self._host_calls -= 1
        if self._fatal is not None:  # (no coroutine per call on the hot path)
            await self._raise_fatal()
        self._raise_failure()

    # -- the tick --------------------------------------------------------------------------------

    async def _tick(self) -> None:
        self._ticking = True
        tick_time = self.time
        started = perf_counter()
        self._slowest.clear()
        record = self._record
        try:
            held = record.enter("bindings", None)
            try:
                for hook in self._pre_tick:  # steps 1-2: bindings, defaults
                    try:
                        hook()
                    except BaseException as exc:
                        if not self._stops_program(exc):
                            raise
                        self._abort(exc)
            finally:
                record.leave(held)
            self._serve_freed()
            yielded = await self._quiet()  # start segments of runs started so far
            self._in_step = True
            try:
                now = self.time
                due: list[Run] = []
                held = record.enter("wait_until predicates", None)
                try:
                    # One count at a time: each release has already marked its strands counted.
                    self._busy += self._gate.release()
                    self._busy += self._timers.release_due(now, due)
                    for run in due:
                        run._wake_at = None  # its timer has fired
                    self._busy += self._timers.poll_predicates()
                finally:
                    record.leave(held)
                self._step_programs(due)
                yielded = await self._quiet() or yielded
            finally:
                self._in_step = False
            self._serve_freed()
            yielded = await self._quiet() or yielded
            if not yielded:
                await anyio.lowlevel.checkpoint()
        finally:
            self._ticking = False
            elapsed = perf_counter() - started
            self._tick_count += 1
            self._tick_last = elapsed
            self._tick_total += elapsed
            self._tick_max = max(self._tick_max, elapsed)
            if self.events:
                self.events.emit(Tick(tick_time, None, tick=self._tick_count, duration=elapsed))

    async def _periodic(self) -> None:
        assert self._period is not None
        assert self._loop_scope is not None
        period, clock = self._period, self._clock
        with self._loop_scope:
            try:
                # Tick k is due at anchor + k * period, computed exactly (TickGrid): never
                # summed, so the grid does not drift, nor multiplied in floats, which is a hair
                # off at some ticks (23 * (1 / 60) < 23 / 60): virtual time lands exactly on
                # the grid, and a sleep of a whole number of periods ends at its tick.
                grid = TickGrid(clock.now(), period)
                k = 0
                while self._fatal is None:
                    await self._tick()
                    if self._tick_last > period:
                        self._report_overrun(period)
                    k += 1
                    now = clock.now()
                    late = now - grid.at(k)
                    if late > 0:
                        # Keep the phase, skip the missed ticks: never run ticks back to back.
                        if late > period and self._tick_last <= period:
                            self._report_clock_step(late)  # not a slow tick: time jumped
                        k = grid.first_after(now)
                    elif late < -1.5 * period:  # (a tolerance for rounding on the grid)
                        # The clock stepped back: waiting for the old grid would stall the loop
                        # for the size of the step. Start a new grid at the new time instead.
                        self._report_clock_step(late + period)
                        grid, k = TickGrid(now, period), 1
                    await clock.sleep_until(grid.at(k))
            except BaseException as exc:
                if not self._stops_program(exc):
                    raise
                self._abort(exc)  # a clock or user code in the tick raised it: stop the program

    def _report_overrun(self, period: float) -> None:
        self._overruns += 1
        slowest = tuple((name, dt) for dt, name in sorted(self._slowest, reverse=True))
        named = (
            ", ".join(f"{name} ({dt * 1e3:.1f} ms)" for name, dt in slowest) or "no single slice"
        )
        logger.warning(
            "tick %d took %.1f ms (period %.1f ms); slowest slices: %s",
            self._tick_count,
            self._tick_last * 1e3,
            period * 1e3,
            named,
        )
        if self.events:
            self.events.emit(
                TickOverrun(
                    self.time,
                    None,
                    tick=self._tick_count,
                    period=period,
                    actual=self._tick_last,
                    slowest=slowest,
                )
            )

    def _report_clock_step(self, step: float) -> None:
        event = ClockStep(self.time, None, step=step)
        logger.warning("%s", event)
        if self.events:
            self.events.emit(event)

    def _note_slow_slice(self, run: Run, elapsed: float) -> None:
        if self._watch is not None and self._watch._pending:
            self._watch.flush()  # the stall watchdog reported this slice while it ran
        slowest = self._slowest
        slowest.append((elapsed, run.command.name))
        if len(slowest) > 3:
            slowest.sort(reverse=True)
            del slowest[3:]

    def _step_programs(self, due: list[Run]) -> None:
        """Step every step program owed a step this tick, inline (the fast path)."""
        active = self._step_active
        batch = list(active)
        batch.extend(due)
        watch = self._watch
        for run in batch:
            if run.state is not RunState.RUNNING or run._paused:
                continue
            program = run._activation.program  # type: ignore[union-attr]
            started = perf_counter()
            if watch is not None:  # the stall watchdog's record, inline (see _watchdog)
                watch.since = started
                watch.what = "step"
                watch.who = run
            try:
                result = program.step()  # type: ignore[union-attr]
            except BaseException as exc:
                self._raised(run, exc)
                continue
            finally:
                if watch is not None:
                    watch.who = watch.what = None
                elapsed = perf_counter() - started
                if elapsed > self._slow_threshold:
                    self._note_slow_slice(run, elapsed)
            if result is not False or run not in active:  # a timer-woken program may ask
                self._after_step(run, result)  # for every tick from now on

    def _after_step(self, run: Run, result: bool | float) -> None:
        """Act on what a step program said: finished, step again, or sleep until a deadline."""
        if result is True:
            if run.state is RunState.RUNNING or run.state is RunState.SUSPENDED:
                self._end(run, RunState.FINISHED, EndCondition.NATURALLY)
            return
        if result is False:
            run._wake_at = None
            if run.state is RunState.RUNNING and not run._paused:
                self._step_active[run] = None
            return
        self._step_active.pop(run, None)
        run._wake_at = float(result)
        if run.state is RunState.RUNNING and not run._paused:
            run._timer = self._timers.wake_run_at(run, run._wake_at)

    # -- quiet -----------------------------------------------------------------------------------

    async def _quiet(self) -> bool:
        """Wait until nothing is owed; True if it had to wait."""
        if not self._busy:
            return False
        while self._busy:
            event = anyio.Event()
            self._quiet_events.append(event)
            await event.wait()
        return True

    def _slice_done(self) -> None:
        self._busy -= 1
        if not self._busy:
            if self._body_settlers:
                # Bodies waiting in settle() go on first, their slices owed again: whoever else
                # waits for quiet waits for those slices to reach their next await.
                settlers, self._body_settlers = self._body_settlers, []
                for strand, event, owed in settlers:
                    if owed:
                        strand.counted = True
                        self._busy += 1
                    event.set()
                if self._busy:
                    return
            if self._quiet_events:
                events, self._quiet_events = self._quiet_events, []
                for event in events:
                    event.set()
            if self._fatal is not None:
                self._interrupt_host()

    # -- jobs ------------------------------------------------------------------------------------

    def _enqueue(self, job: Job, *args: Any) -> None:
        self._jobs.append((job, args))
        self._busy += 1
        idle = self._reactor_idle
        if idle is not None:
            self._reactor_idle = None
            idle.set()
        elif self._closing and self._quiet_events:
            events, self._quiet_events = self._quiet_events, []
            for event in events:
                event.set()

    def _drain_jobs(self) -> None:
        jobs = self._jobs
        while jobs:
            job, args = jobs.popleft()
            try:
                job(*args)
                self._serve_freed()
            except Exception:  # pragma: no cover - a bug in ivy_async itself
                logger.exception("ivy_async internal error in %s", job)
            except BaseException as exc:
                if isinstance(exc, self._cancelled_exc):
                    raise
                self._abort(exc)
            finally:
                self._slice_done()

    async def _reactor(self) -> None:
        while True:
            self._drain_jobs()
            self._reactor_idle = event = anyio.Event()
            await event.wait()

    # -- decisions -------------------------------------------------------------------------------

    def _serve_freed(self) -> None:
        """Serve the waiting line for the requirements freed so far (not during a tick's slices)."""
        if not self._freed or self._in_step:
            return
        freed, self._freed = self._freed, []
        if self._closing:
            return
        for run in self._arbiter.serve(freed):
            self._grant(run)

    def _grant(self, run: Run) -> None:
        """``run`` gets its requirements: it begins or resumes once its predecessors stopped."""
        resuming = run.state is RunState.SUSPENDED
        run.state = RunState.RUNNING
        run._since = self.time
        run._epoch += 1
        run.blocked_by = None
        epoch = run._epoch
        preds = self._arbiter.claim(run)
        run._pending_preds = len(preds)
        for pred in preds:
            pred._drain_waiters.append((run, epoch))
        if resuming and run._begun and self.events:
            self.events.emit(Resumed(self.time, run))
        if not preds:
            self._enqueue(self._go, run, epoch)

    def _suspend(self, run: Run, by: Run | None) -> None:
        run.state = RunState.SUSPENDED
        run._since = self.time
        run._epoch += 1
        run._paused = True
        self._freed.extend(self._arbiter.release(run, keep_draining=run._begun))
        self._arbiter.enqueue(run)
        if self.events:
            self.events.emit(Suspended(self.time, run, by=by))
        if not run._begun:
            return
        if not run._draining:
            run._draining = True
            self._busy += 1
        if run._activation is not None and run._activation.program is not None:
            self._step_active.pop(run, None)
            if run._timer is not None:
                self._timers.cancel(run._timer)
                run._timer = None
        for strand in run._strands:
            if strand.hook_counted:  # a suspended run owes nothing (see _await_hook)
                strand.hook_counted = False
                self._slice_done()
        if run._executing:
            run._suspend_when_quiet = True
        else:
            self._enqueue(self._suspension_hooks, run)

    def _run_quiet(self, run: Run) -> None:
        """The driver says ``run`` left its slice: its pending suspension hook may run now."""
        self._enqueue(self._suspension_hooks, run)

    def _cancel_run(self, run: Run) -> None:
        if run.state is RunState.QUEUED:
            self._end(run, RunState.CANCELLED, None)
        elif run.state.live:
            self._end(run, RunState.INTERRUPTED, EndCondition.INTERRUPTED)

    def _end(
        self,
        run: Run,
        state: RunState,
        condition: EndCondition | None,
        by: Run | None = None,
        from_task: bool = False,
    ) -> None:
        """Decide that ``run`` ends; its hooks follow (in its task, or as a job)."""
        prev = run.state
        if not prev.live:
            return
        run.state = state
        run._since = self.time
        run._epoch += 1
        run._end_condition = condition
        if self._live.get(run.command) is run:
            del self._live[run.command]
        if prev is not RunState.RUNNING:
            self._arbiter.withdraw(run)
        else:
            self._freed.extend(self._arbiter.release(run, keep_draining=run._begun))
        run._paused = False
        if self.events:
            self.events.emit(Ended(self.time, run, state=state, condition=condition, by=by))
        if not run._begun:
            if not run._task_spawned:
                self._finalize(run)
            return  # the task, when it starts, sees the run is over and finalizes it
        if not run._draining:
            run._draining = True
            self._busy += 1
        activation = run._activation
        assert activation is not None
        if activation.program is not None:
            self._step_active.pop(run, None)
            if run._timer is not None:
                self._timers.cancel(run._timer)
                run._timer = None
            self._enqueue(self._step_end_hooks, run)
            return
        for strand in run._strands:
            if strand.resume_event is not None:
                strand.resume_event.set()
            if not from_task:
                cancel_task = getattr(strand, "cancel_task", None)  # a group's child strand
                if cancel_task is not None:
                    cancel_task()
        if not from_task and run._scope is not None:
            run._scope.cancel()

    def _fail(self, run: Run, exc: BaseException, from_task: bool = True) -> None:
        if not run.state.live:
            self._report(run, "while ending", exc)
            return
        run.exception = exc
        self._report(run, "failed", exc)
        if self.events:
            self.events.emit(
                Failed(
                    self.time,
                    run,
                    exception=exc,
                    where=run._scheduled_at,
                    origin=run.command.origin,
                )
            )
        self._end(run, RunState.FAILED, EndCondition.ERROR, from_task=from_task)

    def _report(self, run: Run, what: str, exc: BaseException) -> None:
        logger.error(
            "command %r %s: %s: %s (scheduled at %s, created at %s)",
            run.command.name,
            what,
            type(exc).__name__,
            exc,
            run._scheduled_at,
            run.command.origin,
            exc_info=exc if isinstance(exc, Exception) else None,  # Ctrl+C needs no traceback
        )
        if what != "failed" and self.events:
            self.events.emit(HookFailed(self.time, run, what=what, exception=exc))
        if self._propagate and isinstance(exc, Exception):
            self._failures.append(exc)  # a BaseException is raised as itself (see _abort)

    def _raise_failure(self) -> None:
        if self._failures:
            exc = self._failures[0]
            self._failures.clear()
            raise exc

    # -- base exceptions: Ctrl+C stops the program -----------------------------------------------

    def _raised(self, run: Run, exc: BaseException) -> None:
        """User code of ``run`` raised ``exc``: that run fails; a BaseException stops everything."""
        if isinstance(exc, self._cancelled_exc) and not isinstance(exc, Exception):
            raise exc
        self._fail(run, exc)
        if not isinstance(exc, Exception):
            self._abort(exc)

    def _stops_program(self, exc: BaseException) -> bool:
        """A KeyboardInterrupt, SystemExit...: not a failure, nor the backend's cancellation."""
        return not isinstance(exc, (Exception, self._cancelled_exc))

    def _abort(self, exc: BaseException, run: Run | None = None) -> None:
        """``exc`` (``KeyboardInterrupt``, ``SystemExit``...) was raised in user code: stop.

        Not a command failure: the program is being stopped. Every started run gets its one
        terminal end (INTERRUPTED; the raiser's own run has already failed with ``end(ERROR)``),
        nothing starts or resumes, and then the same exception leaves ``tick()``, ``settle()`` or
        the ``async with`` block. The work is a job, so the decision that was running when the
        exception arrived finishes first and the bookkeeping stays whole. ``run`` is the raiser's
        run when the raiser is not that run's own task (a group's child): it fails at once.
        """
        if run is not None and run.state.live:
            self._fail(run, exc, from_task=False)
        if self._fatal is not None:
            return  # the first one is the one that leaves; the shutdown is already on its way
        self._fatal = exc
        logger.critical(
            "%s raised in command code: stopping the scheduler (every run ends)",
            type(exc).__name__,
        )
        self._enqueue(self._stop_everything)

    def _stop_everything(self) -> None:
        self._closing = True
        if self._loop_scope is not None:
            self._loop_scope.cancel()
        self._cancel_everything()

    def _interrupt_host(self) -> None:
        """Every run has ended since the stop: interrupt the host unless a call will raise."""
        if not self._fatal_delivered and self._host_calls == 0 and self._tg is not None:
            self._tg.cancel_scope.cancel()  # the host's await ends; __aexit__ raises the exception

    async def _raise_fatal(self) -> None:
        fatal = self._fatal
        if fatal is None:
            return
        if self._fatal_delivered:
            raise SchedulerNotRunningError(
                f"the scheduler stopped when {type(fatal).__name__} was raised in command code"
            ) from fatal
        with anyio.CancelScope(shield=True):
            await self._quiet()  # every run has ended, hooks included
        self._fatal_delivered = True
        raise fatal

    # -- jobs: what follows a decision -----------------------------------------------------------

    def _go(self, run: Run, epoch: int) -> None:
        """All predecessors stopped: begin a fresh run, or resume a suspended one."""
        if run._epoch != epoch or run.state is not RunState.RUNNING:
            return
        if run._begun:
            self._resume_hooks(run, epoch)
            return
        run._paused = False  # suspended before it began: nothing to hold, it simply begins now
        if run._task_spawned:
            return  # its task has not run yet: it begins when it does, now that it may
        held = self._record.enter(run, "start")  # a lazy command's factory runs here
        try:
            activation = run.command._activate(run)
        except BaseException as exc:
            self._raised(run, exc)
            return
        finally:
            self._record.leave(held)
        run._activation = activation
        if self.events:
            self.events.emit(Started(self.time, run))
        if activation.body is not None:
            strand = Strand(run)
            strand.counted = True  # the start segment
            run._strands.append(strand)
            run._task_spawned = True
            self._busy += 1
            assert self._tg is not None
            assert self._backend is not None
            self._backend.spawn(
                self._tg, self._body_task, run, strand, name=f"ivy_async: {run.command.name}"
            )
            return
        program = activation.program
        assert program is not None
        run._begun = True
        started = perf_counter()
        held = self._record.enter(run, "start")
        try:
            result = program.start()
        except BaseException as exc:
            self._raised(run, exc)
            return
        finally:
            self._record.leave(held)
            elapsed = perf_counter() - started
            if elapsed > self._slow_threshold:
                self._note_slow_slice(run, elapsed)
        self._after_step(run, result)

    async def _body_task(self, run: Run, strand: Strand) -> None:
        if not run.state.live:  # ended before its task ever ran: no hooks at all
            strand.counted = False
            self._slice_done()
            self._finalize(run)
            return
        if run.state is RunState.SUSPENDED:  # suspended before its task ran: begin when resumed
            strand.counted = False
            self._slice_done()
            run._strands.remove(strand)
            run._task_spawned = False
            return
        run._begun = True
        activation = run._activation
        assert activation is not None
        assert activation.body is not None
        outer: BaseException | None = None
        try:
            with anyio.CancelScope() as scope:
                run._scope = scope
                await drive(strand, activation.body(Context(run, strand)))
        except self._cancelled_exc as exc:  # cancelled from outside the scheduler
            outer = exc
            if run.state.live:
                self._end(run, RunState.INTERRUPTED, EndCondition.INTERRUPTED, from_task=True)
        except BaseException as exc:
            self._raised(run, exc)
        else:
            if run.state.live:
                self._end(run, RunState.FINISHED, EndCondition.NATURALLY, from_task=True)
        if strand.counted:  # pragma: no cover - the driver un-counts on every exit
            strand.counted = False
            self._slice_done()
        with anyio.CancelScope(shield=True):
            tail = run._hook_tail
            if tail is not None:  # a suspension or resume hook still running goes first
                await tail.wait()
            condition = run._end_condition or EndCondition.INTERRUPTED
            pending = self._call_hooks(run, self._terminal_calls(run, condition))
            for label, awaitable in pending:
                await self._await_hook(run, label, awaitable)
        self._stopped(run, terminal=True)
        self._serve_freed()
        if outer is not None:
            raise outer

    def _suspension_hooks(self, run: Run) -> None:
        if not run.state.live or not run._draining:
            return  # ended meanwhile: the terminal path stops it
        calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]] = []
        if not run._hooks_suspended:
            run._hooks_suspended = True
            activation = run._activation
            assert activation is not None
            if activation.program is not None:
                calls.append(("suspend", activation.program.suspend, ()))
            for frame in reversed(run._frames):
                if frame.program is not None:
                    calls.append(("suspend", frame.program.suspend, ()))
                if frame.on_end is not None:
                    calls.append(("end(SUSPENDED)", frame.on_end, (EndCondition.SUSPENDED,)))
            if activation.on_end is not None:
                calls.append(("end(SUSPENDED)", activation.on_end, (EndCondition.SUSPENDED,)))
        self._hooks_then(run, calls, self._suspension_done)

    def _suspension_done(self, run: Run) -> None:
        if run.state.live and run._draining:
            self._stopped(run, terminal=False)

    def _resume_hooks(self, run: Run, epoch: int) -> None:
        calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]] = []
        if run._hooks_suspended:
            run._hooks_suspended = False
            activation = run._activation
            assert activation is not None
            if activation.on_resume is not None:
                calls.append(("resume", activation.on_resume, ()))
            for frame in run._frames:
                if frame.on_resume is not None:
                    calls.append(("resume", frame.on_resume, ()))
                if frame.program is not None:
                    calls.append(("resume", frame.program.resume, ()))
            if activation.program is not None:
                calls.append(("resume", activation.program.resume, ()))

        def unpause(run: Run) -> None:
            if run._epoch != epoch or run.state is not RunState.RUNNING:
                return
            run._paused = False
            for strand in run._strands:
                if strand.resume_event is not None:
                    strand.counted = True  # owed: until it is parked at the gate again
                    self._busy += 1
                    strand.resume_event.set()
                elif strand.hook_owed and not strand.hook_counted:
                    strand.hook_counted = True  # its hook, not held meanwhile, is owed again
                    self._busy += 1
            activation = run._activation
            if activation is not None and activation.program is not None:
                wake_at = run._wake_at
                if wake_at is None or wake_at <= self.time:
                    self._step_active[run] = None
                else:
                    run._timer = self._timers.wake_run_at(run, wake_at)

        self._hooks_then(run, calls, unpause)

    def _step_end_hooks(self, run: Run) -> None:
        condition = run._end_condition or EndCondition.INTERRUPTED
        self._hooks_then(run, self._terminal_calls(run, condition), self._stopped_terminal)

    def _stopped_terminal(self, run: Run) -> None:
        self._stopped(run, terminal=True)
        self._serve_freed()

    def _terminal_calls(
        self, run: Run, condition: EndCondition
    ) -> list[tuple[str, Callable[..., Any], tuple[Any, ...]]]:
        activation = run._activation
        assert activation is not None
        label = f"end({condition.name})"
        calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]] = []
        if activation.program is not None:
            calls.append(("stop", activation.program.stop, (condition,)))
        if activation.on_end is not None:
            calls.append((label, activation.on_end, (condition,)))
        return calls

    # -- hooks -----------------------------------------------------------------------------------

    def _call_hooks(
        self, run: Run, calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]]
    ) -> list[tuple[str, Awaitable[Any]]]:
        """Call each hook; report the ones that raise; return the awaitables still to await.

        A suspension or resume hook is skipped once the run has ended (an earlier hook in the
        line may have cancelled it).
        """
        pending: list[tuple[str, Awaitable[Any]]] = []
        for label, fn, args in calls:
            if label in _PASSING and not run.state.live:
                continue
            held = self._record.enter(run, label)
            try:
                result = fn(*args)
            except BaseException as exc:
                if isinstance(exc, self._cancelled_exc):
                    raise
                self._report(run, f"raised in {label}", exc)
                if not isinstance(exc, Exception):
                    self._abort(exc)
                continue
            finally:
                self._record.leave(held)
            if inspect.isawaitable(result):
                pending.append((label, result))
        return pending

    def _hooks_then(
        self,
        run: Run,
        calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]],
        then: Callable[[Run], None],
    ) -> None:
        tail = run._hook_tail
        if tail is not None:
            # An async hook of this run is still running: these wait their turn, so a run's
            # hooks never overlap and run in the order they were decided (and whoever waits
            # for this run to stop waits for all of them).
            run._hook_tail = done = anyio.Event()
            self._busy += 1
            assert self._tg is not None
            self._tg.start_soon(self._await_hooks_then, run, [], then, done, tail, calls)
            return
        pending = self._call_hooks(run, calls)
        if not pending:
            then(run)
            return
        run._hook_tail = done = anyio.Event()
        self._busy += 1
        assert self._tg is not None
        self._tg.start_soon(self._await_hooks_then, run, pending, then, done)

    async def _await_hooks_then(
        self,
        run: Run,
        pending: list[tuple[str, Awaitable[Any]]],
        then: Callable[[Run], None],
        done: anyio.Event,
        after: anyio.Event | None = None,
        calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]] | None = None,
    ) -> None:
        inside.set(Inside(run, None))  # a hook's task runs the run's code too
        try:
            with anyio.CancelScope(shield=True):
                if after is not None:
                    await after.wait()
                    pending = self._call_hooks(run, calls or [])
                for label, awaitable in pending:
                    if label in _PASSING and not run.state.live:
                        # Ended before this async suspension or resume hook began: none of the
                        # hook's code runs (its terminal end hook comes next).
                        close = getattr(awaitable, "close", None)
                        if callable(close):
                            close()
                        continue
                    await self._await_hook(run, label, awaitable)
            then(run)
            self._serve_freed()
        finally:
            if run._hook_tail is done:
                run._hook_tail = None
            done.set()
            self._slice_done()

    async def _await_hook(
        self, run: Run, label: str, awaitable: Awaitable[Any], strand: Strand | None = None
    ) -> None:
        """Await one async hook, bounded by ``hook_timeout``; report failures, never raise.

        The hook is owed work (``_busy``) while it runs: a child's hook awaited inside a body
        would otherwise look like a foreign await, and the tick would return before it (and the
        hand-off to the next child) had happened. Inside a body (``strand`` given) it is owed
        only while the run is not suspended: suspending the run releases it (``_suspend``) and
        the driver owes it again when the run continues.
        """
        if strand is None:
            self._busy += 1
        else:
            strand.hook_owed = True
            if not run._paused:
                strand.hook_counted = True
                self._busy += 1
        try:
            with anyio.move_on_after(self._hook_timeout) as scope:
                try:
                    await self._record.watched(run, label, awaitable)
                except self._cancelled_exc:
                    raise
                except BaseException as exc:
                    self._report(run, f"raised in {label}", exc)
                    if not isinstance(exc, Exception):
                        self._abort(exc)
        finally:
            if strand is None:
                self._slice_done()
            else:
                strand.hook_owed = False
                if strand.hook_counted:
                    strand.hook_counted = False
                    self._slice_done()
        if scope.cancelled_caught:
            self._report(run, "hung", HookTimeoutError(label, run.command.name, self._hook_timeout))

    # -- stopping --------------------------------------------------------------------------------

    def _stopped(self, run: Run, terminal: bool) -> None:
        """``run`` has stopped executing: release the handover to whoever waits for it."""
        if run._draining:
            run._draining = False
            self._busy_release()
        self._arbiter.stopped(run)
        waiters, run._drain_waiters = run._drain_waiters, []
        for waiter, epoch in waiters:
            if waiter._epoch == epoch:
                waiter._pending_preds -= 1
                if waiter._pending_preds == 0:
                    self._enqueue(self._go, waiter, epoch)
        if terminal:
            self._finalize(run)

    def _busy_release(self) -> None:
        self._slice_done()

    def _finalize(self, run: Run) -> None:
        run._finalized = True
        run._activation = None if run._activation is None else run._activation
        run._strands.clear()
        run._frames.clear()
        if run._done_event is not None:
            run._done_event.set()
