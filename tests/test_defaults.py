"""Default commands (step 2 of the tick): idle → scheduled, taken → ended or suspended, back.

The rules these tests check: docs/bindings.md.
"""

from __future__ import annotations

import pytest

from ivy_async import (
    BlockedBehavior,
    CommandTypeError,
    InterruptedBehavior,
    RequirementError,
    RunState,
    Scheduler,
)

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

END, SUSPEND = InterruptedBehavior.END, InterruptedBehavior.SUSPEND


async def test_an_idle_requirement_gets_its_default_at_the_next_tick(sched: Scheduler) -> None:
    log = Log()
    drive = ticking(log, "drive", requires=("drivetrain",))
    sched.set_default("drivetrain", drive)
    assert not sched.is_scheduled(drive)  # nothing happens between ticks
    await sched.tick()
    assert sched.holder("drivetrain") is sched.run_of(drive)
    assert log.of("drive") == ["start", "tick 1"]  # first slice in the tick that scheduled it


async def test_a_held_requirement_does_not_get_its_default(sched: Scheduler) -> None:
    log = Log()
    drive = ticking(log, "drive", requires=("drivetrain",))
    auto = sched.schedule(ticking(log, "auto", requires=("drivetrain",)))
    sched.set_default("drivetrain", drive)
    await sched.tick()
    await sched.tick()
    assert log.of("drive") == []
    assert sched.holder("drivetrain") is auto


async def test_a_requirement_a_waiter_wants_does_not_get_its_default(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(ticking(log, "climb", requires=("arm", "hook"), priority=5))
    waiting = sched.schedule(
        ticking(log, "stow", requires=("arm", "hook"), blocked=BlockedBehavior.QUEUE)
    )
    sched.schedule(ticking(log, "hold hook", requires=("hook",), priority=9))  # climb ends
    await sched.settle()
    assert sched.holder("arm") is None
    assert waiting.state is RunState.QUEUED
    sched.set_default("arm", ticking(log, "arm default", requires=("arm",)))
    await sched.tick()
    assert log.of("arm default") == []


async def test_a_default_that_ends_when_taken_is_scheduled_afresh_when_free(
    sched: Scheduler,
) -> None:
    log = Log()
    drive = ticking(log, "drive", requires=("drivetrain",), interrupted=END)
    sched.set_default("drivetrain", drive)
    await sched.tick()
    first = sched.run_of(drive)
    aim = sched.schedule(ticking(log, "aim", requires=("drivetrain",), priority=1, ticks=1))
    await sched.settle()
    assert first is not None
    assert first.state is RunState.INTERRUPTED
    await sched.tick()  # aim finishes in this tick; the default waits for the next one
    assert aim.state is RunState.FINISHED
    assert not sched.is_scheduled(drive)
    await sched.tick()
    second = sched.run_of(drive)
    assert second is not None
    assert second is not first
    assert log.of("drive") == ["start", "tick 1", "end INTERRUPTED", "start", "tick 1"]


async def test_a_default_that_suspends_when_taken_resumes_when_free(sched: Scheduler) -> None:
    log = Log()
    hold = ticking(log, "hold arm", requires=("arm",), interrupted=SUSPEND)
    sched.set_default("arm", hold)
    await sched.tick()
    held = sched.run_of(hold)
    score = sched.schedule(ticking(log, "score", requires=("arm",), priority=1, ticks=1))
    await sched.settle()
    assert held is not None
    assert held.state is RunState.SUSPENDED
    await sched.tick()  # score finishes; the suspended default resumes at once (waiting line)
    assert score.state is RunState.FINISHED
    assert held.state is RunState.RUNNING
    assert sched.run_of(hold) is held
    await sched.tick()
    assert log.of("hold arm") == ["start", "tick 1", "end SUSPENDED", "resume", "tick 2"]


async def test_a_default_blocked_by_a_higher_priority_holder_of_another_requirement_is_rejected(
    sched: Scheduler,
) -> None:
    log = Log()
    sched.schedule(ticking(log, "lift", requires=("elevator",), priority=3))
    both = ticking(log, "stow both", requires=("arm", "elevator"))
    sched.set_default("arm", both)
    await sched.tick()
    assert not sched.is_scheduled(both)
    assert sched.holder("arm") is None


async def test_bindings_go_before_defaults_in_a_tick(sched: Scheduler) -> None:
    log = Log()
    drive = ticking(log, "drive", requires=("drivetrain",))
    aim = ticking(log, "aim", requires=("drivetrain",))
    sched.set_default("drivetrain", drive)
    sched.bind(lambda: True).rise(aim)
    await sched.tick()
    assert sched.holder("drivetrain") is sched.run_of(aim)
    assert log.of("drive") == []


async def test_replacing_a_default_leaves_the_running_old_one_alone(sched: Scheduler) -> None:
    log = Log()
    old = ticking(log, "old", requires=("arm",))
    new = ticking(log, "new", requires=("arm",))
    sched.set_default("arm", old)
    await sched.tick()
    sched.set_default("arm", new)
    await sched.tick()
    assert sched.holder("arm") is sched.run_of(old)
    sched.cancel(old)
    await sched.tick()
    assert sched.holder("arm") is sched.run_of(new)


async def test_clearing_a_default_stops_scheduling_it(sched: Scheduler) -> None:
    log = Log()
    drive = ticking(log, "drive", requires=("drivetrain",))
    sched.set_default("drivetrain", drive)
    await sched.tick()
    sched.set_default("drivetrain", None)
    sched.cancel(drive)
    await sched.tick()
    assert not sched.is_scheduled(drive)
    sched.set_default("drivetrain", None)  # clearing twice is fine


async def test_one_command_may_be_the_default_of_several_requirements(sched: Scheduler) -> None:
    log = Log()
    tank = ticking(log, "tank", requires=("left", "right"))
    sched.set_default("left", tank)
    sched.set_default("right", tank)
    await sched.tick()
    assert sched.holder("left") is sched.holder("right") is sched.run_of(tank)
    assert log.of("tank") == ["start", "tick 1"]


async def test_a_default_must_require_its_requirement(sched: Scheduler) -> None:
    arm_only = ticking(Log(), "raise", requires=("arm",))
    with pytest.raises(
        RequirementError,
        match=r"^Scheduler.set_default\('drivetrain', 'raise'\): 'raise' does not require "
        r"'drivetrain' \(it requires 'arm'\)",
    ):
        sched.set_default("drivetrain", arm_only)
    assert isinstance(RequirementError("x"), ValueError)


async def test_a_default_must_be_a_command_on_a_hashable_requirement(sched: Scheduler) -> None:
    with pytest.raises(CommandTypeError, match=r"^Scheduler.set_default: expected a Command"):
        sched.set_default("arm", "raise")  # type: ignore[arg-type]
    with pytest.raises(RequirementError, match=r"requirement \['arm'\] \(list\) is not hashable"):
        sched.set_default(["arm"], None)  # type: ignore[arg-type]


async def test_the_ivy_idiom_keeps_one_run_for_the_whole_match(sched: Scheduler) -> None:
    """Priority −1 + SUSPEND + QUEUE, scheduled once: the alternative docs/bindings.md compares."""
    log = Log()
    hold = ticking(
        log, "hold", requires=("arm",), priority=-1, interrupted=SUSPEND,
        blocked=BlockedBehavior.QUEUE,
    )  # fmt: skip
    score = ticking(log, "score", requires=("arm",), ticks=1)
    sched.schedule(score)
    run = sched.schedule(hold)
    assert run.state is RunState.QUEUED  # waits behind the higher priority
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.RUNNING
    sched.schedule(score)
    await sched.tick()
    assert run.state is RunState.RUNNING  # back at once, same run
    assert log.of("hold") == ["start", "tick 1", "end SUSPENDED", "resume"]
