"""Arbitration: the decision table, atomic acquisition, one live run, the waiting line.

The rules these tests check: docs/arbitration.md.
"""

from __future__ import annotations

import pytest

from ivy_async import (
    BlockedBehavior,
    ConflictBehavior,
    InterruptedBehavior,
    RunState,
    Scheduler,
)

from .helpers import Log, built, ticking

pytestmark = pytest.mark.anyio

END, SUSPEND = InterruptedBehavior.END, InterruptedBehavior.SUSPEND


async def test_no_holders_starts_now(sched: Scheduler) -> None:
    log = Log()
    run = sched.schedule(ticking(log, "a", requires=("arm",)))
    assert run.state is RunState.RUNNING
    await sched.settle()
    assert log.of("a") == ["start"]


async def test_blocked_by_higher_priority_cancel_rejects(sched: Scheduler) -> None:
    log = Log()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=2))
    low = sched.schedule(ticking(log, "low", requires=("arm",), priority=1))
    await sched.settle()
    assert low.state is RunState.REJECTED
    assert low.blocked_by is high
    assert log.of("low") == []
    assert high.state is RunState.RUNNING


async def test_blocked_by_higher_priority_queue_waits_then_starts(sched: Scheduler) -> None:
    log = Log()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=2, ticks=1))
    low = sched.schedule(
        ticking(log, "low", requires=("arm",), priority=1, blocked=BlockedBehavior.QUEUE)
    )
    assert low.state is RunState.QUEUED
    await sched.settle()
    assert log.of("low") == []
    await sched.tick()  # high finishes; low starts once high's end hook returned
    assert high.state is RunState.FINISHED
    assert low.state is RunState.RUNNING
    assert log.entries[-2:] == [("high", "end NATURALLY"), ("low", "start")]


@pytest.mark.parametrize(
    ("conflict", "expected"),
    [
        (ConflictBehavior.CANCEL, RunState.REJECTED),
        (ConflictBehavior.QUEUE, RunState.QUEUED),
        (ConflictBehavior.OVERRIDE, RunState.RUNNING),
    ],
)
async def test_equal_priority_uses_conflict_behavior(
    sched: Scheduler, conflict: ConflictBehavior, expected: RunState
) -> None:
    log = Log()
    first = sched.schedule(ticking(log, "first", requires=("arm",)))
    second = sched.schedule(ticking(log, "second", requires=("arm",), conflict=conflict))
    await sched.settle()
    assert second.state is expected
    holder_state = RunState.INTERRUPTED if expected is RunState.RUNNING else RunState.RUNNING
    assert first.state is holder_state


async def test_lower_priority_holders_are_interrupted(sched: Scheduler) -> None:
    log = Log()
    low = sched.schedule(ticking(log, "low", requires=("arm",)))
    await sched.settle()
    high = sched.schedule(
        ticking(log, "high", requires=("arm",), priority=1, conflict=ConflictBehavior.CANCEL)
    )
    await sched.settle()
    assert low.state is RunState.INTERRUPTED
    assert high.state is RunState.RUNNING
    assert log.entries == [("low", "start"), ("low", "end INTERRUPTED"), ("high", "start")]


async def test_suspend_behavior_suspends_then_resumes(sched: Scheduler) -> None:
    log = Log()
    low = sched.schedule(ticking(log, "low", requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1, ticks=1))
    await sched.settle()
    assert low.state is RunState.SUSPENDED
    assert log.entries == [("low", "start"), ("low", "end SUSPENDED"), ("high", "start")]
    await sched.tick()
    assert high.state is RunState.FINISHED
    assert low.state is RunState.RUNNING
    assert log.entries[-1] == ("low", "resume")
    await sched.tick()
    assert log.entries[-1] == ("low", "tick 1")


async def test_any_higher_holder_decides_even_if_others_are_lower(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "arm0", requires=("arm",), priority=0))
    sched.schedule(ticking(log, "wrist5", requires=("wrist",), priority=5))
    both = sched.schedule(ticking(log, "both", requires=("arm", "wrist"), priority=3))
    await sched.settle()
    assert both.state is RunState.REJECTED
    assert sched.holder("arm") is not None
    assert sched.holder("arm").name == "arm0"  # type: ignore[union-attr]


async def test_acquisition_is_all_or_nothing(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "wrist", requires=("wrist",), priority=5))
    queued = sched.schedule(
        ticking(log, "both", requires=("arm", "wrist"), blocked=BlockedBehavior.QUEUE)
    )
    await sched.settle()
    assert queued.state is RunState.QUEUED
    assert sched.holder("arm") is None  # the free one is not taken either


async def test_override_interrupts_every_holder(sched: Scheduler) -> None:
    log = Log()
    a = sched.schedule(ticking(log, "a", requires=("arm",)))
    w = sched.schedule(ticking(log, "w", requires=("wrist",)))
    both = sched.schedule(ticking(log, "both", requires=("arm", "wrist")))
    await sched.settle()
    assert (a.state, w.state, both.state) == (
        RunState.INTERRUPTED,
        RunState.INTERRUPTED,
        RunState.RUNNING,
    )


async def test_second_schedule_of_live_command_returns_same_run(sched: Scheduler) -> None:
    log = Log()
    cmd = ticking(log, "a", requires=("arm",))
    first = sched.schedule(cmd)
    await sched.settle()
    again = sched.schedule(cmd)
    await sched.settle()
    assert again is first
    assert log.of("a") == ["start"]


async def test_rescheduling_after_end_makes_a_new_run(sched: Scheduler) -> None:
    log = Log()
    cmd = ticking(log, "a", ticks=1)
    first = sched.schedule(cmd)
    await sched.tick()
    assert first.state is RunState.FINISHED
    second = sched.schedule(cmd)
    assert second is not first
    await sched.settle()
    assert log.of("a") == ["start", "tick 1", "end NATURALLY", "start"]


async def test_waiters_served_by_priority_then_arrival(sched: Scheduler) -> None:
    log = Log()
    holder = ticking(log, "holder", requires=("arm",), priority=10)
    sched.schedule(holder)
    q = BlockedBehavior.QUEUE
    sched.schedule(ticking(log, "p1-first", requires=("arm",), priority=1, blocked=q, ticks=0))
    sched.schedule(ticking(log, "p3", requires=("arm",), priority=3, blocked=q, ticks=0))
    sched.schedule(ticking(log, "p1-second", requires=("arm",), priority=1, blocked=q, ticks=0))
    await sched.settle()
    sched.cancel(holder)
    for _ in range(3):
        await sched.settle()
    starts = [who for who, what in log.entries if what == "start" and who != "holder"]
    assert starts == ["p3", "p1-first", "p1-second"]


async def test_suspended_and_queued_share_one_line(sched: Scheduler) -> None:
    log = Log()
    suspended = sched.schedule(
        ticking(log, "suspended", requires=("arm",), priority=2, interrupted=SUSPEND)
    )
    await sched.settle()
    top = ticking(log, "top", requires=("arm",), priority=9)
    sched.schedule(top)
    queued = sched.schedule(
        ticking(log, "queued", requires=("arm",), priority=1, blocked=BlockedBehavior.QUEUE)
    )
    await sched.settle()
    sched.cancel(top)
    await sched.settle()
    # The suspended run (priority 2) goes before the queued one (priority 1), unlike Ivy.
    assert suspended.state is RunState.RUNNING
    assert queued.state is RunState.QUEUED


async def test_lower_waiter_may_go_when_higher_is_blocked_elsewhere(sched: Scheduler) -> None:
    log = Log()
    q = BlockedBehavior.QUEUE
    arm_holder = ticking(log, "arm holder", requires=("arm",), priority=9)
    sched.schedule(arm_holder)
    sched.schedule(ticking(log, "wrist holder", requires=("wrist",), priority=9))
    high = sched.schedule(ticking(log, "high", requires=("arm", "wrist"), priority=5, blocked=q))
    low = sched.schedule(ticking(log, "low", requires=("arm",), priority=1, blocked=q))
    await sched.settle()
    sched.cancel(arm_holder)
    await sched.settle()
    assert high.state is RunState.QUEUED
    assert low.state is RunState.RUNNING


async def test_waiting_run_never_preempts(sched: Scheduler) -> None:
    log = Log()
    q = BlockedBehavior.QUEUE
    holder = ticking(log, "holder", requires=("arm",), priority=5)
    sched.schedule(holder)
    waiter = sched.schedule(
        ticking(log, "waiter", requires=("arm", "wrist"), priority=4, blocked=q)
    )
    wrist = sched.schedule(ticking(log, "wrist", requires=("wrist",), priority=0))
    await sched.settle()
    sched.cancel(holder)
    await sched.settle()
    assert wrist.state is RunState.RUNNING
    assert waiter.state is RunState.QUEUED


async def test_release_is_owner_checked(sched: Scheduler) -> None:
    log = Log()
    old = ticking(log, "old", requires=("arm",))
    old_run = sched.schedule(old)
    await sched.settle()
    new_run = sched.schedule(ticking(log, "new", requires=("arm",)))
    await sched.settle()
    sched.cancel(old_run)  # already ended: must not release the new holder's arm
    await sched.settle()
    assert sched.holder("arm") is new_run


async def test_built_commands_arbitrate_like_coroutines(sched: Scheduler) -> None:
    log = Log()
    low = sched.schedule(built(log, "low", requires=("arm",), interrupted=SUSPEND))
    await sched.tick()
    high = sched.schedule(built(log, "high", requires=("arm",), priority=1, done_after=1))
    await sched.settle()
    assert low.state is RunState.SUSPENDED
    await sched.tick()
    assert high.state is RunState.FINISHED
    assert low.state is RunState.RUNNING
    await sched.tick()
    assert log.of("low") == ["start", "execute 1", "end SUSPENDED", "resume", "execute 2"]
    assert log.of("high") == ["start", "execute 1", "end NATURALLY"]


async def test_no_requirement_commands_never_conflict(sched: Scheduler) -> None:
    log = Log()
    runs = [sched.schedule(ticking(log, f"c{i}", priority=i)) for i in range(3)]
    await sched.settle()
    assert all(r.state is RunState.RUNNING for r in runs)


async def test_cancel_all_starts_no_waiter(sched: Scheduler) -> None:
    log = Log()
    q = BlockedBehavior.QUEUE
    sched.schedule(ticking(log, "holder", requires=("arm",), priority=5))
    queued = sched.schedule(ticking(log, "queued", requires=("arm",), blocked=q))
    suspended = sched.schedule(ticking(log, "susp", requires=("wrist",), interrupted=SUSPEND))
    await sched.settle()
    sched.schedule(ticking(log, "wrist top", requires=("wrist",), priority=3))
    await sched.settle()
    sched.cancel_all()
    await sched.settle()
    assert queued.state is RunState.CANCELLED
    assert suspended.state is RunState.INTERRUPTED
    assert log.of("queued") == []
    assert log.of("susp") == ["start", "end SUSPENDED", "end INTERRUPTED"]
    assert sched.holder("arm") is None
    assert sched.holder("wrist") is None
