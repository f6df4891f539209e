"""``Scheduler.statistics()``: counts of now, the public way into the scheduler's tables."""

from __future__ import annotations

import dataclasses

import anyio
import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    Context,
    InterruptedBehavior,
    Scheduler,
    infinite,
    wait,
)
from ivy_async.events import SchedulerStatistics
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


async def test_a_new_scheduler_counts_nothing(sched: Scheduler) -> None:
    stats = sched.statistics()
    assert isinstance(stats, SchedulerStatistics)
    counts = {k: v for k, v in dataclasses.asdict(stats).items() if k != "ticks"}
    assert counts == dict.fromkeys(counts, 0)
    assert stats.ticks.count == 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        stats.running = 1  # type: ignore[misc]


async def test_runs_and_requirements_are_counted_by_state(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND))
    await sched.settle()
    sched.schedule(ticking(log, "score", requires=("arm", "wrist"), priority=1))
    sched.schedule(ticking(log, "later", requires=("arm",), blocked=BlockedBehavior.QUEUE))
    sched.schedule(ticking(log, "drive", requires=("drive",)))
    await sched.settle()
    stats = sched.statistics()
    assert (stats.running, stats.suspended, stats.queued) == (2, 1, 1)
    assert stats.held == 3  # arm, wrist, drive
    assert stats.parked == 3  # score, drive, and hold (suspended there: its driver holds it)
    assert stats.owed == 0  # settled


async def test_owed_work_is_counted_until_settled(sched: Scheduler) -> None:
    sched.schedule(ticking(Log(), "a"))
    assert sched.statistics().owed > 0  # its start segment has not run yet
    await sched.settle()
    assert sched.statistics().owed == 0


async def test_parked_tables_are_counted(sched: Scheduler, clock: VirtualClock) -> None:
    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(5)

    async def waiter(ctx: Context) -> None:
        await ctx.wait_until(lambda: False)

    sched.schedule(Command(sleeper))
    sched.schedule(Command(waiter))
    sched.schedule(infinite(lambda: None))
    sched.schedule(wait(3))
    await sched.settle()
    stats = sched.statistics()
    assert stats.sleeping == 2  # the sleeper and the wait's deadline
    assert stats.predicates == 1
    assert stats.stepped == 1  # the infinite, stepped at every tick
    assert stats.jobs == 0


async def test_tick_statistics_match_the_snapshot(sched: Scheduler) -> None:
    for _ in range(4):
        await sched.tick()
    stats = sched.statistics()
    assert stats.ticks.count == 4
    assert stats.ticks == sched.snapshot().ticks


async def test_statistics_of_a_periodic_scheduler_name_its_period() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        with anyio.fail_after(5):
            await sched.schedule(wait(0.1)).wait()
        stats = sched.statistics()
    assert stats.ticks.period == 0.02
    assert stats.ticks.count >= 5
