"""Backends: what differs between event loops, chosen once per scheduler.

A scheduler asks `current_backend` once, when it is entered, and keeps the answer: every wait
and wake-up of its strands goes through that backend's objects from then on, and nothing else
in ivy_async tests which event loop it runs on. The choice is made the way anyio makes its own
(``sniffio`` names the running library, and each library's backend is a module-level singleton,
imported the first time it is asked for):

- ``asyncio`` (`ivy_async._backends.asyncio`): one shared future per tick for every parked
  strand, the cheapest wake-up asyncio has. It needs ``Task.cancelling()``, so on Python 3.10
  asyncio gets the portable backend.
- ``trio`` (`ivy_async._backends.trio`): ``wait_task_rescheduled``/``reschedule``, and the
  SIGINT guard (`ivy_async._sigint`).
- any other library (`ivy_async._backends.portable`): anyio primitives only, the reference
  behaviour the fast paths must match.

Each backend provides the tick gate (`ivy_async._park.TickGate`), the timers' wake-ups
(`ivy_async._park.Timers`), the spawn of a body's task (and, for tasks outside the task group,
the wait for them at the shutdown), the scheduler's internal events, and the SIGINT guard.
The scheduler's backend, once it is entered, is `backend_of(scheduler)`.
"""

from __future__ import annotations

import contextlib
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from importlib import import_module
from typing import TYPE_CHECKING, Any

import anyio

if TYPE_CHECKING:
    from ivy_async._core import Core
    from ivy_async._ledger import Event
    from ivy_async._park import TickGate, Timers
    from ivy_async._scheduler import Scheduler

__all__ = [
    "Backend",
    "Spawn",
    "backend_of",
    "current_backend",
    "forced",
    "portable_backend",
    "running_library",
]


Spawn = Callable[..., Any]
"""``spawn(fn, *args, name=...)``: start ``fn(*args)`` as a body's task (`Backend.spawner`)."""


class Backend(ABC):
    """What a scheduler needs of its event loop, made once per library (a singleton)."""

    name: str
    """The backend's name: ``"asyncio"``, ``"trio"`` or ``"portable"``."""

    @abstractmethod
    def tick_gate(self) -> TickGate:
        """A new tick gate for a scheduler (made inside the running event loop)."""

    @abstractmethod
    def timers(self) -> Timers:
        """New timers for a scheduler (made inside the running event loop)."""

    def spawner(self, core: Core) -> Spawn:
        """How ``core``'s scheduler starts a body's task: ``spawn(fn, *args, name=...)``
        starts ``fn(*args)``. Made once, on entry; here, a task of the scheduler's task group."""
        task_group = core.tg
        assert task_group is not None
        return task_group.start_soon

    async def join(self, core: Core) -> None:
        """Wait for the body tasks still ending that the task group does not wait for (the
        shutdown has ended every run; none here: the task group waits for its own)."""
        return

    def event(self) -> Event:
        """A new one-shot event for the scheduler's own waits (the quiet waiters, the
        reactor's idle wait, a suspended strand's resumption): here an ``anyio.Event``."""
        return anyio.Event()

    def guard_sigint(self) -> Callable[[], None] | None:
        """Protect the scheduler's bookkeeping from a Ctrl+C raised in it; return the undo
        (``None`` when there is nothing to undo: the event loop protects it already)."""
        return None

    def __repr__(self) -> str:
        return f"<ivy_async {self.name} backend>"


def running_library() -> str | None:
    """The name of the running async library (``sniffio``), or ``None`` outside one."""
    try:
        import sniffio
    except ModuleNotFoundError:  # pragma: no cover - trio needs sniffio, so this is asyncio
        import asyncio

        try:
            asyncio.get_running_loop()
        except RuntimeError:
            return None
        return "asyncio"
    try:
        return sniffio.current_async_library()
    except sniffio.AsyncLibraryNotFoundError:
        return None


_loaded: dict[str, Backend] = {}
_forced: list[Backend] = []


def _module_for(library: str) -> str:
    if library == "asyncio" and sys.version_info >= (3, 11):
        return "asyncio"
    if library == "trio":
        return "trio"
    return "portable"  # other libraries, and asyncio without Task.cancelling() (Python 3.10)


def current_backend() -> Backend:
    """The backend for the running event loop (the same object every time for a library)."""
    if _forced:
        return _forced[-1]
    library = running_library() or ""
    try:
        return _loaded[library]
    except KeyError:
        pass
    backend: Backend = import_module(f"{__name__}.{_module_for(library)}").backend
    _loaded[library] = backend
    return backend


def portable_backend() -> Backend:
    """The portable backend (anyio primitives only), whatever the running library."""
    from .portable import backend

    return backend


@contextlib.contextmanager
def forced(backend: Backend) -> Iterator[Backend]:
    """For tests: every scheduler entered inside this block takes ``backend``, whatever
    library runs it (the portable backend runs on all of them)."""
    _forced.append(backend)
    try:
        yield backend
    finally:
        _forced.remove(backend)


def backend_of(scheduler: Scheduler) -> Backend | None:
    """The backend ``scheduler`` chose when it was entered (``None`` before)."""
    return scheduler._core.backend
