"""ivy_async.replay: record a match, replay it through the same code, name the first divergence.

Every scenario here uses string requirements and declares its commands in a fixed order, so its
decisions do not depend on hash order; each runs on asyncio and trio.
"""

from __future__ import annotations

import copy
import logging
import subprocess
import sys
from collections.abc import Callable
from dataclasses import field
from pathlib import Path

import anyio
import pytest
import wpiutil

from ivy_async import (
    Command,
    Context,
    InterruptedBehavior,
    IvyError,
    Scheduler,
    Subsystem,
    sequential,
)
from ivy_async import replay as rp
from ivy_async.events import TickOverrun
from ivy_async.replay._format import read_log
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio


@rp.inputs
class Pose:
    x: float = 0.0
    y: float = 0.0


@rp.inputs
class DriverInputs:
    align: bool = False
    stick: float = 0.0
    mode: str = "teleop"
    counts: list[int] = field(default_factory=list)
    axes: tuple[float, ...] = ()
    pose: Pose = field(default_factory=Pose)


def script(k: int, pad: DriverInputs) -> None:
    """What the (simulated) hardware reads in loop ``k`` of a recording."""
    pad.align = 20 <= k < 23
    pad.stick = round(k / 50, 3)
    pad.mode = "auto" if k < 10 else "teleop"
    pad.counts = [k // 10, 7]
    pad.axes = (0.5, k * 0.25)
    pad.pose.x = k * 0.1
    pad.pose.y = 2.0


async def program(
    log: rp.Log,
    *,
    align_priority: int = 2,
    loops: int = 60,
    gain: float = 12.0,
    seen: list[DriverInputs] | None = None,
) -> None:
    """A small robot: a suspendable default drive command, and an align command on a button."""
    pad = DriverInputs()

    async def drive(ctx: Context) -> None:
        while True:
            log.output("Drive/volts", pad.stick * gain)
            await ctx.tick()

    async def align(ctx: Context) -> None:
        log.output("Drive/aligning", True)
        await ctx.sleep(0.1)
        log.output("Drive/aligning", False)

    drive_cmd = Command(
        drive, name="drive", requires=("drivetrain",), interrupted=InterruptedBehavior.SUSPEND
    )
    align_cmd = Command(align, name="align", requires=("drivetrain",), priority=align_priority)
    async with Scheduler(period=None, clock=log.clock) as sched:
        log.attach(sched)
        sched.set_default("drivetrain", drive_cmd)
        sched.bind(lambda: pad.align).rise(align_cmd)
        k = 0
        while log.cycle() and k < loops:
            if log.recording:
                script(k, pad)
            log.inputs("Driver", pad)
            if seen is not None:
                seen.append(copy.deepcopy(pad))
            await sched.tick()
            k += 1
            await log.clock.sleep_until(sched.time + 0.02)


async def record_program(path: Path, **options: object) -> None:
    with rp.record(path, clock=VirtualClock()) as log:
        await program(log, **options)  # type: ignore[arg-type]


async def replay_program(path: Path, out: Path | None, **options: object) -> rp.Log:
    with rp.replay(path, output=out) as log:
        await program(log, **options)  # type: ignore[arg-type]
    return log


# -- the round trip ------------------------------------------------------------------------------


async def test_a_replay_of_the_same_code_matches_the_recording(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog")
    await replay_program(tmp_path / "match.wpilog", tmp_path / "replay.wpilog")
    comparison = rp.compare(tmp_path / "match.wpilog", tmp_path / "replay.wpilog")
    assert comparison.divergence is None, str(comparison)
    assert comparison.cycles == 61  # 60 loops, and the cycle the loop ended in
    assert comparison.matched
    assert "they match, 61 cycles compared" in str(comparison)


async def test_replaying_overwrites_every_field_with_the_recorded_values(tmp_path: Path) -> None:
    recorded: list[DriverInputs] = []
    replayed: list[DriverInputs] = []
    with rp.record(tmp_path / "m.wpilog", clock=VirtualClock()) as log:
        await program(log, seen=recorded)
    with rp.replay(tmp_path / "m.wpilog") as log:
        await program(log, seen=replayed)  # the script does not run: only the log fills `pad`
    assert replayed == recorded
    assert isinstance(replayed[5].counts, list)
    assert isinstance(replayed[5].axes, tuple)
    assert replayed[31].pose == Pose(x=31 * 0.1, y=2.0)


async def test_a_changed_priority_diverges_at_the_decision_it_changes(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog")
    await replay_program(tmp_path / "match.wpilog", tmp_path / "replay.wpilog", align_priority=-1)
    comparison = rp.compare(tmp_path / "match.wpilog", tmp_path / "replay.wpilog")
    d = comparison.divergence
    assert d is not None
    assert (d.cycle, d.time, d.key) == (20, 0.4, "ivy_async/Decisions")
    assert d.expected == rp.Decision("suspended", 0, "drive", 1, "align", "drivetrain")
    assert d.actual == rp.Decision("rejected", 1, "align", 0, "drive", "drivetrain")
    report = str(comparison)
    assert "first divergence at cycle 20 (t = 0.400 s), key 'ivy_async/Decisions'" in report
    assert "expected: #0 'drive' suspended by #1 'align' over drivetrain" in report
    assert "actual:   #1 'align' rejected: #0 'drive' over drivetrain" in report
    assert "cause: 'align' (#1); requirement: drivetrain" in report
    assert "outside the replay bubble" in report
    assert comparison.cycles == 20


async def test_a_changed_output_diverges_at_its_key(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog")
    log = await replay_program(tmp_path / "match.wpilog", None, gain=13.0)
    comparison = rp.compare(tmp_path / "match.wpilog", log)  # a Log object compares too
    d = comparison.divergence
    assert d is not None
    assert (d.cycle, d.key, d.expected, d.actual) == (1, "Drive/volts", 0.24, 0.26)
    assert "expected: 0.24\n  actual:   0.26" in str(comparison)


async def test_a_log_that_ends_before_the_other_is_a_divergence(tmp_path: Path) -> None:
    await record_program(tmp_path / "long.wpilog", loops=30)
    await record_program(tmp_path / "short.wpilog", loops=20)
    comparison = rp.compare(tmp_path / "long.wpilog", tmp_path / "short.wpilog")
    d = comparison.divergence
    assert d is not None
    # The short one ends its loop in cycle 20 (its shutdown there), the long one goes on.
    assert d.cycle == 20
    assert "ends first" in str(comparison) or d.key != "Timestamp"


async def test_shutdown_decisions_belong_to_the_last_cycle(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog", loops=5)
    data = read_log(tmp_path / "match.wpilog")
    last = data.cycles[-1]
    assert len(data.cycles) == 6
    assert [(d.kind, d.name, d.detail) for d in last.decisions] == [
        ("ended", "drive", "interrupted")
    ]
    log = await replay_program(tmp_path / "match.wpilog", None, loops=5)
    assert [(d.kind, d.name) for d in log._stream[-1].decisions] == [("ended", "drive")]


async def test_run_ids_count_runs_in_the_order_the_log_first_sees_them(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog")
    decisions = [d for c in read_log(tmp_path / "match.wpilog").cycles for d in c.decisions]
    assert [(d.kind, d.run, d.name) for d in decisions[:3]] == [
        ("scheduled", 0, "drive"),
        ("started", 0, "drive"),
        ("scheduled", 1, "align"),
    ]
    assert decisions[1].requirements == "drivetrain"


# -- the file ----------------------------------------------------------------------------------


async def test_only_changed_values_are_written(tmp_path: Path) -> None:
    await record_program(tmp_path / "match.wpilog")
    cycles = read_log(tmp_path / "match.wpilog").cycles
    written = [{name for key, name, _ in c.inputs} for c in cycles]
    assert written[0] == {"align", "stick", "mode", "counts", "axes", "pose/x", "pose/y"}
    assert "pose/y" not in set().union(*written[1:])  # 2.0 every cycle: written once
    assert sum("mode" in w for w in written) == 2  # "auto", then "teleop" from cycle 10
    assert all("stick" in w for w in written[1:60])
    volts = [value for c in cycles for key, value in c.outputs if key == "Drive/volts"]
    assert len(volts) == len(set(volts))


async def test_the_log_records_its_version_schemas_and_metadata(tmp_path: Path) -> None:
    with rp.record(tmp_path / "m.wpilog", clock=VirtualClock()) as log:
        log.metadata("event", "2026 test event")
        log.metadata("event", "2026 test event")  # the same again is fine
        with pytest.raises(ValueError, match=r"already recorded as '2026 test event'"):
            log.metadata("event", "another")
        await program(log, loops=3)
    data = read_log(tmp_path / "m.wpilog")
    from ivy_async import __version__

    assert data.version == __version__
    assert data.metadata == {"event": "2026 test event"}
    assert data.schemas["Driver"]["class"] == "DriverInputs"
    assert data.schemas["Driver"]["fields"]["counts"] == "int64[]"
    assert data.schemas["Driver"]["fields"]["pose/x"] == "double"
    assert data.table == "RealOutputs"
    with rp.replay(tmp_path / "m.wpilog", output=tmp_path / "r.wpilog") as replayed:
        assert replayed.recorded_metadata == {"event": "2026 test event"}
        await program(replayed, loops=3)
    assert read_log(tmp_path / "r.wpilog").table == "ReplayOutputs"


def test_the_entries_are_named_as_advantagekit_names_them(tmp_path: Path) -> None:
    async def main() -> None:
        await record_program(tmp_path / "m.wpilog", loops=3)

    anyio.run(main)
    from wpiutil.log import DataLogReader

    names = {
        r.getStartData().name for r in DataLogReader(str(tmp_path / "m.wpilog")) if r.isStart()
    }
    assert {
        "/Timestamp",
        "/Driver/stick",
        "/Driver/pose/x",
        "/RealOutputs/Drive/volts",
        "/RealOutputs/ivy_async/Decisions",
        "/ivy_async/Version",
        "/ivy_async/Schema/Driver",
    } <= names


async def test_timing_reports_are_kept_apart_and_never_compared(tmp_path: Path) -> None:
    async def with_overrun(log: rp.Log) -> None:
        async with Scheduler(period=None, clock=log.clock) as sched:
            log.attach(sched)
            while log.cycle() and log.cycle_index < 5:
                if log.cycle_index == 2 and log.recording:
                    sched.events.emit(
                        TickOverrun(sched.time, None, tick=2, period=0.02, actual=1.0)
                    )
                await sched.tick()
                await log.clock.sleep_until(sched.time + 0.02)

    with rp.record(tmp_path / "slow.wpilog", clock=VirtualClock()) as log:
        await with_overrun(log)
    with rp.replay(tmp_path / "slow.wpilog", output=tmp_path / "fast.wpilog") as log:
        await with_overrun(log)
    timing = [t for c in read_log(tmp_path / "slow.wpilog").cycles for t in c.timing]
    assert timing == ["tick 2 overran: 1000.0 ms for a 20.0 ms period; slowest: no slice"]
    assert not any(c.timing for c in read_log(tmp_path / "fast.wpilog").cycles)
    assert rp.compare(tmp_path / "slow.wpilog", tmp_path / "fast.wpilog").matched


def test_a_large_log_is_flushed_by_size_and_never_blocks(tmp_path: Path) -> None:
    # robotpy-wpiutil's writer blocks for good once ~1-2 MB are unflushed; 6 MB in 300 cycles
    # (more than the time-based flush would let through between two flushes) must not hang.
    code = f"""
from ivy_async import replay
from ivy_async.testing import VirtualClock
clock = VirtualClock()
with replay.record({str(tmp_path / "big.wpilog")!r}, clock=clock) as log:
    for k in range(300):
        log.cycle()
        log.output("blob", str(k) * (20_000 // len(str(k))))
        clock.advance(0.02)
print("done")
"""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.stdout.strip() == "done", done.stderr
    assert (tmp_path / "big.wpilog").stat().st_size > 5_000_000
    assert len(read_log(tmp_path / "big.wpilog").cycles) == 300


# -- periodic and sync schedulers ------------------------------------------------------------


class Inputs(Subsystem):
    """A subsystem whose periodic() reads its inputs (once per tick, before the bindings)."""

    def __init__(self, read: Callable[[], None]) -> None:
        super().__init__(name="inputs")
        self._read = read

    def periodic(self) -> None:
        self._read()


async def periodic_program(log: rp.Log) -> None:
    pad = DriverInputs()

    def read_inputs() -> None:
        if log.recording:
            pad.align = log.cycle_index in (5, 6)
        log.inputs("Driver", pad)

    async def align(ctx: Context) -> None:
        await ctx.sleep(0.06)

    align_cmd = Command(align, name="align", requires=("drivetrain",), priority=2)

    timer = Command(align, name="timer", requires=("clock",))
    # Four runs of `timer` one after the other, each scheduled on its own (a proxy): decided
    # inside the scheduler's ticks. (A host task that schedules between ticks races the loop,
    # and trio randomises that race on purpose.)
    timers = sequential(*(timer.proxy() for _ in range(4))).named("timers")

    async with Scheduler(period=0.02, clock=log.clock) as sched:
        log.attach(sched, cycle_each_tick=True)
        Inputs(read_inputs).register(sched)  # its periodic() reads the inputs, in the cycle
        sched.bind(lambda: pad.align).rise(align_cmd)
        await sched.schedule(timers).wait()
        if not log.recording:
            await log.wait_exhausted()  # the same program; replaying, up to the log's end


async def test_a_periodic_scheduler_begins_a_cycle_at_each_tick(tmp_path: Path) -> None:
    with anyio.fail_after(30):
        with rp.record(tmp_path / "p.wpilog", clock=VirtualClock()) as log:
            await periodic_program(log)
        recorded = log.cycles
        with rp.replay(tmp_path / "p.wpilog", output=tmp_path / "pr.wpilog") as replayed:
            await periodic_program(replayed)
    assert recorded >= 12
    assert replayed.cycles == recorded
    comparison = rp.compare(tmp_path / "p.wpilog", tmp_path / "pr.wpilog")
    assert comparison.matched, str(comparison)
    names = {d.name for c in read_log(tmp_path / "p.wpilog").cycles for d in c.decisions}
    assert names == {"timers", "timer", "align"}


def test_a_sync_scheduler_is_logged_too(tmp_path: Path) -> None:
    def run(log: rp.Log) -> None:
        pad = DriverInputs()

        async def align(ctx: Context) -> None:
            await ctx.sleep(0.04)

        with SyncScheduler(clock=log.clock) as sched:
            log.attach(sched)
            sched.bind(lambda: pad.align).rise(Command(align, name="align", requires=("arm",)))
            while log.cycle() and log.cycle_index < 30:
                if log.recording:
                    script(log.cycle_index, pad)
                log.inputs("Driver", pad)
                sched.tick()
                if log.recording:
                    clock.advance(0.02)

    clock = VirtualClock()
    with rp.record(tmp_path / "s.wpilog", clock=clock) as log:
        run(log)
    with rp.replay(tmp_path / "s.wpilog") as replayed:
        run(replayed)
    assert rp.compare(tmp_path / "s.wpilog", replayed).matched
    kinds = [d.kind for c in replayed._stream for d in c.decisions]
    assert kinds == ["scheduled", "started", "ended"]


# -- bad logs and bad input ----------------------------------------------------------------------


async def test_a_key_the_log_lacks_is_named_with_the_cycle_and_the_keys_it_has(
    tmp_path: Path,
) -> None:
    await record_program(tmp_path / "m.wpilog", loops=3)
    with rp.replay(tmp_path / "m.wpilog") as log:
        assert log.cycle()
        log.inputs("Driver", DriverInputs())
        with pytest.raises(
            rp.ReplayError,
            match=r"asks for inputs 'Arm' in cycle 0 \(t = 0\.000000 s\), which the log lacks "
            r"there; the keys logged in that cycle: 'Driver'$",
        ):
            log.inputs("Arm", DriverInputs())
    assert issubclass(rp.ReplayError, IvyError)


async def test_an_inputs_class_whose_fields_changed_is_named(tmp_path: Path) -> None:
    await record_program(tmp_path / "m.wpilog", loops=3)

    @rp.inputs
    class DriverInputs:  # the same name, other fields: renamed one, dropped one, retyped one
        align: bool = False
        speed: float = 0.0
        mode: int = 0
        counts: list[int] = field(default_factory=list)
        axes: tuple[float, ...] = ()
        pose: Pose = field(default_factory=Pose)

    with rp.replay(tmp_path / "m.wpilog") as log:
        log.cycle()
        with pytest.raises(rp.ReplayError) as raised:
            log.inputs("Driver", DriverInputs())
    message = str(raised.value)
    assert "logged but not in the class: stick" in message
    assert "in the class but not logged: speed" in message
    assert "of another type: mode (string in the log, int64 in DriverInputs)" in message
    assert "were logged as DriverInputs" in message


async def test_a_field_logged_with_another_type_is_an_error(tmp_path: Path) -> None:
    # A log whose schema says int64 while its entry holds doubles: a log edited or written by
    # another version. The entry's own type is checked against the class, not only the schema.
    path = tmp_path / "m.wpilog"
    writer = wpiutil.DataLogWriter(str(path), "ivy_async.replay/1")
    import json

    writer.appendString(writer.start("/ivy_async/Version", "string", "", 1), "x", 1)
    schema = {"class": "Small", "fields": {"n": "int64"}}
    writer.appendString(
        writer.start("/ivy_async/Schema/Small", "string", "", 1), json.dumps(schema), 1
    )
    entry = writer.start(
        "/Small/n", "double", json.dumps({"ivy": "input", "key": "Small", "field": "n"}), 1
    )
    writer.appendInteger(writer.start("/Timestamp", "int64", "", 1), 0, 1)
    writer.appendStringArray(writer.start("/ivy_async/InputKeys", "string[]", "", 1), ["Small"], 1)
    writer.appendDouble(entry, 1.5, 1)
    writer.appendInteger(writer.start("/ivy_async/End", "int64", "", 1), 1, 1)
    writer.flush()
    writer.stop()
    del writer

    @rp.inputs
    class Small:
        n: int = 0

    with rp.replay(path) as log:
        log.cycle()
        with pytest.raises(rp.ReplayError, match=r"field Small/n is double in the log, but int64"):
            log.inputs("Small", Small())


def test_a_file_that_is_not_a_wpilog_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.wpilog").write_text("not a log at all")
    with pytest.raises(rp.ReplayError, match=r"is not a WPILOG file"):
        rp.replay(tmp_path / "notes.wpilog")
    with pytest.raises(rp.ReplayError, match=r"no such log file"):
        rp.replay(tmp_path / "missing.wpilog")


def test_a_wpilog_not_written_by_replay_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.wpilog"
    writer = wpiutil.DataLogWriter(str(path), "AdvantageKit")
    writer.appendDouble(writer.start("/Drive/x", "double", "", 1), 1.0, 1)
    writer.flush()
    writer.stop()
    del writer
    with pytest.raises(rp.ReplayError, match=r"was not written by ivy_async\.replay"):
        rp.replay(path)


async def test_a_truncated_log_raises_or_replays_its_whole_cycles_when_asked(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ivy_async.replay import _format

    monkeypatch.setattr(_format, "_FLUSH_BYTES", 200)  # flush (and mark whole cycles) often
    await record_program(tmp_path / "m.wpilog")
    data = (tmp_path / "m.wpilog").read_bytes()
    flushes = read_log(tmp_path / "m.wpilog")
    assert not flushes.truncated
    cut = tmp_path / "cut.wpilog"
    cut.write_bytes(data[: len(data) - 40])  # the End record and the last records are lost
    with pytest.raises(rp.ReplayError, match=r"is truncated: .* partial=True"):
        rp.replay(cut)
    with caplog.at_level(logging.WARNING, logger="ivy_async"):
        log = rp.replay(cut, partial=True)
    assert log.truncated
    assert "is truncated: replaying its" in caplog.text
    whole = log.cycles
    assert 0 < whole < 61
    with log:
        await program(log)
    comparison = rp.compare(cut, log)
    assert comparison.matched, str(comparison)
    assert comparison.cycles == whole - 1
    assert f"is truncated: its last whole cycle ({whole - 1}) is not compared" in str(comparison)
    empty = tmp_path / "empty.wpilog"
    empty.write_bytes(data[:200])
    with pytest.raises(rp.ReplayError, match=r"truncated before its first whole cycle"):
        rp.replay(empty, partial=True)


def test_a_recording_cut_short_keeps_its_flushed_cycles(tmp_path: Path) -> None:
    # The program dies without closing the log (power lost): what was flushed replays.
    code = f"""
import os
from ivy_async import replay
from ivy_async.testing import VirtualClock
from ivy_async.replay import _format
_format._FLUSH_BYTES = 1000  # flush often
clock = VirtualClock()
log = replay.record({str(tmp_path / "died.wpilog")!r}, clock=clock)
for k in range(200):
    log.cycle()
    log.output("k", k)
    clock.advance(0.02)
os._exit(0)
"""
    subprocess.run([sys.executable, "-c", code], timeout=60, check=True)
    with pytest.raises(rp.ReplayError, match=r"truncated"):
        rp.replay(tmp_path / "died.wpilog")
    data = read_log(tmp_path / "died.wpilog")
    assert data.truncated
    assert 0 < len(data.cycles) < 200
    ks = [v for c in data.cycles for key, v in c.outputs]
    assert ks == list(range(len(data.cycles)))


async def test_inputs_outside_a_cycle_is_an_error(tmp_path: Path) -> None:
    with rp.record(tmp_path / "m.wpilog", clock=VirtualClock()) as log:
        with pytest.raises(IvyError, match=r"outside a cycle \(no cycle has begun\)"):
            log.inputs("Driver", DriverInputs())
        log.cycle()
        log.inputs("Driver", DriverInputs())
        with pytest.raises(ValueError, match=r"logged twice in cycle 0"):
            log.inputs("Driver", DriverInputs())
    with pytest.raises(IvyError, match=r"outside a cycle \(the log is closed\)"):
        log.inputs("Driver", DriverInputs())
    with rp.replay(tmp_path / "m.wpilog") as replayed:
        assert replayed.cycle()
        assert not replayed.cycle()
        with pytest.raises(IvyError, match=r"outside a cycle \(the replayed log is exhausted\)"):
            replayed.inputs("Driver", DriverInputs())


def test_bad_inputs_classes_and_values_fail_at_once(tmp_path: Path) -> None:
    with pytest.raises(TypeError, match=r"field 'where' has type dict\[str, int\]"):

        @rp.inputs
        class Bad:
            where: dict[str, int] = field(default_factory=dict)

    with pytest.raises(TypeError, match=r"field 'angle' needs a default value"):

        @rp.inputs
        class NoDefault:
            angle: float

    with pytest.raises(TypeError, match=r"is optional"):

        @rp.inputs
        class Optional:
            angle: float | None = None

    with rp.record(tmp_path / "m.wpilog", clock=VirtualClock()) as log:
        log.cycle()
        with pytest.raises(TypeError, match=r"is not an inputs object"):
            log.inputs("Driver", object())
        with pytest.raises(
            TypeError, match=r"field 'stick' of DriverInputs must be float, got 'x'"
        ):
            log.inputs("Driver", DriverInputs(stick="x"))  # type: ignore[arg-type]
        with pytest.raises(TypeError, match=r"cannot be logged"):
            log.output("Drive/where", {"x": 1})
        log.output("Drive/volts", 1.0)
        log.output("Drive/volts", 2)  # an int for a double is fine
        with pytest.raises(TypeError, match=r"was double, now string"):
            log.output("Drive/volts", "high")
        with pytest.raises(ValueError, match=r"not starting with '/'"):
            log.output("/RealOutputs/x", 1.0)


async def test_attach_needs_the_logs_clock(tmp_path: Path) -> None:
    with rp.record(tmp_path / "m.wpilog", clock=VirtualClock()) as log:
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            with pytest.raises(ValueError, match=r"make it with clock=log\.clock"):
                log.attach(sched)
        async with Scheduler(period=None, clock=log.clock) as sched:
            with pytest.raises(ValueError, match=r"ticked by hand"):
                log.attach(sched, cycle_each_tick=True)
        with pytest.raises(TypeError, match=r"expected a Scheduler or a SyncScheduler"):
            log.attach("sched")  # type: ignore[arg-type]


async def test_the_clock_reads_the_cycles_time_all_cycle_long(tmp_path: Path) -> None:
    clock = VirtualClock(5.0)
    with rp.record(tmp_path / "m.wpilog", clock=clock) as log:
        assert log.clock.now() == 5.0  # before the first cycle: the clock's own time
        log.cycle()
        clock.advance(0.013)
        assert log.clock.now() == 5.0  # time read later in the cycle does not move
        log.cycle()
        assert log.clock.now() == 5.013
        clock.advance(1e-7)
        log.cycle()
        assert log.clock.now() == 5.013  # to the microsecond the log stores
    with rp.replay(tmp_path / "m.wpilog") as replayed:
        assert replayed.clock.now() == 5.0
        times = []
        while replayed.cycle():
            times.append(replayed.clock.now())
            with anyio.fail_after(1):
                await replayed.clock.sleep_until(1e9)  # returns at once
    assert times == [5.0, 5.013, 5.013]


def test_draw_timeline_marks_the_first_divergence(tmp_path: Path) -> None:
    async def main() -> None:
        await record_program(tmp_path / "match.wpilog")
        await replay_program(tmp_path / "match.wpilog", tmp_path / "r.wpilog", align_priority=-1)

    anyio.run(main)
    comparison = rp.compare(tmp_path / "match.wpilog", tmp_path / "r.wpilog")
    png = rp.draw_timeline(None, tmp_path / "t.png", comparison=comparison)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    alone = rp.draw_timeline(tmp_path / "match.wpilog", tmp_path / "m.svg")
    assert b"<svg" in alone.read_bytes()[:500]
    with pytest.raises(TypeError, match=r"give a log, or a comparison"):
        rp.draw_timeline(None, tmp_path / "x.png")


# -- determinism -------------------------------------------------------------------------------


async def determinism_scenario(log: rp.Log) -> None:
    """Module level, so a child process with another hash seed can import it."""
    await program(log, loops=40)


def test_the_same_program_decides_the_same_on_asyncio_and_trio() -> None:
    comparisons = rp.check_deterministic(determinism_scenario)
    assert [c.matched for c in comparisons] == [True]
    assert comparisons[0].cycles == 41


def test_the_determinism_check_names_a_program_that_is_not() -> None:
    runs: list[int] = []

    async def flaky(log: rp.Log) -> None:
        runs.append(1)
        await program(log, loops=30, align_priority=2 if len(runs) == 1 else -1)

    with pytest.raises(
        AssertionError, match=r"flaky is not deterministic: the asyncio run and the trio run differ"
    ):
        rp.check_deterministic(flaky)


def test_the_same_program_decides_the_same_under_other_hash_seeds() -> None:
    comparisons = rp.check_deterministic(
        determinism_scenario, backends=("asyncio",), hash_seeds=(0, 1, 12345)
    )
    assert all(c.matched for c in comparisons)
    assert len(comparisons) == 3


def test_hash_seed_runs_need_an_importable_scenario() -> None:
    async def local(log: rp.Log) -> None: ...

    with pytest.raises(ValueError, match=r"importable in another process"):
        rp.check_deterministic(local, hash_seeds=(1,))
