"""The life of a run: ends, handover, re-entrancy, the tick and errors inside commands.

The rules these tests check: docs/reliability.md, docs/checkpoints.md.
"""

from __future__ import annotations

import logging

import anyio
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    RunState,
    Scheduler,
)
from ivy_async.testing import VirtualClock

from .helpers import Log, built, ticking

pytestmark = pytest.mark.anyio


async def test_start_segment_runs_immediately(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "a"))
    await sched.settle()
    assert log.of("a") == ["start"]


async def test_run_started_between_ticks_runs_in_next_tick(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "a"))
    await sched.tick()
    assert log.of("a") == ["start", "tick 1"]


async def test_run_started_during_tick_runs_in_following_tick(sched: Scheduler) -> None:
    log = Log()
    late = ticking(log, "late")

    async def body(ctx: Context) -> None:
        await ctx.tick()
        ctx.scheduler.schedule(late)  # during step 3 of tick 1
        await ctx.tick()

    sched.schedule(Command(body))
    await sched.tick()
    assert log.of("late") == ["start"]
    await sched.tick()
    assert log.of("late") == ["start", "tick 1"]


async def test_built_command_lifecycle(sched: Scheduler) -> None:
    log = Log()
    run = sched.schedule(built(log, "b", done_after=2))
    await sched.settle()
    assert log.of("b") == ["start"]
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("b") == ["start", "execute 1", "execute 2", "end NATURALLY"]


async def test_coroutine_returning_without_await_ends_in_start_segment(
    sched: Scheduler,
) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        log.add("a", "ran")

    run = sched.schedule(Command(body, on_end=lambda c: log.add("a", c.name)))
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert log.of("a") == ["ran", "NATURALLY"]


async def test_finally_runs_before_end_hook(sched: Scheduler) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        try:
            await ctx.tick()
        finally:
            log.add("a", "finally")

    cmd = Command(body, on_end=lambda c: log.add("a", f"end {c.name}"))
    sched.schedule(cmd)
    await sched.settle()
    sched.cancel(cmd)
    await sched.settle()
    assert log.of("a") == ["finally", "end INTERRUPTED"]


async def test_handover_waits_for_async_end_hook(sched: Scheduler) -> None:
    log = Log()
    release = anyio.Event()

    async def slow_end(condition: EndCondition) -> None:
        log.add("old", "end begins")
        await release.wait()
        log.add("old", "end returns")

    sched.schedule(ticking(log, "old", requires=("arm",)).set_end(slow_end))
    await sched.settle()
    new = sched.schedule(ticking(log, "new", requires=("arm",)))
    assert new.state is RunState.RUNNING  # decided at once...
    for _ in range(5):
        await anyio.lowlevel.checkpoint()
    assert log.of("new") == []  # ...but does not execute before the old end returned
    release.set()
    await sched.settle()
    assert log.entries[-2:] == [("old", "end returns"), ("new", "start")]


async def test_handover_waits_for_victim_to_leave_its_slice(sched: Scheduler) -> None:
    log = Log()
    new = ticking(log, "new", requires=("arm",), priority=1)

    async def body(ctx: Context) -> None:
        ctx.scheduler.schedule(new)  # displaces this very run
        log.add("old", "still in my slice")
        await ctx.tick()

    sched.schedule(Command(body, requires=("arm",), on_end=lambda c: log.add("old", c.name)))
    await sched.settle()
    assert log.entries == [
        ("old", "still in my slice"),
        ("old", "INTERRUPTED"),
        ("new", "start"),
    ]


async def test_schedule_from_end_hook_of_run_being_ended(sched: Scheduler) -> None:
    log = Log()
    holder: list[Command] = []

    def on_end(condition: EndCondition) -> None:
        log.add("a", f"end {condition.name}")
        if condition is EndCondition.INTERRUPTED:
            run = sched.schedule(holder[0])  # the same command: a new run
            log.add("a", f"rescheduled {run.state.name}")

    cmd = ticking(log, "a", requires=("arm",)).set_end(on_end)
    holder.append(cmd)
    first = sched.schedule(cmd)
    await sched.settle()
    first.cancel()
    await sched.settle()
    second = sched.run_of(cmd)
    assert second is not None
    assert second is not first
    assert second.state is RunState.RUNNING
    assert log.of("a") == ["start", "end INTERRUPTED", "rescheduled RUNNING", "start"]


async def test_schedule_from_end_hook_is_arbitrated_as_if_gone(sched: Scheduler) -> None:
    log = Log()
    follower = ticking(log, "follower", requires=("arm",))

    def on_end(condition: EndCondition) -> None:
        run = sched.schedule(follower)
        log.add("leader", f"follower {run.state.name}")

    sched.schedule(ticking(log, "leader", requires=("arm",), priority=5, ticks=1).set_end(on_end))
    await sched.tick()
    assert log.entries[-2:] == [("leader", "follower RUNNING"), ("follower", "start")]


async def test_cancel_from_body_of_other_run(sched: Scheduler) -> None:
    log = Log()
    victim = ticking(log, "victim")

    async def body(ctx: Context) -> None:
        await ctx.tick()
        ctx.scheduler.cancel(victim)

    sched.schedule(victim)
    sched.schedule(Command(body))
    await sched.tick()
    assert log.of("victim")[-1] == "end INTERRUPTED"


async def test_queued_cancel_calls_no_hooks(sched: Scheduler) -> None:
    log = Log()
    from ivy_async import BlockedBehavior

    sched.schedule(ticking(log, "top", requires=("arm",), priority=5))
    q = sched.schedule(ticking(log, "q", requires=("arm",), blocked=BlockedBehavior.QUEUE))
    q.cancel()
    await sched.settle()
    assert q.state is RunState.CANCELLED
    assert log.of("q") == []
    assert await q.wait() is RunState.CANCELLED


async def test_interrupted_before_start_gets_no_hooks(sched: Scheduler) -> None:
    log = Log()
    a = ticking(log, "a", requires=("arm",))
    run = sched.schedule(a)
    run.cancel()  # before its start segment ever ran
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert log.of("a") == []


async def test_tick_does_not_wait_for_foreign_event(sched: Scheduler) -> None:
    never = anyio.Event()
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.tick()
        log.add("a", "waiting")
        await never.wait()

    run = sched.schedule(Command(body))
    with anyio.fail_after(5):
        await sched.tick()
        await sched.tick()
    assert log.of("a") == ["waiting"]
    assert run.state is RunState.RUNNING


async def test_wait_until_checks_now_then_every_tick(sched: Scheduler) -> None:
    flag = [False]
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.wait_until(lambda: True)
        log.add("a", "immediate")
        await ctx.wait_until(lambda: flag[0])
        log.add("a", "flag")

    sched.schedule(Command(body))
    await sched.settle()
    assert log.of("a") == ["immediate"]
    await sched.tick()
    assert log.of("a") == ["immediate"]
    flag[0] = True
    await sched.tick()
    assert log.of("a") == ["immediate", "flag"]


async def test_run_wait_returns_terminal_state(sched: Scheduler) -> None:
    run = sched.schedule(ticking(Log(), "a", ticks=1))

    async def ticker() -> None:
        while not run.done:
            await sched.tick()

    async with anyio.create_task_group() as tg:
        tg.start_soon(ticker)
        assert await run.wait() is RunState.FINISHED


# -- failures -----------------------------------------------------------------------------------


async def test_failing_body_fails_that_run_only(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    log = Log()
    other = sched.schedule(ticking(log, "other"))

    async def body(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("encoder unplugged")

    bad = sched.schedule(Command(body, name="bad", on_end=lambda c: log.add("bad", c.name)))
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        await sched.tick()
    await sched.tick()
    assert bad.state is RunState.FAILED
    assert isinstance(bad.exception, RuntimeError)
    assert log.of("bad") == ["ERROR"]
    assert other.state is RunState.RUNNING
    assert log.of("other")[-1] == "tick 2"
    assert "encoder unplugged" in caplog.text
    assert "'bad'" in caplog.text
    assert await bad.wait() is RunState.FAILED


async def test_failing_start_fails_built_command(sched: Scheduler) -> None:
    log = Log()

    def start() -> None:
        raise ValueError("no arm")

    cmd = Command.build().set_start(start).set_end(lambda c: log.add("b", c.name))
    run = sched.schedule(cmd)
    await sched.settle()
    assert run.state is RunState.FAILED
    assert log.of("b") == ["ERROR"]


async def test_failing_execute_fails_built_command(sched: Scheduler) -> None:
    log = Log()

    def execute() -> None:
        raise ValueError("motor stall")

    cmd = Command.build().set_execute(execute).set_end(lambda c: log.add("b", c.name))
    run = sched.schedule(cmd)
    await sched.tick()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, ValueError)
    assert log.of("b") == ["ERROR"]


async def test_failing_done_fails_built_command(sched: Scheduler) -> None:
    def done() -> bool:
        raise KeyError("sensor")

    run = sched.schedule(Command.build().set_done(done))
    await sched.tick()
    assert run.state is RunState.FAILED


async def test_failing_end_hook_is_reported_and_ownership_stays_consistent(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    def on_end(condition: EndCondition) -> None:
        raise RuntimeError("hook broke")

    cmd = ticking(Log(), "a", requires=("arm",)).set_end(on_end)
    run = sched.schedule(cmd)
    await sched.settle()
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        run.cancel()
        await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert sched.holder("arm") is None
    assert "hook broke" in caplog.text
    after = sched.schedule(ticking(Log(), "b", requires=("arm",)))
    assert after.state is RunState.RUNNING


async def test_hanging_async_end_hook_is_abandoned(clock: VirtualClock) -> None:
    async def on_end(condition: EndCondition) -> None:
        await anyio.sleep_forever()

    async with Scheduler(period=None, clock=clock, hook_timeout=0.05) as sched:
        run = sched.schedule(ticking(Log(), "a", requires=("arm",)).set_end(on_end))
        await sched.settle()
        new = sched.schedule(ticking(Log(), "b", requires=("arm",)))
        with anyio.fail_after(5):
            await sched.settle()
        assert run.state is RunState.INTERRUPTED
        assert new.state is RunState.RUNNING
        assert sched.holder("arm") is new


async def test_propagate_failures_reraises_from_tick(clock: VirtualClock) -> None:
    async def body(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("boom")

    async with Scheduler(period=None, clock=clock, propagate_failures=True) as sched:
        sched.schedule(Command(body))
        with pytest.raises(RuntimeError, match="^boom$"):
            await sched.tick()


async def test_interrupted_behavior_end_is_default(sched: Scheduler) -> None:
    cmd = ticking(Log(), "a")
    assert cmd.interrupted is InterruptedBehavior.END


# -- regressions: a run's end and the handover -----------------------------------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_run_cancelled_while_its_tick_wake_up_is_pending_runs_no_further_slice(
    sched: Scheduler,
) -> None:
    # The tick releases every strand parked at ctx.tick() before any of them runs; a step
    # program (run inline, first) cancels the victim in that window. The victim used to run one
    # more slice, INTERRUPTED, before its cancellation arrived.
    seen: list[RunState] = []

    async def victim(ctx: Context) -> None:
        while True:
            await ctx.tick()
            seen.append(ctx.run_handle.state)

    victim_cmd = Command(victim, name="victim")
    killer = Command.build().named("killer").set_execute(lambda: sched.cancel(victim_cmd))
    run = sched.schedule(victim_cmd)
    await sched.settle()
    sched.schedule(killer)
    await sched.tick()
    assert await run.wait() is RunState.INTERRUPTED
    assert seen == []


async def test_run_cancelled_while_its_foreign_wake_up_is_pending_runs_no_further_slice(
    sched: Scheduler,
) -> None:
    seen: list[RunState] = []
    event = anyio.Event()

    async def victim(ctx: Context) -> None:
        await event.wait()
        seen.append(ctx.run_handle.state)

    run = sched.schedule(Command(victim, name="victim"))
    await sched.settle()
    event.set()  # the wake-up is on its way...
    run.cancel()  # ...and the run ends before it arrives
    assert await run.wait() is RunState.INTERRUPTED
    assert seen == []


async def test_handover_waits_for_every_unstopped_holder_not_only_the_last_released(
    sched: Scheduler,
) -> None:
    # S is suspended by H; H is cancelled, its async end hook still running, so S is granted
    # back but waits for H. N then overrides S before S resumed. N used to wait only for S (the
    # last run released on "arm") and begin while H's end hook was still running.
    log: list[str] = []
    hook_may_return = anyio.Event()

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def h_end(condition: EndCondition) -> None:
        log.append("H end")
        await hook_may_return.wait()
        log.append("H end returned")

    async def n_body(ctx: Context) -> None:
        log.append("N start")

    s = Command(forever, name="S", requires="arm", interrupted=InterruptedBehavior.SUSPEND)
    h = Command(forever, name="H", requires="arm", priority=1, on_end=h_end)
    n = Command(n_body, name="N", requires="arm")
    s_run = sched.schedule(s)
    await sched.settle()
    sched.schedule(h)
    await sched.settle()
    sched.cancel(h)  # S is granted back, waiting for H's end hook
    assert s_run.state is RunState.RUNNING
    sched.schedule(n)  # overrides S before it resumed
    assert s_run.state is RunState.SUSPENDED
    await anyio.wait_all_tasks_blocked()
    assert log == ["H end"]
    hook_may_return.set()
    await sched.settle()
    assert log == ["H end", "H end returned", "N start"]
