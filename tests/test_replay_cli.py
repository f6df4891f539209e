"""``python -m ivy_async.replay ROBOT LOG [-o OUT]``: exit 0 on a match, 1 at a divergence, 2 for a
bad log or robot; a progress bar on long logs; ``--help``."""

from __future__ import annotations

import io
import subprocess
import sys
import textwrap
from pathlib import Path

import anyio
import pytest

from ivy_async.replay.__main__ import BAD, DIVERGED, MATCH, Progress, main

from .test_replay import record_program

PROGRAM = textwrap.dedent(
    """
    from tests.test_replay import program

    async def same(log):
        await program(log)

    async def changed(log):
        await program(log, align_priority=-1)

    async def broken(log):
        raise RuntimeError("the robot code is broken")

    def not_async(log):
        pass
    """
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def recorded(tmp_path: Path) -> Path:
    anyio.run(record_program, tmp_path / "match.wpilog")
    (tmp_path / "robots.py").write_text(PROGRAM)
    return tmp_path / "match.wpilog"


def run(*args: str) -> int:
    return main(list(args))


def test_a_replay_that_matches_exits_0(recorded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robots = str(recorded.parent / "robots.py")
    assert run(f"{robots}:same", str(recorded), "--no-progress") == MATCH
    out = capsys.readouterr().out
    assert "they match, 61 cycles compared" in out
    assert (recorded.parent / "match-replay.wpilog").is_file()  # beside the log by default


def test_a_divergence_exits_1_with_the_report(
    recorded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    robots = str(recorded.parent / "robots.py")
    png = tmp_path / "timeline.png"
    out_log = tmp_path / "out.wpilog"
    assert run(f"{robots}:changed", str(recorded), "-o", str(out_log), "--timeline", str(png)) == (
        DIVERGED
    )
    out = capsys.readouterr().out
    assert "first divergence at cycle 20 (t = 0.400 s)" in out
    assert out_log.is_file()
    assert png.is_file()


@pytest.mark.parametrize(
    ("robot", "message"),
    [
        (":nothing", "has no 'nothing'"),
        (":not_async", "neither an IvyRobot subclass nor an async function"),
        ("", "no IvyRobot subclass defined there"),
    ],
)
def test_a_bad_robot_exits_2(
    recorded: Path, robot: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    robots = str(recorded.parent / "robots.py")
    assert run(f"{robots}{robot}", str(recorded)) == BAD
    assert message in capsys.readouterr().err


def test_a_robot_that_raises_exits_2(recorded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robots = str(recorded.parent / "robots.py")
    assert run(f"{robots}:broken", str(recorded)) == BAD
    assert "the robot code is broken" in capsys.readouterr().err


def test_a_bad_log_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "robots.py").write_text(PROGRAM)
    (tmp_path / "bad.wpilog").write_bytes(b"garbage")
    assert run(f"{tmp_path / 'robots.py'}:same", str(tmp_path / "bad.wpilog")) == BAD
    assert "is not a WPILOG file" in capsys.readouterr().err
    assert run(f"{tmp_path / 'robots.py'}:same", str(tmp_path / "none.wpilog")) == BAD
    assert "no such log file" in capsys.readouterr().err


def test_a_missing_robot_file_exits_2(recorded: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run("no_such_robot.py", str(recorded)) == BAD
    assert "no_such_robot.py: no such file" in capsys.readouterr().err
    assert run("no_such_package.robot:Robot", str(recorded)) == BAD
    assert "cannot import it" in capsys.readouterr().err


def test_the_progress_bar_counts_cycles() -> None:
    stream = io.StringIO()
    bar = Progress(200, stream)
    for cycle in range(1, 201):
        bar(cycle)
    text = stream.getvalue()
    assert text.count("\r") == 100  # every 2 cycles (1 %) on a 200-cycle log
    assert text.endswith("[##############################] 100% 200/200 cycles\n")


def test_help_describes_the_command() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ivy_async.replay", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=ROOT,
    )
    assert done.returncode == 0
    assert "Exit status: 0 when the replay matches the log, 1 at a divergence" in done.stdout
    assert "--partial" in done.stdout
