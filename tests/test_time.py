"""Time: every timer reads the scheduler clock; the periodic loop keeps its rate.

The rules these tests check: docs/checkpoints.md.
"""

from __future__ import annotations

import itertools
import logging
import time

import pytest

from ivy_async import Command, Context, IvyError, IvyValueError, Scheduler, sequential, wait
from ivy_async._clock import TickGrid
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio


async def test_sleep_completes_at_first_tick_after_deadline(
    sched: Scheduler, clock: VirtualClock
) -> None:
    woke: list[float] = []

    async def body(ctx: Context) -> None:
        await ctx.sleep(0.05)
        woke.append(ctx.time)

    sched.schedule(Command(body))
    await sched.settle()
    for _ in range(2):
        clock.advance(0.02)
        await sched.tick()
    assert woke == []
    clock.advance(0.02)
    await sched.tick()
    assert woke == [pytest.approx(0.06)]


async def test_periodic_loop_advances_virtual_time_without_real_sleep() -> None:
    clock = VirtualClock()
    ticks: list[float] = []

    async def body(ctx: Context) -> None:
        for _ in range(500):
            ticks.append(ctx.time)
            await ctx.tick()

    started = time.perf_counter()
    async with Scheduler(period=0.02, clock=clock) as sched:
        await sched.schedule(Command(body)).wait()
    assert time.perf_counter() - started < 5  # 10 s of virtual time
    ticks = ticks[1:]  # the start segment and the first tick share t=0
    gaps = {round(b - a, 9) for a, b in itertools.pairwise(ticks)}
    assert gaps == {0.02}


async def test_periodic_loop_has_no_drift_on_virtual_clock() -> None:
    clock = VirtualClock()
    async with Scheduler(period=0.01, clock=clock) as sched:

        async def body(ctx: Context) -> None:
            for _ in range(1000):
                await ctx.tick()

        await sched.schedule(Command(body)).wait()
    assert clock.now() == pytest.approx(10.0, abs=1e-6)


async def test_overrun_is_reported_with_slowest_slice(caplog: pytest.LogCaptureFixture) -> None:
    clock = VirtualClock()

    async def hog(ctx: Context) -> None:
        await ctx.tick()
        time.sleep(0.05)  # blocks the loop: a bug the watchdog must name
        await ctx.tick()

    with caplog.at_level(logging.WARNING, logger="ivy_async"):
        async with Scheduler(period=0.01, clock=clock) as sched:
            await sched.schedule(Command(hog, name="hog")).wait()
    assert "slowest slices: hog" in caplog.text


async def test_manual_tick_on_periodic_scheduler_is_an_error() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        with pytest.raises(IvyError, match="ticks itself every 0.02 s"):
            await sched.tick()


@pytest.mark.parametrize("period", [0, -1, float("inf"), float("nan")])
def test_bad_period_is_rejected(period: float) -> None:
    with pytest.raises(IvyValueError, match="period must be positive"):
        Scheduler(period=period)


async def test_negative_sleep_is_rejected(sched: Scheduler) -> None:
    async def body(ctx: Context) -> None:
        await ctx.sleep(-1)

    run = sched.schedule(Command(body))
    await sched.settle()
    assert isinstance(run.exception, IvyValueError)
    assert "-1" in str(run.exception)


def test_virtual_clock_cannot_go_back() -> None:
    with pytest.raises(ValueError, match="cannot go back"):
        VirtualClock().advance(-0.1)


# -- virtual time is exact ------------------------------------------------------------------------

AWKWARD_PERIODS = [0.02, 0.01, 1 / 60]


@pytest.mark.parametrize("period", AWKWARD_PERIODS)
def test_virtual_clock_adds_up_exactly(period: float) -> None:
    # A two-minute match: adding floats drifts (750 steps of 0.02 made 14.999999999999769).
    clock = VirtualClock()
    ticks = round(120 / period)
    for k in range(1, ticks + 1):
        clock.advance(period)
        if k % round(1 / period) == 0:
            assert clock.now() == k // round(1 / period), f"after {k} steps"
    assert clock.now() == 120.0
    assert repr(clock) == "VirtualClock(now=120.0)"


def test_virtual_clock_rejects_a_step_that_is_not_a_time() -> None:
    clock = VirtualClock(start=1.5)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"^VirtualClock.advance: the step must be finite"):
            clock.advance(bad)
    with pytest.raises(ValueError, match="the start must be a finite time"):
        VirtualClock(start=float("inf"))
    assert clock.now() == 1.5


async def test_virtual_clock_refuses_to_sleep_until_never() -> None:
    clock = VirtualClock()
    with pytest.raises(ValueError, match=r"^VirtualClock.sleep_until: inf is never$"):
        await clock.sleep_until(float("inf"))
    await clock.sleep_until(2.5)
    assert clock.now() == 2.5


def _sleep_then_wait(marks: list[float]) -> Command:
    """``ctx.sleep(15)`` then ``wait(5)``, marking the scheduler time after each."""

    async def body(ctx: Context) -> None:
        await ctx.sleep(15.0)
        marks.append(ctx.time)
        await ctx.run(wait(5.0))
        marks.append(ctx.time)

    return Command(body, name="sleep then wait")


@pytest.mark.parametrize("period", AWKWARD_PERIODS)
async def test_sleep_then_wait_ends_at_exactly_20_s_ticking_by_hand(period: float) -> None:
    clock = VirtualClock()
    marks: list[float] = []
    steps = sequential(wait(15.0), wait(5.0))
    step_marks: list[float] = []
    async with Scheduler(period=None, clock=clock) as sched:
        run = sched.schedule(_sleep_then_wait(marks))
        sched.schedule(steps.set_end(lambda _: step_marks.append(sched.time)))
        await sched.settle()
        ticks = 0
        while not run.done:
            clock.advance(period)
            await sched.tick()
            ticks += 1
    assert marks == [15.0, 20.0]
    assert step_marks == [20.0]
    assert ticks == round(20 / period)  # not one tick late


@pytest.mark.parametrize("period", AWKWARD_PERIODS)
async def test_sleep_then_wait_ends_at_exactly_20_s_on_the_periodic_loop(period: float) -> None:
    marks: list[float] = []
    async with Scheduler(period=period, clock=VirtualClock()) as sched:
        await sched.schedule(_sleep_then_wait(marks)).wait()
    assert marks == [15.0, 20.0]


@pytest.mark.parametrize("ticks_per_second", [50, 100, 60])
async def test_every_tick_of_the_periodic_loop_is_exactly_on_the_grid(
    ticks_per_second: int,
) -> None:
    # Tick k reads k / ticks_per_second exactly (the float nearest to it), so a sleep of a whole
    # number of periods ends at its tick, never one late.
    period = 1 / ticks_per_second
    times: list[float] = []
    woke: list[float] = []

    async def body(ctx: Context) -> None:
        for _ in range(3 * ticks_per_second):
            await ctx.tick()
            times.append(ctx.time)

    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(23 / ticks_per_second)
        woke.append(ctx.time)

    async with Scheduler(period=period, clock=VirtualClock()) as sched:
        sched.schedule(Command(sleeper, name="sleeper"))
        await sched.schedule(Command(body, name="ticker")).wait()
    # (the first tick shares time 0 with the start segment)
    assert times == [k / ticks_per_second for k in range(len(times))]
    assert woke == [23 / ticks_per_second]


@pytest.mark.parametrize("ticks_per_second", [50, 100, 60])
def test_tick_grid_times_are_exact(ticks_per_second: int) -> None:
    grid = TickGrid(0.0, 1 / ticks_per_second)
    ticks = range(1, 120 * ticks_per_second + 1)
    assert [grid.at(k) for k in ticks] == [k / ticks_per_second for k in ticks]
    assert grid.at(15 * ticks_per_second) == 15.0


def test_tick_grid_finds_the_first_tick_after_a_time() -> None:
    grid = TickGrid(1.005, 0.01)
    assert grid.at(1) == 1.015
    assert grid.first_after(1.0999) == 10  # a slow tick: the ones it missed are skipped
    assert grid.at(10) == 1.105  # the phase is kept
    assert grid.first_after(1.105) == 11  # exactly on a tick: the next one (not back to back)
    assert grid.first_after(0.5) == 0  # before the anchor: the anchor
    grid = TickGrid(0.0, 1 / 60)  # a time read off the grid: the tick after its own
    assert all(grid.first_after(grid.at(k)) == k + 1 for k in range(7200))
