"""Suspension (docs/checkpoints.md): a suspended run executes no code at all until it resumes."""

from __future__ import annotations

import anyio
import pytest

from ivy_async import Command, Context, EndCondition, InterruptedBehavior, RunState, Scheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND


async def test_suspended_run_ignores_completed_foreign_await(sched: Scheduler) -> None:
    log = Log()
    gate = anyio.Event()

    async def body(ctx: Context) -> None:
        log.add("low", "waiting on event")
        await gate.wait()  # a foreign await, not an ivy_async checkpoint
        log.add("low", "after event")
        await ctx.tick()
        log.add("low", "after tick")

    low = sched.schedule(Command(body, requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1, ticks=2))
    await sched.settle()
    gate.set()  # completes while low is suspended
    for _ in range(5):
        await anyio.lowlevel.checkpoint()
    await sched.tick()
    assert low.state is RunState.SUSPENDED
    assert "after event" not in log.of("low")
    await sched.tick()  # high finishes, low resumes
    assert high.state is RunState.FINISHED
    assert "after event" not in log.of("low")  # continues only at the next tick
    await sched.tick()
    assert log.of("low")[-1] == "after event"
    await sched.tick()
    assert log.of("low")[-1] == "after tick"


async def test_suspended_run_ignores_foreign_sleep(sched: Scheduler) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        await anyio.sleep(0)
        log.add("low", "woke")

    low = sched.schedule(Command(body, requires=("arm",), interrupted=SUSPEND))
    sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    for _ in range(10):
        await anyio.lowlevel.checkpoint()
    assert low.state is RunState.SUSPENDED
    assert log.of("low") == []


async def test_end_suspended_runs_before_newcomer_starts(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "low", requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    assert log.entries.index(("low", "end SUSPENDED")) < log.entries.index(("high", "start"))


async def test_sleep_deadline_passed_during_suspension_completes_after_resume(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.sleep(1.0)
        log.add("low", "slept")

    low = sched.schedule(Command(body, requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    clock.advance(2.0)
    await sched.tick()
    assert log.of("low") == []
    sched.cancel(high)
    await sched.settle()
    assert low.state is RunState.RUNNING
    assert log.of("low") == []
    await sched.tick()
    assert log.of("low") == ["slept"]


async def test_sleep_not_yet_due_at_resume_keeps_its_deadline(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.sleep(1.0)
        log.add("low", f"slept at {ctx.time:g}")

    sched.schedule(Command(body, requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    clock.advance(0.5)
    sched.cancel(high)
    await sched.settle()
    await sched.tick()
    assert log.of("low") == []
    clock.advance(0.5)
    await sched.tick()
    assert log.of("low") == ["slept at 1"]


async def test_suspend_and_resume_many_times(sched: Scheduler) -> None:
    log = Log()
    low = sched.schedule(ticking(log, "low", requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    high = ticking(log, "high", requires=("arm",), priority=1)
    for _ in range(3):
        sched.schedule(high)
        await sched.settle()
        sched.cancel(high)
        await sched.settle()
        await sched.tick()
    assert low.state is RunState.RUNNING
    assert log.of("low").count("end SUSPENDED") == 3
    assert log.of("low").count("resume") == 3
    assert log.of("low").count("tick 1") == 1  # one tick of progress per resumed tick


async def test_cancel_while_suspended_ends_once(sched: Scheduler) -> None:
    log = Log()
    finals: list[str] = []

    async def body(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
        finally:
            finals.append("finally")

    def on_end(condition: EndCondition) -> None:
        log.add("low", f"end {condition.name}")

    low = sched.schedule(Command(body, requires=("arm",), interrupted=SUSPEND, on_end=on_end))
    await sched.settle()
    sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    await sched.tick()  # low is now held at its tick
    low.cancel()
    await sched.settle()
    assert low.state is RunState.INTERRUPTED
    assert log.of("low") == ["end SUSPENDED", "end INTERRUPTED"]
    assert finals == ["finally"]


async def test_cancel_while_suspended_at_completed_foreign_await(sched: Scheduler) -> None:
    log = Log()
    gate = anyio.Event()
    after: list[str] = []

    async def body(ctx: Context) -> None:
        await gate.wait()
        after.append("ran")  # must never run: the run is cancelled first

    low = sched.schedule(
        Command(body, requires=("arm",), interrupted=SUSPEND, on_end=lambda c: log.add("l", c.name))
    )
    await sched.settle()
    sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    gate.set()
    for _ in range(5):
        await anyio.lowlevel.checkpoint()
    low.cancel()
    await sched.settle()
    assert after == []
    assert log.of("l") == ["SUSPENDED", "INTERRUPTED"]


async def test_suspended_run_holds_nothing(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "low", requires=("arm", "wrist"), interrupted=SUSPEND))
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    assert sched.holder("wrist") is None
    wrist = sched.schedule(ticking(log, "wrist", requires=("wrist",)))
    assert wrist.state is RunState.RUNNING
    sched.cancel(high)
    await sched.settle()
    assert sched.run_of(high.command) is None


async def test_self_suspension_finishes_the_slice_first(sched: Scheduler) -> None:
    log = Log()
    high = ticking(log, "high", requires=("arm",), priority=1, ticks=0)

    async def body(ctx: Context) -> None:
        ctx.scheduler.schedule(high)
        log.add("low", "after schedule")  # the same slice: still runs
        await ctx.tick()
        log.add("low", "resumed tick")

    sched.schedule(
        Command(
            body,
            name="low",
            requires=("arm",),
            interrupted=SUSPEND,
            on_end=lambda c: log.add("low", f"end {c.name}"),
        )
    )
    await sched.settle()
    assert log.entries[:4] == [
        ("low", "after schedule"),
        ("low", "end SUSPENDED"),
        ("high", "start"),
        ("high", "end NATURALLY"),
    ]
    await sched.tick()
    assert log.of("low")[-2:] == ["resumed tick", "end NATURALLY"]


async def test_on_resume_may_be_async(sched: Scheduler) -> None:
    log = Log()

    async def on_resume() -> None:
        await anyio.lowlevel.checkpoint()
        log.add("low", "async resume")

    low = sched.schedule(
        ticking(log, "low", requires=("arm",), interrupted=SUSPEND).set_resume(on_resume)
    )
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    await sched.settle()
    sched.cancel(high)
    await sched.settle()
    assert log.of("low")[-1] == "async resume"
    await sched.tick()
    assert log.of("low")[-1] == "tick 1"
    assert low.state is RunState.RUNNING
