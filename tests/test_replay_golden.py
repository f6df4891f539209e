"""The golden-log regression test: the demo's recorded match must still replay with no divergence.

``tests/golden/demo_match.wpilog`` is a recording of ``tests/golden/demo_match.py``. When a change
to ivy_async (or to the demo's commands) makes the code decide differently, this test names the
first decision that changed; if the change was meant, record the log again (the command is in
``demo_match.py``'s docstring) and review the new decisions.
"""

from __future__ import annotations

import logging
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from ivy_async import replay
from ivy_async.examples.demo import Commands

from .golden.demo_match import GOLDEN, program

pytestmark = pytest.mark.anyio

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True)
def _quiet_the_demos_failure(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.CRITICAL, logger="ivy_async")  # vision align fails on purpose


async def test_the_demo_match_replays_with_no_divergence(tmp_path: Path) -> None:
    with replay.replay(GOLDEN, output=tmp_path / "replayed.wpilog") as log:
        await program(log)
    comparison = replay.compare(GOLDEN, tmp_path / "replayed.wpilog")
    assert comparison.divergence is None, str(comparison)
    assert comparison.cycles == 451
    kinds = {d.kind for c in comparison.streams[0] for d in c.decisions}
    assert {"queued", "rejected", "suspended", "resumed", "failed"} <= kinds


def _stow_outranks_the_shot(cmds: Commands) -> Commands:
    return replace(cmds, stow_arm=cmds.stow_arm.set_priority(2))


async def test_a_changed_priority_is_named_at_its_first_decision(tmp_path: Path) -> None:
    with replay.replay(GOLDEN, output=tmp_path / "changed.wpilog") as log:
        await program(log, change=_stow_outranks_the_shot)
    comparison = replay.compare(GOLDEN, tmp_path / "changed.wpilog")
    d = comparison.divergence
    assert d is not None
    assert (d.cycle, d.time, d.key) == (220, 4.4, "ivy_async/Decisions")
    assert str(d.expected) == "#5 'stow arm' rejected: #4 'shoot' over arm"
    assert str(d.actual) == "#4 'shoot' ended interrupted by #5 'stow arm' over arm"


def test_the_replay_command_line_replays_the_golden_log(tmp_path: Path) -> None:
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "ivy_async.replay",
            "tests/golden/demo_match.py:program",
            str(GOLDEN),
            "-o",
            str(tmp_path / "cli.wpilog"),
            "--backend",
            "trio",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "they match, 451 cycles compared" in done.stdout
