"""Backends: what differs between event loops, chosen once per scheduler.

A scheduler asks `current_backend` once, when it is entered, and keeps the answer: every wait
and wake-up of its strands goes through that backend's objects from then on, and nothing else
in ivy_async tests which event loop it runs on. The choice is made the way anyio makes its own
(``sniffio`` names the running library, and each library's backend is a module-level singleton,
imported the first time it is asked for):

- ``asyncio`` (`ivy_async._kernel._backends.asyncio`): one shared future per tick for every parked
  strand, the cheapest wake-up asyncio has. It needs ``Task.cancelling()``, so on Python 3.10
  asyncio gets the portable backend.
- ``trio`` (`ivy_async._kernel._backends.trio`): ``wait_task_rescheduled``/``reschedule``, and the
  SIGINT guard (`ivy_async._sigint`).
- any other library (`ivy_async._kernel._backends.portable`): anyio primitives only, the reference
  behaviour the fast paths must match.

Each backend provides the tick gate (`ivy_async._kernel._park.TickGate`), the timers' wake-ups
(`ivy_async._kernel._park.Timers`), every spawn of a run's task (a body's, a group child's: it
receives the scheduler's task group and the abort callback, and for tasks it starts outside the
task group, waits for them at the shutdown), the cancellation exception class, the scheduler's
internal events, and the SIGINT guard. The scheduler's backend, once it is entered, is
`ivy_async._kernel.backend_of(scheduler)`.
"""

from __future__ import annotations

import contextlib
import sys
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Iterator
from importlib import import_module
from typing import TYPE_CHECKING, Any

import anyio

if TYPE_CHECKING:
    import anyio.abc

    from ivy_async._kernel._ledger import Event
    from ivy_async._kernel._park import TickGate, Timers

__all__ = [
    "Backend",
    "Closer",
    "Spawn",
    "current_backend",
    "forced",
    "portable_backend",
    "running_library",
]


Spawn = Callable[..., Any]
"""``spawn(fn, *args, name=...)``: start ``fn(*args)`` as a body's task (`Backend.open_spawner`)."""

Closer = Callable[[], Awaitable[None]]
"""What closes what a spawner opened, at the scheduler's exit (`Backend.open_spawner`)."""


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

    async def open_spawner(
        self,
        task_group: anyio.abc.TaskGroup,
        abort: Callable[[BaseException], None],
        tasks: set[Any],
    ) -> tuple[Spawn, Closer | None]:
        """How a scheduler starts a run's task (a body's, a group child's): ``spawn(fn, *args,
        name=...)`` starts ``fn(*args)``, and what closes what the backend opened to spawn into
        (``None``: nothing), called at the exit before the task group closes. Made once, on
        entry, in the entering task, with the scheduler's task group, the callback that stops
        everything when a task ends with a base exception (``abort``), and the set of tasks
        started outside the task group (`join` waits for them). Here, a task of the task group
        (which waits for its own, and hands on what they raise)."""
        return task_group.start_soon, None

    async def join(self, tasks: set[Any]) -> None:
        """Wait for the tasks in ``tasks`` (started by the spawner outside the task group)
        still ending (the shutdown has ended every run; none here)."""
        return

    def cancelled_exc(self) -> type[BaseException]:
        """The event loop's cancellation exception (what a cancelled body receives)."""
        return anyio.get_cancelled_exc_class()

    def call_soon(self) -> Callable[..., object] | None:
        """How to call ``fn(*args)`` from the event loop's next round, outside any task (made
        inside the loop, once per scheduler), or None where the loop has no cheap one (trio's
        ``run_sync_soon`` goes through its thread-safe queue and a wake-up write: dearer than
        the task switch it would save)."""
        return None

    def cancel_scope_class(self) -> Callable[..., anyio.CancelScope]:
        """What makes a cancel scope on this event loop (called inside it, once per scheduler):
        anyio's concrete class, so a run's scope skips the dispatch on the running library."""
        return type(anyio.CancelScope())

    def cancel(self, scope: anyio.CancelScope) -> None:
        """Cancel a run's own ``scope`` (its state already says it ended). The driver
        delivers it to a body that the end wakes before the cancellation arrives (see
        `ivy_async._kernel._driver`)."""
        scope.cancel()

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
