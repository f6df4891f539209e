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
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from ._enums import RunState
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

if TYPE_CHECKING:
    from ._command import Activation, Command
    from ._run import Run
    from ._scheduler import Scheduler

__all__ = ("Timeline", "TraceRecorder", "render_timeline")

REQUIREMENTS_PID = 1
COMMANDS_PID = 2
SCHEDULER_PID = 3
_TICKS_TID = 1
_PROCESSES = {
    REQUIREMENTS_PID: "requirements",
    COMMANDS_PID: "commands",
    SCHEDULER_PID: "scheduler",
}

TraceEvent = dict[str, Any]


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


class TraceRecorder:
    """Subscribes to a scheduler's events and keeps them as Chrome trace events.

    Recording starts at construction and stops at [`close`][ivy_async.trace.TraceRecorder.close] (or
    when the ``with`` block ends); [`to_dict`][ivy_async.trace.TraceRecorder.to_dict] and
    [`save`][ivy_async.trace.TraceRecorder.save] may be called at any time, and show the runs still
    live as bars that end "now" (with ``"open": true`` in their ``args``).

    ``ticks=False`` leaves out the per-tick markers (a long match at 50 Hz has many).
    """

    def __init__(self, scheduler: Scheduler, *, ticks: bool = True) -> None:
        self._sched = scheduler
        self._t0 = scheduler.time
        self._ticks = ticks
        self._events: list[TraceEvent] = []
        self._runs: dict[Run, _RunTrack] = {}
        self._run_ids: dict[Run, int] = {}
        self._req_tids: dict[Hashable, int] = {}
        self._cmd_tids: dict[Command, int] = {}
        self._track_names: dict[tuple[int, int], str] = {(SCHEDULER_PID, _TICKS_TID): "ticks"}
        self._last_time = self._t0
        self._unsubscribe = scheduler.events.subscribe(self._on_event)

    # -- recording ---------------------------------------------------------------------------

    def close(self) -> None:
        """Stop recording (what was recorded stays available)."""
        self._unsubscribe()

    def __enter__(self) -> TraceRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _on_event(self, event: Event) -> None:
        self._last_time = max(self._last_time, event.time)
        handler = _HANDLERS.get(type(event))
        if handler is not None:
            handler(self, event)

    def _ts(self, time: float) -> float:
        return round((time - self._t0) * 1e6, 3)

    def _run_id(self, run: Run) -> int:
        found = self._run_ids.get(run)
        if found is None:
            found = self._run_ids[run] = len(self._run_ids) + 1
        return found

    def _req_tid(self, req: Hashable) -> int:
        tid = self._req_tids.get(req)
        if tid is None:
            tid = self._req_tids[req] = len(self._req_tids) + 1
            self._track_names[(REQUIREMENTS_PID, tid)] = requirement_label(req)
        return tid

    def _cmd_tid(self, run: Run) -> int:
        command = run.command
        tid = self._cmd_tids.get(command)
        if tid is None:
            tid = self._cmd_tids[command] = len(self._cmd_tids) + 1
            taken = set(self._track_names.values())
            name = command.name
            n = 2
            while name in taken:  # two commands with one name still get a track each
                name = f"{command.name} ({n})"
                n += 1
            self._track_names[(COMMANDS_PID, tid)] = name
        return tid

    def _base_args(self, run: Run) -> dict[str, Any]:
        return {
            "run": self._run_id(run),
            "command": run.command.name,
            "priority": run.priority,
            "requires": sorted(requirement_label(r) for r in run.requires),
        }

    def _instant(
        self,
        name: str,
        cat: str,
        time: float,
        pid: int,
        tid: int,
        args: dict[str, Any],
        *,
        scope: str = "t",
    ) -> None:
        self._events.append(
            {
                "name": name,
                "cat": cat,
                "ph": "i",
                "s": scope,
                "ts": self._ts(time),
                "pid": pid,
                "tid": tid,
                "args": args,
            }
        )

    def _span(
        self,
        name: str,
        cat: str,
        start: float,
        end: float,
        pid: int,
        tid: int,
        args: dict[str, Any],
    ) -> TraceEvent:
        ts = self._ts(start)
        return {
            "name": name,
            "cat": cat,
            "ph": "X",
            "ts": ts,
            "dur": max(0.0, round(self._ts(end) - ts, 3)),
            "pid": pid,
            "tid": tid,
            "args": args,
        }

    def _track(self, run: Run) -> _RunTrack:
        track = self._runs.get(run)
        if track is None:
            track = self._runs[run] = _RunTrack()
        return track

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
        args = self._base_args(run) | track.span_args | end
        name = run.command.name if track.kind == "running" else track.kind
        self._events.append(
            self._span(name, track.kind, track.since, time, COMMANDS_PID, self._cmd_tid(run), args)
        )
        track.kind = None

    def _hold(self, run: Run, time: float) -> None:
        self._track(run).holding_since = time
        for req in run.requires:
            self._req_tid(req)

    def _release(self, run: Run, time: float, **end: Any) -> None:
        track = self._track(run)
        since = track.holding_since
        if since is None:
            return
        track.holding_since = None
        args = self._base_args(run) | end
        for req in sorted(run.requires, key=requirement_label):
            self._events.append(
                self._span(
                    run.command.name,
                    "holder",
                    since,
                    time,
                    REQUIREMENTS_PID,
                    self._req_tid(req),
                    args,
                )
            )

    # -- a composition's children -----------------------------------------------------------

    def _watch_children(self, run: Run, time: float) -> None:
        """Follow the run's frames from now on (once per run)."""
        track = self._track(run)
        if track.watcher is not None:
            return

        def watcher(activation: Activation, started: bool) -> None:
            self._on_frame(run, activation, started)

        track.watcher = watcher
        run._frames.watchers.append(watcher)
        for frame in run._frames:  # already running when the recording began
            track.children[frame] = time

    def _unwatch_children(self, run: Run, track: _RunTrack, time: float, **end: Any) -> None:
        self._close_children(run, track, time, **end)
        track.children.clear()
        if track.watcher is not None and track.watcher in run._frames.watchers:
            run._frames.watchers.remove(track.watcher)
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
                self._child_slice(run, activation, since, time, {})

    def _close_children(self, run: Run, track: _RunTrack, time: float, **end: Any) -> None:
        """End the slices of the run's active children at ``time`` (a suspension or an end)."""
        for activation, since in list(track.children.items()):
            if since is not None:
                self._child_slice(run, activation, since, time, end)
                track.children[activation] = None

    def _child_slice(
        self, run: Run, activation: Activation, since: float, time: float, end: dict[str, Any]
    ) -> None:
        """A child's slice on each requirement it needs, under its composition's holder bar."""
        self._events.extend(self._child_spans(run, activation, since, time, end))

    def _child_spans(
        self, run: Run, activation: Activation, since: float, time: float, end: dict[str, Any]
    ) -> list[TraceEvent]:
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
        return [
            self._span(
                command.name, "child", since, time, REQUIREMENTS_PID, self._req_tid(req), args
            )
            for req in sorted(command.requires, key=requirement_label)
        ]

    def _mark_requirements(
        self, run: Run, name: str, cat: str, time: float, args: dict[str, Any]
    ) -> None:
        for req in sorted(run.requires, key=requirement_label):
            self._instant(name, cat, time, REQUIREMENTS_PID, self._req_tid(req), args)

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
        self._instant(str(event), "rejection", event.time, COMMANDS_PID, self._cmd_tid(run), args)
        if event.by is not None:  # on the requirements it was refused
            for req in sorted(run.requires & event.by.requires, key=requirement_label):
                self._instant(
                    str(event), "rejection", event.time, REQUIREMENTS_PID, self._req_tid(req), args
                )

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
            self._instant(
                str(event), "interruption", event.time, COMMANDS_PID, self._cmd_tid(run), args
            )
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
        self._instant(str(event), "failure", event.time, COMMANDS_PID, self._cmd_tid(run), args)
        if self._track(run).holding_since is not None:
            self._mark_requirements(run, str(event), "failure", event.time, args)

    def _on_hook_failed(self, event: HookFailed) -> None:
        run = event.run
        assert run is not None
        args = self._base_args(run) | {"what": event.what, "exception": repr(event.exception)}
        self._instant(str(event), "failure", event.time, COMMANDS_PID, self._cmd_tid(run), args)

    def _on_tick(self, event: Tick) -> None:
        if not self._ticks:
            return
        ms = round(event.duration * 1e3, 4)
        self._instant(
            f"tick {event.tick}",
            "tick",
            event.time,
            SCHEDULER_PID,
            _TICKS_TID,
            {"tick": event.tick, "duration_ms": ms},
        )
        self._events.append(
            {
                "name": "tick duration",
                "cat": "tick",
                "ph": "C",
                "ts": self._ts(event.time),
                "pid": SCHEDULER_PID,
                "tid": _TICKS_TID,
                "args": {"ms": ms},
            }
        )

    def _on_overrun(self, event: TickOverrun) -> None:
        args = {
            "tick": event.tick,
            "period_ms": round(event.period * 1e3, 4),
            "actual_ms": round(event.actual * 1e3, 4),
            "slowest": [[name, round(dt * 1e3, 4)] for name, dt in event.slowest],
        }
        self._instant(str(event), "overrun", event.time, SCHEDULER_PID, _TICKS_TID, args, scope="g")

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
            self._instant(str(event), "stall", event.time, SCHEDULER_PID, _TICKS_TID, args)
        else:
            args = self._base_args(run) | args
            self._instant(str(event), "stall", event.time, COMMANDS_PID, self._cmd_tid(run), args)

    # -- export ---------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The trace as a JSON-ready dict (``{"traceEvents": [...], ...}``)."""
        now = max(self._last_time, self._sched.time)
        events = list(self._events)
        for run, track in self._runs.items():  # live runs: bars that end now
            if track.kind is not None:
                args = self._base_args(run) | track.span_args | {"open": True}
                name = run.command.name if track.kind == "running" else track.kind
                events.append(
                    self._span(
                        name, track.kind, track.since, now, COMMANDS_PID, self._cmd_tid(run), args
                    )
                )
            for activation, since in track.children.items():
                if since is not None:
                    events += self._child_spans(run, activation, since, now, {"open": True})
            if track.holding_since is not None:
                args = self._base_args(run) | {"open": True}
                for req in sorted(run.requires, key=requirement_label):
                    events.append(
                        self._span(
                            run.command.name,
                            "holder",
                            track.holding_since,
                            now,
                            REQUIREMENTS_PID,
                            self._req_tid(req),
                            args,
                        )
                    )
        # At one instant, the outer slice first: a composition's bar before its children's, as
        # the trace viewers nest them.
        events.sort(key=lambda e: (e["ts"], e["args"].get("depth", 0)))
        meta: list[TraceEvent] = []
        for pid, name in _PROCESSES.items():
            meta.append(
                {"name": "process_name", "ph": "M", "pid": pid, "tid": 0, "args": {"name": name}}
            )
            meta.append(
                {
                    "name": "process_sort_index",
                    "ph": "M",
                    "pid": pid,
                    "tid": 0,
                    "args": {"sort_index": pid},
                }
            )
        for (pid, tid), name in self._track_names.items():
            meta.append(
                {"name": "thread_name", "ph": "M", "pid": pid, "tid": tid, "args": {"name": name}}
            )
            meta.append(
                {
                    "name": "thread_sort_index",
                    "ph": "M",
                    "pid": pid,
                    "tid": tid,
                    "args": {"sort_index": tid},
                }
            )
        return {
            "traceEvents": meta + events,
            "displayTimeUnit": "ms",
            "otherData": {
                "generator": "ivy_async.trace",
                "clock": repr(self._sched.clock),
                "start_time": self._t0,
                "end_time": now,
            },
        }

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
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "render_timeline needs matplotlib: pip install 'ivy-async[plot]'"
        ) from exc

    data = _load(trace)
    events: list[Mapping[str, Any]] = list(data.get("traceEvents", ()))
    rows_by_tid: dict[int, str] = {}
    order: dict[int, int] = {}
    for e in events:
        if e.get("ph") == "M" and e.get("pid") == REQUIREMENTS_PID:
            if e.get("name") == "thread_name":
                rows_by_tid[int(e["tid"])] = str(e["args"]["name"])
            elif e.get("name") == "thread_sort_index":
                order[int(e["tid"])] = int(e["args"]["sort_index"])
    tids = sorted(rows_by_tid, key=lambda t: order.get(t, t))
    rows = tuple(rows_by_tid[t] for t in tids)
    row_of_tid = {tid: i for i, tid in enumerate(tids)}
    row_of_label = {label: i for i, label in enumerate(rows)}

    commands: dict[str, None] = {}
    for e in events:
        if e.get("ph") == "X" and e.get("pid") == REQUIREMENTS_PID:
            commands[str(e["name"])] = None
    palette = _palette(len(commands))
    colour = {name: palette[i] for i, name in enumerate(commands)}

    height = 1.6 + 0.75 * max(1, len(rows))
    fig = Figure(figsize=(13, height), layout="constrained")
    ax = fig.add_subplot()
    end = 0.0
    for e in events:
        if e.get("ph") == "X":
            end = max(end, (float(e["ts"]) + float(e.get("dur", 0))) / 1e6)
        elif "ts" in e:
            end = max(end, float(e["ts"]) / 1e6)
    end = max(end, 1e-3)

    def y_of(row: int) -> float:
        return float(len(rows) - 1 - row)  # first row at the top

    # A composition's children are drawn inside its bar, one lane per depth (the outermost at
    # the top), and its own name moves to a strip above them.
    children = [
        e
        for e in events
        if e.get("ph") == "X" and e.get("pid") == REQUIREMENTS_PID and e.get("cat") == "child"
    ]
    lanes: dict[int, int] = {}
    for e in children:
        tid, depth = int(e["tid"]), int(e.get("args", {}).get("depth", 1))
        lanes[tid] = max(lanes.get(tid, 0), depth)

    def has_children(e: Mapping[str, Any]) -> bool:
        start, stop = float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0))
        run = e.get("args", {}).get("run")
        return any(
            c["tid"] == e["tid"]
            and c.get("args", {}).get("run") == run
            and start <= float(c["ts"]) < stop
            for c in children
        )

    for e in events:
        ph, pid = e.get("ph"), e.get("pid")
        if ph == "X" and pid == REQUIREMENTS_PID and e.get("cat") == "child":
            if e.get("tid") not in row_of_tid:
                continue
            start, dur = float(e["ts"]) / 1e6, float(e.get("dur", 0)) / 1e6
            y = y_of(row_of_tid[int(e["tid"])])
            name = str(e["name"])
            depth = int(e.get("args", {}).get("depth", 1))
            lane = _CHILD_LANES / lanes[int(e["tid"])]
            bottom = y + _CHILD_TOP - depth * lane
            ax.broken_barh(
                [(start, max(dur, end / 2000))],
                (bottom + 0.01, lane - 0.02),
                facecolors=colour[name],
                edgecolor="black",
                linewidth=0.3,
            )
            if _fits(name, dur, end, 0.8) and lane >= 0.09:
                ax.text(
                    start + dur / 2,
                    bottom + lane / 2,
                    name,
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    clip_on=True,
                )
        elif ph == "X" and pid == REQUIREMENTS_PID and e.get("tid") in row_of_tid:
            start, dur = float(e["ts"]) / 1e6, float(e.get("dur", 0)) / 1e6
            y = y_of(row_of_tid[int(e["tid"])])
            name = str(e["name"])
            ax.broken_barh(
                [(start, max(dur, end / 2000))],
                (y - 0.05, 0.45),
                facecolors=colour[name],
                edgecolor="black",
                linewidth=0.4,
            )
            nested = has_children(e)
            if _fits(name, dur, end, 0.85 if nested else 1.0):
                ax.text(
                    start + dur / 2,
                    y + (0.34 if nested else 0.175),
                    name,
                    ha="center",
                    va="center",
                    fontsize=7 if nested else 8,
                    clip_on=True,
                )
        elif ph == "X" and pid == COMMANDS_PID and e.get("cat") in ("suspended", "queued"):
            start, dur = float(e["ts"]) / 1e6, float(e.get("dur", 0)) / 1e6
            name = str(e.get("args", {}).get("command", ""))
            suspended = e.get("cat") == "suspended"
            for label in e.get("args", {}).get("requires", ()):
                if label not in row_of_label:
                    continue
                y = y_of(row_of_label[label])
                ax.broken_barh(
                    [(start, max(dur, end / 2000))],
                    (y - 0.4, 0.28),
                    facecolors="white",
                    edgecolor=colour.get(name, "grey"),
                    hatch="////" if suspended else "...",
                    linewidth=0.8,
                )
                what = "suspended" if suspended else "queued"
                if _fits(f"{name} ({what})", dur, end, 0.85):
                    ax.text(
                        start + dur / 2,
                        y - 0.26,
                        f"{name} ({what})",
                        ha="center",
                        va="center",
                        fontsize=7,
                        clip_on=True,
                        bbox={"facecolor": "white", "edgecolor": "none", "pad": 0.5},
                    )
        elif ph == "i" and pid == REQUIREMENTS_PID and e.get("tid") in row_of_tid:
            y = y_of(row_of_tid[int(e["tid"])])
            t = float(e["ts"]) / 1e6
            cat = e.get("cat")
            if cat == "interruption":
                ax.plot(
                    [t],
                    [y + 0.5],
                    marker="X",
                    color="crimson",
                    markersize=9,
                    markeredgecolor="black",
                    markeredgewidth=0.5,
                    zorder=5,
                )
            elif cat == "suspension":
                ax.plot(
                    [t],
                    [y + 0.5],
                    marker="v",
                    color="darkorange",
                    markersize=8,
                    markeredgecolor="black",
                    markeredgewidth=0.5,
                    zorder=5,
                )
            elif cat == "rejection":
                ax.plot(
                    [t],
                    [y + 0.5],
                    marker="o",
                    color="white",
                    markersize=7,
                    markeredgecolor="dimgrey",
                    markeredgewidth=1.5,
                    zorder=5,
                )
            elif cat == "failure":
                ax.plot(
                    [t],
                    [y + 0.5],
                    marker="*",
                    color="red",
                    markersize=13,
                    markeredgecolor="black",
                    markeredgewidth=0.5,
                    zorder=5,
                )
        elif ph == "i" and e.get("cat") == "overrun":
            ax.axvline(float(e["ts"]) / 1e6, color="red", linestyle="--", linewidth=0.8)

    ax.set_yticks([y_of(i) + 0.175 for i in range(len(rows))], labels=list(rows))
    ax.set_ylim(-0.6, len(rows) - 0.3)
    ax.set_xlim(0, end * 1.01)
    ax.set_xlabel("scheduler time (s)")
    ax.grid(axis="x", linestyle=":", linewidth=0.5)
    ax.set_title(title or "ivy_async: who held each requirement")
    handles: list[Any] = [Patch(facecolor=colour[n], edgecolor="black", label=n) for n in commands]
    handles += [
        Patch(
            facecolor="white", edgecolor="grey", hatch="////", label="suspended (waits to resume)"
        ),
        Patch(facecolor="white", edgecolor="grey", hatch="...", label="queued"),
        Line2D([], [], marker="X", color="crimson", linestyle="none", label="interrupted"),
        Line2D([], [], marker="v", color="darkorange", linestyle="none", label="suspended"),
        Line2D([], [], marker="*", color="red", linestyle="none", markersize=11, label="failed"),
        Line2D(
            [],
            [],
            marker="o",
            color="white",
            markeredgecolor="dimgrey",
            linestyle="none",
            label="rejected",
        ),
    ]
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(6, len(handles)),
        fontsize=8,
        frameon=False,
    )
    target = Path(path).resolve()
    fig.savefig(target, dpi=110)
    return Timeline(path=target, rows=rows, commands=tuple(commands))


# The children's lanes inside a holder bar (which spans y - 0.05 to y + 0.40): from just under
# the strip that names the composition down to the bar's bottom.
_CHILD_TOP = 0.29
_CHILD_LANES = 0.33

_PLOT_WIDTH_PX = 1250  # the axes' width at 13 in and 110 dpi, give or take the labels


def _fits(text: str, dur: float, end: float, scale: float = 1.0) -> bool:
    """Whether ``text`` (at font size 8, or ``scale`` times it) fits in a bar ``dur`` long."""
    return dur / end * _PLOT_WIDTH_PX > (len(text) * 5.2 * scale + 6)


def _palette(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab20" if n > 10 else "tab10"]
    size = 20 if n > 10 else 10
    return [cmap(i % size) for i in range(n)]
