"""ivy_async.robotpy's adapters: commands2 commands under ivy_async, and ivy_async under commands2.

``from_commands2`` makes an ordinary built command, so its tests run on a plain ``Scheduler`` on
both backends. ``as_commands2`` lives in commands2's synchronous world: its tests drive commands2's
own ``CommandScheduler`` (the simulated driver station enabled) and a ``SyncScheduler``.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterator
from typing import Any

import anyio
import pytest

pytest.importorskip("commands2")
import commands2
from commands2.button import Trigger
from wpilib.simulation import DriverStationSim

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyTypeError,
    RunState,
    Scheduler,
)
from ivy_async.robotpy import (
    as_commands2,
    from_commands2,
    ignoring_disable,
    runs_when_disabled,
)
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock


@pytest.fixture(autouse=True)
def commands2_world() -> Iterator[None]:
    """A fresh commands2 scheduler singleton and an enabled simulated robot."""
    commands2.CommandScheduler.resetInstance()
    DriverStationSim.setEnabled(True)
    DriverStationSim.notifyNewData()
    yield
    commands2.CommandScheduler.resetInstance()
    DriverStationSim.setEnabled(False)
    DriverStationSim.notifyNewData()


class Arm(commands2.Subsystem):
    pass


class Recorder(commands2.Command):
    """Logs every lifecycle call; finishes after ``finish_after`` executes (never if None)."""

    def __init__(self, *requirements: Any, finish_after: int | None = None) -> None:
        self.log: list[object] = []
        self.executes = 0
        self.finish_after = finish_after
        self.fail_at: int | None = None
        self.addRequirements(*requirements)

    def initialize(self) -> None:
        self.log.append("initialize")

    def execute(self) -> None:
        self.executes += 1
        self.log.append("execute")
        if self.executes == self.fail_at:
            raise RuntimeError("encoder unplugged")

    def isFinished(self) -> bool:
        self.log.append("isFinished")
        return self.finish_after is not None and self.executes >= self.finish_after

    def end(self, interrupted: bool) -> None:
        self.log.append(("end", interrupted))


def holding(requirement: object, *, priority: int = 0, log: list[object] | None = None) -> Command:
    """An ivy command that holds ``requirement`` until cancelled, logging its end."""

    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(
        hold,
        name=f"hold p{priority}",
        requires=(requirement,),
        priority=priority,
        on_end=(lambda condition: log.append(condition)) if log is not None else None,
    )


# -- from_commands2 -------------------------------------------------------------------------------


@pytest.mark.anyio
async def test_a_wrapped_command_runs_its_lifecycle_like_commands2(sched: Scheduler) -> None:
    recorder = Recorder(Arm(), finish_after=2)
    run = sched.schedule(from_commands2(recorder))
    await sched.settle()
    assert recorder.log == ["initialize"]
    await sched.tick()
    assert recorder.log == ["initialize", "execute", "isFinished"]
    await sched.tick()
    assert recorder.log[3:] == ["execute", "isFinished", ("end", False)]
    assert run.state is RunState.FINISHED


def test_requirements_name_and_priority_come_from_the_commands2_command() -> None:
    arm = Arm()
    recorder = Recorder(arm)
    recorder.setName("raise arm")
    wrapped = from_commands2(recorder)
    assert (wrapped.name, wrapped.requires, wrapped.priority) == ("raise arm", {arm}, 0)
    assert from_commands2(recorder, priority=3).priority == 3


def test_kcancelincoming_becomes_priority_one() -> None:
    protected = Recorder(Arm()).withInterruptBehavior(
        commands2.InterruptionBehavior.kCancelIncoming
    )
    assert from_commands2(protected).priority == 1
    assert from_commands2(protected, priority=0).priority == 0


@pytest.mark.anyio
async def test_kcancelincoming_rejects_ordinary_ivy_commands(sched: Scheduler) -> None:
    arm = Arm()
    protected = Recorder(arm).withInterruptBehavior(commands2.InterruptionBehavior.kCancelIncoming)
    running = sched.schedule(from_commands2(protected))
    await sched.settle()
    assert sched.schedule(holding(arm)).state is RunState.REJECTED
    assert running.state is RunState.RUNNING


@pytest.mark.anyio
async def test_a_higher_priority_ivy_command_displaces_a_wrapped_one(sched: Scheduler) -> None:
    arm = Arm()
    recorder = Recorder(arm)
    wrapped = sched.schedule(from_commands2(recorder))
    await sched.tick()
    newcomer = sched.schedule(holding(arm, priority=1))
    await sched.settle()
    assert wrapped.state is RunState.INTERRUPTED
    assert recorder.log[-1] == ("end", True)
    assert sched.holder(arm) is newcomer


@pytest.mark.anyio
async def test_a_wrapped_command_displaces_a_lower_priority_ivy_one(sched: Scheduler) -> None:
    arm = Arm()
    ends: list[object] = []
    held = sched.schedule(holding(arm, log=ends))
    await sched.tick()
    recorder = Recorder(arm)
    wrapped = sched.schedule(from_commands2(recorder, priority=1))
    await sched.settle()
    assert held.state is RunState.INTERRUPTED
    assert ends == [EndCondition.INTERRUPTED]
    assert sched.holder(arm) is wrapped
    assert recorder.log == ["initialize"]


@pytest.mark.anyio
async def test_a_suspended_wrapped_command_is_called_not_at_all_until_it_resumes(
    sched: Scheduler,
) -> None:
    arm = Arm()
    recorder = Recorder(arm, finish_after=3)
    wrapped = sched.schedule(from_commands2(recorder, interrupted=InterruptedBehavior.SUSPEND))
    await sched.tick()
    newcomer = sched.schedule(holding(arm, priority=1))
    await sched.settle()
    assert wrapped.state is RunState.SUSPENDED
    calls = list(recorder.log)
    assert calls == ["initialize", "execute", "isFinished"]  # no end at the suspension
    for _ in range(3):
        await sched.tick()
    assert recorder.log == calls
    sched.cancel(newcomer)
    await sched.settle()
    assert wrapped.state is RunState.RUNNING
    await sched.tick()
    await sched.tick()
    assert recorder.log[3:] == ["execute", "isFinished", "execute", "isFinished", ("end", False)]
    assert recorder.log.count("initialize") == 1
    assert wrapped.state is RunState.FINISHED


@pytest.mark.anyio
async def test_a_wrapped_command_cancelled_while_suspended_ends_once_with_true(
    sched: Scheduler,
) -> None:
    arm = Arm()
    recorder = Recorder(arm)
    wrapped = sched.schedule(from_commands2(recorder, interrupted=InterruptedBehavior.SUSPEND))
    await sched.tick()
    sched.schedule(holding(arm, priority=1))
    await sched.settle()
    sched.cancel(wrapped)
    await sched.settle()
    assert wrapped.state is RunState.INTERRUPTED
    assert [entry for entry in recorder.log if isinstance(entry, tuple)] == [("end", True)]


@pytest.mark.anyio
async def test_a_failing_execute_fails_the_run_and_ends_it_interrupted(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    recorder = Recorder(Arm())
    recorder.fail_at = 2
    run = sched.schedule(from_commands2(recorder))
    with caplog.at_level(logging.CRITICAL, logger="ivy_async"):
        for _ in range(3):
            await sched.tick()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, RuntimeError)
    assert recorder.log[-1] == ("end", True)


@pytest.mark.anyio
async def test_one_commands2_object_runs_in_one_place_at_a_time(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    recorder = Recorder()  # no requirements: nothing keeps the two runs apart but the guard
    first = sched.schedule(from_commands2(recorder))
    second = sched.schedule(from_commands2(recorder))
    with caplog.at_level(logging.CRITICAL, logger="ivy_async"):
        await sched.settle()
    assert first.state is RunState.RUNNING
    assert second.state is RunState.FAILED
    assert "already running in another ivy_async run" in str(second.exception)
    assert recorder.log == ["initialize"]


def test_a_commands2_command_that_runs_when_disabled_is_marked() -> None:
    assert runs_when_disabled(from_commands2(Recorder().ignoringDisable(True)))
    assert not runs_when_disabled(from_commands2(Recorder()))


def test_ignoring_disable_marks_a_copy_and_leaves_the_original_alone() -> None:
    original = holding("arm")
    marked = ignoring_disable(original)
    assert marked is not original
    assert (marked.name, marked.requires) == (original.name, original.requires)
    assert runs_when_disabled(marked)
    assert not runs_when_disabled(original)


def test_from_commands2_rejects_what_is_not_a_commands2_command() -> None:
    with pytest.raises(IvyTypeError, match=r"^from_commands2: expected a commands2\.Command, got"):
        from_commands2(holding("arm"))  # type: ignore[arg-type]


def test_from_commands2_rejects_a_bad_priority() -> None:
    with pytest.raises(TypeError, match="priority"):
        from_commands2(Recorder(), priority=1.5)  # type: ignore[arg-type]


# -- as_commands2 ---------------------------------------------------------------------------------


@pytest.fixture
def sync() -> Iterator[SyncScheduler]:
    with SyncScheduler(clock=VirtualClock()) as bridge:
        yield bridge


def loop(sync: SyncScheduler) -> None:
    """One robot loop as IvyRobot runs it: commands2's scheduler, then the ivy tick."""
    commands2.CommandScheduler.getInstance().run()
    sync.tick()


def counting(log: list[object], *, ticks: int | None = None, requires: Any = ()) -> Command:
    async def body(ctx: Context) -> None:
        log.append("start")
        done = 0
        while ticks is None or done < ticks:
            await ctx.tick()
            done += 1
            log.append("tick")

    return Command(body, name="counting", requires=requires, on_end=log.append)


def test_a_commands2_button_binding_schedules_an_ivy_command(sync: SyncScheduler) -> None:
    pressed = {"a": False}
    log: list[object] = []
    cmd = counting(log)
    Trigger(lambda: pressed["a"]).whileTrue(as_commands2(cmd, sync))
    loop(sync)
    assert not sync.is_scheduled(cmd)
    pressed["a"] = True
    loop(sync)
    assert sync.is_scheduled(cmd)
    assert log == ["start", "tick"]  # started by the trigger, first slice in the same loop
    pressed["a"] = False
    loop(sync)
    assert not sync.is_scheduled(cmd)
    assert log[-1] is EndCondition.INTERRUPTED


def test_the_wrapper_finishes_in_the_loop_after_its_ivy_run(sync: SyncScheduler) -> None:
    log: list[object] = []
    wrapper = as_commands2(counting(log, ticks=2), sync)
    scheduler = commands2.CommandScheduler.getInstance()
    scheduler.schedule(wrapper)
    loop(sync)
    loop(sync)  # the ivy run finishes in this tick...
    assert log[-1] is EndCondition.NATURALLY
    assert scheduler.isScheduled(wrapper)
    loop(sync)  # ...and commands2 sees it in the next loop
    assert not scheduler.isScheduled(wrapper)


def test_the_wrappers_requirements_are_the_commands2_subsystems(sync: SyncScheduler) -> None:
    arm = Arm()
    wrapper = as_commands2(counting([], requires=(arm, "intake")), sync)
    assert wrapper.getRequirements() == {arm}
    assert wrapper.getName() == "counting"


def test_a_commands2_command_displacing_the_wrapper_cancels_its_run(sync: SyncScheduler) -> None:
    arm = Arm()
    log: list[object] = []
    cmd = counting(log, requires=arm)
    scheduler = commands2.CommandScheduler.getInstance()
    scheduler.schedule(as_commands2(cmd, sync))
    loop(sync)
    assert sync.holder(arm) is not None
    scheduler.schedule(Recorder(arm))
    assert not sync.is_scheduled(cmd)
    assert log[-1] is EndCondition.INTERRUPTED


def test_an_ivy_command_displacing_the_run_ends_the_wrapper(sync: SyncScheduler) -> None:
    arm = Arm()
    log: list[object] = []
    wrapper = as_commands2(counting(log, requires=arm), sync)
    scheduler = commands2.CommandScheduler.getInstance()
    scheduler.schedule(wrapper)
    loop(sync)
    sync.schedule(holding(arm, priority=1))
    assert log[-1] is EndCondition.INTERRUPTED
    loop(sync)
    assert not scheduler.isScheduled(wrapper)
    assert scheduler.requiring(arm) is None


def test_the_wrapper_leaves_a_run_it_did_not_start_alone(sync: SyncScheduler) -> None:
    cmd = counting([])
    run = sync.schedule(cmd)
    wrapper = as_commands2(cmd, sync)
    scheduler = commands2.CommandScheduler.getInstance()
    scheduler.schedule(wrapper)
    loop(sync)
    scheduler.cancel(wrapper)
    assert run.state is RunState.RUNNING


def test_a_rejected_ivy_run_finishes_the_wrapper_at_once(sync: SyncScheduler) -> None:
    sync.schedule(holding("arm", priority=5))
    wrapper = as_commands2(holding("arm"), sync)
    scheduler = commands2.CommandScheduler.getInstance()
    scheduler.schedule(wrapper)
    assert wrapper.isFinished()
    scheduler.run()
    assert not scheduler.isScheduled(wrapper)


def test_the_wrapper_runs_when_disabled_if_its_command_does(sync: SyncScheduler) -> None:
    assert as_commands2(ignoring_disable(holding("arm")), sync).runsWhenDisabled()
    assert not as_commands2(holding("arm"), sync).runsWhenDisabled()


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda s: as_commands2("arm", s),  # type: ignore[arg-type]
            r"^as_commands2: expected a Command",
        ),
        (
            lambda s: as_commands2(holding("arm"), s.scheduler),
            r"^as_commands2\(hold p0\): scheduler must be a SyncScheduler",
        ),
    ],
)
def test_as_commands2_rejects_bad_input(
    sync: SyncScheduler, call: Callable[[SyncScheduler], object], message: str
) -> None:
    with pytest.raises(TypeError, match=message):
        call(sync)


def test_the_benchmark_row_measures_both_sides() -> None:
    from benchmarks.bench_robotpy import measure

    cost = measure(commands=2, ticks=5, rounds=1)  # each sample checks every execute happened
    assert cost.commands == 2
    assert min(cost.ivy_us, cost.commands2_us, cost.ivy_async_us) > 0


def test_the_idle_benchmark_row_measures_both_sides() -> None:
    from benchmarks.bench_robotpy import measure_idle

    cost = measure_idle(subsystems=2, bindings=2, ticks=5, rounds=1)  # checks every periodic()
    assert (cost.subsystems, cost.bindings) == (2, 2)
    assert min(cost.ivy_us, cost.commands2_us, cost.bare_us, cost.async_us) > 0


def test_every_public_name_of_the_module_is_in_the_api_reference() -> None:
    import re
    from pathlib import Path

    import ivy_async.robotpy

    page = Path(__file__).resolve().parent.parent / "docs" / "api" / "robotpy.md"
    directives = set(re.findall(r"^:::\s+(\S+)", page.read_text(encoding="utf-8"), re.M))
    assert {f"ivy_async.robotpy.{name}" for name in ivy_async.robotpy.__all__} <= directives
    assert "ivy_async.Subsystem" in directives


@pytest.mark.anyio
async def test_a_command_commands2_is_running_cannot_start_under_ivy_too(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    recorder = Recorder()
    commands2.CommandScheduler.getInstance().schedule(recorder)
    run = sched.schedule(from_commands2(recorder))
    with caplog.at_level(logging.CRITICAL, logger="ivy_async"):
        await sched.settle()
    assert run.state is RunState.FAILED
    assert "scheduled on commands2's CommandScheduler" in str(run.exception)
    assert recorder.log == ["initialize"]  # commands2's own start, and no end from ivy_async


@pytest.mark.anyio
async def test_the_fpga_clock_reads_wpilibs_timer_and_sleeps_on_it() -> None:
    import wpilib

    from ivy_async.robotpy import FPGAClock

    clock = FPGAClock()
    assert clock.now() == pytest.approx(wpilib.Timer.getFPGATimestamp(), abs=0.5)
    with anyio.fail_after(5):
        await clock.sleep_until(clock.now() - 1.0)  # a deadline already past: no wait


def test_a_commands2_subsystem_is_labelled_by_its_registered_name() -> None:
    from ivy_async.events import requirement_label

    class Elevator(commands2.Subsystem):
        pass

    elevator = Elevator()
    elevator.setName("Left elevator")
    assert requirement_label(elevator) == "Left elevator"


def test_a_run_commands2_starts_is_scheduled_at_the_as_commands2_call(
    sync: SyncScheduler,
) -> None:
    log: list[object] = []
    cmd = counting(log)
    pressed = {"a": False}
    Trigger(lambda: pressed["a"]).onTrue(as_commands2(cmd, sync))
    line = sys._getframe().f_lineno - 1
    pressed["a"] = True
    loop(sync)
    run = sync.run_of(cmd)
    assert run is not None
    assert run.scheduled_at == f"{__file__}:{line}"


@pytest.mark.anyio
async def test_a_failing_from_commands2_run_names_the_users_lines(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    recorder = Recorder(Arm())
    recorder.fail_at = 1
    wrapped = from_commands2(recorder)
    made = f"{__file__}:{sys._getframe().f_lineno - 1}"
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        run = sched.schedule(wrapped)
        scheduled = f"{__file__}:{sys._getframe().f_lineno - 1}"
        await sched.tick()
    assert run.state is RunState.FAILED
    (record,) = [r for r in caplog.records if "failed" in r.getMessage()]
    assert f"(scheduled at {scheduled}, created at {made})" in record.getMessage()


def test_a_tick_first_loop_executes_as_often_as_commands2_from_the_first_loop(
    sync: SyncScheduler,
) -> None:
    # The porting guide's execute() mapping: a run started in a loop runs its start segment and,
    # in that loop's tick, its next slice. A loop body that ends with `await ctx.tick()` so runs
    # twice in the first loop; one that begins with it runs once per loop, like execute().
    counts = {"commands2": 0, "tick last": 0, "tick first": 0}

    class Execute(commands2.Command):
        def execute(self) -> None:
            counts["commands2"] += 1

    async def tick_last(ctx: Context) -> None:
        while True:
            counts["tick last"] += 1
            await ctx.tick()

    async def tick_first(ctx: Context) -> None:
        while True:
            await ctx.tick()
            counts["tick first"] += 1

    pressed = {"a": False}
    trigger = Trigger(lambda: pressed["a"])
    trigger.onTrue(Execute())  # type: ignore[no-untyped-call]
    trigger.onTrue(as_commands2(Command(tick_last, name="tick last"), sync))
    trigger.onTrue(as_commands2(Command(tick_first, name="tick first"), sync))
    loop(sync)
    pressed["a"] = True
    loop(sync)
    assert counts == {"commands2": 1, "tick last": 2, "tick first": 1}
    for _ in range(3):
        loop(sync)
    assert counts == {"commands2": 4, "tick last": 5, "tick first": 4}
