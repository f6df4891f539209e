"""A clock that steps back, or jumps forward, neither stalls the periodic loop nor bursts it.

The loop keeps tick ``k`` at ``anchor + k * period``. When the clock steps back, waiting for the
old grid would stall the loop for the size of the step; instead the step is reported once (a
``ClockStep`` event and a warning) and the grid is re-anchored on the new time. After a forward
jump the missed ticks are skipped, not run back to back, and the jump is reported once.
"""

from __future__ import annotations

import anyio
import anyio.lowlevel
import pytest

from ivy_async import Command, Context, Scheduler
from ivy_async.events import ClockStep, Event

pytestmark = pytest.mark.anyio

PERIOD = 0.02


class SteppingClock:
    """A virtual clock that can be stepped either way; it records every wait of the loop."""

    def __init__(self) -> None:
        self.t = 100.0
        self.waits: list[float] = []

    def now(self) -> float:
        return self.t

    async def sleep_until(self, deadline: float) -> None:
        self.waits.append(deadline - self.t)
        self.t = max(self.t, deadline)
        await anyio.lowlevel.checkpoint()


async def run_with_step(step: float) -> tuple[SteppingClock, list[ClockStep], int]:
    clock = SteppingClock()
    steps: list[ClockStep] = []
    ticks = [0]

    def record(event: Event) -> None:
        if isinstance(event, ClockStep):
            steps.append(event)

    async def body(ctx: Context) -> None:
        for n in range(40):
            await ctx.tick()
            ticks[0] += 1
            if n == 10:
                clock.t += step

    with anyio.fail_after(5):
        async with Scheduler(period=PERIOD, clock=clock) as sched:
            sched.events.subscribe(record)
            run = sched.schedule(Command(body))
            await run.wait()
    return clock, steps, ticks[0]


async def test_a_clock_stepping_back_is_reported_once_and_does_not_stall_the_loop() -> None:
    clock, steps, ticks = await run_with_step(-1.0)
    assert ticks == 40
    assert len(steps) == 1
    assert steps[0].step == pytest.approx(-1.0, abs=PERIOD)
    assert max(clock.waits) <= PERIOD * 1.01  # never a wait the size of the step


async def test_a_clock_jumping_forward_is_reported_once_and_runs_no_catch_up_ticks() -> None:
    clock, steps, ticks = await run_with_step(+1.0)
    assert ticks == 40
    assert len(steps) == 1
    assert steps[0].step == pytest.approx(1.0, abs=PERIOD)
    assert min(clock.waits) > 0  # no tick back to back with the one before


async def test_a_steady_clock_reports_nothing_and_keeps_the_grid_exact() -> None:
    clock, steps, ticks = await run_with_step(0.0)
    assert ticks == 40
    assert steps == []
    assert all(w == pytest.approx(PERIOD) for w in clock.waits[1:])
