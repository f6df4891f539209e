"""Who is running in this task: the context variables the scheduler reads to refuse misuse.

Each task has its own copy of the context, so a variable set in a body's task says "this task runs
that command's code" for the task's whole life (and for tasks the body starts itself: they are the
command's own concurrency).
"""

from __future__ import annotations

import contextvars
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from ._driver import Strand
    from ._run import Run

__all__ = ["Inside", "inside"]


class Inside(NamedTuple):
    """The run whose code this task executes, and the strand when it is a body (not a hook)."""

    run: Run
    strand: Strand | None


inside: contextvars.ContextVar[Inside | None] = contextvars.ContextVar(
    "ivy_async_inside", default=None
)
