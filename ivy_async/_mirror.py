"""The engine under [`ivy_async.nt`][ivy_async.nt]: keeps a *sink* (NetworkTables, a data log) in
step.

A `Mirror` turns the scheduler's snapshot into flat typed keys (``runs/lift/state``...),
remembers the last value written under each, and hands a sink only what changed, plus every
event as one line. It knows nothing of ntcore, so the ``nt`` extra is needed only by the sinks.

Cost model: the hook at the start of every tick does nothing but read the clock and compare it
with the next due time until an update is due. At a due tick, if no event happened since the
last update, only the clocks move (``time_in_state`` of each live run, ``time``, ``ticks``);
the snapshot is taken and compared with what was written only after the scheduler did
something. Values are written only when they differ from the last written. Subscribing to the
events makes the scheduler build them, a ``Tick`` per tick among them: that, a microsecond or
two, is most of what a quiet tick pays (``benchmarks/bench_nt.py`` measures it all).

Lifetime: a task parked in the scheduler's task group closes the mirror when the scheduler
shuts down, so nothing it owns (an NT instance and its threads, an open file) outlives it.

Invariants: between two updates the sink holds exactly the values in ``_values``; a key of a
run that is no longer live has been dropped; ``_dirty`` is true whenever an event happened since
the last full update (so a quiet update may skip the snapshot and move only the clocks).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Literal

import anyio

from ._current import in_async_code
from ._errors import IvyError, IvyTypeError, IvyValueError, SchedulerNotRunningError
from ._events import EVENT_KINDS, ClockStep, Event, Tick, requirement_label
from ._kernel import kernel_of
from ._protocols import ClosedOnExit
from ._scheduler import Scheduler
from .sync import SyncScheduler

if TYPE_CHECKING:
    from ._run import Run
    from ._snapshot import Snapshot

__all__ = ("Kind", "Mirror", "Sink", "Value", "check_rate", "check_table", "scheduler_of")

Kind = Literal["string", "string[]", "int", "int[]", "double"]
Value = str | int | float | list[str] | list[int]

# An event line for every kind but Tick (one line per tick would drown the rest) and ClockStep.
_EVENT_KINDS = tuple(kind for kind in EVENT_KINDS if kind is not Tick and kind is not ClockStep)
logger = logging.getLogger("ivy_async")
_EARLY = 1e-6  # a tick at 0.0999999 s is the 0.1 s update (virtual clocks add up periods)


class Sink:
    """Where a mirror's values go: typed keys written, dropped, and a stream of event lines."""

    final_update = False  # write one last update when closing (a log keeps it; NT is torn down)

    def write(self, key: str, kind: Kind, value: Value, time: float) -> None:
        raise NotImplementedError

    def drop(self, key: str, time: float) -> None:
        raise NotImplementedError

    def event(self, text: str, time: float) -> None:
        raise NotImplementedError

    def cancel_requests(self) -> list[int]:
        return []

    def flush(self) -> None:
        """Called after each update."""

    def close(self, time: float) -> None:
        raise NotImplementedError


class Mirror(ClosedOnExit):
    """Keeps a sink in step with a scheduler; the common part of both handles.

    It remembers the last value written under every key, so an update writes only what changed
    and drops the keys of runs that are gone.
    """

    def __init__(self, sched: Scheduler | SyncScheduler, sink: Sink, rate: float, where: str):
        self._sched = scheduler_of(sched, where)
        self._sink = sink
        self._period = 1.0 / rate
        self._next = -math.inf  # the first tick publishes
        self._dirty = True  # an event happened since the last full update
        self._closed = False
        self._values: dict[str, Value] = {}
        self._timed: list[tuple[str, float]] = []  # (time_in_state key, since) of live runs
        self._ids: dict[Run, int] = {}
        self._by_id: dict[int, Run] = {}
        self._run_keys: dict[Run, str] = {}
        self._req_keys: dict[Hashable, str] = {}
        self._last_id = 0
        self._watch_scope: anyio.CancelScope | None = None
        start_watch = self._watch_starter(sched, where)  # raises before anything is hooked
        self._unsubscribe = self._sched.events.subscribe(self._on_event, *_EVENT_KINDS)
        self._unhook = kernel_of(self._sched).add_pre_tick(self._pre_tick)
        start_watch()

    # -- lifetime ----------------------------------------------------------------------------

    def _watch_starter(self, given: Scheduler | SyncScheduler, where: str) -> Callable[[], None]:
        """How to park a task in the scheduler's task group that closes this handle at shutdown.

        From async code (a body, or beside the scheduler) the task starts at once; a
        ``SyncScheduler`` called from plain code runs its loop just long enough to start it.
        """
        spawn = kernel_of(self._sched).start_service  # the scheduler is open (scheduler_of)
        name = f"{where} (closes it with the scheduler)"

        def start() -> None:
            spawn(self._watch, name=name)

        if in_async_code():
            return start
        if isinstance(given, SyncScheduler):

            async def start_in_loop() -> None:
                start()

            return lambda: given._run(where, start_in_loop())
        raise IvyError(
            f"{where}: call it from the scheduler's async code (inside "
            "`async with Scheduler() as sched:`), or pass a SyncScheduler"
        )

    async def _watch(self) -> None:
        if self._closed:
            return
        try:
            with anyio.CancelScope() as scope:
                self._watch_scope = scope
                await anyio.sleep_forever()
        finally:
            self._watch_scope = None
            try:
                self.close()
            except Exception:  # a dashboard that fails to close must not fail the shutdown
                logger.exception("closing %r at scheduler shutdown failed", self)

    @property
    def closed(self) -> bool:
        """True once the handle has stopped (by `close` or with the scheduler)."""
        return self._closed

    def close(self) -> None:
        """Stop updating and release everything (idempotent); see the module docstring."""
        if self._closed:
            return
        self._closed = True
        self._unsubscribe()
        self._unhook()
        if self._watch_scope is not None:
            self._watch_scope.cancel()
        now = self._sched.time
        try:
            if self._sink.final_update:
                self._publish(now)
        finally:
            self._sink.close(now)

    # -- updating ----------------------------------------------------------------------------

    def update(self) -> None:
        """Update now, whatever the rate (apply the dashboard's cancels, then publish)."""
        if self._closed:
            raise IvyError(f"{type(self).__name__}.update: this handle is closed")
        self._apply_cancels()
        self._publish(self._sched.time)

    def _pre_tick(self) -> None:
        now = self._sched.time
        if now + _EARLY < self._next:
            return  # the whole cost of a tick between two updates
        self._next += self._period
        if self._next <= now:  # the first update, or ticks were missed: keep the rate
            self._next = now + self._period
        self._apply_cancels()
        self._publish(now)

    def _on_event(self, event: Event) -> None:
        self._dirty = True
        self._sink.event(str(event), event.time)

    def _apply_cancels(self) -> None:
        for run_id in self._sink.cancel_requests():
            run = self._by_id.get(run_id)
            if run is not None and run.state.live:
                self._sched.cancel(run)

    def _publish(self, now: float) -> None:
        if self._dirty:
            self._dirty = False
            self._full_update(self._sched.snapshot(), now)
        else:
            for key, since in self._timed:
                self._put(key, "double", max(0.0, now - since), now)
            self._put_clocks(now)
        self._sink.flush()

    def _put(self, key: str, kind: Kind, value: Value, time: float) -> None:
        if key in self._values and self._values[key] == value:
            return
        self._values[key] = value
        self._sink.write(key, kind, value, time)

    def _put_clocks(self, now: float) -> None:
        sched = self._sched
        self._put("time", "double", now, now)
        ticks = sched.statistics().ticks
        self._put("ticks/count", "int", ticks.count, now)
        self._put("ticks/overruns", "int", ticks.overruns, now)
        self._put("ticks/last_ms", "double", ticks.last * 1e3, now)
        self._put("ticks/max_ms", "double", ticks.max * 1e3, now)

    def _full_update(self, snap: Snapshot, now: float) -> None:
        runs = snap.runs
        live = {r.run: r for r in runs if r.run is not None}
        for gone in [run for run in self._ids if run not in live]:
            del self._by_id[self._ids.pop(gone)]
            del self._run_keys[gone]
        taken = set(self._run_keys.values())
        for run, r in live.items():
            if run not in self._ids:
                self._last_id += 1
                self._ids[run] = self._last_id
                self._by_id[self._last_id] = run
                key = self._run_keys[run] = _unique(_key_part(r.name), taken)
                taken.add(key)

        frame: dict[str, tuple[Kind, Value]] = {
            "Scheduler/Names": ("string[]", [r.name for r in live.values()]),
            "Scheduler/Ids": ("int[]", [self._ids[run] for run in live]),
        }
        timed: list[tuple[str, float]] = []
        for run, r in live.items():
            base = f"runs/{self._run_keys[run]}/"
            frame[base + "state"] = ("string", r.state.name)
            frame[base + "priority"] = ("int", r.priority)
            frame[base + "time_in_state"] = ("double", r.time_in_state)
            frame[base + "requires"] = ("string[]", list(r.requires))
            frame[base + "id"] = ("int", self._ids[run])
            timed.append((base + "time_in_state", r.since))
        self._timed = timed

        seen = {req.requirement: req for req in snap.requirements}
        taken = set(self._req_keys.values())
        for requirement in seen:
            if requirement not in self._req_keys:
                key = _unique(_key_part(requirement_label(requirement)), taken)
                self._req_keys[requirement] = key
                taken.add(key)
        for requirement, key in self._req_keys.items():
            req = seen.get(requirement)
            base = f"requirements/{key}/"
            frame[base + "holder"] = ("string", "" if req is None else req.holder or "")
            frame[base + "waiting"] = ("string[]", [] if req is None else list(req.waiters))

        for key, (kind, value) in frame.items():
            self._put(key, kind, value, now)
        for key in [k for k in self._values if k.startswith("runs/") and k not in frame]:
            del self._values[key]
            self._sink.drop(key, now)
        self._put_clocks(now)


def scheduler_of(sched: object, where: str) -> Scheduler:
    if isinstance(sched, SyncScheduler):
        if sched.closed:
            raise SchedulerNotRunningError(f"{where}: the SyncScheduler is closed")
        inner = sched.scheduler
    elif isinstance(sched, Scheduler):
        inner = sched
    else:
        raise IvyTypeError(
            f"{where}: expected a Scheduler or a SyncScheduler, got {sched!r} "
            f"({type(sched).__name__})"
        )
    if not inner._accepting():
        state = "has stopped" if inner._used else "has not started"
        raise SchedulerNotRunningError(
            f"{where}: the scheduler {state}; call it inside `async with Scheduler() as sched:`"
        )
    return inner


def check_rate(rate: object, where: str) -> float:
    if isinstance(rate, bool) or not isinstance(rate, (int, float)):
        raise IvyTypeError(f"{where}: rate must be a number of updates per second, got {rate!r}")
    if not (0 < rate < math.inf):
        raise IvyValueError(f"{where}: rate must be positive and finite, got {rate!r}")
    return float(rate)


def check_table(table: object, where: str) -> str:
    if not isinstance(table, str):
        raise IvyTypeError(f"{where}: table must be a string like '/ivy', got {table!r}")
    name = "/" + table.strip("/")
    if name == "/":
        raise IvyValueError(f"{where}: table must name a table, like '/ivy', got {table!r}")
    return name


def _key_part(label: str) -> str:
    return label.replace("/", "_") or "_"


def _unique(name: str, taken: set[str]) -> str:
    if name not in taken:
        return name
    n = 2
    while f"{name} ({n})" in taken:
        n += 1
    return f"{name} ({n})"
