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
from ._errors import IvyTypeError, IvyValueError
from ._events import Tick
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

    The scheduler must run on a ``VirtualClock``. A manually ticked one
    (``period=None``) is ticked every ``step`` seconds (default 0.02): the clock moves by
    ``step``, then one tick runs, until ``seconds`` have passed (``advance(s, 1.0)`` is 50
    ticks, the last at 1.0 s). A periodic one ticks itself, moving the clock one period per
    tick; ``advance`` lets its loop run until ``seconds`` have passed (``step`` may only be its
    period).

    >>> async def test_intake_stops_after_two_seconds(ivy_scheduler: Scheduler) -> None:
    ...     run = ivy_scheduler.schedule(intake.with_timeout(2.0))
    ...     assert await advance(ivy_scheduler, 2.0) == 100
    ...     assert run.state is RunState.INTERRUPTED
    """
    duration = check_seconds(seconds, "advance()")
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
        return await _let_the_loop_run(scheduler, duration)
    step = MANUAL_STEP if step is None else step
    ticks = math.ceil(duration / step - _EPSILON) if duration else 0
    for _ in range(ticks):
        clock.advance(step)
        await scheduler.tick()
    return ticks


async def _let_the_loop_run(scheduler: Scheduler, duration: float) -> int:
    """A periodic scheduler on a virtual clock ticks as fast as the event loop lets it: give it
    the loop until it has run its tick at ``duration`` from now."""
    until = scheduler.time + duration - _EPSILON
    ticks: list[float] = []
    unsubscribe = scheduler.events.subscribe(lambda tick: ticks.append(tick.time), Tick)
    try:
        while not ticks or ticks[-1] < until:
            await anyio.lowlevel.checkpoint()
    finally:
        unsubscribe()
    return len(ticks)
