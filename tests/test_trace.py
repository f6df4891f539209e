"""The trace: valid Chrome Trace Event JSON, complete, and drawn as a timeline picture."""

from __future__ import annotations

import itertools
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from ivy_async import (
    Command,
    ConflictBehavior,
    Context,
    InterruptedBehavior,
    Scheduler,
)
from ivy_async.events import TickOverrun
from ivy_async.examples.demo import run_demo
from ivy_async.testing import VirtualClock
from ivy_async.trace import TraceRecorder, render_timeline

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def check_chrome_trace(data: Mapping[str, Any]) -> None:
    """The Trace Event format's JSON object flavour: required fields and their types."""
    assert isinstance(data, dict)
    assert data.get("displayTimeUnit") in ("ms", "ns")
    events = data["traceEvents"]
    assert isinstance(events, list)
    assert events
    for e in events:
        where = f"in {e!r}"
        assert isinstance(e.get("name"), str), where
        assert e["name"], where
        assert e.get("ph") in {"X", "i", "C", "M"}, where
        assert type(e.get("pid")) is int, where
        assert type(e.get("tid")) is int, where
        assert isinstance(e.get("args", {}), dict), where
        if "cat" in e:
            assert isinstance(e["cat"], str), where
        if e["ph"] == "M":
            assert e["name"] in {
                "process_name",
                "process_sort_index",
                "thread_name",
                "thread_sort_index",
            }, where
            continue
        assert isinstance(e.get("ts"), (int, float)), where
        assert e["ts"] >= 0, where
        if e["ph"] == "X":
            assert isinstance(e.get("dur"), (int, float)), where
            assert e["dur"] >= 0, where
        elif e["ph"] == "i":
            assert e.get("s") in {"g", "p", "t"}, where
        elif e["ph"] == "C":
            assert all(isinstance(v, (int, float)) for v in e["args"].values()), where
    json.loads(json.dumps(data))  # plain JSON all the way down


def tracks(data: Mapping[str, Any], pid: int) -> dict[int, str]:
    return {
        e["tid"]: e["args"]["name"]
        for e in data["traceEvents"]
        if e["ph"] == "M" and e["name"] == "thread_name" and e["pid"] == pid
    }


def bars(data: Mapping[str, Any], pid: int, track: str) -> list[tuple[str, str, float, float]]:
    """``(name, category, start s, end s)`` of the bars on one track, in time order."""
    tid = {name: tid for tid, name in tracks(data, pid).items()}[track]
    return [
        (e["name"], e["cat"], e["ts"] / 1e6, (e["ts"] + e["dur"]) / 1e6)
        for e in data["traceEvents"]
        if e["ph"] == "X" and e["pid"] == pid and e["tid"] == tid
    ]


def instants(data: Mapping[str, Any], cat: str) -> list[tuple[int, str]]:
    return [
        (e["pid"], e["name"]) for e in data["traceEvents"] if e["ph"] == "i" and e.get("cat") == cat
    ]


def assert_one_holder_at_a_time(data: Mapping[str, Any]) -> None:
    for track in tracks(data, 1).values():
        spans = sorted((s, e) for _, cat, s, e in bars(data, 1, track) if cat == "holder")
        for (_, end), (start, _) in itertools.pairwise(spans):
            assert start >= end - 1e-9, f"two holders of {track} at once"


def assert_slices_nest(data: Mapping[str, Any]) -> None:
    """On every track, two slices are disjoint or one holds the other: what a trace viewer
    needs to draw children under their composition (a partial overlap would break it)."""
    for pid in (1, 2):
        for track in tracks(data, pid).values():
            spans = [(s, e, name) for name, _, s, e in bars(data, pid, track)]
            for (s1, e1, n1), (s2, e2, n2) in itertools.combinations(spans, 2):
                disjoint = e1 <= s2 + 1e-9 or e2 <= s1 + 1e-9
                nested = (s1 <= s2 + 1e-9 and e2 <= e1 + 1e-9) or (
                    s2 <= s1 + 1e-9 and e1 <= e2 + 1e-9
                )
                assert disjoint or nested, f"{n1!r} and {n2!r} overlap on {track}"


async def test_suspension_shows_on_the_requirement_and_command_tracks(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()
    recorder = TraceRecorder(sched)
    sched.schedule(ticking(log, "driver", requires=("drive",), interrupted=SUSPEND))
    await sched.settle()
    clock.advance(1.0)
    sched.schedule(ticking(log, "align", requires=("drive",), priority=1, ticks=1))
    await sched.settle()
    clock.advance(0.5)
    await sched.tick()  # align finishes, driver resumes
    clock.advance(0.5)
    data = recorder.to_dict()
    check_chrome_trace(data)
    assert bars(data, 1, "drive") == [
        ("driver", "holder", 0.0, 1.0),
        ("align", "holder", 1.0, 1.5),
        ("driver", "holder", 1.5, 2.0),  # still holding: ends "now", marked open
    ]
    assert bars(data, 2, "driver") == [
        ("driver", "running", 0.0, 1.0),
        ("suspended", "suspended", 1.0, 1.5),
        ("driver", "running", 1.5, 2.0),
    ]
    assert instants(data, "suspension") == [(1, "driver suspended by align")]
    suspended = next(e for e in data["traceEvents"] if e.get("cat") == "suspended")
    assert suspended["args"]["by"] == "align"
    assert suspended["args"]["requires"] == ["drive"]
    open_bars = [e for e in data["traceEvents"] if e.get("args", {}).get("open")]
    assert len(open_bars) == 2  # driver's command bar and its holder bar


async def test_queue_interruption_and_rejection_are_marked(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()
    with TraceRecorder(sched) as recorder:
        sched.schedule(ticking(log, "raise", requires=("arm",), priority=1))
        await sched.settle()
        clock.advance(0.5)
        sched.schedule(ticking(log, "lower", requires=("arm",), priority=1, ticks=1))
        sched.schedule(
            ticking(log, "shoot", requires=("arm",), priority=1, conflict=ConflictBehavior.QUEUE)
        )
        sched.schedule(ticking(log, "stow", requires=("arm",)))
        await sched.settle()
        clock.advance(0.5)
        await sched.tick()
    data = recorder.to_dict()
    check_chrome_trace(data)
    assert [(name, cat) for name, cat, _, _ in bars(data, 2, "shoot")] == [
        ("queued", "queued"),
        ("shoot", "running"),
    ]
    assert instants(data, "interruption") == [
        (2, "raise interrupted by lower"),
        (1, "raise interrupted by lower"),
    ]
    assert instants(data, "rejection") == [
        (2, "stow rejected: lower holds arm"),
        (1, "stow rejected: lower holds arm"),
    ]
    assert_one_holder_at_a_time(data)


async def test_failures_and_overruns_are_marked(clock: VirtualClock, tmp_path: Path) -> None:
    async def body(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("encoder unplugged")

    def stop(condition: object) -> None:
        raise RuntimeError("motor controller offline")

    async with Scheduler(period=None, clock=clock) as sched:
        recorder = TraceRecorder(sched)
        run = sched.schedule(Command(body, name="arm pid", requires=("arm",), on_end=stop))
        await sched.tick()
        await run.wait()
        sched.events.emit(
            TickOverrun(sched.time, None, tick=1, period=0.02, actual=0.05, slowest=(("x", 0.04),))
        )
    data = recorder.to_dict()
    check_chrome_trace(data)
    failures = [e for e in data["traceEvents"] if e.get("cat") == "failure"]
    assert {e["pid"] for e in failures} == {1, 2}
    assert failures[0]["args"]["exception"] == "RuntimeError('encoder unplugged')"
    assert failures[0]["args"]["scheduled_at"] == run.scheduled_at
    assert failures[-1]["args"]["what"] == "raised in end(ERROR)"
    (overrun,) = [e for e in data["traceEvents"] if e.get("cat") == "overrun"]
    assert overrun["s"] == "g"
    assert overrun["args"]["slowest"] == [["x", 40.0]]
    assert render_timeline(data, tmp_path / "failure.png").rows == ("arm",)


async def test_ticks_are_markers_and_a_counter(sched: Scheduler, clock: VirtualClock) -> None:
    recorder = TraceRecorder(sched)
    quiet = TraceRecorder(sched, ticks=False)
    for _ in range(3):
        await sched.tick()
        clock.advance(0.02)
    data = recorder.to_dict()
    check_chrome_trace(data)
    assert [name for _, name in instants(data, "tick")] == ["tick 1", "tick 2", "tick 3"]
    counters = [e for e in data["traceEvents"] if e["ph"] == "C"]
    assert [e["ts"] for e in counters] == [0.0, 20000.0, 40000.0]
    assert tracks(data, 3) == {1: "ticks"}
    assert instants(quiet.to_dict(), "tick") == []


async def test_two_commands_with_one_name_get_a_track_each(sched: Scheduler) -> None:
    recorder = TraceRecorder(sched)
    sched.schedule(ticking(Log(), "spin", requires=("intake",)))
    sched.schedule(ticking(Log(), "spin", requires=("shooter",)))
    assert sorted(tracks(recorder.to_dict(), 2).values()) == ["spin", "spin (2)"]


async def test_the_demo_trace_is_valid_and_complete(tmp_path: Path) -> None:
    result = await run_demo(out_dir=tmp_path, echo=lambda line: None)
    assert result.trace_path == (tmp_path / "demo-trace.json").resolve()
    with open(result.trace_path) as f:
        data = json.load(f)
    check_chrome_trace(data)
    assert list(tracks(data, 1).values()) == ["drivetrain", "arm", "shooter"]
    assert set(tracks(data, 2).values()) == {
        "driver control",
        "auto-align",
        "raise arm",
        "lower arm",
        "shoot",
        "stow arm",
        "vision align",
    }
    cats = {e.get("cat") for e in data["traceEvents"]}
    assert {"holder", "running", "queued", "suspended", "tick"} <= cats
    assert {"interruption", "suspension", "rejection", "failure"} <= cats
    assert [name for name, *_ in bars(data, 1, "drivetrain")] == [
        "driver control",
        "auto-align",
        "driver control",
        "vision align",
        "driver control",
    ]
    assert [name for name, cat, *_ in bars(data, 1, "arm") if cat == "holder"] == [
        "raise arm",
        "lower arm",
        "shoot",
        "raise arm",
    ]
    # The composition's children, nested under its bar on the requirements they need.
    assert [name for name, cat, *_ in bars(data, 1, "shooter") if cat == "child"] == [
        "(spin up & aim arm)",
        "spin up",
        "feed",
    ]
    assert_one_holder_at_a_time(data)
    assert_slices_nest(data)
    ticks = instants(data, "tick")
    assert len(ticks) == result.snapshot.ticks.count == 450
    assert data["otherData"]["end_time"] == pytest.approx(9.0)


async def test_the_timeline_png_has_a_row_per_requirement(tmp_path: Path) -> None:
    result = await run_demo(out_dir=tmp_path, echo=lambda line: None)
    assert result.timeline_path == (tmp_path / "demo-timeline.png").resolve()
    assert result.rows == ("drivetrain", "arm", "shooter")
    png = result.timeline_path.read_bytes()
    assert png.startswith(PNG_MAGIC)
    width = int.from_bytes(png[16:20], "big")
    height = int.from_bytes(png[20:24], "big")
    assert width == 1100  # 10 in at 110 dpi: legible at a docs page's width
    assert height > 300
    again = render_timeline(result.trace_path, tmp_path / "again.svg", title="redrawn")
    assert again.rows == result.rows
    assert "vision align" in again.commands
    assert (tmp_path / "again.svg").read_text().lstrip().startswith("<?xml")


async def test_an_empty_recording_still_draws(sched: Scheduler, tmp_path: Path) -> None:
    recorder = TraceRecorder(sched)
    check_chrome_trace(recorder.to_dict())
    picture = recorder.render(tmp_path / "empty.png")
    assert picture.rows == ()
    assert picture.path.read_bytes().startswith(PNG_MAGIC)
    saved = recorder.save(tmp_path / "empty.json")
    assert json.loads(saved.read_text())["traceEvents"]
    assert render_timeline(json.loads(saved.read_text()), tmp_path / "e.png").rows == ()


# -- a SyncScheduler (an IvyRobot's) is recorded too ---------------------------------------------


def test_a_sync_scheduler_is_recorded_and_saved(tmp_path: Path) -> None:
    from ivy_async.sync import SyncScheduler

    clock = VirtualClock()
    log = Log()
    with SyncScheduler(clock=clock) as sched, TraceRecorder(sched) as recorder:
        sched.schedule(ticking(log, "driver", requires=("drive",), interrupted=SUSPEND))
        for _ in range(50):
            clock.advance(0.02)
            sched.tick()
        sched.schedule(ticking(log, "align", requires=("drive",), priority=1, ticks=1))
        clock.advance(0.02)
        sched.tick()  # align's one tick: it finishes, driver resumes
        path = recorder.save(tmp_path / "match-trace.json")
    data = json.loads(path.read_text(encoding="utf-8"))
    check_chrome_trace(data)
    assert data["otherData"]["clock"].startswith("VirtualClock(")
    assert [(name, s, e) for name, cat, s, e in bars(data, 1, "drive") if cat == "holder"] == [
        ("driver", 0.0, pytest.approx(1.0)),
        ("align", pytest.approx(1.0), pytest.approx(1.02)),
        ("driver", pytest.approx(1.02), pytest.approx(1.02)),
    ]


def test_a_closed_sync_scheduler_or_another_object_is_refused_at_once() -> None:
    from ivy_async import IvyTypeError, SchedulerNotRunningError
    from ivy_async.sync import SyncScheduler

    sched = SyncScheduler(clock=VirtualClock())
    sched.close()
    with pytest.raises(SchedulerNotRunningError, match=r"^TraceRecorder: <SyncScheduler .*closed"):
        TraceRecorder(sched)
    with pytest.raises(
        IvyTypeError,
        match=r"^TraceRecorder: expected a Scheduler or a SyncScheduler, got 3 \(int\)$",
    ):
        TraceRecorder(3)  # type: ignore[arg-type]
