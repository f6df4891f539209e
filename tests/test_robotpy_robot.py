"""IvyRobot in WPILib's simulation: the scheduler's life, the tick's place in the loop, the modes.

Each test runs a small robot's ``startCompetition()`` in a thread of its own while simulated time
is paused, and steps time with ``stepTiming`` (which returns once the robot loop has caught up),
so every loop is deterministic. The driver station is set through ``DriverStationSim``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("commands2")
import commands2
from wpilib.simulation import (
    DriverStationSim,
    stepTiming,
)

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyError,
    Run,
    RunState,
    Subsystem,
    command,
)
from ivy_async.robotpy import IvyRobot, ignoring_disable

from .robot_loop import competing

pytestmark = pytest.mark.timeout(120, method="thread")  # stepTiming blocks in C


def set_mode(*, enabled: bool, autonomous: bool = False) -> None:
    DriverStationSim.setAutonomous(autonomous)
    DriverStationSim.setEnabled(enabled)
    DriverStationSim.notifyNewData()


def loops(n: int = 1) -> None:
    for _ in range(n):
        stepTiming(0.02)


@contextmanager
def running(robot_class: type[IvyRobot]) -> Iterator[IvyRobot]:
    """Start ``robot_class`` disabled; after the block, end the match and check it stopped."""
    commands2.CommandScheduler.resetInstance()
    set_mode(enabled=False)
    try:
        with competing(robot_class) as robot:
            loops(1)  # robotInit and the first loop
            yield robot
    finally:
        set_mode(enabled=False)
        commands2.CommandScheduler.resetInstance()
    assert robot.scheduler.closed


def forever(name: str, log: list[object], requires: object = (), **options: object) -> Command:
    async def body(ctx: Context) -> None:
        log.append(f"{name} start")
        while True:
            await ctx.tick()

    return Command(
        body,
        name=name,
        requires=requires,
        on_end=lambda condition: log.append((name, condition)),
        **options,  # type: ignore[arg-type]
    )


def robot_with(setup: Callable[[IvyRobot], None]) -> type[IvyRobot]:
    class Robot(IvyRobot):
        def robotInit(self) -> None:
            setup(self)

        def disabledPeriodic(self) -> None:
            pass

        def autonomousPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    return Robot


def test_the_scheduler_works_in_the_constructor_and_starts_with_the_loop() -> None:
    log: list[object] = []
    pressed = {"a": False}
    errors: list[Exception] = []

    class Robot(IvyRobot):
        def __init__(self) -> None:  # (a TimedRobot made but never run stalls stepTiming)
            super().__init__()
            self.arm = Subsystem(name="arm")  # registers itself with the robot's scheduler
            self.arm.set_default(forever("hold", log, self.arm))
            self.scheduler.bind(lambda: pressed["a"]).rise(forever("raise", log, self.arm))
            try:
                self.scheduler.schedule(forever("too early", log))
            except IvyError as exc:
                errors.append(exc)

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        assert not robot.scheduler.closed
        set_mode(enabled=True)
        loops(1)
        assert log == ["hold start"]
        pressed["a"] = True
        loops(1)
        assert log[-1] == "raise start"
    assert len(errors) == 1
    assert str(errors[0]).startswith(
        "SyncScheduler.schedule('too early'): the robot loop has not started yet"
    )


def test_disabling_ends_every_run_with_its_hooks() -> None:
    log: list[object] = []
    arm = "arm"
    holder = forever("holder", log, arm, interrupted=InterruptedBehavior.SUSPEND)
    top = forever("top", log, arm, priority=1)
    queued = forever("queued", log, "intake")

    runs: list[Run] = []

    class Robot(IvyRobot):
        def teleopInit(self) -> None:  # in the robot loop's thread, where the scheduler lives
            if not runs:  # the first teleop only
                runs.extend(self.scheduler.schedule(cmd) for cmd in (holder, top, queued))

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        set_mode(enabled=True)
        loops(1)
        sched = robot.scheduler
        assert [run.state for run in runs] == [
            RunState.SUSPENDED,
            RunState.RUNNING,
            RunState.RUNNING,
        ]
        set_mode(enabled=False)
        loops(1)
        assert [run.state for run in runs] == [RunState.INTERRUPTED] * 3
        assert {entry for entry in log if isinstance(entry, tuple)} == {
            ("holder", EndCondition.SUSPENDED),
            ("holder", EndCondition.INTERRUPTED),
            ("top", EndCondition.INTERRUPTED),
            ("queued", EndCondition.INTERRUPTED),
        }
        set_mode(enabled=True)
        loops(2)
        assert sched.holder(arm) is None  # nothing resumes on enabling


def test_while_disabled_only_commands_ignoring_disable_run() -> None:
    log: list[object] = []
    drivetrain = Subsystem(name="drivetrain")
    pressed = {"start": False}
    reset = ignoring_disable(forever("reset", log, "odometry"))
    shoot = forever("shoot", log, "shooter")

    def setup(robot: IvyRobot) -> None:
        drivetrain.register(robot.scheduler)
        drivetrain.set_default(forever("drive", log, drivetrain))
        robot.scheduler.bind(lambda: pressed["start"]).rise(reset).rise(shoot)

    with running(robot_with(setup)) as robot:
        loops(3)
        pressed["start"] = True
        loops(3)
        # The default and shoot were ended before they began: no start, no hooks.
        assert log == ["reset start"]
        assert robot.scheduler.is_scheduled(reset)
        assert robot.scheduler.holder(drivetrain) is None
        set_mode(enabled=True)
        loops(1)
        assert robot.scheduler.holder(drivetrain) is not None  # the default, once enabled
        assert log[-1] == "drive start"


def test_autonomous_mode_runs_a_routine_for_the_length_of_autonomous() -> None:
    log: list[object] = []
    auto = forever("auto", log, "drivetrain")

    def setup(robot: IvyRobot) -> None:
        robot.autonomous_mode.rise_to_fall(auto)

    with running(robot_with(setup)) as robot:
        loops(2)
        assert not robot.scheduler.is_scheduled(auto)
        set_mode(enabled=True, autonomous=True)
        loops(1)
        assert log == ["auto start"]
        set_mode(enabled=True, autonomous=False)  # teleop
        loops(1)
        assert log == ["auto start", ("auto", EndCondition.INTERRUPTED)]
        assert robot.autonomous_mode is robot.autonomous_mode  # one binding, however often read


def test_each_loop_runs_robot_periodic_then_commands2_then_the_ivy_tick() -> None:
    order: list[str] = []

    class Commands2Arm(commands2.Subsystem):
        def periodic(self) -> None:
            order.append("commands2 periodic")

    class IvyArm(Subsystem):
        def periodic(self) -> None:
            order.append("ivy periodic")

    @command
    async def each_tick(ctx: Context) -> None:
        while True:
            order.append("ivy command")
            await ctx.tick()

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            self.arms = (Commands2Arm(), IvyArm().register(self.scheduler))
            self.scheduler.schedule(ignoring_disable(each_tick))
            order.clear()

        def robotPeriodic(self) -> None:
            order.append("robotPeriodic")

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot):
        order.clear()
        loops(3)
    # The tick runs 5 ms after robotPeriodic, so a 20 ms step may end between the two: look at
    # whole loops, each starting at robotPeriodic.
    one_loop = ["robotPeriodic", "commands2 periodic", "ivy periodic", "ivy command"]
    first = order.index("robotPeriodic")
    assert order[first : first + 8] == one_loop * 2


def test_uses_commands2_false_leaves_commands2_alone() -> None:
    calls: list[str] = []

    class Commands2Arm(commands2.Subsystem):
        def periodic(self) -> None:
            calls.append("commands2 periodic")

    class Robot(IvyRobot):
        uses_commands2 = False

        def robotInit(self) -> None:
            self.arm = Commands2Arm()

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot):
        loops(3)
    assert calls == []


def test_closing_at_the_end_of_the_match_ends_every_run() -> None:
    log: list[object] = []
    keeps = ignoring_disable(forever("keeps", log, "lights"))

    def setup(robot: IvyRobot) -> None:
        robot.scheduler.schedule(keeps)

    with running(robot_with(setup)):
        loops(2)
    assert log == ["keeps start", ("keeps", EndCondition.INTERRUPTED)]


def test_a_command_scheduled_by_robot_code_while_disabled_ends_at_the_next_tick() -> None:
    log: list[object] = []
    lights = forever("lights", log, "lights")
    runs: list[Run] = []

    class Robot(IvyRobot):
        def disabledInit(self) -> None:  # runs before this loop's tick
            runs.append(self.scheduler.schedule(lights))

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot):
        loops(2)
    assert runs[0].state is RunState.INTERRUPTED
    assert log[:2] == ["lights start", ("lights", EndCondition.INTERRUPTED)]


def test_teleop_and_disabled_mode_bindings_follow_the_driver_station() -> None:
    log: list[object] = []
    driver_feedback = forever("rumble", log, "rumble")
    park_leds = ignoring_disable(forever("leds", log, "leds"))

    def setup(robot: IvyRobot) -> None:
        robot.teleop_mode.rise_to_fall(driver_feedback)
        robot.disabled_mode.rise_to_fall(park_leds)
        robot.test_mode.rise(forever("never", log))

    with running(robot_with(setup)) as robot:
        loops(1)
        assert robot.scheduler.is_scheduled(park_leds)
        set_mode(enabled=True)
        loops(1)
        assert robot.scheduler.is_scheduled(driver_feedback)
        assert not robot.scheduler.is_scheduled(park_leds)
        set_mode(enabled=False)
        loops(1)
        assert not robot.scheduler.is_scheduled(driver_feedback)
        assert robot.scheduler.is_scheduled(park_leds)
    assert "never start" not in log


def test_a_finished_robot_is_freed_with_its_scheduler() -> None:
    import gc
    import weakref

    from ivy_async.robotpy import as_commands2

    log: list[object] = []

    class Arm(commands2.Subsystem):
        pass

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            self.arm = Arm()
            self.ivy_arm = Subsystem(name="ivy arm")
            self.ivy_arm.set_default(forever("hold", log, self.ivy_arm))
            self.scheduler.bind(self.isEnabled).rise(forever("enabled", log, "leds"))
            self.teleop_mode.rise_to_fall(forever("teleop", log, "rumble"))
            commands2.button.Trigger(self.isEnabled).onTrue(
                as_commands2(forever("wrapped", log, self.arm), self.scheduler)
            )

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        set_mode(enabled=True)
        loops(3)
        assert {"hold start", "enabled start", "teleop start", "wrapped start"} <= set(log)
        refs: list[weakref.ref[Any]] = [
            weakref.ref(robot),
            weakref.ref(robot.scheduler),
            weakref.ref(robot.ivy_arm),  # type: ignore[attr-defined]
        ]
    del robot
    commands2.CommandScheduler.resetInstance()  # (commands2's singleton keeps its subsystems)
    gc.collect()
    assert [ref() for ref in refs] == [None, None, None]


def test_a_gamepad_made_in_the_robot_is_polled_every_loop() -> None:
    from ivy_async.gamepad import Gamepad

    reads: list[int] = []
    log: list[object] = []

    def source(pad: Gamepad) -> None:
        reads.append(1)
        pad.update(a=len(reads) >= 3)

    class Robot(IvyRobot):
        def __init__(self) -> None:
            super().__init__()
            self.pad = Gamepad(source=source)
            self.scheduler.bind(self.pad.a).rise(ignoring_disable(forever("a", log, "leds")))

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot):
        loops(3)
        assert len(reads) >= 3  # (the first loop ran before this block)
        assert log == ["a start"]
    outside = Gamepad(source=source)  # made after the match: nobody polls it for you
    count = len(reads)
    loops(2)
    assert len(reads) == count
    assert not outside.pressed("a")


def test_ticking_the_robots_scheduler_yourself_raises_and_says_what_to_do() -> None:
    errors: list[Exception] = []

    class Robot(IvyRobot):
        def robotPeriodic(self) -> None:
            try:
                self.scheduler.tick()  # the habit of a plain TimedRobot + SyncScheduler
            except IvyError as exc:
                errors.append(exc)

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        before = robot.scheduler.statistics().ticks.count
        loops(3)
        assert robot.scheduler.statistics().ticks.count - before == 3  # one tick per loop
    assert errors
    assert str(errors[0]).startswith(
        "SyncScheduler.tick: Robot (an IvyRobot) already ticks this scheduler once per robot loop"
    )
    assert "remove your own scheduler.tick() call" in str(errors[0])


def test_a_run_a_binding_starts_is_scheduled_at_the_line_that_bound_it() -> None:
    pressed = {"a": False}
    cmd = ignoring_disable(forever("bound", [], "leds"))

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            self.scheduler.bind(lambda: pressed["a"]).rise(cmd)  # (the line named)

        def disabledPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        pressed["a"] = True
        loops(2)
        run = robot.scheduler.run_of(cmd)
        assert run is not None
        assert "test_robotpy_robot.py:" in run.scheduled_at
        line = int(run.scheduled_at.rpartition(":")[2])
        source = Path(__file__).read_text(encoding="utf-8").splitlines()[line - 1]
        assert "(the line named)" in source


# -- one owner per commands2 subsystem, across both schedulers ------------------------------------


class _Arm(commands2.Subsystem):
    def __init__(self) -> None:
        super().__init__()
        self.setName("arm")
        self.power = 0.0


class _ArmDown(commands2.Command):
    def __init__(self, arm: _Arm, log: list[object]) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self.arm = arm
        self.log = log
        self.setName("ArmDown")
        self.addRequirements(arm)

    def execute(self) -> None:
        self.arm.power = -0.6

    def end(self, interrupted: bool) -> None:
        self.arm.power = 0.0
        self.log.append(("ArmDown end", interrupted))


def _two_scheduler_robot(
    log: list[object], *, ivy_priority: int = 0, incoming: bool = False
) -> tuple[type[IvyRobot], dict[str, bool], list[_Arm]]:
    pressed = {"x": False, "y": False}
    arms: list[_Arm] = []

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            arm = _Arm()
            arms.append(arm)
            down: commands2.Command = _ArmDown(arm, log)
            if incoming:
                down = down.withInterruptBehavior(commands2.InterruptionBehavior.kCancelIncoming)
            commands2.button.Trigger(lambda: pressed["x"]).onTrue(down)

            async def up(ctx: Context) -> None:
                while True:
                    arm.power = 0.6
                    await ctx.tick()

            arm_up = Command(
                up,
                name="arm_up",
                requires=arm,
                priority=ivy_priority,
                on_end=lambda condition: log.append(("arm_up end", condition)),
            )
            self.scheduler.bind(lambda: pressed["y"]).rise(arm_up)

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    return Robot, pressed, arms


def _powers(arm: _Arm, n: int) -> list[float]:
    seen = []
    for _ in range(n):
        loops(1)
        seen.append(arm.power)
    return seen


def test_a_commands2_command_takes_a_subsystem_from_an_ivy_run_by_commands2s_rules() -> None:
    log: list[object] = []
    robot_class, pressed, arms = _two_scheduler_robot(log)
    with running(robot_class) as robot:
        set_mode(enabled=True)
        pressed["y"] = True
        assert _powers(arms[0], 3) == [0.6] * 3
        claim = commands2.CommandScheduler.getInstance().requiring(arms[0])
        assert claim is not None
        assert claim.getName() == "arm_up (ivy_async)"
        pressed["x"] = True  # commands2 interrupts ivy's claim: arm_up ends, with its hook
        assert _powers(arms[0], 3) == [-0.6] * 3  # one owner: no fighting
        assert ("arm_up end", EndCondition.INTERRUPTED) in log
        holder = robot.scheduler.holder(arms[0])
        assert holder is not None
        assert holder.command.name == "ArmDown (commands2)"


def test_an_ivy_command_takes_a_subsystem_from_a_commands2_command_by_ivys_rules() -> None:
    log: list[object] = []
    robot_class, pressed, arms = _two_scheduler_robot(log)
    with running(robot_class):
        set_mode(enabled=True)
        pressed["x"] = True
        assert _powers(arms[0], 3) == [-0.6] * 3
        pressed["y"] = True  # equal priority, OVERRIDE: arm_up takes the arm, ArmDown is cancelled
        assert _powers(arms[0], 3) == [0.6] * 3
        assert ("ArmDown end", True) in log


def test_priorities_and_kcancelincoming_decide_across_the_two_schedulers(
    caplog: pytest.LogCaptureFixture,
) -> None:
    log: list[object] = []
    robot_class, pressed, arms = _two_scheduler_robot(log, incoming=True)
    with running(robot_class), caplog.at_level(logging.WARNING, logger="ivy_async"):
        set_mode(enabled=True)
        pressed["x"] = True
        assert _powers(arms[0], 2) == [-0.6] * 2
        pressed["y"] = True  # an ordinary ivy command cannot take it from kCancelIncoming
        assert _powers(arms[0], 2) == [-0.6] * 2
    assert not any(entry[0] == "arm_up end" for entry in log if isinstance(entry, tuple))

    log.clear()
    robot_class, pressed, arms = _two_scheduler_robot(log, ivy_priority=1)
    with running(robot_class):
        set_mode(enabled=True)
        pressed["y"] = True
        assert _powers(arms[0], 2) == [0.6] * 2
        pressed["x"] = True  # priority 1 appears to commands2 as kCancelIncoming: refused
        assert _powers(arms[0], 2) == [0.6] * 2
    assert ("ArmDown end", True) not in log


def test_a_commands2_command_that_finishes_lets_go_of_the_subsystem_in_ivy_too() -> None:
    log: list[object] = []
    arms: list[_Arm] = []

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            arm = _Arm()
            arms.append(arm)
            self.scheduler.set_default(arm, forever("ivy default", log, arm))
            self.down = _ArmDown(arm, log).withTimeout(0.06).withName("ArmDown")

        def teleopInit(self) -> None:
            self.down.schedule()

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    with running(Robot) as robot:
        set_mode(enabled=True)
        loops(2)
        holder = robot.scheduler.holder(arms[0])
        assert holder is not None
        assert holder.command.name == "ArmDown (commands2)"  # it took the arm from the default
        loops(5)  # the timeout ends it in commands2: the ivy default takes the arm
        holder = robot.scheduler.holder(arms[0])
        assert holder is not None
        assert holder.command.name == "ivy default"
        assert ("ArmDown end", True) in log


def test_a_commands2_command_refused_by_a_higher_ivy_priority_is_cancelled_with_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    log: list[object] = []
    arms: list[_Arm] = []
    pressed = {"x": False}

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            arm = _Arm()
            arms.append(arm)
            self.down = _ArmDown(arm, log)
            self.climb = forever("climb", log, arm, priority=2)

        def robotPeriodic(self) -> None:
            # Both in one loop, before the tick: commands2 does not know of climb yet.
            if pressed["x"] and not self.scheduler.is_scheduled(self.climb):
                self.scheduler.schedule(self.climb)
                self.down.schedule()

        def disabledPeriodic(self) -> None:
            pass

        def teleopPeriodic(self) -> None:
            pass

    with running(Robot) as robot, caplog.at_level(logging.WARNING, logger="ivy_async"):
        set_mode(enabled=True)
        loops(1)
        pressed["x"] = True
        loops(2)
        holder = robot.scheduler.holder(arms[0])
        assert holder is not None
        assert holder.command.name == "climb"
        assert ("ArmDown end", True) in log
    (warning,) = [r.getMessage() for r in caplog.records if "was cancelled" in r.getMessage()]
    assert warning.startswith("commands2 command 'ArmDown' was cancelled: it requires arm")
    assert "held in ivy_async by 'climb' (priority 2)" in warning
