"""Two Hatchbots (RobotPy's HatchbotInlined and HatchbotTraditional, on ``IvyRobot``) pass pyfrc's
tests in one process, one after the other: each test's robot is freed with its ``DoubleSolenoid``
on channels 0 and 1, so the next test can open them again.

Each robot runs in a subprocess of its own (pyfrc's teardown resets the whole HAL, which this
suite's other robot tests share), with pyfrc's plugin in its non-isolated mode: pyfrc's four
built-in tests and ``pyfrc_hatchbots/checks.py``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pyfrc")

RUN = Path(__file__).resolve().parent / "pyfrc_hatchbots" / "run.py"


@pytest.mark.parametrize("robot", ["HatchbotInlined", "HatchbotTraditional"])
def test_a_hatchbot_passes_pyfrcs_tests_in_one_process(robot: str) -> None:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    done = subprocess.run(
        [sys.executable, str(RUN), robot],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        check=False,
    )
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "7 passed" in output, output
    assert "reuse an allocated resource" not in output
    assert "A handle parameter was passed incorrectly" not in output
