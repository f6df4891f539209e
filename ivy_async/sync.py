"""A scheduler for synchronous robot loops: ``while True:`` and RobotPy's ``robotPeriodic``.

>>> from ivy_async.sync import SyncScheduler
>>> with SyncScheduler() as sched:                      # doctest: +SKIP
...     sched.bind(gamepad.a).rise(raise_arm)
...     while robot.enabled():
...         read_sensors()
...         sched.tick()                                  # one tick, as a plain call
...         write_telemetry()

How it works, and why this way
------------------------------
Command bodies stay ``async def``: the :class:`SyncScheduler` owns a private asyncio event loop
in the thread that made it, and each call (``tick()``, ``schedule()``, ``cancel()``...) runs that
loop with ``run_until_complete`` until the call's work is done, then returns. There is no second
thread and no hand-off per tick, so a tick costs the async tick plus one turn of the loop, and
command code runs in the caller's thread (safe to touch WPILib objects from).

The async :class:`~ivy_async.Scheduler` lives inside, entered by a *host* task that stays parked
between calls (an anyio task group must be left by the task that entered it). Between two calls
the loop does not run at all: a body awaiting something foreign (``anyio.sleep``, a socket)
makes progress only while a call is running. ``ctx.tick()``, ``ctx.sleep()`` and
``ctx.wait_until()`` are unaffected: they are served by ticks.

Differences from the async form, on purpose: ``schedule`` and ``cancel`` return once their
effects have settled (the start segment ran, displaced runs ended and their hooks returned), as
a plain call should. Inside a command body (where the loop is already running) they are the
async scheduler's own ``schedule``/``cancel``, which decide at once.
"""

from __future__ import annotations

import asyncio
import contextvars
import logging
import threading
from collections.abc import Callable, Coroutine, Hashable
from types import TracebackType
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from ._errors import IvyError, SchedulerNotRunningError
from ._scheduler import Scheduler, current_scheduler

if TYPE_CHECKING:
    from ._bindings import Binding
    from ._clock import Clock
    from ._command import Command
    from ._run import Run

__all__ = ("SyncScheduler",)

T = TypeVar("T")

logger = logging.getLogger("ivy_async")

_current_sync: contextvars.ContextVar[SyncScheduler | None] = contextvars.ContextVar(
    "ivy_async_sync_scheduler", default=None
)


class SyncScheduler:
    """A manually ticked scheduler driven by plain calls; command bodies are still async.

    It opens at construction and must be closed (``close()``, or use it as a context manager):
    closing ends every run INTERRUPTED with its hooks (motors stop) and withdraws the queued.
    Use it from the thread that created it. Options are those of
    :class:`~ivy_async.Scheduler` (there is no ``period``: the caller's loop ticks it).

    The stall watchdog watches this thread while a call runs: a body, hook or binding that holds
    it longer than ``stall_threshold`` (0.1 s by default) is logged while it does, and with
    ``stall_action="fail"`` fails in place. Between calls nothing runs, so nothing stalls::

        sched = SyncScheduler(stall_threshold=0.05, stall_action="fail")

    While it is open, the Ivy-style shortcuts ``cmd.schedule()``, ``cmd.cancel()`` and
    ``cmd.is_scheduled()`` work on it from this thread's synchronous code.
    """

    def __init__(
        self,
        *,
        clock: Clock | None = None,
        hook_timeout: float = 1.0,
        propagate_failures: bool = False,
        stall_threshold: float | Literal["auto"] | None = "auto",
        stall_action: Literal["report", "fail"] = "report",
    ) -> None:
        if _in_async_code():
            raise IvyError(
                "SyncScheduler is for synchronous code; in async code use "
                "`async with Scheduler(...) as sched:` and `await sched.tick()`"
            )
        self._thread = threading.get_ident()
        self._sched = Scheduler(
            period=None,
            clock=clock,
            hook_timeout=hook_timeout,
            propagate_failures=propagate_failures,
            stall_threshold=stall_threshold,
            stall_action=stall_action,
        )
        self._closed = False
        self._loop = asyncio.new_event_loop()
        try:
            self._stop: asyncio.Future[None] = self._loop.create_future()
            opened: asyncio.Future[None] = self._loop.create_future()
            self._host = self._loop.create_task(self._host_main(opened))
            self._loop.run_until_complete(opened)
        except BaseException:
            self._loop.close()
            raise
        self._token: contextvars.Token[SyncScheduler | None] | None = _current_sync.set(self)

    async def _host_main(self, opened: asyncio.Future[None]) -> None:
        async with self._sched:
            opened.set_result(None)
            await self._stop

    # -- plumbing --------------------------------------------------------------------------------

    def _check(self, what: str) -> None:
        if threading.get_ident() != self._thread:
            raise IvyError(
                f"SyncScheduler.{what}: called from another thread; a SyncScheduler runs its "
                "commands in the thread that created it, so call it from that thread only"
            )
        if self._closed:
            raise SchedulerNotRunningError(f"SyncScheduler.{what}: the scheduler is closed")

    def _in_loop(self) -> bool:
        """True when called from a command body or hook (the loop is running right now)."""
        return self._loop.is_running()

    def _run(self, what: str, coro: Coroutine[Any, Any, T]) -> T:
        if self._in_loop():
            coro.close()
            raise IvyError(
                f"SyncScheduler.{what}() called from inside a command; there, await "
                f"`ctx.scheduler.{what}()` or let the robot loop call it"
            )
        return self._loop.run_until_complete(coro)

    async def _then_settle(self, fn: Callable[[], T]) -> T:
        result = fn()
        await self._sched.settle()
        return result

    # -- the scheduler's operations as plain calls ------------------------------------------------

    @property
    def scheduler(self) -> Scheduler:
        """The async :class:`~ivy_async.Scheduler` inside (``ctx.scheduler`` in bodies)."""
        return self._sched

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    @property
    def time(self) -> float:
        """The scheduler's clock, in seconds."""
        return self._sched.time

    def tick(self) -> None:
        """Run one tick (bindings, defaults, every run due) and return when it is over."""
        self._check("tick")
        self._run("tick", self._sched.tick())

    def settle(self) -> None:
        """Let every effect of the calls made so far take effect (see ``Scheduler.settle``)."""
        self._check("settle")
        self._run("settle", self._sched.settle())

    def schedule(self, cmd: Command) -> Run:
        """Schedule ``cmd``; returns once its start segment ran and displaced runs ended."""
        self._check("schedule")
        if self._in_loop():
            return self._sched.schedule(cmd)
        return self._loop.run_until_complete(self._then_settle(lambda: self._sched.schedule(cmd)))

    def cancel(self, target: Command | Run) -> None:
        """End a command's live run (or the given run); returns once its end hook returned."""
        self._check("cancel")
        if self._in_loop():
            self._sched.cancel(target)
            return
        self._loop.run_until_complete(self._then_settle(lambda: self._sched.cancel(target)))

    def cancel_all(self) -> None:
        """End every live run (no waiter starts because of it); returns once they all ended."""
        self._check("cancel_all")
        if self._in_loop():
            self._sched.cancel_all()
            return
        self._loop.run_until_complete(self._then_settle(self._sched.cancel_all))

    def is_scheduled(self, cmd: Command) -> bool:
        """True while ``cmd`` has a live (queued, running or suspended) run."""
        return self._sched.is_scheduled(cmd)

    def run_of(self, cmd: Command) -> Run | None:
        """The live run of ``cmd``, if any."""
        return self._sched.run_of(cmd)

    def holder(self, requirement: Hashable) -> Run | None:
        """The running run that holds ``requirement`` now, if any."""
        return self._sched.holder(requirement)

    def bind(self, pred: Callable[[], object]) -> Binding:
        """Poll ``pred`` at the start of every tick (see :meth:`Scheduler.bind`)."""
        self._check("bind")
        return self._sched.bind(pred)

    def set_default(self, requirement: Hashable, cmd: Command | None) -> None:
        """Default command of ``requirement`` (see :meth:`Scheduler.set_default`)."""
        self._check("set_default")
        self._sched.set_default(requirement, cmd)

    # -- shutdown --------------------------------------------------------------------------------

    def close(self) -> None:
        """End every run (hooks included), withdraw the queued, and close the event loop.

        Idempotent. A command failure kept by ``propagate_failures=True`` is raised here after
        everything has been shut down.
        """
        if self._closed:
            return
        if threading.get_ident() != self._thread:
            raise IvyError("SyncScheduler.close: call it from the thread that created it")
        if self._in_loop():
            raise IvyError("SyncScheduler.close() called from inside a command")
        self._closed = True
        loop = self._loop
        try:
            self._stop.set_result(None)
            loop.run_until_complete(self._host)
        finally:
            try:
                leftovers = [t for t in asyncio.all_tasks(loop) if not t.done()]
                for task in leftovers:  # pragma: no cover - the task group leaves none
                    task.cancel()
                if leftovers:  # pragma: no cover
                    loop.run_until_complete(asyncio.gather(*leftovers, return_exceptions=True))
                loop.run_until_complete(loop.shutdown_asyncgens())
            finally:
                loop.close()
                self._forget()

    def _forget(self) -> None:
        if _current_sync.get() is self:
            token, self._token = self._token, None
            try:
                if token is None:
                    raise ValueError
                _current_sync.reset(token)
            except ValueError:  # closed in another context than it was opened in
                _current_sync.set(None)

    def __enter__(self) -> SyncScheduler:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
            return
        try:
            self.close()
        except Exception:  # the exception already on its way out is the one to see
            logger.exception("SyncScheduler.close() failed while %s propagated", exc_type)

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<SyncScheduler {state} time={self.time:g}>"


def _in_async_code() -> bool:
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


def current_target(what: str) -> Scheduler | SyncScheduler:
    """Where ``cmd.schedule()`` goes: the running scheduler, else this thread's SyncScheduler."""
    try:
        return current_scheduler()
    except SchedulerNotRunningError:
        sync = _current_sync.get()
        if sync is not None and not sync._closed and sync._thread == threading.get_ident():
            return sync
        raise SchedulerNotRunningError(
            f"Command.{what}(): no ivy_async scheduler is running here; use it inside "
            "`async with Scheduler() as sched:` (or a command body), or open a "
            "SyncScheduler in this thread first"
        ) from None
