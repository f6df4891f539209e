"""Suspension (docs/checkpoints.md): a suspended run executes no code at all until it resumes."""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    Run,
    RunState,
    Scheduler,
    sequential,
)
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


# -- regressions: async suspension and resume hooks ------------------------------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_terminal_end_hook_waits_for_the_async_suspension_hook_still_running(
    sched: Scheduler,
) -> None:
    # A is suspended; its async end(SUSPENDED) is still running when A is cancelled. Its
    # end(INTERRUPTED) (motors off) used to run at once, alongside end(SUSPENDED).
    log: list[str] = []
    suspension_may_return = anyio.Event()

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def a_end(condition: EndCondition) -> None:
        log.append(f"{condition.name} called")
        if condition is EndCondition.SUSPENDED:
            await suspension_may_return.wait()
        log.append(f"{condition.name} returned")

    a = Command(
        forever, name="A", requires="arm", interrupted=InterruptedBehavior.SUSPEND, on_end=a_end
    )
    b = Command(forever, name="B", requires="arm", priority=1)
    a_run = sched.schedule(a)
    await sched.settle()
    sched.schedule(b)
    await anyio.wait_all_tasks_blocked()
    sched.cancel(a)
    await anyio.wait_all_tasks_blocked()
    assert log == ["SUSPENDED called"]
    suspension_may_return.set()
    assert await a_run.wait() is RunState.INTERRUPTED
    assert log == [
        "SUSPENDED called",
        "SUSPENDED returned",
        "INTERRUPTED called",
        "INTERRUPTED returned",
    ]


async def test_new_holder_waits_for_the_async_resume_hook_of_the_run_it_suspends(
    sched: Scheduler,
) -> None:
    # A resumes, and its async on_resume (re-homing the arm, say) is still running when C
    # suspends it again. C used to begin as soon as A's end(SUSPENDED) returned, while A's
    # on_resume was still driving the arm.
    log: list[str] = []
    resume_may_return = anyio.Event()

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def a_resume() -> None:
        log.append("A resume called")
        await resume_may_return.wait()
        log.append("A resume returned")

    async def c_body(ctx: Context) -> None:
        log.append("C start")

    a = Command(
        forever,
        name="A",
        requires="arm",
        interrupted=InterruptedBehavior.SUSPEND,
        on_end=lambda condition: log.append(f"A end {condition.name}"),
        on_resume=a_resume,
    )
    b = Command(forever, name="B", requires="arm", priority=1)
    c = Command(c_body, name="C", requires="arm", priority=1)
    sched.schedule(a)
    await sched.settle()
    sched.schedule(b)
    await sched.settle()
    sched.cancel(b)  # A resumes: on_resume starts and waits
    await anyio.wait_all_tasks_blocked()
    sched.schedule(c)  # suspends A again while its on_resume still runs
    await anyio.wait_all_tasks_blocked()
    assert "C start" not in log
    resume_may_return.set()
    await sched.settle()
    assert log == [
        "A end SUSPENDED",
        "A resume called",
        "A resume returned",
        "A end SUSPENDED",
        "C start",
        "A resume called",  # C finished in its start segment: A resumes again
        "A resume returned",
    ]


async def test_finally_of_a_suspended_run_waits_for_its_async_suspension_hook(
    sched: Scheduler,
) -> None:
    # A is suspended; its async end(SUSPENDED) is still running when A is cancelled. A's body
    # used to unwind (its finally blocks ran) alongside that hook.
    log: list[str] = []
    suspension_may_return = anyio.Event()

    async def a_body(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
        finally:
            log.append("A finally")

    async def a_end(condition: EndCondition) -> None:
        log.append(f"{condition.name} called")
        if condition is EndCondition.SUSPENDED:
            await suspension_may_return.wait()
        log.append(f"{condition.name} returned")

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    a = Command(
        a_body, name="A", requires="arm", interrupted=InterruptedBehavior.SUSPEND, on_end=a_end
    )
    sched.schedule(a)
    await sched.settle()
    sched.schedule(Command(forever, name="B", requires="arm", priority=1))
    await anyio.wait_all_tasks_blocked()
    sched.cancel(a)
    await anyio.wait_all_tasks_blocked()
    assert log == ["SUSPENDED called"]
    suspension_may_return.set()
    await sched.settle()
    assert log == [
        "SUSPENDED called",
        "SUSPENDED returned",
        "A finally",
        "INTERRUPTED called",
        "INTERRUPTED returned",
    ]


async def test_async_resume_hook_of_a_run_ended_before_it_began_runs_no_code(
    sched: Scheduler,
) -> None:
    # A's resume hook returns a coroutine after deciding (in its plain part) to cancel A: the
    # coroutine's code used to run anyway, on an ended run, before A's end(INTERRUPTED).
    log: list[str] = []
    box: dict[str, Command] = {}

    async def resumed_part() -> None:
        log.append("resume code ran")

    def on_resume() -> Awaitable[None]:
        sched.cancel(box["a"])
        return resumed_part()

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    box["a"] = Command(
        forever,
        name="A",
        requires="arm",
        interrupted=InterruptedBehavior.SUSPEND,
        on_end=lambda condition: log.append(f"end {condition.name}"),
        on_resume=on_resume,
    )
    a_run = sched.schedule(box["a"])
    await sched.settle()
    b_run = sched.schedule(Command(forever, name="B", requires="arm", priority=1))
    await sched.settle()
    b_run.cancel()
    assert await a_run.wait() is RunState.INTERRUPTED
    assert log == ["end SUSPENDED", "end INTERRUPTED"]


# -- regressions: a child's async end hook held with its suspended run -----------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


def _sequence_with_a_waiting_end_hook(release: anyio.Event, log: list[str]) -> Command:
    """A suspendable sequence on the arm: its first child ends at once and its async end hook
    waits for ``release``; the second child logs its start, then ticks."""

    async def first_end(condition: EndCondition) -> None:
        log.append("hook begins")
        await release.wait()
        log.append("hook ends")

    async def quick(ctx: Context) -> None:
        pass

    async def second(ctx: Context) -> None:
        log.append("second starts")
        while True:
            await ctx.tick()

    return (
        sequential(Command(quick, name="first").set_end(first_end), Command(second, name="second"))
        .requiring("arm")
        .named("parent")
        .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
    )


def _bumper() -> Command:
    return ticking(Log(), "bumper", requires=("arm",), priority=1)


async def test_settle_returns_while_a_suspended_run_holds_its_childs_async_end_hook(
    sched: Scheduler,
) -> None:
    # A child's async end hook, awaited inside its sequence's body, counted as owed work. The
    # sequence was suspended while the hook ran; the driver held the hook with the body, but the
    # count stayed, so settle() and every tick waited for a run that could not go on: the
    # scheduler hung.
    release = anyio.Event()
    log: list[str] = []
    run = sched.schedule(_sequence_with_a_waiting_end_hook(release, log))
    await anyio.wait_all_tasks_blocked()
    assert log == ["hook begins"]
    bumper = sched.schedule(_bumper())
    with anyio.fail_after(5):  # a bound, not a synchronisation: settle() used to never return
        await sched.settle()
        await sched.tick()
    assert run.state is RunState.SUSPENDED
    assert bumper.state is RunState.RUNNING
    release.set()
    await anyio.wait_all_tasks_blocked()
    assert log == ["hook begins"]  # the hook is held with its run's body
    bumper.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.RUNNING
    assert log == ["hook begins", "hook ends", "second starts"]


async def test_a_childs_async_end_hook_still_waiting_when_its_parent_resumes_is_owed_again(
    sched: Scheduler,
) -> None:
    # The companion of the test above: the parent resumes before the hook's await completes, so
    # the driver never held it. From the resumption the hook is owed work again: settle() waits
    # for it and for the hand-off to the next child.
    release = anyio.Event()
    log: list[str] = []
    run = sched.schedule(_sequence_with_a_waiting_end_hook(release, log))
    await anyio.wait_all_tasks_blocked()
    bumper = sched.schedule(_bumper())
    with anyio.fail_after(5):
        await sched.settle()
    bumper.cancel()
    await anyio.wait_all_tasks_blocked()
    assert run.state is RunState.RUNNING
    assert log == ["hook begins"]
    release.set()
    await sched.settle()
    assert log == ["hook begins", "hook ends", "second starts"]


# -- regressions: a result held through a suspension is delivered at the first tick after ----------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


def _held(run: Run) -> bool:
    """The run's foreign await has completed and its driver holds the result for it."""
    return any(strand.resume_event is not None for strand in run._rec.strands)


async def _until_held(run: Run) -> None:
    with anyio.fail_after(5):  # a bound: the foreign await ends on its own, in real time
        while not _held(run):
            await anyio.lowlevel.checkpoint()


def _suspendable(body: Callable[[Context], Coroutine[Any, Any, None]]) -> Command:
    return Command(body, name="worker", requires="arm", interrupted=InterruptedBehavior.SUSPEND)


async def _suspend_hold_and_resume(
    sched: Scheduler, worker: Run, arrive: Callable[[], object]
) -> None:
    """Suspend ``worker`` (parked in a foreign await), let ``arrive`` complete that await while
    it is suspended, tick twice, and resume it with the resuming call's ``settle()``."""
    # Parked in it, not on the way: a foreign await may pass a checkpoint of its own first
    # (anyio's receive() does), which settle() does not wait for.
    await anyio.wait_all_tasks_blocked()
    bumper = sched.schedule(_bumper())
    await sched.settle()
    assert worker.state is RunState.SUSPENDED
    arrive()
    await _until_held(worker)
    await sched.tick()
    await sched.tick()
    bumper.cancel()
    await sched.settle()
    assert worker.state is RunState.RUNNING


async def test_a_foreign_sleep_that_ends_during_a_suspension_continues_at_the_tick_after(
    sched: Scheduler,
) -> None:
    # trio's sleep ends by its cancel scope's deadline, and the scope stays cancelled. The
    # driver waited for the tick after the resumption unshielded, inside that scope, so it took
    # the cancellation at once and the body went on during the resuming call's settle(), before
    # any tick: about one run in three on trio, depending on which task trio ran first. On
    # asyncio a deadline of the body's own (below) did the same every time.
    log: list[str] = []

    async def worker(ctx: Context) -> None:
        await ctx.tick()
        await anyio.sleep(0.01)  # the foreign await of the scenario: it ends in real time
        log.append("after the sleep")
        while True:
            await ctx.tick()

    for attempt in range(50):
        log.clear()

        run = sched.schedule(_suspendable(worker))
        await sched.settle()
        await sched.tick()
        await _suspend_hold_and_resume(sched, run, lambda: None)
        assert log == [], f"attempt {attempt}: continued before the tick"
        await sched.tick()
        assert log == ["after the sleep"], f"attempt {attempt}"
        run.cancel()
        await sched.settle()


async def test_a_deadline_of_the_body_that_passes_during_a_suspension_is_met_at_the_tick_after(
    sched: Scheduler,
) -> None:
    # The cause above, without the clock: the body's own scope is cancelled while it is
    # suspended inside it.
    log: list[str] = []
    scopes: list[anyio.CancelScope] = []

    async def worker(ctx: Context) -> None:
        with anyio.CancelScope() as scope:
            scopes.append(scope)
            await anyio.sleep_forever()
        log.append(f"cancelled caught: {scope.cancelled_caught}")
        while True:
            await ctx.tick()

    run = sched.schedule(_suspendable(worker))
    await sched.settle()
    await _suspend_hold_and_resume(sched, run, lambda: scopes[0].cancel())
    assert log == []
    await sched.tick()
    assert log == ["cancelled caught: True"]


async def test_a_value_held_through_a_suspension_is_not_dropped_for_a_cancellation_meanwhile(
    sched: Scheduler,
) -> None:
    # A message arrives for the suspended body, then its scope is cancelled. The resumption used
    # to drop the held message for the cancellation: the item was gone from the stream and the
    # body never saw it. The message comes first, at the tick; the cancellation at the body's
    # next await.
    send, receive = anyio.create_memory_object_stream[str](1)
    log: list[str] = []
    scopes: list[anyio.CancelScope] = []

    async def worker(ctx: Context) -> None:
        with anyio.CancelScope() as scope:
            scopes.append(scope)
            log.append(await receive.receive())
            await ctx.tick()
            log.append("not reached: the scope is cancelled")
        log.append(f"cancelled caught: {scope.cancelled_caught}")
        while True:
            await ctx.tick()

    def arrive() -> None:
        send.send_nowait("message")
        scopes[0].cancel()

    with send, receive:
        run = sched.schedule(_suspendable(worker))
        await sched.settle()
        await _suspend_hold_and_resume(sched, run, arrive)
        assert log == []
        await sched.tick()
        assert log[:1] == ["message"]
        await anyio.wait_all_tasks_blocked()  # the cancellation, met at the body's next await
        assert log == ["message", "cancelled caught: True"]


async def test_a_run_cancelled_between_its_resumption_and_the_next_tick_ends_at_once(
    sched: Scheduler,
) -> None:
    # Waiting for the tick after a resumption is shielded from the body's scopes; the run's end
    # must still reach it, or settle() would wait for a tick that a manual host never gives.
    log = Log()
    ends: list[EndCondition] = []

    async def worker(ctx: Context) -> None:
        try:
            with anyio.CancelScope() as scope:
                scopes.append(scope)
                await anyio.sleep_forever()
            log.add("worker", "went on")
        finally:
            log.add("worker", "unwound")

    scopes: list[anyio.CancelScope] = []
    run = sched.schedule(_suspendable(worker).set_end(ends.append))
    await sched.settle()
    await _suspend_hold_and_resume(sched, run, lambda: scopes[0].cancel())
    run.cancel()
    with anyio.fail_after(5):
        await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert log.of("worker") == ["unwound"]
    assert ends == [EndCondition.SUSPENDED, EndCondition.INTERRUPTED]


async def test_a_run_suspended_again_before_the_tick_after_its_resumption_holds_on(
    sched: Scheduler,
) -> None:
    # Suspended again while it waits for that tick, then resumed before a tick (the resumption
    # wakes the wait, which parks again) and once more after one: each time the held result
    # goes to the body at the next tick only.
    log: list[str] = []
    scopes: list[anyio.CancelScope] = []

    async def worker(ctx: Context) -> None:
        with anyio.CancelScope() as scope:
            scopes.append(scope)
            await anyio.sleep_forever()
        log.append("went on")
        while True:
            await ctx.tick()

    run = sched.schedule(_suspendable(worker))
    await sched.settle()
    await _suspend_hold_and_resume(sched, run, lambda: scopes[0].cancel())
    for tick_while_suspended in (False, True):
        bumper = sched.schedule(_bumper())
        await sched.settle()
        assert run.state is RunState.SUSPENDED
        if tick_while_suspended:
            await sched.tick()
        bumper.cancel()
        await sched.settle()
        assert run.state is RunState.RUNNING
        assert log == []
    await sched.tick()
    assert log == ["went on"]
