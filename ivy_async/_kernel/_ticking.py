"""The tick, the periodic loop, step programs, and the tick statistics and reports.

One tick: the pre-tick hooks (bindings, defaults, mirrors), then every parked strand, due timer
and true predicate is released and every step program owed a step is stepped, inline; the tick
waits for the released slices (the ledger) and serves the waiting line once, after them. The
periodic loop ticks on an exact grid of the period, skipping missed ticks rather than running
them back to back, and reports overruns and clock steps.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from time import perf_counter
from typing import TYPE_CHECKING

import anyio.lowlevel

from ivy_async._clock import Clock, TickGrid
from ivy_async._enums import EndCondition, RunState
from ivy_async._errors import ClockError
from ivy_async._events import ClockStep, Tick, TickOverrun
from ivy_async._snapshot import TickStatistics

if TYPE_CHECKING:
    from ._core import Kernel
    from ._run import Run

__all__ = ["Ticker"]

logger = logging.getLogger("ivy_async")

_NO_TICK = (
    "no tick happened (nothing was polled, released or stepped); the next tick reads it again"
)
_STOPPED = "the scheduler stops (every run ends with its hooks)"
_LOOP = "the periodic loop"


class Ticker:
    """Ticks one scheduler (see the module docstring) and keeps its tick statistics."""

    __slots__ = (
        "_kernel",
        "_slowest",
        "_without_clock",
        "count",
        "last",
        "max",
        "overruns",
        "period",
        "pre_tick",
        "slow_threshold",
        "ticking",
        "total",
    )

    def __init__(self, kernel: Kernel) -> None:
        self._kernel = kernel
        self.period = kernel.period
        self.slow_threshold = kernel.slow_threshold
        """A slice or step longer than this is named in an overrun's report."""
        self.pre_tick: list[Callable[[], None]] = []
        """Called at the start of every tick, in order (bindings, defaults, mirrors)."""
        self.ticking = False
        self.count = 0
        self.total = 0.0
        self.last = 0.0
        self.max = 0.0
        self.overruns = 0
        self._slowest: list[tuple[float, str]] = []
        # What a tick that cannot read the clock is, and what follows (see `tick`).
        self._without_clock = (
            ("Scheduler.tick", _NO_TICK) if self.period is None else (_LOOP, _STOPPED)
        )

    def statistics(self) -> TickStatistics:
        """The tick statistics of now."""
        count = self.count
        return TickStatistics(
            count=count,
            last=self.last,
            mean=self.total / count if count else 0.0,
            max=self.max,
            overruns=self.overruns,
            period=self.period,
        )

    async def tick(self) -> None:
        """One tick (see the module docstring)."""
        kernel = self._kernel
        lifecycle = kernel.lifecycle
        ledger = kernel.ledger
        jobs = lifecycle.drain_jobs  # the host runs them itself (see Ledger.quiet)
        # A clock that cannot be read makes no tick at all (ClockError): nothing is polled,
        # released or stepped; by hand the next tick reads it again, the periodic loop stops.
        tick_time = kernel.read_clock(*self._without_clock)
        self.ticking = True
        started = perf_counter()
        self._slowest.clear()
        try:
            self._pre_tick()
            lifecycle.serve_freed()
            yielded = await ledger.quiet(jobs)  # start segments of runs started so far
            kernel.in_step = True
            try:
                now = kernel.now()
                due: list[Run] = []
                held = kernel.record.enter("wait_until predicates", None)
                try:
                    # One count at a time: each release has already marked its strands counted.
                    ledger.owe(kernel.gate.release())
                    ledger.owe(kernel.timers.release_due(now, due))
                    for run in due:
                        run._rec.wake_at = None  # its timer has fired
                    ledger.owe(kernel.timers.poll_predicates())
                finally:
                    kernel.record.leave(held)
                self.step_programs(due)
                yielded = await ledger.quiet(jobs) or yielded
            finally:
                kernel.in_step = False
            lifecycle.serve_freed()
            yielded = await ledger.quiet(jobs) or yielded
            if not yielded:
                await anyio.lowlevel.checkpoint()
        finally:
            self.ticking = False
            elapsed = perf_counter() - started
            self.count += 1
            self.last = elapsed
            self.total += elapsed
            self.max = max(self.max, elapsed)
            if kernel.events:
                kernel.events.emit(Tick(tick_time, None, tick=self.count, duration=elapsed))

    def _pre_tick(self) -> None:
        """Steps 1-2: bindings, defaults (and whatever else asked to run first)."""
        record = self._kernel.record
        fatal = self._kernel.fatal
        held = record.enter("bindings", None)
        try:
            for hook in self.pre_tick:
                try:
                    hook()
                except BaseException as exc:
                    if not fatal.stops_program(exc):
                        raise
                    fatal.abort(exc)
        finally:
            record.leave(held)

    async def periodic(self, clock: Clock) -> None:
        """Tick every period until the loop's scope is cancelled or the program stops."""
        kernel = self._kernel
        period = self.period
        assert period is not None
        assert kernel.loop_scope is not None
        fatal = kernel.fatal
        with kernel.loop_scope:
            try:
                await self._loop(clock, period)
            except ClockError as error:
                # No time, no tick: stop the scheduler as a Ctrl+C would (every run ends with
                # its hooks), and the block raises this. Never retried in a loop: that spins.
                fatal.abort(error, why=str(error))
            except BaseException as exc:
                if not fatal.stops_program(exc):
                    raise
                fatal.abort(exc)  # a clock or user code in the tick raised it: stop the program

    async def _loop(self, clock: Clock, period: float) -> None:
        """`periodic`'s loop: tick on the grid, until the program stops."""
        kernel = self._kernel
        fatal = kernel.fatal

        def read() -> float:
            return kernel.read_clock(_LOOP, _STOPPED)

        # Tick k is due at anchor + k * period, computed exactly (TickGrid): never summed, so
        # the grid does not drift, nor multiplied in floats, which is a hair off at some ticks
        # (23 * (1 / 60) < 23 / 60): virtual time lands exactly on the grid, and a sleep of a
        # whole number of periods ends at its tick.
        grid = TickGrid(read(), period)
        k = 0
        while fatal.exc is None:
            await self.tick()
            if self.last > period:
                self._report_overrun(period)
            k += 1
            now = read()
            late = now - grid.at(k)
            if late > 0:
                # Keep the phase, skip the missed ticks: never run ticks back to back.
                if late > period and self.last <= period:
                    self._report_clock_step(late)  # not a slow tick: time jumped
                k = grid.first_after(now)
            elif late < -1.5 * period:  # (a tolerance for rounding on the grid)
                # The clock stepped back: waiting for the old grid would stall the loop for
                # the size of the step. Start a new grid at the new time instead.
                self._report_clock_step(late + period)
                grid, k = TickGrid(now, period), 1
            try:
                await clock.sleep_until(grid.at(k))
            except Exception as exc:
                raise ClockError(
                    f"{_LOOP}: the clock {clock!r} raised {type(exc).__name__} in "
                    f"sleep_until: {exc}; {_STOPPED}",
                    clock,
                ) from exc

    def _report_overrun(self, period: float) -> None:
        self.overruns += 1
        slowest = tuple((name, dt) for dt, name in sorted(self._slowest, reverse=True))
        named = (
            ", ".join(f"{name} ({dt * 1e3:.1f} ms)" for name, dt in slowest) or "no single slice"
        )
        logger.warning(
            "tick %d took %.1f ms (period %.1f ms); slowest slices: %s",
            self.count,
            self.last * 1e3,
            period * 1e3,
            named,
        )
        events = self._kernel.events
        if events:
            events.emit(
                TickOverrun(
                    self._kernel.now(),
                    None,
                    tick=self.count,
                    period=period,
                    actual=self.last,
                    slowest=slowest,
                )
            )

    def _report_clock_step(self, step: float) -> None:
        event = ClockStep(self._kernel.now(), None, step=step)
        logger.warning("%s", event)
        if self._kernel.events:
            self._kernel.events.emit(event)

    def note_slow_slice(self, run: Run, elapsed: float) -> None:
        """A slice of ``run`` took longer than ``slow_threshold``: keep the three slowest."""
        watch = self._kernel.watch
        if watch is not None:
            watch.flush()  # anything the stall watchdog reported of this slice while it ran
        slowest = self._slowest
        slowest.append((elapsed, run.command.name))
        if len(slowest) > 3:
            slowest.sort(reverse=True)
            del slowest[3:]

    def step_programs(self, due: list[Run]) -> None:
        """Step every step program owed a step this tick, inline (the fast path)."""
        kernel = self._kernel
        active = kernel.step_active
        batch = list(active)
        batch.extend(due)
        watch = kernel.watch
        raised = kernel.fatal.raised
        timed = self.period is not None  # only the periodic loop reports slow steps (drive)
        started = 0.0
        for run in batch:
            if run.state is not RunState.RUNNING or run._rec.paused:
                continue
            program = run._rec.activation.program  # type: ignore[union-attr]
            if watch is not None:  # the stall watchdog's record, inline (see _watchdog)
                watch.since = started = perf_counter()
                watch.what = "step"
                watch.who = run
            elif timed:
                started = perf_counter()
            try:
                result = program.step()  # type: ignore[union-attr]
            except BaseException as exc:
                raised(run, exc)
                continue
            finally:
                if watch is not None:
                    watch.who = watch.what = None
                    if not timed and watch.reported:
                        watch.flush()  # the stall watchdog reported this step while it ran
                if timed:
                    elapsed = perf_counter() - started
                    if elapsed > self.slow_threshold:
                        self.note_slow_slice(run, elapsed)
            if result is not False or run not in active:  # a timer-woken program may ask
                self.after_step(run, result)  # for every tick from now on

    def after_step(self, run: Run, result: bool | float) -> None:
        """Act on what a step program said: finished, step again, or sleep until a deadline."""
        kernel = self._kernel
        if result is True:
            if run.state is RunState.RUNNING or run.state is RunState.SUSPENDED:
                kernel.lifecycle.end(run, RunState.FINISHED, EndCondition.NATURALLY)
            return
        if result is False:
            run._rec.wake_at = None
            if run.state is RunState.RUNNING and not run._rec.paused:
                kernel.step_active[run] = None
            return
        kernel.step_active.pop(run, None)
        run._rec.wake_at = float(result)
        if run.state is RunState.RUNNING and not run._rec.paused:
            run._rec.timer = kernel.timers.wake_run_at(run, run._rec.wake_at)
