"""The timeline picture: every bar is named somewhere, and a rejection says who was refused.

A bar's name goes inside it when it fits, else beside it when the gap to its neighbour on that
line fits, else a number over the bar that the legend spells out. These tests read the drawn
matplotlib figure (its texts and its legend), from traces built by hand and from a recorder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from ivy_async import Scheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytest.importorskip("matplotlib")

from ivy_async._chrome import COMMANDS_PID, REQUIREMENTS_PID
from ivy_async._timeline import figure
from ivy_async.trace import TraceRecorder, render_timeline

pytestmark = pytest.mark.anyio


def _track(tid: int, name: str) -> list[dict[str, Any]]:
    return [
        {"ph": "M", "pid": REQUIREMENTS_PID, "tid": tid, "name": "thread_name",
         "args": {"name": name}},
        {"ph": "M", "pid": REQUIREMENTS_PID, "tid": tid, "name": "thread_sort_index",
         "args": {"sort_index": tid}},
    ]  # fmt: skip


def _holder(name: str, start: float, stop: float, tid: int = 1) -> dict[str, Any]:
    return {
        "ph": "X", "pid": REQUIREMENTS_PID, "tid": tid, "name": name, "cat": "holder",
        "ts": start * 1e6, "dur": (stop - start) * 1e6, "args": {"command": name, "run": name},
    }  # fmt: skip


def _texts(data: dict[str, Any]) -> tuple[list[Any], list[str], Any]:
    fig, picture = figure(data, None)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    return list(picture.ax.texts), legend, picture


def test_a_bar_that_fits_its_name_has_it_inside() -> None:
    data = {"traceEvents": [*_track(1, "arm"), _holder("hold arm", 0.0, 10.0)]}
    texts, _, picture = _texts(data)
    (text,) = texts
    assert (text.get_text(), text.get_position(), text.get_ha()) == (
        "hold arm",
        (5.0, 0.175),
        "center",
    )
    assert picture.named == [("hold arm", "inside")]


def test_a_narrow_bar_is_named_beside_it_where_there_is_room() -> None:
    data = {
        "traceEvents": [
            *_track(1, "arm"),
            *_track(2, "claw"),
            _holder("hold arm", 0.0, 5.0),
            _holder("arm stop", 5.0, 5.02),  # an instant command: far too narrow for its name
            _holder("grip", 0.0, 10.0, tid=2),  # the picture goes on to 10 s
        ]
    }
    texts, legend, picture = _texts(data)
    beside = next(t for t in texts if t.get_text() == "arm stop")
    assert beside.get_ha() == "left"
    assert beside.get_position()[0] > 5.02  # right of the bar, in the free space after it
    assert picture.named == [("hold arm", "inside"), ("arm stop", "beside"), ("grip", "inside")]
    assert not any(" at " in t for t in legend)


def test_a_narrow_bar_with_no_room_beside_it_is_numbered_and_in_the_legend() -> None:
    data = {
        "traceEvents": [
            *_track(1, "arm"),
            _holder("hold arm", 0.0, 5.0),
            _holder("arm stop", 5.0, 5.02),
            _holder("score", 5.02, 10.0),
        ]
    }
    texts, legend, picture = _texts(data)
    assert "1" in [t.get_text() for t in texts]
    assert "arm stop at 5.00 s" in legend
    assert ("arm stop", "tag") in picture.named
    assert [n for n, how in picture.named if how == "inside"] == ["hold arm", "score"]


def test_a_narrow_bar_can_be_named_to_its_left() -> None:
    data = {
        "traceEvents": [
            *_track(1, "arm"),
            _holder("arm stop", 4.98, 5.0),
            _holder("score", 5.0, 10.0),
        ]
    }
    texts, _, _ = _texts(data)
    left = next(t for t in texts if t.get_text() == "arm stop")
    assert left.get_ha() == "right"
    assert left.get_position()[0] < 4.98


def test_a_queued_claim_too_short_for_its_name_is_still_named() -> None:
    queued = {
        "ph": "X", "pid": COMMANDS_PID, "tid": 3, "name": "queued", "cat": "queued",
        "ts": 2.0e6, "dur": 0.02e6, "args": {"command": "stow", "requires": ["arm"]},
    }  # fmt: skip
    data = {"traceEvents": [*_track(1, "arm"), _holder("hold arm", 0.0, 10.0), queued]}
    texts, _, picture = _texts(data)
    assert ("stow (queued)", "beside") in picture.named
    assert "stow (queued)" in [t.get_text() for t in texts]


def _rejection(command: str, at: float) -> dict[str, Any]:
    return {
        "ph": "i", "s": "t", "pid": REQUIREMENTS_PID, "tid": 1, "cat": "rejection",
        "name": f"{command} rejected", "ts": at * 1e6, "args": {"command": command, "by": "x"},
    }  # fmt: skip


def test_a_rejection_names_the_refused_command_once_per_stretch() -> None:
    # A button held down: the same command refused at every tick writes its name once.
    refusals = [_rejection("stow", 1.0 + 0.02 * i) for i in range(10)]
    later = _rejection("stow", 8.0)
    other = _rejection("climb", 1.02)
    data = {
        "traceEvents": [*_track(1, "arm"), _holder("hold arm", 0.0, 10.0), *refusals, later, other]
    }
    texts, _, picture = _texts(data)
    assert [t.get_text() for t in texts].count("stow") == 2
    assert [t.get_text() for t in texts].count("climb") == 1
    assert sum(1 for line in picture.ax.lines if line.get_marker() == "o") == 12


async def test_a_recorded_rejection_is_drawn_with_the_name(
    sched: Scheduler, clock: VirtualClock, tmp_path: Path
) -> None:
    log = Log()
    with TraceRecorder(sched) as recorder:
        sched.schedule(ticking(log, "raise", requires=("arm",), priority=1))
        await sched.settle()
        clock.advance(0.5)
        sched.schedule(ticking(log, "stow", requires=("arm",)))
        await sched.settle()
        clock.advance(0.5)
        await sched.tick()
    texts, _, picture = _texts(recorder.to_dict())
    assert ("stow", "marker") in picture.named
    assert "stow" in [t.get_text() for t in texts]
    assert render_timeline(recorder, tmp_path / "rejected.png").rows == ("arm",)


def test_a_narrow_child_is_named_beside_it_inside_its_parent_or_numbered() -> None:
    def child(name: str, start: float, stop: float) -> dict[str, Any]:
        return {**_holder(name, start, stop), "cat": "child", "args": {"depth": 1, "run": "auto"}}

    data = {
        "traceEvents": [
            *_track(1, "drive"),
            _holder("auto", 0.0, 10.0),
            child("drive out", 0.0, 4.0),
            child("turn", 4.0, 4.02),  # room after it, inside auto's bar
            child("score", 6.0, 9.99),
            child("stop", 9.99, 10.0),  # no room: auto's bar ends here
        ]
    }
    _, legend, picture = _texts(data)
    assert ("turn", "beside") in picture.named
    assert ("stop", "tag") in picture.named
    assert "stop at 9.99 s" in legend
