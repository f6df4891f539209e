"""The engine under ivy_async.nt (no ntcore needed): keys, diffs, rate, events, cancels, lifetime.

A recording sink stands in for NetworkTables and the data log; tests/test_nt.py runs the same
engine against real NT4 instances and a real ``.wpilog``.
"""

from __future__ import annotations

import pytest

from ivy_async import (
    BlockedBehavior,
    InterruptedBehavior,
    IvyError,
    IvyTypeError,
    IvyValueError,
    RunState,
    Scheduler,
    SchedulerNotRunningError,
)
from ivy_async._kernel import kernel_of
from ivy_async._mirror import Kind, Mirror, Sink, Value
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


class RecordingSink(Sink):
    """Keeps what a sink would hold now, and every call it received."""

    def __init__(self, *, final_update: bool = False) -> None:
        self.final_update = final_update
        self.values: dict[str, Value] = {}
        self.kinds: dict[str, Kind] = {}
        self.writes: list[str] = []
        self.drops: list[str] = []
        self.events: list[str] = []
        self.requests: list[int] = []
        self.times: list[float] = []  # when each update happened
        self.flushes = 0
        self.closed_at: float | None = None

    def write(self, key: str, kind: Kind, value: Value, time: float) -> None:
        self.values[key] = value
        self.kinds[key] = kind
        self.writes.append(key)
        if key == "time":
            self.times.append(time)

    def drop(self, key: str, time: float) -> None:
        del self.values[key]
        self.drops.append(key)

    def event(self, text: str, time: float) -> None:
        self.events.append(text)

    def cancel_requests(self) -> list[int]:
        requests, self.requests = self.requests, []
        return requests

    def flush(self) -> None:
        self.flushes += 1

    def close(self, time: float) -> None:
        self.closed_at = time


def mirror(sched: Scheduler, sink: RecordingSink, rate: float = 10.0) -> Mirror:
    return Mirror(sched, sink, rate, "test")


async def test_the_first_tick_publishes_the_scheduler_table(sched: Scheduler) -> None:
    log = Log()
    sink = RecordingSink()
    mirror(sched, sink)
    sched.schedule(ticking(log, "drive", requires=("wheels",), priority=2))
    await sched.tick()
    v = sink.values
    assert v["Scheduler/Names"] == ["drive"]
    assert v["Scheduler/Ids"] == [v["runs/drive/id"]]
    assert v["runs/drive/state"] == "RUNNING"
    assert v["runs/drive/priority"] == 2
    assert v["runs/drive/requires"] == ["wheels"]
    assert v["requirements/wheels/holder"] == "drive"
    assert v["requirements/wheels/waiting"] == []
    assert sink.kinds["Scheduler/Ids"] == "int[]"
    assert sink.kinds["runs/drive/time_in_state"] == "double"


async def test_ticks_between_updates_write_nothing(sched: Scheduler, clock: VirtualClock) -> None:
    sink = RecordingSink()
    mirror(sched, sink, rate=10.0)
    await sched.tick()
    written, flushes = len(sink.writes), sink.flushes
    for _ in range(4):
        clock.advance(0.02)
        await sched.tick()
    assert (len(sink.writes), sink.flushes) == (written, flushes)
    clock.advance(0.02)  # 0.1 s after the first update (five additions of 0.02: 0.0999...)
    await sched.tick()
    assert sink.flushes == flushes + 1


async def test_a_quiet_update_moves_only_the_clocks(sched: Scheduler, clock: VirtualClock) -> None:
    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    sched.schedule(ticking(log, "drive", requires=("wheels",)))
    await sched.tick()
    sink.writes.clear()
    clock.advance(0.5)
    m.update()
    assert sorted(sink.writes) == [
        "runs/drive/time_in_state",
        "ticks/count",
        "ticks/last_ms",
        "ticks/max_ms",
        "time",
    ]
    assert sink.values["runs/drive/time_in_state"] == pytest.approx(0.5)
    assert sink.values["time"] == pytest.approx(0.5)


async def test_preemption_shows_the_new_holder_and_the_waiters_in_serving_order(
    sched: Scheduler,
) -> None:
    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    hold = ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    lift = ticking(log, "lift", requires=("arm",), priority=1)
    after = ticking(log, "after", requires=("arm",), blocked=BlockedBehavior.QUEUE)
    sched.schedule(hold)
    sched.schedule(lift)
    sched.schedule(after)
    await sched.settle()
    m.update()
    v = sink.values
    assert v["requirements/arm/holder"] == "lift"
    assert v["requirements/arm/waiting"] == ["hold", "after"]
    assert v["runs/hold/state"] == "SUSPENDED"
    assert v["runs/after/state"] == "QUEUED"
    assert v["Scheduler/Names"] == ["lift", "hold", "after"]


async def test_an_ended_run_goes_away_and_its_requirement_stays_free(sched: Scheduler) -> None:
    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    run = sched.schedule(ticking(log, "drive", requires=("wheels",)))
    await sched.settle()
    m.update()
    run.cancel()
    await sched.settle()
    m.update()
    assert not any(key.startswith("runs/") for key in sink.values)
    assert sorted(sink.drops) == [f"runs/drive/{k}" for k in sorted(_RUN_KEYS)]
    assert sink.values["Scheduler/Names"] == []
    assert sink.values["requirements/wheels/holder"] == ""


_RUN_KEYS = ("state", "priority", "time_in_state", "requires", "id")


async def test_runs_and_requirements_with_one_label_get_keys_of_their_own(
    sched: Scheduler,
) -> None:
    class Motor:
        def __init__(self) -> None:
            self.name = "motor/left"

    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    for _ in range(3):
        sched.schedule(ticking(log, "spin", requires=(Motor(),)))
    await sched.settle()
    m.update()
    v = sink.values
    assert v["Scheduler/Names"] == ["spin", "spin", "spin"]
    assert v["runs/spin/requires"] == v["runs/spin (3)/requires"] == ["motor/left"]
    assert v["requirements/motor_left/holder"] == "spin"
    assert v["requirements/motor_left (2)/holder"] == "spin"
    assert v["requirements/motor_left (3)/holder"] == "spin"


async def test_every_event_but_ticks_is_one_line(sched: Scheduler) -> None:
    log = Log()
    sink = RecordingSink()
    mirror(sched, sink)
    hold = ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    sched.schedule(hold)
    await sched.settle()
    sched.schedule(ticking(log, "lift", requires=("arm",), priority=1, ticks=1))
    await sched.tick()
    await sched.tick()
    assert sink.events == [
        "hold scheduled",
        "hold started",
        "lift scheduled",
        "hold suspended by lift",
        "lift started",
        "lift finished",
        "hold resumed",
    ]


async def test_a_cancel_request_cancels_that_run_and_unknown_ids_are_ignored(
    sched: Scheduler,
) -> None:
    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    keep = sched.schedule(ticking(log, "keep", requires=("a",)))
    drop = sched.schedule(ticking(log, "drop", requires=("b",)))
    await sched.settle()
    m.update()
    drop_id = sink.values["runs/drop/id"]
    assert isinstance(drop_id, int)
    sink.requests = [drop_id, 999]
    m.update()
    await sched.settle()
    assert (keep.state, drop.state) == (RunState.RUNNING, RunState.INTERRUPTED)
    assert sink.values["Scheduler/Names"] == ["keep"]


async def test_a_run_keeps_its_id_across_updates(sched: Scheduler) -> None:
    log = Log()
    sink = RecordingSink()
    m = mirror(sched, sink)
    sched.schedule(ticking(log, "one", requires=("a",)))
    await sched.settle()
    m.update()
    first = sink.values["runs/one/id"]
    sched.schedule(ticking(log, "two", requires=("b",)))
    await sched.settle()
    m.update()
    assert sink.values["runs/one/id"] == first
    assert sink.values["Scheduler/Ids"] == [first, sink.values["runs/two/id"]]


async def test_close_unhooks_it_and_update_then_refuses(sched: Scheduler) -> None:
    sink = RecordingSink()
    with mirror(sched, sink) as m:
        assert m._pre_tick in kernel_of(sched).pre_tick_hooks()
    assert m.closed
    assert sink.closed_at == sched.time
    assert m._pre_tick not in kernel_of(sched).pre_tick_hooks()
    flushes = sink.flushes
    await sched.tick()
    assert sink.flushes == flushes
    m.close()  # idempotent
    with pytest.raises(IvyError, match=r"^Mirror.update: this handle is closed$"):
        m.update()


async def test_it_stops_with_the_scheduler_after_a_last_update() -> None:
    log = Log()
    sink = RecordingSink(final_update=True)
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        m = mirror(sched, sink)
        sched.schedule(ticking(log, "drive", requires=("wheels",)))
        await sched.tick()
    assert m.closed
    assert sink.closed_at is not None
    assert sink.values["Scheduler/Names"] == []
    assert sink.events[-1] == "drive interrupted"


async def test_it_runs_with_the_periodic_loop() -> None:
    sink = RecordingSink()
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        mirror(sched, sink, rate=10.0)
        while sched.time < 0.45:
            await sched.settle()
    # One update every 0.1 s of scheduler time, that is every fifth tick of 0.02 s.
    assert sink.times[:5] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])


async def test_a_sink_that_fails_to_close_does_not_fail_the_shutdown(
    caplog: pytest.LogCaptureFixture,
) -> None:
    class Broken(RecordingSink):
        def close(self, time: float) -> None:
            raise OSError("disk full")

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        m = mirror(sched, Broken())
    assert m.closed
    assert "closing <ivy_async._mirror.Mirror object" in caplog.text
    assert "OSError: disk full" in caplog.text


def test_it_works_with_a_sync_scheduler() -> None:
    log = Log()
    sink = RecordingSink()
    with SyncScheduler(clock=VirtualClock()) as sync:
        m = Mirror(sync, sink, 10.0, "test")
        sync.schedule(ticking(log, "drive", requires=("wheels",)))
        sync.tick()
        assert sink.values["requirements/wheels/holder"] == "drive"
    assert m.closed


async def test_bad_arguments_fail_at_once(sched: Scheduler) -> None:
    from ivy_async._mirror import check_rate, check_table, scheduler_of

    with pytest.raises(IvyTypeError, match=r"rate must be a number"):
        check_rate(True, "f")
    with pytest.raises(IvyValueError, match=r"rate must be positive and finite, got 0$"):
        check_rate(0, "f")
    with pytest.raises(IvyTypeError, match=r"table must be a string"):
        check_table(None, "f")
    with pytest.raises(IvyValueError, match=r"table must name a table"):
        check_table("//", "f")
    assert check_table("ivy/", "f") == "/ivy"
    with pytest.raises(IvyTypeError, match=r"^f: expected a Scheduler or a SyncScheduler"):
        scheduler_of(object(), "f")
    with pytest.raises(SchedulerNotRunningError, match=r"^f: the scheduler has not started"):
        scheduler_of(Scheduler(period=None), "f")


def test_a_closed_sync_scheduler_is_refused() -> None:
    from ivy_async._mirror import scheduler_of

    sync = SyncScheduler()
    sync.close()
    with pytest.raises(SchedulerNotRunningError, match=r"^f: the SyncScheduler is closed$"):
        scheduler_of(sync, "f")


def test_a_scheduler_from_plain_code_is_refused() -> None:
    with SyncScheduler() as sync:
        with pytest.raises(IvyError, match=r"call it from the scheduler's async code"):
            Mirror(sync.scheduler, RecordingSink(), 10.0, "f")
        assert kernel_of(sync.scheduler).pre_tick_hooks() == ()
