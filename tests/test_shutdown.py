"""Shutdown: leaving ``async with Scheduler()`` ends everything, whatever the way out.

The rules these tests check: docs/reliability.md.
"""

from __future__ import annotations

import anyio
import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    Context,
    InterruptedBehavior,
    RunState,
    Scheduler,
    SchedulerNotRunningError,
)
from ivy_async.testing import VirtualClock

from .helpers import Log, built, ticking

pytestmark = pytest.mark.anyio


def _match(log: Log) -> dict[str, Command]:
    return {
        "running": ticking(log, "running", requires=("drive",)),
        "suspended": ticking(
            log, "suspended", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND
        ),
        "holder": ticking(log, "holder", requires=("arm",), priority=5),
        "queued": ticking(log, "queued", requires=("arm",), blocked=BlockedBehavior.QUEUE),
        "built": built(log, "built", requires=("intake",)),
    }


async def _start(sched: Scheduler, cmds: dict[str, Command]) -> dict[str, object]:
    runs: dict[str, object] = {}
    for name, cmd in cmds.items():
        runs[name] = sched.schedule(cmd)
        await sched.settle()  # each one starts before the next arrives
    await sched.tick()
    return runs


def _check_all_ended(log: Log, runs: dict[str, object]) -> None:
    states = {name: run.state for name, run in runs.items()}  # type: ignore[attr-defined]
    assert states == {
        "running": RunState.INTERRUPTED,
        "suspended": RunState.INTERRUPTED,
        "holder": RunState.INTERRUPTED,
        "queued": RunState.CANCELLED,
        "built": RunState.INTERRUPTED,
    }
    assert log.of("suspended")[-2:] == ["end SUSPENDED", "end INTERRUPTED"]
    assert log.of("queued") == []
    for name in ("running", "holder", "built"):
        assert log.of(name).count("end INTERRUPTED") == 1
    assert log.of("holder").count("start") == 1


async def test_normal_exit_ends_every_run(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock) as sched:
        runs = await _start(sched, _match(log))
    _check_all_ended(log, runs)


async def test_exception_exit_ends_every_run_and_propagates_unwrapped(
    clock: VirtualClock,
) -> None:
    log = Log()
    runs: dict[str, object] = {}
    with pytest.raises(KeyError, match="driver station lost"):
        async with Scheduler(period=None, clock=clock) as sched:
            runs = await _start(sched, _match(log))
            raise KeyError("driver station lost")
    _check_all_ended(log, runs)


async def test_outside_cancellation_ends_every_run(clock: VirtualClock) -> None:
    log = Log()
    runs: dict[str, object] = {}
    with anyio.CancelScope() as scope:
        async with Scheduler(period=None, clock=clock) as sched:
            runs = await _start(sched, _match(log))
            scope.cancel()
            await anyio.sleep_forever()
    assert scope.cancelled_caught
    _check_all_ended(log, runs)


async def test_outside_cancellation_reaching_a_task_first_leaves_the_block_cleanly(
    clock: VirtualClock,
) -> None:
    """Bodies that take the outer cancellation themselves (before the shutdown ends their
    runs: one waits in a foreign await, one's task first runs in the cancelled block) still
    leave the block with that cancellation alone, caught by the scope that made it, not an
    exception group nor a corrupted scope stack (on trio, the runs' tasks live in a nursery of
    the scheduler's own). Each run still gets its one end."""
    log = Log()

    async def foreign(ctx: Context) -> None:
        await anyio.Event().wait()

    with anyio.CancelScope() as scope:
        async with Scheduler(period=None, clock=clock) as sched:
            waiting = sched.schedule(Command(foreign, name="foreign", requires=("intake",)))
            running = sched.schedule(ticking(log, "running", requires=("drive",)))
            await sched.settle()
            await sched.tick()
            late = sched.schedule(ticking(log, "late"))  # its task has not run yet
            scope.cancel()
            await anyio.sleep_forever()
    assert scope.cancelled_caught
    assert [run.state for run in (waiting, running, late)] == [RunState.INTERRUPTED] * 3
    assert log.of("running").count("end INTERRUPTED") == 1
    assert log.of("late").count("end INTERRUPTED") <= 1  # none if it never began


async def test_shutdown_starts_and_resumes_nothing(clock: VirtualClock) -> None:
    log = Log()
    scheduled_in_hook: list[RunState] = []
    other = ticking(log, "other", requires=("arm",))

    def on_end(condition: object) -> None:
        scheduled_in_hook.append(sched.schedule(other).state)

    async with Scheduler(period=None, clock=clock) as sched:
        sched.schedule(ticking(log, "a", requires=("arm",)).set_end(on_end))
        await sched.settle()
    assert scheduled_in_hook == [RunState.REJECTED]
    assert log.of("other") == []


async def test_shutdown_leaves_no_task_behind(clock: VirtualClock) -> None:
    finished: list[str] = []

    async def body(ctx: Context) -> None:
        try:
            await anyio.sleep_forever()
        finally:
            finished.append("stopped")

    async with Scheduler(period=None, clock=clock) as sched:
        for _ in range(5):
            sched.schedule(Command(body))
        await sched.settle()
    assert finished == ["stopped"] * 5


async def test_periodic_scheduler_shuts_down(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=0.02, clock=clock) as sched:
        run = sched.schedule(ticking(log, "a", ticks=3))
        assert await run.wait() is RunState.FINISHED
    assert clock.now() == pytest.approx(0.06)


async def test_using_scheduler_before_start_is_an_error() -> None:
    sched = Scheduler(period=None)
    with pytest.raises(SchedulerNotRunningError, match=r"Scheduler.schedule: .*has not started"):
        sched.schedule(ticking(Log(), "a"))


async def test_using_scheduler_after_stop_is_an_error(clock: VirtualClock) -> None:
    async with Scheduler(period=None, clock=clock) as sched:
        pass
    with pytest.raises(SchedulerNotRunningError, match=r"Scheduler.tick: .*has stopped"):
        await sched.tick()


async def test_scheduler_cannot_be_entered_twice(clock: VirtualClock) -> None:
    sched = Scheduler(period=None, clock=clock)
    async with sched:
        pass
    with pytest.raises(SchedulerNotRunningError, match="entered only once"):
        async with sched:
            pass


# -- regressions: shutdown ends a re-suspended run first -------------------------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_outside_cancellation_does_not_unwind_a_re_suspended_run_before_shutdown_ends_it(
    clock: VirtualClock,
) -> None:
    # A resumes (waiting for its next tick), is suspended again, then the scheduler is cancelled
    # from outside. A's body used to unwind at once, still SUSPENDED, while the run that had
    # taken the arm executed; shutdown must end A (INTERRUPTED) first.
    states: list[RunState] = []

    async def a_body(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
        finally:
            states.append(ctx.run_handle.state)

    async def one_tick(ctx: Context) -> None:
        await ctx.tick()

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    with anyio.CancelScope() as outer:
        async with Scheduler(period=None, clock=clock) as sched:
            sched.schedule(
                Command(a_body, name="A", requires="arm", interrupted=InterruptedBehavior.SUSPEND)
            )
            await sched.settle()
            sched.schedule(Command(one_tick, name="bump", requires="arm", priority=1))
            await sched.settle()
            await sched.tick()  # bump finishes: A resumes, and waits for its next tick
            sched.schedule(Command(forever, name="taker", requires="arm", priority=1))
            outer.cancel()
            await anyio.sleep_forever()
    assert outer.cancelled_caught
    assert states == [RunState.INTERRUPTED]
