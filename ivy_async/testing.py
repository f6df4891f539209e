"""Helpers for testing robot code: a virtual clock, ``advance()``, and the pytest fixtures.

Installing ivy_async installs a pytest plugin (``pytest_plugin``) with two fixtures,
``ivy_clock`` (a ``VirtualClock``) and ``ivy_scheduler`` (a started, manually ticked
scheduler on that clock), for ``@pytest.mark.asyncio`` and ``@pytest.mark.anyio`` tests alike:

>>> @pytest.mark.asyncio                                     # doctest: +SKIP
... async def test_arm_rises(ivy_scheduler: Scheduler) -> None:
...     run = ivy_scheduler.schedule(raise_arm)
...     await advance(ivy_scheduler, 2.0)                   # 100 ticks of 20 ms
...     assert run.state is RunState.FINISHED

>>> clock = VirtualClock()
>>> clock.advance(0.02)
>>> clock.now()
0.02
"""

from __future__ import annotations

import math

import anyio.lowlevel

from ._clock import VirtualClock as VirtualClock
from ._clock import hold_sleepers, release_sleepers
from ._errors import IvyTypeError, IvyValueError
from ._events import Event, Tick
from ._scheduler import Scheduler
from ._validate import check_seconds

__all__ = ("VirtualClock", "advance")

MANUAL_STEP = 0.02
"""The step of ``advance`` on a manually ticked scheduler: a robot loop's 20 ms."""

# Ticks are counted down from seconds / step; this much below a whole number is float noise
# (1.0 / 0.02 is 50.00000000000001), not a tick more.
_EPSILON = 1e-9


async def advance(scheduler: Scheduler, seconds: float, *, step: float | None = None) -> int:
    """Let ``seconds`` of scheduler time pass, ticking, and return how many ticks ran.

    The scheduler must be an async [`Scheduler`][ivy_async.Scheduler] on a ``VirtualClock``.
    The ticks counted are those after now, up to the first at or after ``now + seconds``, and
    ``advance`` returns right after that last tick, with the clock reading its time:

    - A manually ticked scheduler (``period=None``) is ticked every ``step`` seconds (default
      0.02): the clock moves by ``step``, then one tick runs. ``advance(s, 1.0)`` is 50 ticks,
      the last at 1.0 s; ``advance(s, 0.25, step=0.1)`` is 3, the last at 0.3 s.
    - A periodic scheduler ticks itself, on its grid of its period; ``advance`` lets its loop
      run, then holds it after the last tick (``step`` may only be its period). From 0 at a
      period of 0.02, ``advance(s, 1.0)`` is 50 ticks, the last at 1.0 s, and ``s.time`` is 1.0
      when it returns; the loop goes on at the caller's next ``await``.

    On a manually ticked scheduler, what was asked for before the call first takes effect at the
    current time (``settle()``): a run scheduled just before begins now, so ``wait(0.1)``
    scheduled at 0 finishes at the tick at 0.1. Times are compared exactly on the clock's grid,
    so float noise (``1.0 / 0.02`` is 50.00000000000001, ``0.1 + 0.2`` is not 0.3) never adds
    or drops a tick.

    A [`SyncScheduler`][ivy_async.sync.SyncScheduler] is refused: it is driven by plain calls, so
    advance its clock and call ``sched.tick()`` in a loop instead.

    >>> async def test_intake_stops_after_two_seconds(ivy_scheduler: Scheduler) -> None:
    ...     run = ivy_scheduler.schedule(intake.with_timeout(2.0))
    ...     assert await advance(ivy_scheduler, 2.0) == 100
    ...     assert run.state is RunState.INTERRUPTED
    """
    duration = check_seconds(seconds, "advance()")
    if not isinstance(scheduler, Scheduler):
        raise IvyTypeError(_not_a_scheduler(scheduler))
    clock = scheduler.clock
    if not isinstance(clock, VirtualClock):
        raise IvyTypeError(
            f"advance(): the scheduler's clock is {clock!r}; advance() moves a VirtualClock, "
            "so make the scheduler with Scheduler(clock=VirtualClock())"
        )
    period = scheduler.period
    if step is not None:
        step = check_seconds(step, "advance()", "step")
        if step == 0:
            raise IvyValueError("advance(): step must be > 0, got 0")
        if period is not None and not math.isclose(step, period):
            raise IvyValueError(
                f"advance(): this scheduler ticks itself every {period:g} s, so step can only "
                f"be its period; got step={step!r}"
            )
    if period is not None:
        return await _let_the_loop_run(scheduler, clock, duration) if duration else 0
    # What was asked for before the call happens at the time it was asked: a run scheduled just
    # before begins now, not after the clock has moved (a 0.1 s wait then ends at +0.1 s).
    await scheduler.settle()
    step = MANUAL_STEP if step is None else step
    ticks = math.ceil(duration / step - _EPSILON) if duration else 0
    for _ in range(ticks):
        clock.advance(step)
        await scheduler.tick()
    return ticks


def _not_a_scheduler(scheduler: object) -> str:
    if isinstance(getattr(scheduler, "scheduler", None), Scheduler):  # a SyncScheduler
        return (
            f"advance(): {scheduler!r} is driven by plain calls, not awaited; advance its clock "
            "and tick it yourself: `for _ in range(50): clock.advance(0.02); sched.tick()`"
        )
    return (
        f"advance(): expected a Scheduler on a VirtualClock, got {scheduler!r} "
        f"({type(scheduler).__name__})"
    )


async def _let_the_loop_run(scheduler: Scheduler, clock: VirtualClock, duration: float) -> int:
    """Give a periodic scheduler on a virtual clock the event loop (it ticks as fast as the loop
    lets it) until it has run its first tick at or after ``duration`` from now; then hold it
    there: the clock's gate makes the loop's next sleep wait until ``advance`` returns."""
    start = scheduler.time
    until = start + duration - _EPSILON
    counted = 0
    reached = False
    gate = anyio.Event()

    def on_tick(tick: Event) -> None:  # only Ticks (the subscription filters them)
        nonlocal counted, reached
        if reached or tick.time <= start + _EPSILON:  # a tick due at the start is not counted
            return
        counted += 1
        if tick.time >= until:
            reached = True
            hold_sleepers(clock, gate)  # the loop's sleep after this tick waits for the gate

    unsubscribe = scheduler.events.subscribe(on_tick, Tick)
    try:
        while not reached:
            await anyio.lowlevel.checkpoint()
    finally:
        unsubscribe()
        release_sleepers(clock, gate)  # the loop goes on at the caller's next checkpoint
    return counted
