"""Hangs and misbehaviour: what the scheduler does when user code does not play along.

Hooks are bounded in time (a hook that hangs is abandoned after ``hook_timeout``, the
failure is reported, and the requirements are released anyway). An overrun tick is
reported with the slices that took longest. Leaving ``async with Scheduler()`` by outside
cancellation still ends everything.

These tests use real time where the behaviour is about real time (the hook bound, the overrun
watchdog), with bounds small enough to keep each test well under a second.
"""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Awaitable, Callable

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    Context,
    EndCondition,
    HookTimeoutError,
    InterruptedBehavior,
    RunState,
    Scheduler,
    parallel,
    sequential,
)
from ivy_async.events import Event, HookFailed, TickOverrun
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

BOUND = 0.05  # the hook bound used here, in real seconds


def hang_on(
    log: Log, name: str, *, on: EndCondition | None = None
) -> Callable[[EndCondition], Awaitable[None]]:
    """An async end hook that logs its call and never returns (for ``on``, or any condition)."""

    async def on_end(condition: EndCondition) -> None:
        log.add(name, f"end {condition.name}")
        if on is None or condition is on:
            await anyio.sleep_forever()

    return on_end


async def forever(ctx: Context) -> None:
    while True:
        await ctx.tick()


# -- hooks that never return ---------------------------------------------------------------------


async def test_async_end_hook_that_never_returns_is_abandoned_and_the_requirement_released(
    clock: VirtualClock,
) -> None:
    log = Log()
    failures: list[Event] = []
    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        sched.events.subscribe(failures.append, HookFailed)
        stuck = Command(forever, name="stuck", requires="arm", on_end=hang_on(log, "stuck"))
        stuck_run = sched.schedule(stuck)
        await sched.settle()
        waiter = ticking(log, "waiter", requires=("arm",)).set_blocked_behavior(
            BlockedBehavior.QUEUE
        )
        sched.cancel(stuck)
        waiter_run = sched.schedule(waiter)
        started = time.perf_counter()
        await sched.settle()
        elapsed = time.perf_counter() - started
        assert stuck_run.state is RunState.INTERRUPTED
        assert waiter_run.state is RunState.RUNNING
        assert log.of("waiter") == ["start"]
        assert sched.holder("arm") is waiter_run
    assert BOUND * 0.8 <= elapsed < BOUND + 1.0
    assert [type(f) for f in failures] == [HookFailed]
    failure = failures[0]
    assert isinstance(failure, HookFailed)
    assert isinstance(failure.exception, HookTimeoutError)
    assert failure.run is stuck_run
    assert "end(INTERRUPTED)" in str(failure.exception)
    assert "'stuck'" in str(failure.exception)


async def test_async_suspension_hook_that_never_returns_is_abandoned_and_the_new_holder_starts(
    clock: VirtualClock,
) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        drive = Command(
            forever,
            name="drive",
            requires="drivetrain",
            interrupted=InterruptedBehavior.SUSPEND,
            on_end=hang_on(log, "drive", on=EndCondition.SUSPENDED),
        )
        drive_run = sched.schedule(drive)
        await sched.settle()
        auto = ticking(log, "auto", requires=("drivetrain",), priority=1, ticks=1)
        auto_run = sched.schedule(auto)
        await sched.settle()  # returns once the hung end(SUSPENDED) was abandoned
        assert drive_run.state is RunState.SUSPENDED
        assert log.of("auto") == ["start"]
        await sched.tick()  # auto finishes; drive resumes
        assert auto_run.state is RunState.FINISHED
        assert drive_run.state is RunState.RUNNING
    assert log.of("drive") == ["end SUSPENDED", "end INTERRUPTED"]


async def test_async_resume_hook_that_never_returns_is_abandoned_and_the_body_continues(
    clock: VirtualClock,
) -> None:
    ticks: list[int] = []

    async def counting(ctx: Context) -> None:
        while True:
            await ctx.tick()
            ticks.append(len(ticks))

    async def resume_forever() -> None:
        await anyio.sleep_forever()

    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        arm = Command(
            counting,
            name="hold arm",
            requires="arm",
            interrupted=InterruptedBehavior.SUSPEND,
            on_resume=resume_forever,
        )
        arm_run = sched.schedule(arm)
        await sched.settle()
        bump = sched.schedule(Command(forever, name="bump", requires="arm", priority=1))
        await sched.settle()
        bump.cancel()
        await sched.settle()  # the hung on_resume is abandoned
        assert arm_run.state is RunState.RUNNING
        await sched.tick()
        await sched.tick()
    assert ticks == [0, 1]


async def test_hung_end_hook_of_a_composition_child_is_abandoned(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        first = Command(forever, name="first", requires="arm", on_end=hang_on(log, "first"))
        second = ticking(log, "second", requires=("arm",))
        group = parallel(sequential(first, second), ticking(log, "side", requires=("claw",)))
        run = sched.schedule(group)
        await sched.settle()
        run.cancel()
        assert await run.wait() is RunState.INTERRUPTED
        assert sched.holder("arm") is None
        again = sched.schedule(ticking(log, "next", requires=("arm", "claw")))
        await sched.settle()
        assert again.state is RunState.RUNNING
    assert log.of("first") == ["end INTERRUPTED"]
    assert log.of("second") == []
    assert log.of("side") == ["start", "end INTERRUPTED"]


async def test_shutdown_abandons_a_hung_end_hook_and_still_completes(clock: VirtualClock) -> None:
    log = Log()
    started = time.perf_counter()
    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        runs = [
            sched.schedule(
                Command(forever, name=f"stuck {i}", requires=f"r{i}", on_end=hang_on(log, "s"))
            )
            for i in range(3)
        ]
        await sched.settle()
    elapsed = time.perf_counter() - started
    assert [r.state for r in runs] == [RunState.INTERRUPTED] * 3
    assert log.of("s") == ["end INTERRUPTED"] * 3
    assert elapsed < 3 * BOUND + 1.0  # each bounded (they hang side by side, not in a line)


async def test_hook_that_hangs_synchronously_blocks_until_it_returns_then_all_is_well(
    clock: VirtualClock,
) -> None:
    # No bound can interrupt a plain function that blocks the loop (Python cannot pre-empt it);
    # what the scheduler promises is that it is none the worse once the hook returns.
    log = Log()

    def blocks(condition: EndCondition) -> None:
        time.sleep(0.02)
        log.add("blocker", f"end {condition.name}")

    async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
        run = sched.schedule(Command(forever, name="blocker", requires="arm", on_end=blocks))
        await sched.settle()
        run.cancel()
        nxt = sched.schedule(ticking(log, "next", requires=("arm",)))
        await sched.settle()
        assert nxt.state is RunState.RUNNING
    assert log.entries[:2] == [("blocker", "end INTERRUPTED"), ("next", "start")]


# -- a body that blocks the loop ------------------------------------------------------------------


async def test_body_blocking_the_loop_is_named_by_the_overrun_watchdog_in_real_time(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def hog(ctx: Context) -> None:
        await ctx.tick()
        time.sleep(0.05)  # synchronous work in a slice: blocks the whole loop
        await ctx.tick()

    with caplog.at_level(logging.WARNING, logger="ivy_async"):
        async with Scheduler(period=0.01) as sched:  # the real clock
            assert sched.period == 0.01
            async with sched.events.stream(TickOverrun) as overruns:
                sched.schedule(Command(forever, name="innocent"))
                sched.schedule(Command(hog, name="vision pipeline"))
                with anyio.fail_after(5):
                    event = await overruns.__anext__()
    assert isinstance(event, TickOverrun)
    assert event.actual >= 0.05 > event.period
    assert event.slowest[0][0] == "vision pipeline"
    assert all(name != "innocent" for name, _ in event.slowest[:1])
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert any("vision pipeline" in message for message in warnings)


async def test_built_command_blocking_the_loop_is_named_by_the_overrun_watchdog() -> None:
    calls = [0]

    def execute() -> None:
        calls[0] += 1
        if calls[0] == 2:
            time.sleep(0.05)

    async with Scheduler(period=0.01) as sched, sched.events.stream(TickOverrun) as overruns:
        sched.schedule(Command.build().named("slow odometry").set_execute(execute))
        with anyio.fail_after(5):
            event = await overruns.__anext__()
    assert isinstance(event, TickOverrun)
    assert event.slowest[0][0] == "slow odometry"


async def test_overrun_does_not_make_the_loop_catch_up_with_back_to_back_ticks() -> None:
    seen: list[float] = []

    async def hog(ctx: Context) -> None:
        await ctx.tick()
        time.sleep(0.06)  # three periods lost
        for _ in range(3):
            await ctx.tick()
            seen.append(time.perf_counter())

    async with Scheduler(period=0.02) as sched:
        run = sched.schedule(Command(hog, name="hog"))
        with anyio.fail_after(5):
            await run.wait()
    gaps = [b - a for a, b in itertools.pairwise(seen)]
    assert all(gap > 0.01 for gap in gaps), gaps  # paced by the period, not bunched


# -- cancellation from outside --------------------------------------------------------------------


async def test_outside_cancellation_ends_running_suspended_and_queued_runs_with_their_hooks(
    clock: VirtualClock,
) -> None:
    log = Log()
    tasks_before = len(anyio.get_running_tasks())
    with anyio.CancelScope() as scope:
        async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
            low = ticking(log, "low", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
            high = ticking(log, "high", requires=("arm",), priority=1)
            queued = ticking(log, "queued", requires=("arm",)).set_blocked_behavior(
                BlockedBehavior.QUEUE
            )
            hanging = Command(forever, name="hanging", requires="claw", on_end=hang_on(log, "h"))
            runs = [sched.schedule(low)]
            await sched.settle()  # low begins, so it is suspended (not just withdrawn) next
            runs += [sched.schedule(c) for c in (high, queued, hanging)]
            await sched.settle()
            assert [r.state for r in runs] == [
                RunState.SUSPENDED,
                RunState.RUNNING,
                RunState.QUEUED,
                RunState.RUNNING,
            ]
            scope.cancel()
            await anyio.sleep_forever()
    assert scope.cancelled_caught
    assert [r.state for r in runs] == [
        RunState.INTERRUPTED,
        RunState.INTERRUPTED,
        RunState.CANCELLED,
        RunState.INTERRUPTED,
    ]
    assert log.of("low") == ["start", "end SUSPENDED", "end INTERRUPTED"]
    assert log.of("high") == ["start", "end INTERRUPTED"]
    assert log.of("queued") == []
    assert log.of("h") == ["end INTERRUPTED"]
    await anyio.lowlevel.checkpoint()
    assert len(anyio.get_running_tasks()) == tasks_before


async def test_outside_cancellation_in_the_middle_of_a_handover_starts_nothing(
    clock: VirtualClock,
) -> None:
    log = Log()
    with anyio.CancelScope() as scope:
        async with Scheduler(period=None, clock=clock, hook_timeout=BOUND) as sched:
            old = Command(forever, name="old", requires="arm", on_end=hang_on(log, "old"))
            sched.schedule(old)
            await sched.settle()
            new = sched.schedule(ticking(log, "new", requires=("arm",), priority=1))
            assert new.state is RunState.RUNNING  # decided; it waits for old's end hook
            scope.cancel()
            await anyio.sleep_forever()
    assert new.state is RunState.INTERRUPTED
    assert log.of("old") == ["end INTERRUPTED"]
    assert log.of("new") == []  # never began, so no hooks either


async def test_body_that_swallows_its_cancellation_once_still_ends_with_one_end(
    sched: Scheduler,
) -> None:
    log = Log()

    async def stubborn(ctx: Context) -> None:
        try:
            await ctx.tick()
        except BaseException:
            log.add("stubborn", "swallowed")
        await ctx.tick()  # the run is over: this checkpoint ends it again

    run = sched.schedule(Command(stubborn, name="stubborn", on_end=lambda c: log.add("s", c.name)))
    await sched.settle()
    run.cancel()
    assert await run.wait() is RunState.INTERRUPTED
    assert log.of("stubborn") == ["swallowed"]
    assert log.of("s") == ["INTERRUPTED"]


# -- the commands2 comparison (benchmarks/faults_vs_commands2.py) keeps its ivy_async side true --


def test_ivy_async_survives_every_fault_of_the_commands2_comparison() -> None:
    from benchmarks.faults_vs_commands2 import ROWS, SCENARIOS, ivy_fault_scenarios

    reports = ivy_fault_scenarios()
    failed = [
        (SCENARIOS[kind], question)
        for kind, report in reports.items()
        for question, answer in ROWS
        if not answer(report)
    ]
    assert failed == []
    group = reports["parallel_child_execute"]
    # The group fails as one: its siblings end with it, unlike commands2's.
    assert not group["sibling_before_executes_next_run"]
    assert not group["sibling_after_executes_next_run"]
