"""What a scheduler's events become in a log: decisions (compared) and timing reports (not).

Run ids are given here, in the order the log first sees each run, and forgotten when the run
ends: the same program on the same inputs numbers its runs the same way in every process.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from ivy_async._errors import HookTimeoutError
from ivy_async._events import EVENT_KINDS, Tick
from ivy_async.events import (
    ClockStep,
    Ended,
    Event,
    Failed,
    HookFailed,
    Queued,
    Rejected,
    Stalled,
    Started,
    Suspended,
    TickOverrun,
    requirement_label,
)

from ._format import Decision

if TYPE_CHECKING:
    from ivy_async._run import Run

__all__ = ["WATCHED", "DecisionRecorder"]

WATCHED = tuple(kind for kind in EVENT_KINDS if kind is not Tick)
"""The events a log listens to: every kind the scheduler emits but `Tick`."""

_ADDRESS = re.compile(r"0x[0-9a-fA-F]{6,}")


def _shared(run: Run | None, other: Run | None) -> str:
    if run is None or other is None:
        return ""
    return ", ".join(sorted(requirement_label(r) for r in run.requires & other.requires))


def _error_text(exc: BaseException | None) -> str:
    if exc is None:
        return "?"
    return _ADDRESS.sub("0x…", f"{type(exc).__name__}: {exc}")


class DecisionRecorder:
    """Turns events into decisions, numbering the runs (see the module docstring)."""

    __slots__ = ("_ids", "_next_id")

    def __init__(self) -> None:
        self._ids: dict[Run, int] = {}
        self._next_id = 0

    def _id(self, run: Run | None) -> int | None:
        if run is None:
            return None
        found = self._ids.get(run)
        if found is None:
            found = self._ids[run] = self._next_id
            self._next_id += 1
        return found

    def decide(self, event: Event) -> Decision | str:
        """The decision ``event`` is, or the text of a timing report (never compared)."""
        kind = type(event)
        run = event.run
        if kind is TickOverrun or kind is Stalled or kind is ClockStep:
            return str(event)
        if kind is HookFailed and isinstance(getattr(event, "exception", None), HookTimeoutError):
            return str(event)
        rid = self._id(run)
        assert rid is not None
        assert run is not None
        name = run.command.name
        if kind is Started:
            labels = ", ".join(sorted(requirement_label(r) for r in run.requires))
            decision = Decision("started", rid, name, requirements=labels)
        elif kind is Queued or kind is Suspended or kind is Rejected:
            cause: Run | None = getattr(event, "behind" if kind is Queued else "by")
            decision = Decision(
                kind.__name__.lower(),
                rid,
                name,
                self._id(cause),
                cause.command.name if cause is not None else "",
                _shared(run, cause),
            )
            if kind is Rejected:
                self._ids.pop(run, None)
        elif kind is Ended:
            by: Run | None = event.by  # type: ignore[attr-defined]
            decision = Decision(
                "ended",
                rid,
                name,
                self._id(by),
                by.command.name if by is not None else "",
                _shared(run, by),
                event.state.name.lower(),  # type: ignore[attr-defined]
            )
            self._ids.pop(run, None)
        elif kind is Failed:
            decision = Decision("failed", rid, name, detail=_error_text(event.exception))  # type: ignore[attr-defined]
        elif kind is HookFailed:
            what = event.what  # type: ignore[attr-defined]
            detail = f"{what}: {_error_text(event.exception)}"  # type: ignore[attr-defined]
            decision = Decision("hook failed", rid, name, detail=detail)
        else:
            decision = Decision(kind.__name__.lower(), rid, name)
        return decision
