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


async def test_sleeping_counts_live_timers_and_withdrawn_ones_apart(sched: Scheduler) -> None:
    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(5)

    runs = [sched.schedule(Command(sleeper, name=f"s{i}")) for i in range(3)]
    await sched.settle()
    runs[0].cancel()
    await sched.settle()
    stats = sched.statistics()
    assert (stats.sleeping, stats.sleeping_withdrawn) == (2, 1)


async def test_withdrawn_gate_entries_and_predicates_are_counted(sched: Scheduler) -> None:
    async def ticker(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def waiter(ctx: Context) -> None:
        await ctx.wait_until(lambda: False)

    a = sched.schedule(Command(ticker, name="a"))
    sched.schedule(Command(ticker, name="b"))
    w = sched.schedule(Command(waiter, name="w"))
    await sched.settle()
    a.cancel()
    w.cancel()
    await sched.settle()
    stats = sched.statistics()
    assert (stats.parked, stats.parked_withdrawn) == (1, 1)
    assert (stats.predicates, stats.predicates_withdrawn) == (0, 1)
    await sched.tick()  # the tick drops what was withdrawn
    stats = sched.statistics()
    assert (stats.parked, stats.parked_withdrawn, stats.predicates_withdrawn) == (1, 0, 0)


async def test_live_bindings_are_counted_and_a_finished_runs_binding_is_dropped(
    sched: Scheduler,
) -> None:
    async def binder(ctx: Context) -> None:
        ctx.bind(lambda: False).rise(wait(1))
        await ctx.tick()

    sched.bind(lambda: False).rise(wait(1))
    assert sched.statistics().bindings == 1
    run = sched.schedule(Command(binder, name="binder"))
    await sched.settle()
    assert sched.statistics().bindings == 2
    await sched.tick()  # the body returns: its binding goes at the next poll
    assert run.done
    await sched.tick()
    assert sched.statistics().bindings == 1


async def test_a_scheduler_says_whether_it_is_open_closing_or_closed() -> None:
    seen: list[tuple[bool, bool]] = []
    sched = Scheduler(period=None, clock=VirtualClock())

    def on_end(condition: object) -> None:
        stats = sched.statistics()
        seen.append((stats.closing, stats.closed))

    async def body(ctx: Context) -> None:
        await ctx.tick()

    with anyio.fail_after(5):
        async with sched:
            stats = sched.statistics()
            assert (stats.closing, stats.closed) == (False, False)
            sched.schedule(Command(body, name="holder", on_end=on_end))
            await sched.settle()
    assert seen == [(True, False)]  # the shutdown ends it: closing
    stats = sched.statistics()
    assert (stats.closing, stats.closed) == (False, True)


async def test_a_run_names_its_scheduler(sched: Scheduler) -> None:
    run = sched.schedule(wait(1))
    assert run.scheduler is sched
    async with Scheduler(period=None, clock=VirtualClock()) as other:
        assert other.schedule(wait(1)).scheduler is other
