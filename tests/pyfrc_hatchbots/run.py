"""Run pyfrc's tests and ``checks.py`` on one Hatchbot, in this process (no isolation).

``python run.py HatchbotInlined`` exits with pytest's status.
"""

from __future__ import annotations

import gc
import os
import pathlib
import sys

import pytest
from pyfrc.test_support.pytest_plugin import PyFrcPlugin

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))  # the repository: tests.hatchbots

from tests import hatchbots  # noqa: E402

if __name__ == "__main__":
    name = sys.argv[1]
    os.environ["HATCHBOT"] = name
    plugin = PyFrcPlugin(getattr(hatchbots, name), HERE / "run.py", False, 10.0)
    status = pytest.main(
        [
            str(HERE / "checks.py"),
            "-q",
            "-p",
            "no:cacheprovider",
            "-p",
            "no:ivy_async",
            "--rootdir",
            str(HERE),
            "-c",
            os.devnull,
            "-W",
            "ignore::DeprecationWarning",
        ],
        plugins=[plugin],
    )
    # What a leaked robot would print as it is destroyed ("Error at ~PWM") prints now; then
    # leave without the interpreter's teardown, where RobotPy's notifier thread can abort the
    # process ("terminate called without an active exception", a known RobotPy exit crash)
    # after every test has passed.
    gc.collect()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(status))
