"""Record what a scheduler did, export it as a Chrome trace, and draw it as a timeline.

>>> recorder = TraceRecorder(sched)                           # doctest: +SKIP
>>> ...                                                       # the match runs
>>> recorder.save("match-trace.json")                         # doctest: +SKIP
>>> render_timeline(recorder, "match-timeline.png")           # doctest: +SKIP

The JSON is the Chrome Trace Event format (the "JSON object" flavour): open it in
https://ui.perfetto.dev or ``chrome://tracing``. It has three groups of tracks:

- **requirements**: one track per requirement; a bar per holder, named for its command, from the
  moment it started (or resumed) on it until it was suspended or ended. A composition's children
  are slices nested under its bar (category ``child``; ``args`` give their ``parent`` and
  ``depth``), on the requirements each child needs, from when the child started to when it ended
  (split where the composition was suspended). Instant markers show where a holder was
  interrupted (category ``interruption``), suspended (``suspension``) or failed (``failure``).
- **commands**: one track per command; bars for the time it spent ``running``, ``queued`` and
  ``suspended`` (the category says which), and instant markers for rejections and failures.
- **scheduler**: one marker per tick (with its duration in ``args``), a ``tick duration``
  counter, and a global marker for every overrun.

Timestamps are microseconds of *scheduler* time since the recorder started, so a match replayed
on a [`VirtualClock`][ivy_async.testing.VirtualClock] shows match time, not the few milliseconds it
took.

[`render_timeline`][ivy_async.trace.render_timeline] draws the requirement tracks with matplotlib
(the ``plot`` extra): one row per requirement, holders as coloured bars (a composition's children as
labelled sub-bars inside its bar, a lane per level of nesting), suspended claims hatched under them,
queued claims dotted, interruptions marked with a cross and failures with a star. It reads the
exported JSON only, so it can redraw a trace saved earlier.
Rejections show as hollow circles on the requirements that were refused.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ._chrome import COMMANDS_PID as COMMANDS_PID  # the track groups, for readers of a trace
from ._chrome import REQUIREMENTS_PID as REQUIREMENTS_PID
from ._chrome import SCHEDULER_PID as SCHEDULER_PID
from ._chrome import TICKS_TID, TraceEvent, TraceLog
from ._enums import RunState
from ._errors import IvyTypeError, SchedulerNotRunningError
from ._events import (
    Ended,
    Event,
    Failed,
    HookFailed,
    Queued,
    Rejected,
    Resumed,
    Scheduled,
    Stalled,
    Started,
    Suspended,
    Tick,
    TickOverrun,
    requirement_label,
)
from ._kernel import kernel_of_run
from ._protocols import ClosedOnExit
from ._scheduler import Scheduler

if TYPE_CHECKING:
    from ._command import Activation
    from ._run import Run
    from .sync import SyncScheduler

__all__ = ("Timeline", "TraceRecorder", "render_timeline")


def _async_scheduler(scheduler: object) -> Scheduler:
    """The async scheduler to record: the one given, or the one inside a SyncScheduler."""
    if isinstance(scheduler, Scheduler):
        return scheduler
    inner = getattr(scheduler, "scheduler", None)  # a SyncScheduler, without importing sync
    if isinstance(inner, Scheduler):
        if getattr(scheduler, "closed", False):
            raise SchedulerNotRunningError(
                f"TraceRecorder: {scheduler!r} is closed; make the recorder while it is open"
            )
        return inner
    raise IvyTypeError(
        f"TraceRecorder: expected a Scheduler or a SyncScheduler, got {scheduler!r} "
        f"({type(scheduler).__name__})"
    )


class _RunTrack:
    """What the recorder knows about one live run."""

    __slots__ = ("children", "holding_since", "kind", "since", "span_args", "watcher")

    def __init__(self) -> None:
        self.kind: str | None = None  # "queued" | "running" | "suspended"
        self.since = 0.0
        self.span_args: dict[str, Any] = {}
        self.holding_since: float | None = None
        self.children: dict[Activation, float | None] = {}
        """The run's active children (its frames), each with the time its current slice began
        (None while the run is suspended: a child's slice never spans a suspension)."""
        self.watcher: Callable[[Activation, bool], None] | None = None


class TraceRecorder(ClosedOnExit):
    """Subscribes to a scheduler's events and keeps them as Chrome trace events.

    Recording starts at construction and stops at [`close`][ivy_async.trace.TraceRecorder.close] (or
    when the ``with`` block ends); [`to_dict`][ivy_async.trace.TraceRecorder.to_dict] and
    [`save`][ivy_async.trace.TraceRecorder.save] may be called at any time, and show the runs still
    live as bars that end "now" (with ``"open": true`` in their ``args``).

    ``scheduler`` is a [`Scheduler`][ivy_async.Scheduler] or an open
    [`SyncScheduler`][ivy_async.sync.SyncScheduler] (the one an ``IvyRobot`` ticks):

        with SyncScheduler(clock=VirtualClock()) as sched, TraceRecorder(sched) as recorder:
            ...                                  # the robot loop ticks sched
            recorder.save("match-trace.json")

    ``ticks=False`` leaves out the per-tick markers (a long match at 50 Hz has many).
    """

    def __init__(self, scheduler: Scheduler | SyncScheduler, *, ticks: bool = True) -> None:
        scheduler = _async_scheduler(scheduler)
        self._sched = scheduler
        self._ticks = ticks
        self._log = TraceLog(scheduler.time)
        self._runs: dict[Run, _RunTrack] = {}
        self._run_ids: dict[Run, int] = {}
        self._last_time = scheduler.time
        self._unsubscribe = scheduler.events.subscribe(self._on_event)

    # -- recording ---------------------------------------------------------------------------

    def close(self) -> None:
        """Stop recording (what was recorded stays available)."""
        self._unsubscribe()

    def _on_event(self, event: Event) -> None:
        self._last_time = max(self._last_time, event.time)
        handler = _HANDLERS.get(type(event))
        if handler is not None:
            handler(self, event)

    def _run_id(self, run: Run) -> int:
        found = self._run_ids.get(run)
        if found is None:
            found = self._run_ids[run] = len(self._run_ids) + 1
        return found

    def _cmd_tid(self, run: Run) -> int:
        return self._log.cmd_tid(run.command)

    def _base_args(self, run: Run) -> dict[str, Any]:
        return {
            "run": self._run_id(run),
            "command": run.command.name,
            "priority": run.priority,
            "requires": sorted(requirement_label(r) for r in run.requires),
        }

    def _track(self, run: Run) -> _RunTrack:
        track = self._runs.get(run)
        if track is None:
            track = self._runs[run] = _RunTrack()
        return track

    # -- bars and markers --------------------------------------------------------------------

    def _state_bar(
        self, run: Run, track: _RunTrack, time: float, end: dict[str, Any]
    ) -> TraceEvent:
        """The bar of the run's current state (on its command's track), ending at ``time``."""
        kind = track.kind
        assert kind is not None
        args = self._base_args(run) | track.span_args | end
        name = run.command.name if kind == "running" else kind
        return self._log.span(name, kind, track.since, time, COMMANDS_PID, self._cmd_tid(run), args)

    def _holder_bars(
        self, run: Run, since: float, time: float, end: dict[str, Any]
    ) -> list[TraceEvent]:
        """The run's holder bar on each of its requirements, from ``since`` to ``time``."""
        args = self._base_args(run) | end
        log = self._log
        return [
            log.span(
                run.command.name, "holder", since, time, REQUIREMENTS_PID, log.req_tid(r), args
            )
            for r in sorted(run.requires, key=requirement_label)
        ]

    def _mark_command(
        self, run: Run, name: str, cat: str, time: float, args: dict[str, Any]
    ) -> None:
        self._log.instant(name, cat, time, COMMANDS_PID, self._cmd_tid(run), args)

    def _mark_requirements(
        self, run: Run, name: str, cat: str, time: float, args: dict[str, Any]
    ) -> None:
        for req in sorted(run.requires, key=requirement_label):
            self._log.instant(name, cat, time, REQUIREMENTS_PID, self._log.req_tid(req), args)

    def _enter(self, run: Run, kind: str, time: float, **args: Any) -> None:
        """Close the run's current state bar and open one for ``kind``."""
        track = self._track(run)
        self._leave(run, track, time)
        track.kind = kind
        track.since = time
        track.span_args = args

    def _leave(self, run: Run, track: _RunTrack, time: float, **end: Any) -> None:
        if track.kind is None:
            return
        self._log.events.append(self._state_bar(run, track, time, end))
        track.kind = None

    def _hold(self, run: Run, time: float) -> None:
        self._track(run).holding_since = time
        for req in run.requires:
            self._log.req_tid(req)

    def _release(self, run: Run, time: float, **end: Any) -> None:
        track = self._track(run)
        since = track.holding_since
        if since is None:
            return
        track.holding_since = None
        self._log.events.extend(self._holder_bars(run, since, time, end))

    # -- a composition's children -----------------------------------------------------------

    def _watch_children(self, run: Run, time: float) -> None:
        """Follow the run's frames from now on (once per run)."""
        track = self._track(run)
        if track.watcher is not None:
            return

        def watcher(activation: Activation, started: bool) -> None:
            self._on_frame(run, activation, started)

        track.watcher = watcher
        frames = kernel_of_run(run).watched_frames(run)
        frames.watch(watcher)
        for frame in frames:  # already running when the recording began
            track.children[frame] = time

    def _unwatch_children(self, run: Run, track: _RunTrack, time: float, **end: Any) -> None:
        self._close_children(run, track, time, **end)
        track.children.clear()
        if track.watcher is not None:
            kernel_of_run(run).watched_frames(run).unwatch(track.watcher)
        track.watcher = None

    def _on_frame(self, run: Run, activation: Activation, started: bool) -> None:
        track = self._runs.get(run)
        if track is None:
            return
        time = self._sched.time
        self._last_time = max(self._last_time, time)
        if started:
            track.children[activation] = None if track.kind == "suspended" else time
        elif activation in track.children:
            since = track.children.pop(activation)
            if since is not None:
                self._log.events.extend(self._child_spans(run, activation, since, time, {}))

    def _close_children(self, run: Run, track: _RunTrack, time: float, **end: Any) -> None:
        """End the slices of the run's active children at ``time`` (a suspension or an end)."""
        for activation, since in list(track.children.items()):
            if since is not None:
                self._log.events.extend(self._child_spans(run, activation, since, time, end))
                track.children[activation] = None

    def _child_spans(
        self, run: Run, activation: Activation, since: float, time: float, end: dict[str, Any]
    ) -> list[TraceEvent]:
        """A child's slice on each requirement it needs, under its composition's holder bar."""
        command = activation.command
        if command is None or not command.requires:
            return []
        depth, parent = 1, activation.parent
        while parent is not None:
            depth += 1
            parent = parent.parent
        outer = activation.parent
        args = {
            "run": self._run_id(run),
            "command": command.name,
            "composition": run.command.name,
            "parent": run.command.name
            if outer is None or outer.command is None
            else outer.command.name,
            "depth": depth,
            "requires": sorted(requirement_label(r) for r in command.requires),
        } | end
        log = self._log
        return [
            log.span(command.name, "child", since, time, REQUIREMENTS_PID, log.req_tid(req), args)
            for req in sorted(command.requires, key=requirement_label)
        ]

    # -- one handler per event kind -----------------------------------------------------------

    def _on_scheduled(self, event: Scheduled) -> None:
        assert event.run is not None
        self._cmd_tid(event.run)  # every command scheduled gets its track, rejected or not

    def _on_queued(self, event: Queued) -> None:
        assert event.run is not None
        behind = None if event.behind is None else event.behind.command.name
        self._enter(event.run, "queued", event.time, behind=behind)

    def _on_rejected(self, event: Rejected) -> None:
        run = event.run
        assert run is not None
        by = None if event.by is None else event.by.command.name
        args = self._base_args(run) | {"by": by}
        self._mark_command(run, str(event), "rejection", event.time, args)
        if event.by is not None:  # on the requirements it was refused
            for req in sorted(run.requires & event.by.requires, key=requirement_label):
                tid = self._log.req_tid(req)
                self._log.instant(str(event), "rejection", event.time, REQUIREMENTS_PID, tid, args)

    def _on_started(self, event: Started | Resumed) -> None:
        run = event.run
        assert run is not None
        self._enter(run, "running", event.time)
        self._hold(run, event.time)
        self._watch_children(run, event.time)
        children = self._track(run).children
        for activation, since in children.items():
            if since is None:  # resumed: its children's slices go on
                children[activation] = event.time

    def _on_suspended(self, event: Suspended) -> None:
        run = event.run
        assert run is not None
        by = None if event.by is None else event.by.command.name
        self._close_children(run, self._track(run), event.time, end="suspended", by=by)
        self._release(run, event.time, end="suspended", by=by)
        self._enter(run, "suspended", event.time, by=by)
        args = self._base_args(run) | {"by": by}
        self._mark_requirements(run, str(event), "suspension", event.time, args)

    def _on_ended(self, event: Ended) -> None:
        run = event.run
        assert run is not None
        track = self._track(run)
        by = None if event.by is None else event.by.command.name
        end = {"end": event.state.name.lower(), "by": by}
        was_holding = track.holding_since is not None
        self._unwatch_children(run, track, event.time, **end)
        self._release(run, event.time, **end)
        self._leave(run, track, event.time, **end)
        del self._runs[run]
        if event.state is RunState.INTERRUPTED:
            args = self._base_args(run) | {"by": by}
            self._mark_command(run, str(event), "interruption", event.time, args)
            if was_holding:
                self._mark_requirements(run, str(event), "interruption", event.time, args)

    def _on_failed(self, event: Failed) -> None:
        run = event.run
        assert run is not None
        args = self._base_args(run) | {
            "exception": repr(event.exception),
            "scheduled_at": event.where,
            "origin": event.origin,
        }
        self._mark_command(run, str(event), "failure", event.time, args)
        if self._track(run).holding_since is not None:
            self._mark_requirements(run, str(event), "failure", event.time, args)

    def _on_hook_failed(self, event: HookFailed) -> None:
        run = event.run
        assert run is not None
        args = self._base_args(run) | {"what": event.what, "exception": repr(event.exception)}
        self._mark_command(run, str(event), "failure", event.time, args)

    def _on_tick(self, event: Tick) -> None:
        if not self._ticks:
            return
        ms = round(event.duration * 1e3, 4)
        args = {"tick": event.tick, "duration_ms": ms}
        self._log.instant(f"tick {event.tick}", "tick", event.time, SCHEDULER_PID, TICKS_TID, args)
        self._log.counter("tick duration", "tick", event.time, {"ms": ms})

    def _on_overrun(self, event: TickOverrun) -> None:
        args = {
            "tick": event.tick,
            "period_ms": round(event.period * 1e3, 4),
            "actual_ms": round(event.actual * 1e3, 4),
            "slowest": [[name, round(dt * 1e3, 4)] for name, dt in event.slowest],
        }
        self._log.instant(
            str(event), "overrun", event.time, SCHEDULER_PID, TICKS_TID, args, scope="g"
        )

    def _on_stalled(self, event: Stalled) -> None:
        args: dict[str, Any] = {
            "what": event.what,
            "where": event.where,
            "function": event.function,
            "via": event.via,
            "held_ms": round(event.held * 1e3, 4),
            "failed": event.failed,
        }
        run = event.run
        if run is None:  # the tick's own user code (bindings, predicates)
            self._log.instant(str(event), "stall", event.time, SCHEDULER_PID, TICKS_TID, args)
        else:
            self._mark_command(run, str(event), "stall", event.time, self._base_args(run) | args)

    # -- export ---------------------------------------------------------------------------------

    def _open_bars(self, run: Run, track: _RunTrack, now: float) -> list[TraceEvent]:
        """The bars of a live run, ending ``now`` and marked open."""
        bars = [] if track.kind is None else [self._state_bar(run, track, now, {"open": True})]
        for activation, since in track.children.items():
            if since is not None:
                bars += self._child_spans(run, activation, since, now, {"open": True})
        if track.holding_since is not None:
            bars += self._holder_bars(run, track.holding_since, now, {"open": True})
        return bars

    def to_dict(self) -> dict[str, Any]:
        """The trace as a JSON-ready dict (``{"traceEvents": [...], ...}``)."""
        now = max(self._last_time, self._sched.time)
        events = list(self._log.events)
        for run, track in self._runs.items():  # live runs: bars that end now
            events += self._open_bars(run, track, now)
        other = {"clock": repr(self._sched.clock), "start_time": self._log.t0, "end_time": now}
        return self._log.document(events, other)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the trace as JSON to ``path``; returns the absolute path written."""
        target = Path(path).resolve()
        with open(target, "w", encoding="utf-8") as f:
            json.dump(self.to_dict(), f, separators=(",", ":"))
        return target

    def render(self, path: str | os.PathLike[str], *, title: str | None = None) -> Timeline:
        """Shorthand for [`render_timeline`][ivy_async.trace.render_timeline] on this recording."""
        return render_timeline(self, path, title=title)


_HANDLERS: dict[type[Event], Any] = {
    Scheduled: TraceRecorder._on_scheduled,
    Queued: TraceRecorder._on_queued,
    Rejected: TraceRecorder._on_rejected,
    Started: TraceRecorder._on_started,
    Resumed: TraceRecorder._on_started,
    Suspended: TraceRecorder._on_suspended,
    Ended: TraceRecorder._on_ended,
    Failed: TraceRecorder._on_failed,
    HookFailed: TraceRecorder._on_hook_failed,
    Tick: TraceRecorder._on_tick,
    TickOverrun: TraceRecorder._on_overrun,
    Stalled: TraceRecorder._on_stalled,
}


# -- the timeline picture ----------------------------------------------------------------------


@dataclass(frozen=True)
class Timeline:
    """What [`render_timeline`][ivy_async.trace.render_timeline] drew: the file, its rows top to
    bottom, and the legend."""

    path: Path
    rows: tuple[str, ...]
    commands: tuple[str, ...]


def _load(trace: TraceRecorder | Mapping[str, Any] | str | os.PathLike[str]) -> Mapping[str, Any]:
    if isinstance(trace, TraceRecorder):
        return trace.to_dict()
    if isinstance(trace, Mapping):
        return trace
    with open(trace, encoding="utf-8") as f:
        loaded: Mapping[str, Any] = json.load(f)
    return loaded


def render_timeline(
    trace: TraceRecorder | Mapping[str, Any] | str | os.PathLike[str],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Timeline:
    """Draw the requirement tracks of ``trace`` (a recorder, a trace dict or a JSON file).

    The format follows ``path``'s suffix (``.png``, ``.svg``, ``.pdf``). Needs matplotlib
    (``pip install 'ivy-async[plot]'``); draws off-screen, so it works without a display.
    """
    try:
        from ._timeline import draw
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "render_timeline needs matplotlib: pip install 'ivy-async[plot]'"
        ) from exc

    target = Path(path).resolve()
    rows, commands = draw(_load(trace), target, title)
    return Timeline(path=target, rows=rows, commands=commands)
