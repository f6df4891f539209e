"""pyfrc tests run on a Hatchbot in one process (pyfrc's ``--no-isolation``), with pyfrc's own
``robot`` and ``control`` fixtures: pyfrc's built-in tests, then these.

Not collected by the suite itself: ``tests/test_robotpy_hatchbots.py`` runs this file, with
pyfrc's plugin for one robot class, in a subprocess of its own.
"""

from __future__ import annotations

import gc
import os
import weakref
from typing import Any

import wpilib
from pyfrc.tests.basic import (  # noqa: F401  (pyfrc's built-in tests, run here too)
    test_autonomous,
    test_disabled,
    test_operator_control,
    test_practice,
)
from wpilib.simulation import DriverStationSim, PS4ControllerSim, XboxControllerSim

ROBOT = os.environ["HATCHBOT"]
_previous: list[weakref.ref[Any]] = []  # the schedulers of the robots of the tests before


def _press(button: str, down: bool) -> None:
    if ROBOT == "HatchbotInlined":
        pad = PS4ControllerSim(0)
        {"grab": pad.setCrossButton, "release": pad.setCircleButton}[button](down)
    else:
        xbox = XboxControllerSim(0)
        {"grab": xbox.setAButton, "release": xbox.setBButton}[button](down)
    DriverStationSim.notifyNewData()


def _hatch(robot: Any) -> wpilib.DoubleSolenoid.Value:
    return robot.container.hatch.hatch_solenoid.get()  # type: ignore[no-any-return]


def test_the_robots_of_the_tests_before_were_freed(control: Any, robot: Any) -> None:
    gc.collect()
    assert [ref for ref in _previous if ref() is not None] == []
    with control.run_robot():
        control.step_timing(seconds=0.4, autonomous=False, enabled=True)
        _previous.append(weakref.ref(robot.scheduler))


def test_the_buttons_grab_and_release_the_hatch(control: Any, robot: Any) -> None:
    with control.run_robot():
        control.step_timing(seconds=0.4, autonomous=False, enabled=True)
        _press("grab", True)
        control.step_timing(seconds=0.4, autonomous=False, enabled=True)
        _press("grab", False)
        assert _hatch(robot) == wpilib.DoubleSolenoid.Value.kForward
        _press("release", True)
        control.step_timing(seconds=0.4, autonomous=False, enabled=True)
        _press("release", False)
        assert _hatch(robot) == wpilib.DoubleSolenoid.Value.kReverse
        _previous.append(weakref.ref(robot.scheduler))


def test_the_robots_of_every_test_before_were_freed_again(control: Any, robot: Any) -> None:
    test_the_robots_of_the_tests_before_were_freed(control, robot)
