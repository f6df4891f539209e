"""ivy_async.testing: ``advance()``, and the pytest plugin's fixtures used in place, under
anyio's plugin (both backends) and under pytest-asyncio."""

from __future__ import annotations

import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    Context,
    IvyTypeError,
    IvyValueError,
    MonotonicClock,
    RunState,
    Scheduler,
    current_scheduler,
    wait,
)
from ivy_async.testing import VirtualClock, advance


async def _ticking(ctx: Context) -> None:
    while True:
        await ctx.tick()


def _counting(times: list[float]) -> Command:
    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()
            times.append(ctx.time)

    return Command(body, name="counter")


# -- the fixtures, under anyio's plugin -----------------------------------------------------------


@pytest.mark.anyio
async def test_ivy_scheduler_is_started_manual_and_on_ivy_clock(
    ivy_scheduler: Scheduler, ivy_clock: VirtualClock
) -> None:
    assert ivy_scheduler.period is None
    assert ivy_scheduler.clock is ivy_clock
    assert ivy_clock.now() == 0.0
    assert current_scheduler() is ivy_scheduler
    run = ivy_scheduler.schedule(wait(0.1))
    await ivy_scheduler.settle()
    ivy_clock.advance(0.1)
    await ivy_scheduler.tick()
    assert run.state is RunState.FINISHED


@pytest.mark.anyio
async def test_ivy_scheduler_propagates_command_failures(ivy_scheduler: Scheduler) -> None:
    async def broken(ctx: Context) -> None:
        raise RuntimeError("encoder unplugged")

    ivy_scheduler.schedule(Command(broken, name="broken"))
    with pytest.raises(RuntimeError, match="^encoder unplugged$"):
        await ivy_scheduler.settle()


_SEEN: list[Scheduler] = []


@pytest.mark.anyio
@pytest.mark.parametrize("attempt", [1, 2])
async def test_ivy_scheduler_is_fresh_for_each_test(ivy_scheduler: Scheduler, attempt: int) -> None:
    assert all(s is not ivy_scheduler for s in _SEEN)
    _SEEN.append(ivy_scheduler)
    assert ivy_scheduler.snapshot().ticks.count == 0


# -- the fixtures, under pytest-asyncio (asyncio only) --------------------------------------------


@pytest.mark.asyncio
async def test_ivy_scheduler_under_pytest_asyncio(
    ivy_scheduler: Scheduler, ivy_clock: VirtualClock
) -> None:
    assert current_scheduler() is ivy_scheduler
    holding = ivy_scheduler.schedule(Command(_ticking, name="hold"))
    assert await advance(ivy_scheduler, 0.1) == 5
    assert ivy_clock.now() == pytest.approx(0.1)
    assert holding.state is RunState.RUNNING  # ended by the teardown, in another task


# -- advance() ------------------------------------------------------------------------------------


@pytest.mark.anyio
async def test_advance_ticks_every_20_ms_by_default(ivy_scheduler: Scheduler) -> None:
    times: list[float] = []
    ivy_scheduler.schedule(_counting(times))
    assert await advance(ivy_scheduler, 1.0) == 50
    assert len(times) == 50
    assert times[0] == pytest.approx(0.02)
    assert times[-1] == pytest.approx(1.0)
    assert ivy_scheduler.time == pytest.approx(1.0)


@pytest.mark.anyio
async def test_advance_begins_what_was_scheduled_before_it_at_the_time_it_was_scheduled(
    ivy_scheduler: Scheduler,
) -> None:
    run = ivy_scheduler.schedule(wait(0.1))  # its start segment has not run yet
    assert await advance(ivy_scheduler, 0.1) == 5
    assert run.state is RunState.FINISHED  # counted from 0.0, not from the first tick at 0.02


@pytest.mark.anyio
async def test_advance_ticks_at_the_given_step(ivy_scheduler: Scheduler) -> None:
    times: list[float] = []
    ivy_scheduler.schedule(_counting(times))
    assert await advance(ivy_scheduler, 0.25, step=0.1) == 3  # the last tick at 0.3
    assert times == pytest.approx([0.1, 0.2, 0.3])
    assert await advance(ivy_scheduler, 0) == 0


@pytest.mark.anyio
async def test_advance_lets_a_periodic_scheduler_tick_itself() -> None:
    clock = VirtualClock()
    async with Scheduler(period=0.05, clock=clock) as sched:
        run = sched.schedule(wait(1.0))
        assert await advance(sched, 1.0) == 20  # at 0.05 ... 1.0; the one due at 0.0 is not counted
        assert sched.time == 1.0
        assert run.state is RunState.FINISHED
        assert await advance(sched, 0.1, step=0.05) == 2


@pytest.mark.anyio
async def test_advance_on_a_periodic_scheduler_stops_after_the_tick_at_the_end() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        times: list[float] = []
        sched.schedule(_counting(times))
        assert await advance(sched, 1.0) == 50
        assert sched.time == 1.0  # held after its tick at 1.0, not moved on to 1.02
        assert times[-1] == 1.0
        assert await advance(sched, 0.5) == 25
        assert sched.time == 1.5
        assert times[-1] == 1.5
        assert len(times) == 76  # and the tick due at 0.0, which ran but is not counted
        assert await advance(sched, 0) == 0
        assert sched.time == 1.5


@pytest.mark.anyio
async def test_advance_on_a_periodic_scheduler_is_exact_on_float_grids() -> None:
    async with Scheduler(period=1 / 60, clock=VirtualClock()) as sched:
        assert await advance(sched, 1.0) == 60  # 60 * (1/60) in floats is not always 1.0
        assert sched.time == 1.0
        assert await advance(sched, 0.1 + 0.2) == 18  # 0.30000000000000004 s: still 18 ticks
    async with Scheduler(period=0.3, clock=VirtualClock()) as sched:
        assert await advance(sched, 0.5) == 2  # at 0.3 and 0.6: the first tick at or after 0.5
        assert sched.time == 0.6


@pytest.mark.anyio
async def test_advance_lets_the_loop_go_on_at_the_next_await() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        await advance(sched, 0.2)
        ticks = sched.statistics().ticks.count
        for _ in range(10):
            await anyio.lowlevel.checkpoint()
        assert sched.statistics().ticks.count > ticks  # the hold ended with advance()


def test_advance_refuses_a_sync_scheduler_saying_what_to_do() -> None:
    from ivy_async.sync import SyncScheduler

    async def go(sched: object) -> int:
        return await advance(sched, 1.0)  # type: ignore[arg-type]

    told = r"^advance\(\): <SyncScheduler .* tick it yourself"
    with SyncScheduler(clock=VirtualClock()) as sched, pytest.raises(IvyTypeError, match=told):
        anyio.run(go, sched)
    with pytest.raises(IvyTypeError, match=r"^advance\(\): expected a Scheduler on a Virtual"):
        anyio.run(go, "sched")


@pytest.mark.anyio
async def test_advance_needs_a_virtual_clock() -> None:
    async with Scheduler(period=None, clock=MonotonicClock()) as sched:
        with pytest.raises(IvyTypeError, match=r"^advance\(\): the scheduler's clock is "):
            await advance(sched, 1.0)


@pytest.mark.anyio
async def test_advance_rejects_bad_durations_and_steps(ivy_scheduler: Scheduler) -> None:
    with pytest.raises(IvyValueError, match=r"^advance\(\): seconds must be >= 0, got -1$"):
        await advance(ivy_scheduler, -1)
    with pytest.raises(IvyValueError, match=r"^advance\(\): step must be > 0, got 0$"):
        await advance(ivy_scheduler, 1, step=0)
    with pytest.raises(IvyTypeError, match=r"^advance\(\): step must be a number"):
        await advance(ivy_scheduler, 1, step="fast")  # type: ignore[arg-type]


@pytest.mark.anyio
async def test_advance_on_a_periodic_scheduler_takes_only_its_period_as_step() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        with pytest.raises(IvyValueError, match=r"ticks itself every 0.02 s, so step can only"):
            await advance(sched, 1.0, step=0.01)
