"""A RobotPy robot's match in a thread of its own, for the tests that run one in simulation.

Imported only by tests that have already skipped when RobotPy is not installed.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

from wpilib.simulation import pauseTiming, restartTiming, resumeTiming, stepTiming

R = TypeVar("R", bound=Any)


@contextmanager
def competing(make_robot: Callable[[], R]) -> Iterator[R]:
    """Make a robot with simulated time paused and run ``startCompetition()`` in a thread.

    The block steps time itself. Afterwards the match is ended, time resumes, and the robot loop
    must have stopped without raising.
    """
    pauseTiming()
    restartTiming()
    robot = make_robot()
    failure: list[BaseException] = []

    def competition() -> None:
        try:
            robot.startCompetition()
        except BaseException as exc:  # pragma: no cover - reported by the assertion below
            failure.append(exc)

    thread = threading.Thread(target=competition, name="robot loop", daemon=True)
    thread.start()
    try:
        yield robot
    finally:
        robot.endCompetition()
        stepTiming(0.04)
        thread.join(timeout=10)
        resumeTiming()
    assert not thread.is_alive(), "the robot loop did not stop"
    assert failure == []
