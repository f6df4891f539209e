"""The Chrome Trace Event format as the trace recorder writes it: its tracks and its events.

Three processes (groups of tracks): one track per requirement, one per command, and the
scheduler's tick track. Times are microseconds of scheduler time since the recording began.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import TYPE_CHECKING, Any

from ._events import requirement_label

if TYPE_CHECKING:
    from ._command import Command

__all__ = [
    "COMMANDS_PID",
    "REQUIREMENTS_PID",
    "SCHEDULER_PID",
    "TICKS_TID",
    "TraceEvent",
    "TraceLog",
]

REQUIREMENTS_PID = 1
COMMANDS_PID = 2
SCHEDULER_PID = 3
TICKS_TID = 1
_PROCESSES = {
    REQUIREMENTS_PID: "requirements",
    COMMANDS_PID: "commands",
    SCHEDULER_PID: "scheduler",
}

TraceEvent = dict[str, Any]


def _metadata(kind: str, pid: int, tid: int, name: str, index: int) -> list[TraceEvent]:
    """The name and the sort index of a process (``kind="process"``) or a track (``"thread"``)."""
    return [
        {"name": f"{kind}_name", "ph": "M", "pid": pid, "tid": tid, "args": {"name": name}},
        {
            "name": f"{kind}_sort_index",
            "ph": "M",
            "pid": pid,
            "tid": tid,
            "args": {"sort_index": index},
        },
    ]


class TraceLog:
    """A trace being written: its finished events and its named tracks, timed from ``t0``."""

    __slots__ = ("_cmd_tids", "_req_tids", "events", "t0", "track_names")

    def __init__(self, t0: float) -> None:
        self.t0 = t0
        self.events: list[TraceEvent] = []
        self._req_tids: dict[Hashable, int] = {}
        self._cmd_tids: dict[Command, int] = {}
        self.track_names: dict[tuple[int, int], str] = {(SCHEDULER_PID, TICKS_TID): "ticks"}

    def ts(self, time: float) -> float:
        """Scheduler ``time`` as a trace timestamp."""
        return round((time - self.t0) * 1e6, 3)

    def req_tid(self, req: Hashable) -> int:
        """The track of requirement ``req`` (made, and named by its label, on first use)."""
        tid = self._req_tids.get(req)
        if tid is None:
            tid = self._req_tids[req] = len(self._req_tids) + 1
            self.track_names[(REQUIREMENTS_PID, tid)] = requirement_label(req)
        return tid

    def cmd_tid(self, command: Command) -> int:
        """The track of ``command`` (made on first use; two commands with one name get two)."""
        tid = self._cmd_tids.get(command)
        if tid is None:
            tid = self._cmd_tids[command] = len(self._cmd_tids) + 1
            taken = set(self.track_names.values())
            name = command.name
            n = 2
            while name in taken:
                name = f"{command.name} ({n})"
                n += 1
            self.track_names[(COMMANDS_PID, tid)] = name
        return tid

    def instant(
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
        """Add an instant marker (``scope="g"``: across every track)."""
        self.events.append(
            {
                "name": name,
                "cat": cat,
                "ph": "i",
                "s": scope,
                "ts": self.ts(time),
                "pid": pid,
                "tid": tid,
                "args": args,
            }
        )

    def counter(self, name: str, cat: str, time: float, args: dict[str, Any]) -> None:
        """Add a sample of the scheduler's counter ``name``."""
        self.events.append(
            {
                "name": name,
                "cat": cat,
                "ph": "C",
                "ts": self.ts(time),
                "pid": SCHEDULER_PID,
                "tid": TICKS_TID,
                "args": args,
            }
        )

    def span(
        self,
        name: str,
        cat: str,
        start: float,
        end: float,
        pid: int,
        tid: int,
        args: dict[str, Any],
    ) -> TraceEvent:
        """A bar from ``start`` to ``end`` (not added: the caller adds it or keeps it open)."""
        ts = self.ts(start)
        return {
            "name": name,
            "cat": cat,
            "ph": "X",
            "ts": ts,
            "dur": max(0.0, round(self.ts(end) - ts, 3)),
            "pid": pid,
            "tid": tid,
            "args": args,
        }

    def document(self, events: list[TraceEvent], other: dict[str, Any]) -> dict[str, Any]:
        """The JSON-ready trace of ``events`` (sorted in place), with every track named."""
        # At one instant, the outer slice first: a composition's bar before its children's, as
        # the trace viewers nest them.
        events.sort(key=lambda e: (e["ts"], e["args"].get("depth", 0)))
        meta: list[TraceEvent] = []
        for pid, name in _PROCESSES.items():
            meta += _metadata("process", pid, 0, name, pid)
        for (pid, tid), name in self.track_names.items():
            meta += _metadata("thread", pid, tid, name, tid)
        return {
            "traceEvents": meta + events,
            "displayTimeUnit": "ms",
            "otherData": {"generator": "ivy_async.trace", **other},
        }
