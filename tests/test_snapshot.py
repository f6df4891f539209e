"""``sched.snapshot()``: who runs, who waits and for how long, who holds what, how ticks go."""

from __future__ import annotations

import dataclasses
import re

import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    ConflictBehavior,
    Context,
    InterruptedBehavior,
    RunState,
    Scheduler,
)
from ivy_async.events import FrameSnapshot, Snapshot
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND


async def test_snapshot_in_the_middle_of_a_suspension(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()
    sched.schedule(ticking(log, "driver", requires=("drive",), interrupted=SUSPEND))
    await sched.settle()
    clock.advance(1.0)
    align = sched.schedule(ticking(log, "align", requires=("drive",), priority=2))
    await sched.settle()
    clock.advance(0.25)
    await sched.tick()

    snap = sched.snapshot()
    assert snap.time == 1.25
    assert [r.name for r in snap.running] == ["align"]
    assert [r.name for r in snap.suspended] == ["driver"]
    assert snap.queued == ()
    driver = snap.suspended[0]
    assert (driver.state, driver.priority, driver.requires) == (RunState.SUSPENDED, 0, ("drive",))
    assert (driver.since, driver.time_in_state) == (1.0, 0.25)
    running = snap.running[0]
    assert running.run is align
    assert (running.state, running.priority, running.since) == (RunState.RUNNING, 2, 1.0)
    assert "test_snapshot.py" in running.scheduled_at
    (drive,) = snap.requirements
    assert (drive.label, drive.holder, drive.waiters, drive.draining) == (
        "drive",
        "align",
        ("driver",),
        None,
    )
    assert snap.holder("drive") == "align"
    assert snap.run("driver") == driver


async def test_snapshot_in_the_middle_of_a_queue(sched: Scheduler, clock: VirtualClock) -> None:
    log = Log()
    sched.schedule(ticking(log, "lower arm", requires=("arm",), priority=1))
    clock.advance(0.5)
    sched.schedule(
        ticking(
            log, "shoot", requires=("arm", "shooter"), priority=1, conflict=ConflictBehavior.QUEUE
        )
    )
    clock.advance(0.5)
    snap = sched.snapshot()
    assert [r.name for r in snap.running] == ["lower arm"]
    (shoot,) = snap.queued
    assert (shoot.name, shoot.state, shoot.blocked_by) == ("shoot", RunState.QUEUED, "lower arm")
    assert shoot.requires == ("arm", "shooter")
    assert shoot.time_in_state == 0.5
    assert shoot.describe() == "shoot  QUEUED  p1  [arm, shooter]  0.50 s  behind lower arm"
    by_label = {r.label: r for r in snap.requirements}
    assert by_label["arm"].holder == "lower arm"
    assert by_label["arm"].waiters == ("shoot",)
    assert by_label["shooter"].holder is None
    assert by_label["shooter"].waiters == ("shoot",)
    assert snap.holder("shooter") is None
    assert snap.holder("intake") is None
    assert [r.name for r in snap.runs] == ["lower arm", "shoot"]


async def test_waiters_are_listed_in_serving_order(sched: Scheduler) -> None:
    log = Log()
    queue = BlockedBehavior.QUEUE
    sched.schedule(ticking(log, "holder", requires=("arm",), priority=5))
    sched.schedule(ticking(log, "low", requires=("arm",), priority=1, blocked=queue))
    sched.schedule(ticking(log, "urgent", requires=("arm",), priority=3, blocked=queue))
    snap = sched.snapshot()
    assert [r.name for r in snap.queued] == ["urgent", "low"]
    assert snap.requirements[0].waiters == ("urgent", "low")


async def test_inline_children_appear_under_their_run(sched: Scheduler) -> None:
    log = Log()
    inner = ticking(log, "inner", requires=("arm",))

    async def outer(ctx: Context) -> None:
        await ctx.run(inner)

    sched.schedule(Command(outer, name="outer", requires=("arm",)))
    await sched.settle()
    (run,) = sched.snapshot().running
    assert run.children == (FrameSnapshot("inner"),)
    assert "\nouter    running  0     arm       0.00 s  inner\n" in str(sched.snapshot())


async def test_children_of_a_step_program_are_read_from_children() -> None:
    from ivy_async._command import Activation
    from ivy_async._snapshot import _frame

    class Program:
        def children(self) -> list[Activation]:
            child = Activation()
            child.command = Command.build().named("child")
            return [child]

    parent = Activation(program=Program())  # type: ignore[arg-type]
    parent.command = Command.build().named("parent")
    assert _frame(parent, 0) == FrameSnapshot("parent", (FrameSnapshot("child"),))

    class Broken:
        def children(self) -> list[Activation]:
            raise RuntimeError("mid-change")

    nameless = Activation(program=Broken())  # type: ignore[arg-type]
    assert _frame(nameless, 0) == FrameSnapshot("Broken")


async def test_tick_statistics(sched: Scheduler) -> None:
    assert sched.snapshot().ticks.count == 0
    assert sched.snapshot().ticks.mean == 0.0
    for _ in range(3):
        await sched.tick()
    ticks = sched.snapshot().ticks
    assert ticks.count == 3
    assert ticks.period is None
    assert ticks.overruns == 0
    assert 0 <= ticks.last <= ticks.max
    assert 0 < ticks.mean <= ticks.max
    assert ticks == sched.statistics().ticks


async def test_a_snapshot_is_frozen_and_forgets_finished_runs(sched: Scheduler) -> None:
    run = sched.schedule(ticking(Log(), "a", requires=("arm",), ticks=1))
    snap = sched.snapshot()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert [r.name for r in snap.running] == ["a"]  # the old picture does not change
    assert sched.snapshot().running == ()
    assert sched.snapshot().requirements == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        snap.time = 3.0  # type: ignore[misc]
    assert isinstance(snap, Snapshot)


async def test_a_step_program_may_expose_its_children(sched: Scheduler) -> None:
    from ivy_async._command import Activation

    class Program:
        def start(self) -> bool:
            return False

        def step(self) -> bool:
            return False

        def suspend(self) -> None:
            pass

        def resume(self) -> None:
            pass

        def stop(self, condition: object) -> None:
            pass

        def children(self) -> list[Activation]:
            child = Activation()
            child.command = Command.build().named("spin up")
            return [child]

    group = Command._from_program(lambda run: Program(), name="group")
    sched.schedule(group)
    await sched.settle()
    (run,) = sched.snapshot().running
    assert run.children == (FrameSnapshot("spin up"),)


def test_the_composition_programs_have_the_children_protocol() -> None:
    from ivy_async._protocols import HasChildren
    from ivy_async._steps import GroupProgram, SequenceProgram

    programs: tuple[type[HasChildren], ...] = (SequenceProgram, GroupProgram)  # checked by mypy
    assert all(issubclass(program, HasChildren) for program in programs)


async def test_a_snapshot_prints_as_plain_text_tables(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()
    sched.schedule(ticking(log, "hold arm", requires=("arm",), interrupted=SUSPEND))
    await sched.settle()
    clock.advance(1.0)
    sched.schedule(ticking(log, "score", requires=("arm", "claw"), priority=1))
    sched.schedule(ticking(log, "stow", requires=("claw",), blocked=BlockedBehavior.QUEUE))
    await sched.settle()
    clock.advance(0.4)
    await sched.tick()

    text = str(sched.snapshot())
    tables, ticks = text.rsplit("\n\n", 1)
    assert tables == (
        "ivy_async at 1.40 s\n"
        "command   state      prio  requires   for     inside / waiting for\n"
        "score     running    1     arm, claw  0.40 s\n"
        "hold arm  suspended  0     arm        0.40 s\n"
        "stow      queued     0     claw       0.40 s  behind score\n"
        "\n"
        "requirement  holder  waiting\n"
        "arm          score   hold arm\n"
        "claw         score   stow"
    )
    assert re.fullmatch(
        r"ticks 1  last \d+\.\d\d ms  mean \d+\.\d\d ms  max \d+\.\d\d ms  overruns 0", ticks
    )
    assert repr(sched.snapshot()).startswith("Snapshot(time=1.4, running=(RunSnapshot(")


async def test_an_empty_snapshot_says_so(sched: Scheduler) -> None:
    assert str(sched.snapshot()).split("\n\n")[:2] == [
        "ivy_async at 0.00 s\n"
        "command            state  prio  requires  for  inside / waiting for\n"
        "(nothing running)",
        "requirement  holder  waiting",
    ]
