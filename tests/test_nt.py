"""ivy_async.nt against real NetworkTables 4 on loopback, and a real .wpilog read back.

Each test starts its own NT4 server and client instances on free ports, in this process, and
destroys them at the end. NetworkTables is asynchronous across instances (its threads send at
their own pace), so reading a value back from the client polls with a bound (:func:`eventually`);
the scheduler itself is still stepped deterministically with ticks and the virtual clock.
Skipped only when the ``nt`` extra (pyntcore, robotpy-wpiutil) is missing.
"""

from __future__ import annotations

import importlib.util
import os
import socket
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import anyio
import pytest

ntcore = pytest.importorskip("ntcore")
wpilog = pytest.importorskip("wpiutil.log")

from ivy_async import (  # noqa: E402
    BlockedBehavior,
    InterruptedBehavior,
    IvyError,
    IvyTypeError,
    IvyValueError,
    RunState,
    Scheduler,
    nt,
)
from ivy_async._kernel import kernel_of  # noqa: E402
from ivy_async.sync import SyncScheduler  # noqa: E402
from ivy_async.testing import VirtualClock  # noqa: E402

from .helpers import Log, ticking  # noqa: E402

pytestmark = pytest.mark.anyio

WAIT = 10.0  # seconds a value may take to cross loopback before a test fails
FAST = ntcore.PubSubOptions(periodic=0.005)  # the server sends this client's values at 200 Hz
EVERY = ntcore.PubSubOptions(periodic=0.005, sendAll=True, keepDuplicates=True, pollStorage=256)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def eventually(check: Callable[[], bool], what: str) -> None:
    """Poll ``check`` until it holds; fail after ``WAIT`` seconds (the network is not ours)."""
    deadline = time.monotonic() + WAIT
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {WAIT:g} s waiting for {what}")
        await anyio.sleep(0.005)


class Dashboard:
    """An NT4 client reading the table the way Shuffleboard, Elastic or AdvantageScope would."""

    def __init__(self, port: int, table: str = "/ivy") -> None:
        self.inst = ntcore.NetworkTableInstance.create()
        self.table = table
        # Subscribed before connecting, so the server knows every subscription by the time the
        # first value arrives: from then on no event is missed.
        self.events = self.inst.getStringTopic(f"{table}/events").subscribe("", EVERY)
        self.everything = ntcore.MultiSubscriber(self.inst, [f"{table}/"], FAST)
        self.inst.setServer("127.0.0.1", port)
        self.inst.startClient4("test dashboard")

    def get(self, key: str, default: Any = None) -> Any:
        return self.inst.getTable(self.table).getValue(key, default)

    async def ready(self) -> None:
        await eventually(lambda: self.get("Scheduler/.type") == "Scheduler", "the Scheduler table")

    async def sees(self, key: str, value: object) -> None:
        await eventually(
            lambda: self.get(key) == value, f"{key} == {value!r} (is {self.get(key)!r})"
        )

    def close(self) -> None:
        self.everything.close()
        self.events.close()
        ntcore.NetworkTableInstance.destroy(self.inst)


@pytest.fixture
def dashboards() -> Iterator[Callable[[int], Dashboard]]:
    made: list[Dashboard] = []

    def connect(port: int) -> Dashboard:
        made.append(Dashboard(port))
        return made[-1]

    yield connect
    for dashboard in made:
        dashboard.close()


@pytest.fixture
def team_server(tmp_path: Path) -> Iterator[tuple[Any, int]]:
    """An NT4 server the way a robot program runs one, its persistent file in tmp_path."""
    port = free_port()
    inst = ntcore.NetworkTableInstance.create()
    inst.startServer(str(tmp_path / "networktables.json"), "127.0.0.1", 0, port)
    yield inst, port
    ntcore.NetworkTableInstance.destroy(inst)


async def step(sched: Scheduler, clock: VirtualClock, seconds: float = 0.1) -> None:
    """Let ``seconds`` of scheduler time pass and tick once (an update is due every 0.1 s)."""
    clock.advance(seconds)
    await sched.tick()


# -- the dashboard view --------------------------------------------------------------------------


async def test_the_scheduler_table_has_the_layout_of_the_stock_widget(
    sched: Scheduler, dashboards: Callable[[int], Dashboard]
) -> None:
    port = free_port()
    nt.publish(sched, port=port)
    dash = dashboards(port)
    run = sched.schedule(ticking(Log(), "drive", requires=("wheels",), priority=2))
    await sched.tick()
    await dash.ready()
    await dash.sees("Scheduler/Names", ["drive"])
    assert dash.get("Scheduler/Ids") == [dash.get("runs/drive/id")]
    assert dash.get("Scheduler/Cancel") == []
    assert dash.get("Scheduler/.name") == "Scheduler"
    properties = dash.inst.getTopic("/ivy/Scheduler/.type").getProperties()
    assert properties["SmartDashboard"] == "Scheduler"
    topics = {t.getName(): t.getTypeString() for t in dash.inst.getTopics("/ivy/Scheduler/")}
    assert topics == {
        "/ivy/Scheduler/.type": "string",
        "/ivy/Scheduler/.name": "string",
        "/ivy/Scheduler/Names": "string[]",
        "/ivy/Scheduler/Ids": "int[]",
        "/ivy/Scheduler/Cancel": "int[]",
    }
    assert run.state is RunState.RUNNING


async def test_holders_waiting_lists_and_run_states_follow_a_preemption(
    sched: Scheduler, clock: VirtualClock, dashboards: Callable[[int], Dashboard]
) -> None:
    port = free_port()
    nt.publish(sched, port=port)
    dash = dashboards(port)
    log = Log()
    hold = ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    lift = ticking(log, "lift", requires=("arm",), priority=1)
    after = ticking(log, "after", requires=("arm",), blocked=BlockedBehavior.QUEUE)
    sched.schedule(hold)
    await sched.tick()
    await dash.sees("requirements/arm/holder", "hold")

    lifting = sched.schedule(lift)
    sched.schedule(after)
    await step(sched, clock)
    await dash.sees("requirements/arm/holder", "lift")
    assert dash.get("requirements/arm/waiting") == ["hold", "after"]
    assert dash.get("Scheduler/Names") == ["lift", "hold", "after"]
    assert dash.get("runs/hold/state") == "SUSPENDED"
    assert dash.get("runs/after/state") == "QUEUED"
    assert dash.get("runs/lift/priority") == 1
    assert dash.get("runs/lift/requires") == ["arm"]

    await step(sched, clock, 0.5)  # time in state moves even when nothing else does
    await dash.sees("runs/lift/time_in_state", pytest.approx(0.6))  # since 0.0 s

    lifting.cancel()
    await step(sched, clock)
    await dash.sees("requirements/arm/holder", "hold")
    assert dash.get("requirements/arm/waiting") == ["after"]
    await eventually(lambda: not dash.inst.getTopic("/ivy/runs/lift/state").exists(), "lift gone")


async def test_every_event_reaches_the_console_once_in_order(
    sched: Scheduler, clock: VirtualClock, dashboards: Callable[[int], Dashboard]
) -> None:
    port = free_port()
    nt.publish(sched, port=port)
    dash = dashboards(port)
    await dash.ready()
    log = Log()
    sched.schedule(ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND))
    await sched.settle()
    sched.schedule(ticking(log, "lift", requires=("arm",), priority=1, ticks=1))
    await step(sched, clock)
    await step(sched, clock)
    expected = [
        "hold scheduled",
        "hold started",
        "lift scheduled",
        "hold suspended by lift",
        "lift started",
        "lift finished",
        "hold resumed",
    ]
    lines: list[str] = []

    def received() -> bool:
        lines.extend(value.value for value in dash.events.readQueue())
        return len(lines) >= len(expected)

    await eventually(received, "seven events")
    assert lines == expected


async def test_a_cancel_written_by_the_dashboard_cancels_that_run(
    sched: Scheduler, clock: VirtualClock, dashboards: Callable[[int], Dashboard]
) -> None:
    port = free_port()
    nt.publish(sched, port=port)
    dash = dashboards(port)
    log = Log()
    keep = sched.schedule(ticking(log, "keep", requires=("a",)))
    drop = sched.schedule(ticking(log, "drop", requires=("b",)))
    await sched.tick()
    await dash.sees("Scheduler/Names", ["keep", "drop"])
    drop_id = dash.get("runs/drop/id")
    assert drop_id in dash.get("Scheduler/Ids")

    # What the widget's cancel button does: write the run's id into Cancel.
    cancel = dash.inst.getIntegerArrayTopic("/ivy/Scheduler/Cancel").publish()
    cancel.set([drop_id])
    deadline = time.monotonic() + WAIT
    while not drop.done and time.monotonic() < deadline:
        await anyio.sleep(0.005)  # for the request to cross loopback; the tick applies it
        await step(sched, clock)
    assert (drop.state, keep.state) == (RunState.INTERRUPTED, RunState.RUNNING)
    assert log.of("drop")[-1] == "end INTERRUPTED"
    await dash.sees("Scheduler/Names", ["keep"])
    await dash.sees("Scheduler/Cancel", [])  # the request was consumed
    cancel.close()


# -- instances: the team's own, a client of a server, or one of its own ---------------------------


async def test_it_publishes_to_the_instance_the_team_already_runs(
    sched: Scheduler, team_server: tuple[Any, int], dashboards: Callable[[int], Dashboard]
) -> None:
    team, port = team_server
    dash = dashboards(port)
    with nt.publish(sched, instance=team, table="/SmartDashboard/ivy") as pub:
        assert pub.instance is team
        assert pub.table == "/SmartDashboard/ivy"
        sched.schedule(ticking(Log(), "drive", requires=("wheels",)))
        await sched.tick()
        await eventually(
            lambda: (
                dash.inst.getTable("/SmartDashboard/ivy").getValue("Scheduler/Names", None)
                == ["drive"]
            ),
            "the Scheduler table under /SmartDashboard/ivy",
        )
    # Closing unpublishes everything (no stale robot on the dashboard) and keeps the team's server.
    await eventually(
        lambda: not dash.inst.getTopics("/SmartDashboard/ivy/"), "the topics to be unpublished"
    )
    assert dash.inst.isConnected()


async def test_in_client_mode_it_joins_a_server(
    sched: Scheduler, team_server: tuple[Any, int]
) -> None:
    server, port = team_server
    holder = server.getStringTopic("/ivy/requirements/wheels/holder").subscribe("", FAST)
    pub = nt.publish(sched, server="127.0.0.1", port=port)
    assert pub.instance is not server
    sched.schedule(ticking(Log(), "drive", requires=("wheels",)))
    await sched.tick()
    await eventually(lambda: holder.get() == "drive", "the holder on the server")
    pub.close()
    holder.close()


async def test_it_stops_with_the_scheduler_and_leaves_nothing_behind(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    before = set(threading.enumerate())
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        pub = nt.publish(sched, port=free_port())
        owned = pub._nt._owned
        assert owned is not None
        assert owned.is_dir()
        directory: Path = owned
        sched.schedule(ticking(Log(), "drive", requires=("wheels",)))
        await sched.tick()
    assert pub.closed
    assert not directory.exists()  # the server's persistent file went with its directory
    assert list(tmp_path.iterdir()) == []  # and nothing was written to the current directory
    assert [t.name for t in set(threading.enumerate()) - before] == []
    with pytest.raises(IvyError, match=r"^NTPublisher.update: this handle is closed$"):
        pub.update()


def test_the_interpreter_exits_promptly(tmp_path: Path) -> None:
    script = textwrap.dedent(
        f"""
        import time
        import anyio
        from ivy_async import Scheduler, command
        from ivy_async import nt

        @command(requires=("arm",))
        async def hold(ctx):
            while True:
                await ctx.tick()

        async def main():
            async with Scheduler(period=0.02) as sched:
                nt.publish(sched, port={free_port()})
                nt.log_to_wpilog(sched, "match.wpilog")
                sched.schedule(hold)
                await anyio.sleep(0.3)
            print("stopped", flush=True)

        anyio.run(main)
        """
    )
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)},
    )
    elapsed = time.monotonic() - started
    assert done.returncode == 0, done.stderr
    assert done.stdout == "stopped\n"
    assert elapsed < 15, f"the interpreter took {elapsed:.1f} s to exit"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["match.wpilog"]


def test_it_works_with_a_sync_scheduler() -> None:
    team = ntcore.NetworkTableInstance.create()
    team.startLocal()
    holder = team.getStringTopic("/ivy/requirements/wheels/holder").subscribe("")
    try:
        with SyncScheduler(clock=VirtualClock()) as sync:
            pub = nt.publish(sync, instance=team)
            sync.schedule(ticking(Log(), "drive", requires=("wheels",)))
            sync.tick()
            assert holder.get() == "drive"
        assert pub.closed
    finally:
        holder.close()
        ntcore.NetworkTableInstance.destroy(team)


def test_a_refused_publish_or_log_leaves_nothing_open(tmp_path: Path) -> None:
    team = ntcore.NetworkTableInstance.create()
    team.startLocal()
    try:
        with SyncScheduler() as sync:
            # The async scheduler inside, from plain code: no task could close the handle later.
            with pytest.raises(IvyError, match=r"call it from the scheduler's async code"):
                nt.publish(sync.scheduler, instance=team)
            with pytest.raises(IvyError, match=r"call it from the scheduler's async code"):
                nt.log_to_wpilog(sync.scheduler, tmp_path / "match.wpilog")
            assert kernel_of(sync.scheduler).pre_tick_hooks() == ()
        assert team.getTopics() == []
        assert wpilog.DataLogReader(str(tmp_path / "match.wpilog")).isValid()  # closed, readable
    finally:
        ntcore.NetworkTableInstance.destroy(team)


async def test_handles_say_what_they_are(sched: Scheduler, tmp_path: Path) -> None:
    team = ntcore.NetworkTableInstance.create()
    try:
        pub = nt.publish(sched, instance=team, table="robot/ivy/")
        assert repr(pub) == "<NTPublisher '/robot/ivy' open>"
        pub.close()
        assert repr(pub) == "<NTPublisher '/robot/ivy' closed>"
    finally:
        ntcore.NetworkTableInstance.destroy(team)
    with nt.log_to_wpilog(sched, tmp_path / "m.wpilog") as writer:
        assert repr(writer) == f"<WpilogWriter {str(tmp_path / 'm.wpilog')!r} open>"
    assert repr(writer).endswith(" closed>")


async def test_publish_checks_its_arguments(sched: Scheduler) -> None:
    team = ntcore.NetworkTableInstance.create()
    try:
        with pytest.raises(IvyTypeError, match=r"instance must be an ntcore.NetworkTableInstance"):
            nt.publish(sched, instance="localhost")  # type: ignore[arg-type]
        with pytest.raises(IvyValueError, match=r"server='x' applies only with instance=None$"):
            nt.publish(sched, instance=team, server="x")
        with pytest.raises(IvyTypeError, match=r"server must be a host name"):
            nt.publish(sched, server=5810)  # type: ignore[arg-type]
        with pytest.raises(IvyValueError, match=r"port must be an integer in 1..65535, got 0$"):
            nt.publish(sched, port=0)
        with pytest.raises(IvyValueError, match=r"rate must be positive"):
            nt.publish(sched, instance=team, rate=-1)
        with pytest.raises(IvyTypeError, match=r"table must be a string"):
            nt.publish(sched, instance=team, table=3)  # type: ignore[arg-type]
        assert team.getTopics() == []  # nothing was published by the refused calls
    finally:
        ntcore.NetworkTableInstance.destroy(team)


# -- the data log --------------------------------------------------------------------------------


def read_wpilog(path: Path) -> tuple[dict[str, list[tuple[int, Any]]], set[str], str]:
    """Every entry's (timestamp µs, value) records, the finished entries, and the extra header."""
    reader = wpilog.DataLogReader(str(path))
    assert reader.isValid()
    started: dict[int, tuple[str, str]] = {}
    records: dict[str, list[tuple[int, Any]]] = {}
    finished: set[str] = set()
    decode = {
        "string": "getString",
        "string[]": "getStringArray",
        "int64": "getInteger",
        "int64[]": "getIntegerArray",
        "double": "getDouble",
    }
    for record in reader:
        if record.isStart():
            data = record.getStartData()
            started[data.entry] = (data.name, data.type)
            records.setdefault(data.name, [])
        elif record.isFinish():
            finished.add(started[record.getFinishEntry()][0])
        elif not record.isControl():
            name, kind = started[record.getEntry()]
            records[name].append((record.getTimestamp(), getattr(record, decode[kind])()))
    return records, finished, reader.getExtraHeader()


def values(records: dict[str, list[tuple[int, Any]]], name: str) -> list[Any]:
    return [value for _, value in records[name]]


async def test_the_wpilog_holds_the_same_information(
    sched: Scheduler, clock: VirtualClock, tmp_path: Path
) -> None:
    path = tmp_path / "match.wpilog"
    log = Log()
    writer = nt.log_to_wpilog(sched, path)
    assert writer.path == path
    hold = ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    sched.schedule(hold)
    await sched.tick()  # at 0.0 s
    lifting = sched.schedule(ticking(log, "lift", requires=("arm",), priority=1))
    await step(sched, clock)  # at 0.1 s
    lifting.cancel()
    await step(sched, clock)  # at 0.2 s
    writer.close()

    records, finished, header = read_wpilog(path)
    assert header == "ivy_async"
    assert values(records, "/ivy/requirements/arm/holder") == ["hold", "lift", "hold"]
    assert [t for t, _ in records["/ivy/requirements/arm/holder"]] == [1, 100_000, 200_000]
    assert values(records, "/ivy/requirements/arm/waiting") == [[], ["hold"], []]
    assert values(records, "/ivy/Scheduler/Names") == [["hold"], ["lift", "hold"], ["hold"]]
    assert values(records, "/ivy/runs/hold/state") == ["RUNNING", "SUSPENDED", "RUNNING"]
    assert values(records, "/ivy/runs/lift/priority") == [1]
    assert "/ivy/runs/lift/state" in finished  # the run ended: its entries were finished
    assert "/ivy/runs/hold/state" not in finished
    ids = values(records, "/ivy/Scheduler/Ids")
    assert ids[1] == [
        values(records, "/ivy/runs/lift/id")[0],
        values(records, "/ivy/runs/hold/id")[0],
    ]
    assert values(records, "/ivy/events") == [
        "hold scheduled",
        "hold started",
        "lift scheduled",
        "hold suspended by lift",
        "lift started",
        "lift interrupted",
        "hold resumed",
    ]
    assert "/ivy/Scheduler/Cancel" not in records  # dashboard plumbing stays on NetworkTables


async def test_the_wpilog_is_closed_with_the_scheduler(tmp_path: Path) -> None:
    path = tmp_path / "match.wpilog"
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        writer = nt.log_to_wpilog(sched, str(path), table="/robot/ivy", rate=50)
        sched.schedule(ticking(Log(), "drive", requires=("wheels",)))
        await sched.tick()
    assert writer.closed
    records, _, _ = read_wpilog(path)
    assert values(records, "/robot/ivy/Scheduler/Names") == [["drive"], []]  # the last update
    assert values(records, "/robot/ivy/events")[-1] == "drive interrupted"


async def test_log_to_wpilog_checks_its_arguments(sched: Scheduler, tmp_path: Path) -> None:
    with pytest.raises(IvyTypeError, match=r"path must be a file name, got 3$"):
        nt.log_to_wpilog(sched, 3)  # type: ignore[arg-type]
    with pytest.raises(IvyValueError, match=r"the directory of '.*missing.*' does not exist$"):
        nt.log_to_wpilog(sched, tmp_path / "missing" / "match.wpilog")
    assert list(tmp_path.iterdir()) == []


def test_the_publish_benchmark_runs_and_a_quiet_tick_pays_little(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_nt.py"
    spec = importlib.util.spec_from_file_location("bench_nt", path)
    assert spec is not None
    assert spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_nt", bench)  # dataclasses look it up
    spec.loader.exec_module(bench)
    costs = bench.measure("churn", commands=2, ticks=50, repeats=1)
    assert set(costs) == set(bench.SINKS)
    assert costs["none"].update_tick == 0.0
    assert all(cost.update_tick > 0 for sink, cost in costs.items() if sink != "none")
    parts = bench.quiet_parts(number=2000)
    assert 0 < parts.check < 20e-6  # a clock read and a comparison, not an update


# -- a burst between two updates never blocks the writer -----------------------------------------

BURST = 20_000


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
def test_a_burst_of_schedules_between_two_updates_is_written_not_frozen(
    tmp_path: Path, backend: str
) -> None:
    # robotpy-wpiutil's writer blocks for good once about 1 MiB waits unflushed: 20,000
    # schedules with no tick between used to hang here, with a 0-byte file. In a subprocess,
    # under a timeout, since the bug is a hang.
    script = textwrap.dedent(
        f"""
        import anyio
        from ivy_async import Command, Scheduler, nt
        from ivy_async.testing import VirtualClock

        async def body(ctx):
            await ctx.tick()

        async def main():
            async with Scheduler(period=None, clock=VirtualClock(), stall_threshold=None) as s:
                nt.log_to_wpilog(s, "burst.wpilog")
                for i in range({BURST}):
                    s.schedule(Command(body, name=f"command {{i}}"))
                await s.tick()
                await s.tick()
            print("stopped", flush=True)

        anyio.run(main, backend={backend!r})
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)},
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout == "stopped\n"
    path = tmp_path / "burst.wpilog"
    assert path.stat().st_size > 1_000_000
    records, _, header = read_wpilog(path)
    assert header == "ivy_async"
    events = values(records, "/ivy/events")
    assert sum(1 for text in events if text.endswith(" scheduled")) == BURST
    assert sum(1 for text in events if text.endswith(" finished")) == BURST


def test_the_data_log_file_flushes_by_size(tmp_path: Path) -> None:
    from ivy_async._datalog import DataLogFile, record_size

    log = DataLogFile(tmp_path / "sized.wpilog", "sized")
    entry = wpilog.StringLogEntry(log.writer, "/t/text", 1)
    log.wrote(DataLogFile.START)
    most = 0
    text = "x" * 200
    for i in range(20_000):  # 4 MB of records: far past what the writer holds unflushed
        log.append(entry, text, i + 1)
        most = max(most, log.pending)
    assert most < DataLogFile.FLUSH_BYTES + record_size(text)
    assert log.pending < DataLogFile.FLUSH_BYTES
    del entry
    log.close()
    records, _, header = read_wpilog(tmp_path / "sized.wpilog")
    assert header == "sized"
    assert len(records["/t/text"]) == 20_000
    assert record_size("é") == 17 + 4
    assert record_size(["ab", "c"]) == 17 + (8 + 4) + (4 + 4)
    assert record_size(1.5) == record_size(True) == 25
