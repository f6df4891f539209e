"""Who is running here: the context variables behind ``current_scheduler()`` and misuse checks.

Each task has its own copy of the context, so a variable set in a task holds for that task's
whole life and for the tasks it starts. Three things are kept:

- the scheduler of the ``async with Scheduler()`` block this task runs in (``current_scheduler``);
- this thread's open sync bridge, for ``cmd.schedule()`` in plain synchronous robot code;
- the run whose code this task executes (a body or a hook), so that the scheduler can refuse a
  tick from inside a command and let ``settle()`` in a body skip its own slice.

A scheduler counts as current only while it is open: ``opened`` and ``closed`` keep the set of
open ones, so a task that outlives its block never sees a stopped scheduler as current.
"""

from __future__ import annotations

import asyncio
import contextvars
import threading
import weakref
from typing import TYPE_CHECKING, NamedTuple, Protocol

from ._errors import SchedulerNotRunningError

if TYPE_CHECKING:
    from ._command import Command
    from ._kernel import Strand
    from ._run import Run
    from ._scheduler import Scheduler

__all__ = [
    "Inside",
    "Target",
    "closed",
    "current_scheduler",
    "current_target",
    "in_async_code",
    "inside",
    "opened",
    "scheduler_var",
    "sync_var",
]


class Target(Protocol):
    """What ``cmd.schedule()``, ``cmd.cancel()`` and ``cmd.is_scheduled()`` need of a scheduler."""

    def schedule(self, cmd: Command) -> Run: ...

    def cancel(self, target: Command | Run) -> None: ...

    def is_scheduled(self, cmd: Command) -> bool: ...


class Inside(NamedTuple):
    """The run whose code this task executes, and the strand when it is a body (not a hook)."""

    run: Run
    strand: Strand | None


scheduler_var: contextvars.ContextVar[Scheduler | None] = contextvars.ContextVar(
    "ivy_async_scheduler", default=None
)
sync_var: contextvars.ContextVar[tuple[Target, int] | None] = contextvars.ContextVar(
    "ivy_async_sync_scheduler", default=None
)
inside: contextvars.ContextVar[Inside | None] = contextvars.ContextVar(
    "ivy_async_inside", default=None
)

_open: weakref.WeakSet[object] = weakref.WeakSet()


def opened(target: object) -> None:
    """``target`` (a scheduler or a sync bridge) is open: it may be current from now on."""
    _open.add(target)


def closed(target: object) -> None:
    """``target`` has stopped: it is never current again."""
    _open.discard(target)


def current_scheduler() -> Scheduler:
    """The scheduler of the ``async with Scheduler()`` block this task runs in."""
    sched = scheduler_var.get()
    if sched is None or sched not in _open:
        raise SchedulerNotRunningError(
            "no ivy_async scheduler is running in this task; use `async with Scheduler() as "
            "sched:` around the code that schedules commands"
        )
    return sched


def current_target(what: str) -> Target:
    """Where ``cmd.schedule()`` goes: the running scheduler, else this thread's sync bridge."""
    sched = scheduler_var.get()
    if sched is not None and sched in _open:
        return sched
    entry = sync_var.get()
    if entry is not None and entry[0] in _open and entry[1] == threading.get_ident():
        return entry[0]
    raise SchedulerNotRunningError(
        f"Command.{what}(): no ivy_async scheduler is running here; use it inside "
        "`async with Scheduler() as sched:` (or a command body), or open a "
        "SyncScheduler in this thread first"
    )


def in_async_code() -> bool:
    """True inside a running event loop (asyncio, or any library sniffio knows)."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        pass
    else:
        return True
    try:
        import sniffio
    except ImportError:  # pragma: no cover - trio (and so sniffio) is not installed
        return False
    try:
        sniffio.current_async_library()
    except sniffio.AsyncLibraryNotFoundError:
        return False
    return True
