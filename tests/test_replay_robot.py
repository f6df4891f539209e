"""IvyRobot with a log, in WPILib's simulation: recorded match by match, replayed from the log.

The robot is recorded with simulated time paused and stepped (as in ``test_robotpy_robot``); its
driver station is set through ``DriverStationSim``. The replay runs the log's cycles back to back,
feeding the logged driver-station state to the simulated driver station, and must decide what the
recording decided.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("commands2")
from wpilib.simulation import DriverStationSim, stepTiming

from ivy_async import replay
from ivy_async.robotpy import FPGAClock, IvyRobot

from .robot_loop import competing

pytestmark = pytest.mark.timeout(120, method="thread")  # stepTiming blocks in C

ROBOT = textwrap.dedent(
    """
    import wpilib
    from ivy_async import Command, Context
    from ivy_async.robotpy import IvyRobot


    class Robot(IvyRobot):
        uses_commands2 = False
        auto_seconds = 0.5

        def robotInit(self) -> None:
            self.stick = wpilib.Joystick(0)
            self.axis = 0.0
            self.volts = 0.0

            async def drive(ctx: Context) -> None:
                while True:
                    self.volts = self.axis * 12.0
                    await ctx.tick()

            async def auto(ctx: Context) -> None:
                await ctx.sleep(self.auto_seconds)

            drive_cmd = Command(drive, name="drive", requires=("drivetrain",))
            auto_cmd = Command(auto, name="auto", requires=("drivetrain",), priority=1)
            self.scheduler.set_default("drivetrain", drive_cmd)
            self.autonomous_mode.rise_to_fall(auto_cmd)

        def robotPeriodic(self) -> None:
            self.axis = self.stick.getRawAxis(1)  # the joystick, as the loop's inputs logged it

        def disabledPeriodic(self) -> None: ...
        def autonomousPeriodic(self) -> None: ...
        def teleopPeriodic(self) -> None: ...
        def _simulationPeriodic(self) -> None: ...


    class Changed(Robot):
        auto_seconds = 0.3
    """
)


def set_mode(*, enabled: bool, autonomous: bool = False) -> None:
    DriverStationSim.setAutonomous(autonomous)
    DriverStationSim.setEnabled(enabled)
    DriverStationSim.notifyNewData()


@pytest.fixture
def robot_module(tmp_path: Path) -> Path:
    path = tmp_path / "robot.py"
    path.write_text(ROBOT)
    return path


def _load(path: Path) -> type[IvyRobot]:
    import importlib.util

    spec = importlib.util.spec_from_file_location("replayed_robot", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    robot: type[IvyRobot] = module.Robot
    return robot


def _record(robot_class: type[IvyRobot], path: Path) -> int:
    log = replay.record(path, clock=FPGAClock())
    set_mode(enabled=False)
    try:
        with competing(lambda: robot_class(log=log)):
            for i in range(80):
                if i == 10:
                    set_mode(enabled=True, autonomous=True)
                if i == 50:
                    set_mode(enabled=True)
                DriverStationSim.setJoystickAxisCount(0, 2)
                DriverStationSim.setJoystickAxis(0, 1, i / 100)
                DriverStationSim.notifyNewData()
                stepTiming(0.02)
    finally:
        log.close()
        set_mode(enabled=False)
        DriverStationSim.setJoystickAxisCount(0, 0)
        DriverStationSim.notifyNewData()
    return log.cycles


def test_a_logged_ivy_robot_replays_its_match(robot_module: Path, tmp_path: Path) -> None:
    robot_class = _load(robot_module)
    cycles = _record(robot_class, tmp_path / "match.wpilog")
    assert cycles >= 79
    with replay.replay(tmp_path / "match.wpilog", output=tmp_path / "replay.wpilog") as log:
        robot_class(log=log).startCompetition()  # runs the log's cycles, then returns
    comparison = replay.compare(tmp_path / "match.wpilog", tmp_path / "replay.wpilog")
    assert comparison.matched, str(comparison)
    decisions = [(d.kind, d.name) for c in comparison.streams[1] for d in c.decisions]
    assert ("started", "auto") in decisions  # the logged autonomous mode was fed back
    ds = [c for c in comparison.streams[0] if any(k == "DriverStation" for k, _, _ in c.inputs)]
    assert ds  # the driver station was logged as inputs


def test_the_command_line_replays_a_robot_py(robot_module: Path, tmp_path: Path) -> None:
    _record(_load(robot_module), tmp_path / "m.wpilog")
    same = subprocess.run(
        [
            sys.executable,
            "-m",
            "ivy_async.replay",
            str(robot_module),
            str(tmp_path / "match.wpilog"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
        cwd=tmp_path,
    )
    assert same.returncode == 2, same.stdout + same.stderr  # two IvyRobot subclasses: name one
    assert "several IvyRobot subclasses" in same.stderr
    results = {}
    for name in ("Robot", "Changed"):
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "ivy_async.replay",
                f"{robot_module}:{name}",
                str(tmp_path / "m.wpilog"),
                "-o",
                str(tmp_path / f"{name}.wpilog"),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
            cwd=tmp_path,
        )
        results[name] = (done.returncode, done.stdout)
    assert results["Robot"][0] == 0, results["Robot"][1]
    assert results["Changed"][0] == 1, results["Changed"][1]
    assert "actual:   #0 'auto' ended finished" in results["Changed"][1]


def test_a_log_and_a_clock_together_are_refused(tmp_path: Path) -> None:
    with (
        replay.record(tmp_path / "m.wpilog") as log,
        pytest.raises(ValueError, match=r"give the robot's clock to replay\.record"),
    ):
        IvyRobot(log=log, clock=FPGAClock())
