"""The sync bridge's read-only views: ``snapshot()``, ``statistics()`` and ``events``, as on the
async scheduler.

The bridge runs its own asyncio loop in the caller's thread, so these are plain tests (no
backend to choose).
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from ivy_async import InterruptedBehavior, RunState
from ivy_async.events import Ended, Event, Started, Suspended
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking


@pytest.fixture
def sync() -> Iterator[SyncScheduler]:
    bridge = SyncScheduler(clock=VirtualClock())
    yield bridge
    bridge.close()


def test_snapshot_shows_who_runs_and_who_is_suspended(sync: SyncScheduler) -> None:
    log = Log()
    sync.schedule(ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND))
    sync.schedule(ticking(log, "score", requires=("arm",), priority=1))
    sync.tick()
    snap = sync.snapshot()
    assert [r.name for r in snap.running] == ["score"]
    assert [r.name for r in snap.suspended] == ["hold"]
    assert snap.holder("arm") == "score"
    assert snap.ticks.count == 1
    assert snap == sync.scheduler.snapshot()


def test_statistics_count_what_runs(sync: SyncScheduler) -> None:
    log = Log()
    sync.schedule(ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND))
    sync.schedule(ticking(log, "score", requires=("arm",), priority=1))
    sync.tick()
    stats = sync.statistics()
    assert (stats.running, stats.suspended) == (1, 1)
    assert stats == sync.scheduler.statistics()


def test_events_are_the_scheduler_events(sync: SyncScheduler) -> None:
    seen: list[Event] = []
    log = Log()
    assert sync.events is sync.scheduler.events
    sync.events.subscribe(seen.append)
    run = sync.schedule(
        ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    )
    sync.schedule(ticking(log, "score", requires=("arm",), priority=1, ticks=1))
    sync.tick()
    sync.tick()
    assert run.state is RunState.RUNNING
    kinds = [(type(e), e.name) for e in seen if isinstance(e, (Started, Suspended, Ended))]
    assert kinds[:4] == [
        (Started, "hold"),
        (Suspended, "hold"),
        (Started, "score"),
        (Ended, "score"),
    ]
