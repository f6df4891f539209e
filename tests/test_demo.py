"""The demo: ``python -m ivy_async demo`` plays the scripted match end to end."""

from __future__ import annotations

import io
import json
import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest
from rich.console import Console

from ivy_async import RunState
from ivy_async.__main__ import main
from ivy_async.events import Ended, Failed, Queued, Rejected, Resumed, Suspended
from ivy_async.examples.demo import MATCH_LENGTH, CameraError, Robot, run_demo

pytestmark = pytest.mark.anyio


async def test_the_match_shows_every_arbitration_case(tmp_path: Path) -> None:
    lines: list[str] = []
    result = await run_demo(out_dir=tmp_path, echo=lines.append)
    text = "\n".join(lines)
    for expected in (
        "driver control suspended by auto-align",
        "driver control resumed",
        "raise arm interrupted by lower arm",
        "shoot queued behind lower arm",
        "stow arm rejected: shoot holds arm",
        "vision align FAILED: CameraError: camera disconnected",
        "gamepad: A pressed: auto-align",
        "match over",
    ):
        assert expected in text
    assert lines == result.lines
    assert "(command created at demo.py:" in text
    kinds = {type(e) for e in result.events}
    assert {Suspended, Resumed, Queued, Rejected, Failed, Ended} <= kinds
    failed = next(e for e in result.events if isinstance(e, Failed))
    assert isinstance(failed.exception, CameraError)
    assert result.robot.shooter.notes == 1
    assert result.robot.arm.angle > 90  # the last raise finished
    assert result.snapshot.time == pytest.approx(MATCH_LENGTH)
    assert [r.name for r in result.snapshot.running] == ["driver control"]
    ends = [e for e in result.events if isinstance(e, Ended)]
    assert ends[-1].name in {"driver control"}
    assert ends[-1].state is RunState.INTERRUPTED  # ended by leaving the scheduler


def test_main_writes_both_files_into_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    trace = tmp_path / "demo-trace.json"
    timeline = tmp_path / "demo-timeline.png"
    assert f"wrote {trace}" in out
    assert f"wrote {timeline}" in out
    assert "rows: drivetrain, arm, shooter" in out
    assert "450 ticks" in out
    assert json.loads(trace.read_text())["traceEvents"]
    assert timeline.read_bytes().startswith(b"\x89PNG")


def test_main_on_trio_with_logging_elsewhere(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "match" / "one"  # made if missing
    assert main(["demo", "--backend", "trio", "--out", str(out), "--log", "warning"]) == 0
    assert (out / "demo-trace.json").exists()
    assert "vision align FAILED" in capsys.readouterr().out


async def test_the_live_view_shows_the_snapshot(tmp_path: Path) -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, width=120, force_terminal=False)
    result = await run_demo(out_dir=tmp_path, live=True, console=console, match_length=4.0)
    out = buffer.getvalue()
    assert "shoot queued behind lower arm" in out  # the log scrolls above the view
    assert "spin up, aim arm" in out  # the view shows what the composition runs inside
    assert "requirement" in out
    assert "notes scored: 0" in out  # the robot's status under the tables
    assert result.timeline_path is not None


async def test_realtime_runs_at_wall_speed_and_shows_match_time(tmp_path: Path) -> None:
    buffer = io.StringIO()
    console = Console(file=buffer, width=120, force_terminal=False)
    result = await run_demo(
        out_dir=tmp_path, realtime=True, live=True, console=console, match_length=0.1
    )
    assert result.snapshot.ticks.count == 5
    assert result.trace_path.exists()
    # match time, not the monotonic clock's (under a second: a loaded machine may oversleep)
    assert re.search(r"ivy_async at 0\.\d\d s", buffer.getvalue())


def test_the_command_line_prints_no_traceback_for_the_deliberate_failure(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "ivy_async", "demo", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    assert "vision align FAILED" in done.stdout
    assert done.stderr == ""
    assert (tmp_path / "demo-timeline.png").exists()


async def test_without_logging_configured_the_demo_silences_the_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(logging.getLogger(), "handlers", [])
    ivy_logger = logging.getLogger("ivy_async")
    monkeypatch.setattr(ivy_logger, "handlers", [])
    await run_demo(out_dir=tmp_path, echo=lambda line: None, match_length=0.1)
    assert ivy_logger.handlers == []
    assert ivy_logger.propagate


def test_subsystems_name_themselves_in_messages() -> None:
    robot = Robot()
    assert [repr(s) for s in (robot.drivetrain, robot.arm, robot.shooter)] == [
        "drivetrain",
        "arm",
        "shooter",
    ]


# -- the docs' pictures (ivy_async.examples.pictures) ----------------------------------------------

ROOT = Path(__file__).resolve().parent.parent
PICTURES = ("arm-override.png", "arm-queue.png", "arm-suspend.png", "binding-actions.png")
LOOP_PICTURE = "ivy-robot-loop.png"


def _draw(command: list[str], folder: Path) -> list[str]:
    """Run a picture script into ``folder``; the names of the files it says it drew."""
    result = subprocess.run(
        [sys.executable, *command, str(folder / "img")],
        cwd=folder,  # NetworkTables writes its file here
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return sorted(Path(line).name for line in result.stdout.splitlines() if line.endswith(".png"))


def test_the_pictures_script_draws_every_picture_the_docs_show(tmp_path: Path) -> None:
    drawn = _draw(["-m", "ivy_async.examples.pictures"], tmp_path)
    assert drawn == sorted(PICTURES)
    _check_pictures(tmp_path, PICTURES)


@pytest.mark.timeout(120, method="thread")  # stepTiming blocks in C: only a thread can time it out
def test_the_robot_loop_picture_is_recorded_from_an_ivy_robot(tmp_path: Path) -> None:
    pytest.importorskip("commands2", reason="the loop picture runs an IvyRobot (robotpy extra)")
    assert _draw([str(ROOT / "examples" / "ivy_robot_loop.py")], tmp_path) == [LOOP_PICTURE]
    _check_pictures(tmp_path, (LOOP_PICTURE,))
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "ivy_robot_loop", ROOT / "examples" / "ivy_robot_loop.py"
    )
    assert spec is not None
    assert spec.loader is not None
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    order = [what for loop, _, what in script.record_loops(4) if loop == 2]
    assert order == [
        "your teleopPeriodic()",
        "your robotPeriodic()",
        "commands2 subsystem periodic()",
        "commands2 command execute()",
        "ivy_async Subsystem periodic()",
        "ivy_async binding polled",
        "ivy_async command body (slice)",
    ]


def _check_pictures(folder: Path, names: tuple[str, ...]) -> None:
    pages = "\n".join(p.read_text(encoding="utf-8") for p in (ROOT / "docs").glob("*.md"))
    for name in names:
        assert (folder / "img" / name).read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
        assert (ROOT / "docs" / "img" / name).is_file(), f"commit docs/img/{name}"
        assert f"img/{name}" in pages, f"no docs page shows img/{name}"


@pytest.mark.parametrize(
    ("scene", "marks"),
    [
        ("arm-override.png", {"interruption"}),
        ("arm-queue.png", {"queued"}),
        ("arm-suspend.png", {"suspension", "suspended"}),
    ],
)
def test_each_arm_picture_shows_its_outcome(
    scene: str, marks: set[str], anyio_backend: str
) -> None:
    import anyio

    from ivy_async.examples.pictures import ARM_SCENES, SCENE_LENGTH, _play_arm_scene

    (played,) = [s for s in ARM_SCENES if s.file == scene]
    trace = anyio.run(_play_arm_scene, played, backend=anyio_backend)
    categories = {e.get("cat") for e in trace["traceEvents"]}
    outcomes = {"interruption", "queued", "suspension", "suspended"}
    assert categories & outcomes == marks
    holders = [e["name"] for e in trace["traceEvents"] if e.get("cat") == "holder"]
    expected = ["raise arm", "lower arm", "raise arm"] if "suspended" in marks else None
    assert holders == (expected or ["raise arm", "lower arm"])
    assert trace["otherData"]["end_time"] == pytest.approx(SCENE_LENGTH)


def test_the_binding_picture_samples_each_action_as_the_binding_table_says(
    anyio_backend: str,
) -> None:
    import anyio

    from ivy_async.examples.pictures import _play_binding, _spans

    def spans(action: str) -> list[tuple[float, float]]:
        got = _spans(anyio.run(_play_binding, action, backend=anyio_backend))
        return [(round(start, 2), round(length, 2)) for start, length in got]

    assert spans("rise") == [(0.2, 0.3), (1.0, 0.3)]  # the 0.3 s command, from each press
    assert spans("fall") == [(0.7, 0.3), (1.8, 0.3)]  # ... and from each release
    assert spans("rise_to_fall") == [(0.2, 0.5), (1.0, 0.8)]  # while held
    # while released, from the first release (the value before the first tick counts as False)
    assert spans("fall_to_rise") == [(0.7, 0.3), (1.8, 0.82)]
    assert spans("toggle_rise") == [(0.2, 0.8)]  # on at the first press, off at the second
    assert spans("toggle_fall") == [(0.7, 1.1)]  # on at the first release, off at the second
