"""examples/robotpy_robot.py in RobotPy's simulation: an IvyRobot, half ivy_async, half commands2.

The robot runs ``startCompetition()`` in its own thread while simulated time is paused; the test
steps time with ``stepTiming`` (which waits for the robot loop), sets the driver station and the
Xbox controller through WPILib's sim API, and reads the motor outputs back through ``PWMSim``.
The example robot runs once per process (its motor controllers keep their channels), so the match
is one test. The last test runs pyfrc's built-in robot tests on the example, the way a team would
(``python -m robotpy --main robotpy_robot.py test`` in ``examples/``), in a child process.
Skipped only when RobotPy is not installed (``pip install 'ivy-async[robotpy]'``).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from ivy_async.events import requirement_label

wpilib = pytest.importorskip("wpilib")
commands2 = pytest.importorskip("commands2")
from wpilib.simulation import (  # noqa: E402
    DriverStationSim,
    PWMSim,
    XboxControllerSim,
    stepTiming,
)

from .robot_loop import competing  # noqa: E402

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "robotpy_robot.py"


def _load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("robotpy_robot", EXAMPLE)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["robotpy_robot"] = module
    spec.loader.exec_module(module)
    return module


class Match:
    """Drives the simulated driver station and gamepad; steps simulated time."""

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.xbox = XboxControllerSim(0)
        self.left, self.right, self.arm = PWMSim(0), PWMSim(1), PWMSim(2)

    def mode(self, *, enabled: bool, autonomous: bool = False) -> None:
        DriverStationSim.setAutonomous(autonomous)
        DriverStationSim.setEnabled(enabled)
        DriverStationSim.notifyNewData()

    def pad(self, **values: float | bool) -> None:
        for name, value in values.items():
            getattr(self.xbox, "set" + name)(value)
        DriverStationSim.notifyNewData()

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds / 0.02)):
            stepTiming(0.02)

    @property
    def arm_angle(self) -> float:
        return float(self.robot.arm.angle)


@pytest.fixture
def match(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Match]:
    monkeypatch.chdir(tmp_path)  # NetworkTables writes its persistent file here
    example = _load_example()
    commands2.CommandScheduler.resetInstance()  # the example's commands2 parts register there
    try:
        with competing(example.Robot) as robot:
            stepTiming(0.02)  # robotInit and the first disabled loop
            yield Match(robot)
    finally:
        DriverStationSim.setEnabled(False)
        DriverStationSim.notifyNewData()
        commands2.CommandScheduler.resetInstance()
        sys.modules.pop("robotpy_robot", None)
    assert robot.scheduler.closed  # startCompetition closed the scheduler: every run ended


@pytest.mark.timeout(120, method="thread")  # stepTiming blocks in C: only a thread can time it out
def test_the_robot_plays_a_match_in_simulation(match: Match) -> None:
    robot = match.robot
    sched = robot.scheduler
    # The commands2 arm is labelled by its registered name (it has a `name` property for that).
    assert requirement_label(robot.arm) == "arm"
    # Disabled: nothing runs, not even the defaults, and nothing moves.
    match.pad(AButton=True)
    match.run_for(0.1)
    match.pad(AButton=False)
    assert (match.left.getSpeed(), match.right.getSpeed(), match.arm.getSpeed()) == (0, 0, 0)
    assert sched.holder(robot.drivetrain) is None
    assert sched.holder(robot.arm) is None

    # Autonomous: drive forward for a second, then raise the arm.
    match.mode(enabled=True, autonomous=True)
    match.run_for(0.5)
    assert match.left.getSpeed() == pytest.approx(0.5, abs=0.01)
    assert match.arm_angle == 0.0
    match.run_for(0.7)  # past 1 s: stopped, the arm on its way up
    assert match.left.getSpeed() == 0.0
    assert match.arm.getSpeed() == pytest.approx(0.6, abs=0.01)
    match.run_for(1.2)
    assert match.arm_angle >= 90.0
    assert not sched.is_scheduled(robot.commands["autonomous"])

    # Teleop: lower the arm with B (a commands2 command run by ivy_async), then the drivetrain's
    # default drives with the sticks.
    match.mode(enabled=True)
    assert not sched.is_scheduled(robot.commands["autonomous"])  # ended with autonomous
    match.pad(BButton=True)
    match.run_for(0.06)
    match.pad(BButton=False)
    assert sched.is_scheduled(robot.commands["lower arm"])
    assert match.arm.getSpeed() == pytest.approx(-0.6, abs=0.01)
    match.run_for(1.2)
    assert match.arm_angle <= 0.0
    assert not sched.is_scheduled(robot.commands["lower arm"])
    match.pad(LeftY=-1.0)  # stick forward
    match.run_for(0.1)
    assert match.left.getSpeed() == pytest.approx(1.0, abs=0.01)
    assert match.right.getSpeed() == pytest.approx(-1.0, abs=0.01)  # the right side is inverted

    # The right bumper creeps while held (commands2's trigger scheduling an ivy_async command):
    # the default is displaced, then comes back.
    match.pad(RightBumperButton=True)
    match.run_for(0.1)
    assert match.left.getSpeed() == pytest.approx(0.5, abs=0.01)
    assert sched.is_scheduled(robot.commands["creep"])
    match.pad(RightBumperButton=False)
    match.run_for(0.1)
    assert not sched.is_scheduled(robot.commands["creep"])
    assert match.left.getSpeed() == pytest.approx(1.0, abs=0.01)
    match.pad(LeftY=0.0)

    # A raises the arm until it is up; the hold default resumes afterwards.
    match.pad(AButton=True)
    match.run_for(0.06)
    match.pad(AButton=False)
    assert match.arm.getSpeed() == pytest.approx(0.6, abs=0.01)
    match.run_for(1.2)
    assert match.arm_angle >= 90.0
    assert match.arm.getSpeed() == 0.0
    assert sched.holder(robot.arm).command is robot.commands["hold arm"]

    # Y toggles the spin demo on and off.
    match.pad(YButton=True)
    match.run_for(0.06)
    match.pad(YButton=False)
    match.run_for(0.06)
    assert match.left.getSpeed() == pytest.approx(0.4, abs=0.01)
    match.pad(YButton=True)
    match.run_for(0.06)
    match.pad(YButton=False)
    match.run_for(0.06)
    assert not sched.is_scheduled(robot.commands["spin"])

    # Disabling ends everything that runs (the drive default with the stick still forward).
    match.pad(LeftY=-1.0)
    match.run_for(0.1)
    assert match.left.getSpeed() == pytest.approx(1.0, abs=0.01)
    match.mode(enabled=False)
    match.run_for(0.1)
    assert match.left.getSpeed() == 0.0
    assert sched.holder(robot.drivetrain) is None


@pytest.mark.timeout(600, method="thread")
def test_the_example_passes_pyfrcs_built_in_robot_tests() -> None:
    pytest.importorskip("pyfrc")
    # What a team types in its robot project; pyfrc runs each test in a robot process of its own.
    argv = [sys.executable, "-m", "robotpy", "--main", "robotpy_robot.py", "test"]
    result = subprocess.run(
        [*argv, "--", "-q", "-p", "no:cacheprovider"],
        cwd=EXAMPLE.parent,
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
        capture_output=True,
        text=True,
        timeout=540,
        check=False,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "4 passed" in output, output
