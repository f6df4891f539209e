"""The small vocabularies of ivy_async: how runs end, behave and what state they are in."""

from __future__ import annotations

import enum

__all__ = [
    "BlockedBehavior",
    "ConflictBehavior",
    "EndCondition",
    "InterruptedBehavior",
    "RunState",
]


class EndCondition(enum.Enum):
    """Why a command's ``on_end`` hook is being called.

    ``NATURALLY``, ``INTERRUPTED`` and ``ERROR`` are terminal: a started run gets exactly one of
    them. ``SUSPENDED`` is not: the run will resume later (and may be suspended again).

    >>> def stop_arm(condition: EndCondition) -> None:
    ...     if condition is EndCondition.SUSPENDED:
    ...         print("arm parked, will resume")
    """

    NATURALLY = "naturally"
    INTERRUPTED = "interrupted"
    SUSPENDED = "suspended"
    ERROR = "error"


class InterruptedBehavior(enum.Enum):
    """What a running command does when a higher-priority command takes its requirement."""

    END = "end"
    """End with ``end(INTERRUPTED)`` (the default)."""
    SUSPEND = "suspend"
    """Call ``end(SUSPENDED)``, wait, and resume when the requirements are free again."""


class BlockedBehavior(enum.Enum):
    """What a newly scheduled command does when a higher-priority command holds its requirement."""

    CANCEL = "cancel"
    """Be rejected at once (the default)."""
    QUEUE = "queue"
    """Wait in line and start when the requirements are free."""


class ConflictBehavior(enum.Enum):
    """What a new command does when an *equal*-priority command holds its requirement."""

    CANCEL = "cancel"
    """Be rejected at once."""
    QUEUE = "queue"
    """Wait in line behind the holder."""
    OVERRIDE = "override"
    """Interrupt the holder and start (the default)."""


class RunState(enum.Enum):
    """Where one run of a command is in its life.

    ``QUEUED``, ``RUNNING`` and ``SUSPENDED`` are *live*; the others are terminal.
    """

    QUEUED = "queued"
    RUNNING = "running"
    SUSPENDED = "suspended"
    FINISHED = "finished"
    INTERRUPTED = "interrupted"
    FAILED = "failed"
    REJECTED = "rejected"
    CANCELLED = "cancelled"

    live: bool
    """True for the states in which the run still waits or works."""


# A plain attribute of each member, set once: reading it is no call (a property was one, and
# testing membership in a set of members ran Enum's Python ``__hash__``), so the hot paths
# read ``state.live`` as they would a field.
for _state in RunState:
    _state.live = _state in (RunState.QUEUED, RunState.RUNNING, RunState.SUSPENDED)
del _state


# -- internal kinds (not exported) ----------------------------------------------------------------


class GroupKind(enum.Enum):
    """Which children decide when a ``parallel``/``race``/``deadline`` group is over."""

    PARALLEL = "parallel"  # all of them
    RACE = "race"  # the first to finish
    DEADLINE = "deadline"  # the first child


class Edge(enum.Enum):
    """What a binding does on an edge of its predicate (the method that added the action)."""

    RISE = "rise"
    FALL = "fall"
    RISE_TO_FALL = "rise_to_fall"
    FALL_TO_RISE = "fall_to_rise"
    TOGGLE_RISE = "toggle_rise"
    TOGGLE_FALL = "toggle_fall"
