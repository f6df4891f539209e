"""The robot loop of an [`IvyRobot`][ivy_async.robotpy.IvyRobot] that has a log.

With a log, the robot runs this loop instead of ``TimedRobot``'s (as AdvantageKit's
``LoggedRobot`` does), because a cycle must begin before any of the robot's code in a loop, and
``TimedRobot`` gives no hook there. Each loop:

1. ``log.cycle()``;
2. the driver station's state (enabled, mode, e-stop, match time, the six joysticks' axes,
   buttons and POVs) is logged as the inputs ``DriverStation``; replaying, the logged state is
   fed to WPILib's simulated driver station instead, so ``isEnabled()``, ``isAutonomous()`` and
   every joystick read what the robot read in the match;
3. WPILib's own loop function (mode transitions, ``...Init``/``...Periodic``, ``robotPeriodic``,
   SmartDashboard and LiveWindow updates);
4. the IvyRobot's tick (commands2's scheduler, then the ivy scheduler).

Recording, the loop waits for each period on a HAL notifier (simulated time in simulation);
replaying, it runs the log's cycles back to back and returns when the log is exhausted.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import field
from typing import Any

import hal
import wpilib
from wpilib.simulation import DriverStationSim

from ivy_async._errors import IvyTypeError, IvyValueError
from ivy_async.replay._inputs import inputs
from ivy_async.replay._log import Log
from ivy_async.sync import SyncScheduler

__all__ = [
    "DriverStationInputs",
    "JoystickInputs",
    "LoggedLoop",
    "ambient_log",
    "log_for_robot",
    "replaying_with",
]

_STICKS = 6


@inputs
class JoystickInputs:
    """One driver-station joystick: its axes, its buttons (a bit mask, button 1 the lowest bit)
    and its POV hats."""

    axes: tuple[float, ...] = ()
    buttons: int = 0
    button_count: int = 0
    povs: tuple[int, ...] = ()


@inputs
class DriverStationInputs:
    """What the driver station tells the robot, logged every cycle under ``DriverStation``."""

    enabled: bool = False
    autonomous: bool = False
    test: bool = False
    estop: bool = False
    ds_attached: bool = False
    fms_attached: bool = False
    match_time: float = -1.0
    joystick0: JoystickInputs = field(default_factory=JoystickInputs)
    joystick1: JoystickInputs = field(default_factory=JoystickInputs)
    joystick2: JoystickInputs = field(default_factory=JoystickInputs)
    joystick3: JoystickInputs = field(default_factory=JoystickInputs)
    joystick4: JoystickInputs = field(default_factory=JoystickInputs)
    joystick5: JoystickInputs = field(default_factory=JoystickInputs)


def read_driver_station(ds: DriverStationInputs) -> None:
    """Fill ``ds`` from WPILib's driver station (refreshed first)."""
    station = wpilib.DriverStation
    station.refreshData()
    ds.enabled = station.isEnabled()
    ds.autonomous = station.isAutonomous()
    ds.test = station.isTest()
    ds.estop = station.isEStopped()
    ds.ds_attached = station.isDSAttached()
    ds.fms_attached = station.isFMSAttached()
    ds.match_time = float(station.getMatchTime())
    for i in range(_STICKS):
        stick: JoystickInputs = getattr(ds, f"joystick{i}")
        count = station.getStickAxisCount(i)
        stick.axes = tuple(float(station.getStickAxis(i, a)) for a in range(count))
        stick.buttons = int(station.getStickButtons(i))
        stick.button_count = int(station.getStickButtonCount(i))
        povs = station.getStickPOVCount(i)
        stick.povs = tuple(int(station.getStickPOV(i, p)) for p in range(povs))


def feed_driver_station(ds: DriverStationInputs) -> None:
    """Give WPILib's simulated driver station the logged state ``ds``."""
    sim = DriverStationSim
    sim.setEnabled(ds.enabled)
    sim.setAutonomous(ds.autonomous)
    sim.setTest(ds.test)
    sim.setEStop(ds.estop)
    sim.setDsAttached(ds.ds_attached)
    sim.setFmsAttached(ds.fms_attached)
    sim.setMatchTime(ds.match_time)
    for i in range(_STICKS):
        stick: JoystickInputs = getattr(ds, f"joystick{i}")
        sim.setJoystickAxisCount(i, len(stick.axes))
        for a, value in enumerate(stick.axes):
            sim.setJoystickAxis(i, a, value)
        sim.setJoystickButtonCount(i, stick.button_count)
        sim.setJoystickButtons(i, stick.buttons)
        sim.setJoystickPOVCount(i, len(stick.povs))
        for p, value in enumerate(stick.povs):
            sim.setJoystickPOV(i, p, value)
    sim.notifyNewData()


class LoggedLoop:
    """The loop of an IvyRobot with a log (see the module docstring)."""

    def __init__(self, robot: Any, log: Log) -> None:
        # Weakly, as everything the robot's C++ loop keeps: a finished robot is freed.
        self._robot = weakref.ref(robot)
        self._log = log
        self._tick: Callable[[], None] = _nothing
        self._ds = DriverStationInputs()
        self._stopped = False

    def plug(self, tick: Callable[[], None]) -> None:
        """Run ``tick`` (the robot's scheduler loop) in every cycle of the log's loop."""
        self._tick = tick
        robot = self._robot()
        if self._log.recording and robot is not None:
            # A cycle begins a microsecond before each of TimedRobot's loops (its callbacks run
            # in order of due time), so before any of the robot's code in that loop; the tick
            # runs after robotPeriodic as without a log.
            robot.addPeriodic(self._begin_recorded_cycle, robot.getPeriod(), -1e-6)
            robot.addPeriodic(tick, robot.getPeriod(), robot.scheduler_offset)

    def replay(self, scheduler: SyncScheduler) -> bool:
        """Attach the log to ``scheduler``; replaying, run the robot through the whole log and
        return True. Recording, return False: TimedRobot's own loop runs the match (the robot
        calls it: pybind11 lets only the override itself reach the C++ base)."""
        robot, log, ds = self._robot(), self._log, self._ds
        if robot is None:
            return False
        log.attach(scheduler)
        if log.recording:
            return False
        robot.robotInit()
        if robot.isSimulation():
            robot._simulationInit()
        hal.observeUserProgramStarting()
        while not self._stopped and log.cycle():
            log.inputs("DriverStation", ds)
            feed_driver_station(ds)
            robot._loopFunc()
            self._tick()
        return True

    def _begin_recorded_cycle(self) -> None:
        log = self._log
        if log.closed:
            return
        log.cycle()
        read_driver_station(self._ds)
        log.inputs("DriverStation", self._ds)

    def mode(self, name: str) -> Callable[[], bool]:
        """A predicate on the cycle's logged driver-station state: ``autonomous``, ``teleop``
        or ``test`` (each while enabled), or ``disabled``. The robot's mode bindings and its
        disabled gate read these, so they decide on what the log holds in both modes, even
        when the driver station changes between the cycle's start and the tick."""
        ds = self._ds
        if name == "disabled":
            return lambda: not ds.enabled
        if name == "autonomous":
            return lambda: ds.enabled and ds.autonomous
        if name == "test":
            return lambda: ds.enabled and ds.test
        if name == "teleop":
            return lambda: ds.enabled and not ds.autonomous and not ds.test
        raise ValueError(f"LoggedLoop.mode: no mode {name!r}")

    def stop(self) -> None:
        """End a replay's loop (``endCompetition``)."""
        self._stopped = True


_AMBIENT: list[Log] = []


def ambient_log() -> Log | None:
    """The log ``python -m ivy_async.replay`` is replaying, while it makes the robot."""
    return _AMBIENT[-1] if _AMBIENT else None


@contextmanager
def replaying_with(log: Log) -> Iterator[Log]:
    """While in this block, an IvyRobot made without a log takes ``log``."""
    _AMBIENT.append(log)
    try:
        yield log
    finally:
        _AMBIENT.remove(log)


def log_for_robot(log: Log | None, clock: object) -> Log | None:
    """The log an IvyRobot runs with: the one given, or the one being replayed from the shell."""
    if log is None:
        log = ambient_log()
        if log is None:
            return None
    elif not isinstance(log, Log):
        raise IvyTypeError(
            f"IvyRobot: log must be a replay.record() or replay.replay() log, got {log!r}"
        )
    if clock is not None:
        raise IvyValueError(
            "IvyRobot: with a log, the scheduler runs on log.clock; give the robot's clock to "
            "replay.record(path, clock=...) instead of to IvyRobot"
        )
    return log


def _nothing() -> None:
    pass
