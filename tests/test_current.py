"""``current_scheduler()``: the scheduler a piece of code runs on, with schedulers nested.

A body (and its hooks) runs on its own run's scheduler, whichever task ran the queued job that
started it: the host of another scheduler nested inside the block, or a task older than the
block. A host call (``tick()``, ``settle()``) makes its scheduler current for the user code it
runs inline (step programs, sync hooks) and gives the caller's back when it returns; a body's
``settle()`` of another scheduler waits for that scheduler's effects, not its own.
"""

from __future__ import annotations

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    Context,
    InterruptedBehavior,
    Scheduler,
    SchedulerNotRunningError,
    current_scheduler,
    infinite,
    wait,
)
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio

LIMIT = 10.0


def manual() -> Scheduler:
    return Scheduler(period=None, clock=VirtualClock())


def recording(seen: dict[str, object], name: str, **options: object) -> Command:
    """A body that records its scheduler and where ``wait(1).schedule()`` from it lands."""

    async def body(ctx: Context) -> None:
        seen[name] = current_scheduler()
        seen[f"{name} child"] = wait(1).schedule().scheduler
        while True:
            await ctx.tick()

    return Command(body, name=name, **options)  # type: ignore[arg-type]


async def test_a_body_on_the_outer_scheduler_sees_it_inside_the_inner_block() -> None:
    seen: dict[str, object] = {}
    outer, inner = manual(), manual()
    with anyio.fail_after(LIMIT):
        async with outer, inner:
            assert current_scheduler() is inner
            outer.schedule(recording(seen, "on outer"))
            inner.schedule(recording(seen, "on inner"))
            await outer.settle()
            await inner.settle()
            assert current_scheduler() is inner  # the host's own is given back
    assert seen["on outer"] is outer
    assert seen["on outer child"] is outer  # cmd.schedule() from the body lands on its own
    assert seen["on inner"] is inner
    assert seen["on inner child"] is inner


async def test_a_body_started_by_a_task_older_than_the_block_sees_its_scheduler() -> None:
    seen: dict[str, object] = {}
    sched = manual()
    entered = anyio.Event()
    done = anyio.Event()

    async def driver() -> None:  # started before the block: its context has no scheduler
        await entered.wait()
        with pytest.raises(SchedulerNotRunningError):
            current_scheduler()
        sched.schedule(recording(seen, "driven"))
        await sched.settle()
        await sched.tick()
        done.set()

    with anyio.fail_after(LIMIT):
        async with anyio.create_task_group() as tg:
            tg.start_soon(driver)
            async with sched:
                entered.set()
                await done.wait()
    assert seen["driven"] is sched
    assert seen["driven child"] is sched


async def test_hooks_and_step_programs_run_on_their_own_scheduler() -> None:
    seen: list[tuple[str, Scheduler]] = []
    outer, inner = manual(), manual()

    def note(what: str) -> None:
        seen.append((what, current_scheduler()))

    holder = recording(
        {},
        "holder",
        requires=("arm",),
        interrupted=InterruptedBehavior.SUSPEND,
        on_end=lambda condition: note(f"end {condition.name}"),
        on_resume=lambda: note("resume"),
    )
    taker = wait(0.5).requiring("arm").set_priority(1).named("taker")
    with anyio.fail_after(LIMIT):
        async with outer, inner:
            outer.schedule(holder)
            outer.schedule(infinite(lambda: note("step")).named("stepper"))
            await outer.settle()
            outer.schedule(taker)  # suspends the holder: its hook runs in this host's settle
            await outer.settle()
            await outer.tick()
            assert current_scheduler() is inner
    assert seen
    assert {sched for _, sched in seen} == {outer}
    assert {what for what, _ in seen} >= {"end SUSPENDED", "step"}


async def test_a_body_that_settles_another_scheduler_waits_for_that_ones_effects() -> None:
    log: list[str] = []
    outer, inner = manual(), manual()

    async def on_outer(ctx: Context) -> None:
        log.append("outer start")
        await ctx.tick()

    async def on_inner(ctx: Context) -> None:
        outer.schedule(Command(on_outer, name="on outer"))
        await outer.settle()  # the other scheduler's settle: its start segment has run
        log.append("inner after outer.settle")
        await ctx.tick()

    with anyio.fail_after(LIMIT):
        async with outer, inner:
            inner.schedule(Command(on_inner, name="on inner"))
            await inner.settle()  # (the other scheduler's settle is a foreign await to this one)
            while len(log) < 2:
                await anyio.lowlevel.checkpoint()
            assert log == ["outer start", "inner after outer.settle"]
            assert outer.statistics().owed == 0
