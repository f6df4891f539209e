"""When a ``race``, ``deadline`` or ``parallel`` is decided: one rule for both kinds of group.

The step-program groups (`ivy_async._steps`) and the concurrent ones (`ivy_async._concurrent`)
decide by the same rule; each says which of its children have finished.
"""

from __future__ import annotations

from collections.abc import Sequence

from ._enums import GroupKind

__all__ = ["won", "won_early"]


def won(kind: GroupKind, finished: Sequence[bool]) -> bool:
    """Whether the children finished so far (in argument order) decide the group's success: a
    race by any child, a deadline by its first, a parallel by all of them."""
    if kind is GroupKind.RACE:
        return any(finished)
    if kind is GroupKind.DEADLINE:
        return bool(finished) and finished[0]
    return all(finished)


def won_early(kind: GroupKind, finished: Sequence[bool]) -> bool:
    """`won`, before every child is over: only a race or a deadline can be (a parallel waits)."""
    return kind is not GroupKind.PARALLEL and won(kind, finished)
