"""Regression tests: one per bug the reliability suites found, named for the bug.

Each test is the smallest deterministic reproduction of what the stateful suite
(tests/test_stateful.py) or the soak (benchmarks/soak.py) first caught.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Awaitable, Callable, Coroutine
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    CompositionError,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    Run,
    RunState,
    Scheduler,
    lazy,
    parallel,
    sequential,
)
from ivy_async.events import Tick
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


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


async def test_tick_waits_for_a_childs_async_end_hook_and_the_hand_off_after_it(
    sched: Scheduler,
) -> None:
    # sequential(a, b): a ends at the first tick and its async end hook awaits. The tick used
    # to return while that hook was still running (it looked like a foreign await of the
    # composition's body), so b did not start in the tick in which a ended.
    log: list[str] = []

    async def a_body(ctx: Context) -> None:
        await ctx.tick()

    async def a_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        log.append("a end returned")

    async def b_body(ctx: Context) -> None:
        log.append("b start")
        await ctx.tick()

    a = Command(a_body, name="a", on_end=a_end)
    b = Command(b_body, name="b")
    sched.schedule(sequential(a, b))
    await sched.settle()
    await sched.tick()
    assert log == ["a end returned", "b start"]


async def test_ctx_run_starts_no_child_after_its_run_was_ended_in_the_same_slice(
    sched: Scheduler,
) -> None:
    log: list[str] = []

    async def child_body(ctx: Context) -> None:
        log.append("child start")

    child = Command(child_body, name="child")

    async def parent_body(ctx: Context) -> None:
        ctx.run_handle.cancel()  # ended in this slice...
        await ctx.run(child)  # ...so the child must not start

    run = sched.schedule(Command(parent_body, name="parent"))
    assert await run.wait() is RunState.INTERRUPTED
    assert log == []


async def test_ctx_run_starts_no_child_while_its_run_is_suspended(sched: Scheduler) -> None:
    log: list[str] = []

    async def child_body(ctx: Context) -> None:
        log.append(f"child start, parent {ctx.run_handle.state.name}")

    async def taker_body(ctx: Context) -> None:
        log.append("taker start")

    child = Command(child_body, name="child", requires="arm")
    taker = Command(taker_body, name="taker", requires="arm", priority=1)

    async def parent_body(ctx: Context) -> None:
        ctx.scheduler.schedule(taker)  # suspends this run, in this slice
        await ctx.run(child)

    parent = Command(
        parent_body, name="parent", requires="arm", interrupted=InterruptedBehavior.SUSPEND
    )
    run = sched.schedule(parent)
    await sched.settle()
    assert log == ["taker start"]  # taker finished at once; parent resumes at the next tick
    await sched.tick()
    assert log == ["taker start", "child start, parent RUNNING"]
    assert await run.wait() is RunState.FINISHED


async def test_child_failure_is_reported_when_its_group_is_cancelled_before_deciding(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    # A child of a parallel fails; its end hook cancels the group before the group decides.
    # The group ends INTERRUPTED (the cancel came first), and the child's exception used to
    # vanish: not raised, not reported.
    holder: dict[str, Command] = {}

    def boom() -> None:
        raise RuntimeError("intake jammed")

    async def quick(ctx: Context) -> None:
        return None

    faulty = (
        Command.build()
        .named("faulty")
        .set_start(boom)
        .set_end(lambda condition: sched.cancel(holder["group"]))
    )
    group = holder["group"] = parallel(Command(quick, name="quick"), faulty)
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        run = sched.schedule(group)
        assert await run.wait() is RunState.INTERRUPTED
    assert any("intake jammed" in record.getMessage() for record in caplog.records)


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


async def test_lazy_that_returns_itself_fails_with_a_composition_error_not_a_recursion_error(
    sched: Scheduler,
) -> None:
    # The run used to fail with a RecursionError raised deep in the stack (again while it was
    # being handled). ctx.run now stops at a nesting depth no real routine reaches.
    box: dict[str, Command] = {}
    box["self"] = lazy(lambda: box["self"], requires="arm")
    run = sched.schedule(box["self"])
    assert await run.wait() is RunState.FAILED
    assert isinstance(run.exception, CompositionError)


async def test_a_wide_parallel_is_not_mistaken_for_deep_nesting(sched: Scheduler) -> None:
    async def child(ctx: Context) -> None:
        await ctx.run(Command(quick, name="leaf"))
        await ctx.tick()

    async def quick(ctx: Context) -> None:
        return None

    run = sched.schedule(parallel(*(Command(child, name=f"c{i}") for i in range(100))))
    await sched.settle()
    await sched.tick()
    assert await run.wait() is RunState.FINISHED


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


async def test_children_of_an_ended_group_run_no_slice_before_its_root_ends_them(
    clock: VirtualClock, anyio_backend: str
) -> None:
    # A suspended parallel of coroutine children is cancelled: the end wakes every held strand.
    # A child whose task ran before the group's root (trio picks the order at random) used to
    # run one more slice, INTERRUPTED. Repeated so that trio tries both orders.
    seen: list[str] = []

    def child(name: str, requirement: str) -> Command:
        async def body(ctx: Context) -> None:
            while True:
                await ctx.tick()
                seen.append(f"{name} {ctx.run_handle.state.name}")

        return Command(body, name=name, requires=requirement)

    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    for _ in range(12):
        async with Scheduler(period=None, clock=clock) as sched:
            group = parallel(child("a", "arm"), child("b", "claw"))
            run = sched.schedule(group.set_interrupted_behavior(InterruptedBehavior.SUSPEND))
            await sched.settle()
            await sched.tick()
            sched.schedule(Command(hold, name="bump", requires="arm", priority=1))
            await sched.settle()
            await sched.tick()  # the children are woken, and held
            seen.clear()
            run.cancel()
            assert await run.wait() is RunState.INTERRUPTED
        assert seen == []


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


@pytest.mark.parametrize("hooks", ["plain", "async"])
async def test_a_group_cancelled_by_its_childs_suspension_hook_gets_no_end_suspended_after_it(
    sched: Scheduler, hooks: str
) -> None:
    # Suspending a sequence calls its child's end(SUSPENDED), then its own. The child's hook
    # cancelled the sequence; the sequence's end(SUSPENDED) used to be called (or, async, awaited)
    # all the same, after the run had ended, and then its terminal end.
    log: list[tuple[str, EndCondition]] = []

    async def quick(ctx: Context) -> None:
        pass

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    def child_end(condition: EndCondition) -> None:
        log.append(("child", condition))
        if condition is EndCondition.SUSPENDED:
            sched.cancel(group)

    def group_end(condition: EndCondition) -> None:
        log.append(("group", condition))

    async def async_child_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        child_end(condition)

    async def async_group_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        group_end(condition)

    plain = hooks == "plain"
    group = (
        sequential(
            Command(quick, name="quick", requires="arm"),
            Command(forever, name="forever").set_end(child_end if plain else async_child_end),
        )
        .named("group")
        .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
        .set_end(group_end if plain else async_group_end)
    )
    run = sched.schedule(group)
    await sched.settle()
    taker = Command(forever, name="taker", requires="arm")
    sched.schedule(taker.set_conflict_behavior(ConflictBehavior.OVERRIDE))
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert log == [
        ("child", EndCondition.SUSPENDED),
        ("child", EndCondition.INTERRUPTED),
        ("group", EndCondition.INTERRUPTED),
    ]


async def test_step_sequence_starts_no_next_child_after_a_childs_end_hook_cancelled_it(
    sched: Scheduler,
) -> None:
    # A sequence of built commands runs inline in the tick. The first child finished and its end
    # hook cancelled the sequence; the sequence used to start the second child all the same,
    # after the run had ended.
    calls: list[str] = []

    def first_end(condition: EndCondition) -> None:
        calls.append(f"first end({condition.name})")
        sched.cancel(seq)

    first = (
        Command.build()
        .named("first")
        .set_execute(lambda: calls.append("first execute"))
        .set_done(lambda: True)
        .set_end(first_end)
    )
    second = (
        Command.build()
        .named("second")
        .set_start(lambda: calls.append("second start"))
        .set_execute(lambda: calls.append("second execute"))
    )
    seq = sequential(first, second).named("seq")
    run = sched.schedule(seq)
    await sched.settle()
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert calls == ["first execute", "first end(NATURALLY)"]


async def test_step_group_steps_no_other_child_after_a_childs_end_hook_cancelled_it(
    sched: Scheduler,
) -> None:
    # A parallel of built commands steps its children in order within the tick. The first child
    # finished and its end hook cancelled the group; the second child used to be stepped once
    # more in the same step, after the run had ended.
    calls: list[str] = []
    finish = [False]

    def first_end(condition: EndCondition) -> None:
        calls.append(f"first end({condition.name})")
        if condition is EndCondition.NATURALLY:
            sched.cancel(group)

    first = (
        Command.build()
        .named("first")
        .set_execute(lambda: calls.append("first execute"))
        .set_done(lambda: finish[0])
        .set_end(first_end)
    )
    second = (
        Command.build()
        .named("second")
        .set_execute(lambda: calls.append("second execute"))
        .set_end(lambda condition: calls.append(f"second end({condition.name})"))
    )
    group = parallel(first, second).named("group")
    run = sched.schedule(group)
    await sched.settle()
    await sched.tick()
    calls.clear()
    finish[0] = True
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert calls == ["first execute", "first end(NATURALLY)", "second end(INTERRUPTED)"]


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


async def test_time_sleep_in_a_start_segment_between_periodic_ticks_is_reported_while_it_sleeps(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # A start segment scheduled between two ticks of a 20 ms loop slept 0.1 s: the loop missed
    # five ticks and nothing said so (the overrun report only covers a tick's own slices).
    # Now the stall watchdog names it, while it sleeps, at two periods.
    def stall_reports() -> list[str]:
        return [r.getMessage() for r in caplog.records if r.getMessage().startswith("stall:")]

    seen_during: list[str] = []

    async def read_camera(ctx: Context) -> None:
        time.sleep(0.1)
        deadline = time.perf_counter() + 1.0
        while not stall_reports() and time.perf_counter() < deadline:
            time.sleep(0.01)  # a loaded machine may take longer: still the same stall
        seen_during.extend(stall_reports())

    caplog.set_level(logging.WARNING, logger="ivy_async")
    async with Scheduler(period=0.02) as sched:
        with anyio.fail_after(3):
            async with sched.events.stream(Tick) as ticks:
                await ticks.__anext__()  # a tick is over: the next one is 20 ms away
            await sched.schedule(Command(read_camera, name="read camera")).wait()
    [report] = seen_during
    assert "command 'read camera' (body) has held the event loop for " in report
    assert "(threshold 40 ms)" in report
    assert "in read_camera()" in report


# -- a result held through a suspension is delivered at the first tick after the resumption ------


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
