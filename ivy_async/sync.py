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
Command bodies stay ``async def``: the [`SyncScheduler`][ivy_async.sync.SyncScheduler] owns a
private asyncio event loop in the thread that made it, and each call (``tick()``, ``schedule()``,
``cancel()``...) runs that loop with ``run_until_complete`` until the call's work is done, then
returns. There is no second thread and no hand-off per tick, so a tick costs the async tick plus one
turn of the loop, and command code runs in the caller's thread (safe to touch WPILib objects from).

The async [`Scheduler`][ivy_async.Scheduler] lives inside, entered by a *host* task that stays
parked between calls (an anyio task group must be left by the task that entered it). Between two
calls the loop does not run at all: a body awaiting something foreign (``anyio.sleep``, a socket)
makes progress only while a call is running. ``ctx.tick()``, ``ctx.sleep()`` and
``ctx.wait_until()`` are unaffected: they are served by ticks.

Differences from the async form, on purpose: ``schedule`` and ``cancel`` return once their
effects have settled (the start segment ran, displaced runs ended and their hooks returned), as
a plain call should. Inside a command body (where the loop is already running) they are the
async scheduler's own ``schedule``/``cancel``, which decide at once.

Ctrl+C
------
A ``KeyboardInterrupt`` (or ``SystemExit``) raised in a command, or arriving while a call runs,
stops the scheduler: every started run gets its one terminal end (the raiser's ``end(ERROR)``, the
others ``end(INTERRUPTED)``: motors stop), the scheduler closes, and the same exception leaves the
call. Python raises Ctrl+C wherever the main thread happens to be, so while a call runs the
scheduler has its own SIGINT handler (installed only over Python's default one, in the main
thread): in command code it raises at once, as Python would; inside ivy_async's or the event
loop's own bookkeeping it raises at the next point between two of the loop's callbacks, so that
no count is left half-updated and the shutdown cannot hang.
"""

from __future__ import annotations

import asyncio
import atexit
import contextvars
import logging
import signal
import sys
import threading
import weakref
from collections.abc import Callable, Coroutine, Hashable
from types import FrameType
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from ._current import closed, in_async_code, opened, sync_var
from ._errors import IvyError, SchedulerNotRunningError
from ._protocols import ClosedOnExit
from ._scheduler import Scheduler
from ._sigint import in_command_code as _in_command_code
from ._sigint import note_interrupt

if TYPE_CHECKING:
    from ._bindings import Binding
    from ._clock import Clock
    from ._command import Command
    from ._current import Target
    from ._events import EventBus
    from ._run import Run
    from ._snapshot import SchedulerStatistics, Snapshot

__all__ = ("SyncScheduler",)

T = TypeVar("T")

logger = logging.getLogger("ivy_async")


class SyncScheduler(ClosedOnExit):
    """A manually ticked scheduler driven by plain calls; command bodies are still async.

    It opens at construction and must be closed (``close()``, or use it as a context manager):
    closing ends every run INTERRUPTED with its hooks (motors stop) and withdraws the queued.
    Use it from the thread that created it. Options are those of
    [`Scheduler`][ivy_async.Scheduler] (there is no ``period``: the caller's loop ticks it).

    The stall watchdog watches this thread while a call runs: a body, hook or binding that holds
    it longer than ``stall_threshold`` (0.1 s by default) is logged while it does, and with
    ``stall_action="fail"`` fails in place. Between calls nothing runs, so nothing stalls:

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
        self._prepare(
            Scheduler(
                period=None,
                clock=clock,
                hook_timeout=hook_timeout,
                propagate_failures=propagate_failures,
                stall_threshold=stall_threshold,
                stall_action=stall_action,
            )
        )
        self._start()

    @classmethod
    def _unstarted(cls, ticked_by: str, **options: Any) -> SyncScheduler:
        """A scheduler that takes bindings, defaults and subsystems now and starts (opens its
        loop in the calling thread) at `_start`: a robot's, made in ``__init__``, started by
        the robot loop's thread. ``ticked_by`` names the robot loop that ticks it (and only
        it: a ``tick()`` of anyone else's raises)."""
        self = cls.__new__(cls)
        self._prepare(Scheduler(period=None, **options))
        self._ticked_by = ticked_by
        return self

    def _prepare(self, sched: Scheduler) -> None:
        if in_async_code():
            raise IvyError(
                "SyncScheduler is for synchronous code; in async code use "
                "`async with Scheduler(...) as sched:` and `await sched.tick()`"
            )
        self._thread = threading.get_ident()
        self._sched = sched
        self._closed = False
        self._started = False
        self._driving = False  # a call is turning the event loop (command code may run)
        self._ticked_by: str | None = None  # a robot loop that ticks this one itself
        self._token: contextvars.Token[tuple[Target, int] | None] | None = None
        self._sigint_installed = False

    def _start(self) -> None:
        """Open the event loop and the scheduler inside, in (and for) the calling thread."""
        self._thread = threading.get_ident()
        self._loop = asyncio.new_event_loop()
        try:
            self._stop: asyncio.Future[None] = self._loop.create_future()
            ready: asyncio.Future[None] = self._loop.create_future()
            self._host = self._loop.create_task(self._host_main(ready))
            self._loop.run_until_complete(ready)
        except BaseException:
            self._loop.close()
            raise
        self._started = True
        opened(self)
        _OPEN[id(self)] = self
        self._token = sync_var.set((self, self._thread))
        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            signal.signal(signal.SIGINT, self._on_sigint)
            self._sigint_installed = True

    def _on_sigint(self, signum: int, frame: FrameType | None) -> None:
        if self._closed or not self._in_loop() or _in_command_code(frame):
            raise KeyboardInterrupt  # where Python would raise it: nothing of ours is half done
        # In ivy_async's or the loop's own bookkeeping: raise between two callbacks instead, and
        # note it, so the stall watchdog delivers it if the next slice never yields.
        note_interrupt()
        self._loop.call_soon_threadsafe(_raise_keyboard_interrupt)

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

    def _check_started(self, what: str) -> None:
        self._check(what)
        if not self._started:
            raise SchedulerNotRunningError(
                f"SyncScheduler.{what}: the robot loop has not started yet; here (in the "
                "robot's __init__) bind commands to buttons or modes and set defaults "
                "(self.autonomous_mode.rise_to_fall(auto)), and schedule from robotInit() or a "
                "mode's ...Init() on"
            )

    def _in_loop(self) -> bool:
        """True when called from a command body or hook (the loop is running right now)."""
        return self._driving or (self._started and self._loop.is_running())

    def _run(self, what: str, coro: Coroutine[Any, Any, T]) -> T:
        if self._in_loop():
            coro.close()
            raise IvyError(
                f"SyncScheduler.{what}() called from inside a command; there, await "
                f"`ctx.scheduler.{what}()` or let the robot loop call it"
            )
        return self._call(coro)

    def _call(self, coro: Coroutine[Any, Any, T]) -> T:
        task = self._loop.create_task(coro)
        self._driving = True
        try:
            return _run_to_completion(self._loop, task)
        except BaseException as exc:
            self._driving = False
            if task.done() and not task.cancelled():
                task.exception()  # retrieved: it is the one on its way out of this call
            if not isinstance(exc, Exception):
                self._stop_on(exc, task)
            raise
        finally:
            self._driving = False

    def _stop_on(self, exc: BaseException, task: asyncio.Task[Any]) -> None:
        """Ctrl+C (or another BaseException) left a call: stop, every end hook called, and close."""
        if self._closed:
            return
        self._sched._abort(exc)  # nothing if it is the scheduler's own, raised by the call
        if not task.done():
            try:
                self._loop.run_until_complete(task)  # the call ends with the shutdown it awaits
            except BaseException:  # the exception on its way out is the one to see
                pass
        try:
            self.close()
        except Exception:
            logger.exception("SyncScheduler.close() failed while %s propagated", type(exc))

    async def _then_settle(self, fn: Callable[[], T]) -> T:
        result = fn()
        await self._sched.settle()
        return result

    # -- the scheduler's operations as plain calls ------------------------------------------------

    @property
    def scheduler(self) -> Scheduler:
        """The async [`Scheduler`][ivy_async.Scheduler] inside (``ctx.scheduler`` in bodies)."""
        return self._sched

    @property
    def closed(self) -> bool:
        """True once [`close`][ivy_async.sync.SyncScheduler.close] has run."""
        return self._closed

    @property
    def time(self) -> float:
        """The scheduler's clock, in seconds."""
        return self._sched.time

    def tick(self) -> None:
        """Run one tick (bindings, defaults, every run due) and return when it is over.

        The scheduler of an [`IvyRobot`][ivy_async.robotpy.IvyRobot] is ticked by the robot
        loop, once per loop: calling ``tick()`` on it raises (a second tick would run every
        command twice as fast).
        """
        if self._ticked_by is not None:
            raise IvyError(
                f"SyncScheduler.tick: {self._ticked_by} already ticks this scheduler once per "
                "robot loop (after robotPeriodic); a second tick() in the same loop would run "
                "every command twice per loop: remove your own scheduler.tick() call"
            )
        self._tick()

    def _tick(self) -> None:
        self._check_started("tick")
        self._run("tick", self._sched.tick())

    def settle(self) -> None:
        """Let every effect of the calls made so far take effect (see ``Scheduler.settle``)."""
        self._check_started("settle")
        self._run("settle", self._sched.settle())

    def schedule(self, cmd: Command) -> Run:
        """Schedule ``cmd``; returns once its start segment ran and displaced runs ended."""
        self._check_started(f"schedule({getattr(cmd, 'name', cmd)!r})")
        if self._in_loop():
            return self._sched.schedule(cmd)
        return self._call(self._then_settle(lambda: self._sched.schedule(cmd)))

    def cancel(self, target: Command | Run) -> None:
        """End a command's live run (or the given run); returns once its end hook returned."""
        self._check_started("cancel")
        if self._in_loop():
            self._sched.cancel(target)
            return
        self._call(self._then_settle(lambda: self._sched.cancel(target)))

    def cancel_all(self) -> None:
        """End every live run (no waiter starts because of it); returns once they all ended."""
        self._check_started("cancel_all")
        if self._in_loop():
            self._sched.cancel_all()
            return
        self._call(self._then_settle(self._sched.cancel_all))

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
        """Poll ``pred`` at the start of every tick (see
        [`Scheduler.bind`][ivy_async.Scheduler.bind])."""
        self._check("bind")
        return self._sched.bind(pred)

    def set_default(self, requirement: Hashable, cmd: Command | None) -> None:
        """Default command of ``requirement`` (see
        [`Scheduler.set_default`][ivy_async.Scheduler.set_default])."""
        self._check("set_default")
        self._sched.set_default(requirement, cmd)

    # -- read-only views of the scheduler inside ---------------------------------------------------

    @property
    def events(self) -> EventBus:
        """The typed event stream of the scheduler inside (see ``Scheduler``).

        Subscribe a callback; it is called from inside ``tick()``, in this thread:

        >>> with SyncScheduler() as sched:                      # doctest: +SKIP
        ...     sched.events.subscribe(lambda event: print(event))
        ...     sched.schedule(raise_arm)                       # prints "raise_arm scheduled"...
        """
        return self._sched.events

    def snapshot(self) -> Snapshot:
        """A frozen picture of now: who runs, waits and holds what, and the tick statistics.

        >>> def robotPeriodic(self) -> None:                     # doctest: +SKIP
        ...     self.sched.tick()
        ...     holder = self.sched.snapshot().holder("arm")
        ...     wpilib.SmartDashboard.putString("arm", holder or "-")
        """
        return self._sched.snapshot()

    def statistics(self) -> SchedulerStatistics:
        """Counts of now: ticks, runs, tables and owed work (see ``Scheduler.statistics``).

        >>> sched.tick()                                         # doctest: +SKIP
        >>> wpilib.SmartDashboard.putNumber("running", sched.statistics().running)
        """
        return self._sched.statistics()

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
        if not self._started:
            return  # nothing ran: no loop to close
        _OPEN.pop(id(self), None)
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
                if self._sigint_installed and signal.getsignal(signal.SIGINT) == self._on_sigint:
                    signal.signal(signal.SIGINT, signal.default_int_handler)

    def _forget(self) -> None:
        closed(self)
        entry = sync_var.get()
        if entry is not None and entry[0] is self:
            token, self._token = self._token, None
            try:
                if token is None:
                    raise ValueError
                sync_var.reset(token)
            except ValueError:  # closed in another context than it was opened in
                sync_var.set(None)

    def _close_on_exit(self, exc: BaseException | None) -> None:
        if exc is None:
            self.close()
            return
        try:
            self.close()
        except Exception:  # the exception already on its way out is the one to see
            logger.exception("SyncScheduler.close() failed while %s propagated", type(exc))

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open" if self._started else "not started"
        return f"<SyncScheduler {state} time={self.time:g}>"


def _run_to_completion(loop: asyncio.AbstractEventLoop, task: asyncio.Task[T]) -> T:
    """``loop.run_until_complete(task)``, with less of its ceremony: a tick with nothing to do is
    mostly this call's cost, and ``run_until_complete`` spends a third of it on a done callback
    that stops the loop one turn later and on setting the loop up as running. Here the loop turns
    until the task is done, and once more only if something is still ready; it is the thread's
    running loop (with its async-generator hooks) for just as long, as in ``run_forever``."""
    run_once = getattr(loop, "_run_once", None)
    if run_once is None:  # pragma: no cover - an event loop other than asyncio's own
        return loop.run_until_complete(task)
    hooks = sys.get_asyncgen_hooks()
    sys.set_asyncgen_hooks(
        firstiter=loop._asyncgen_firstiter_hook,  # type: ignore[attr-defined]
        finalizer=loop._asyncgen_finalizer_hook,  # type: ignore[attr-defined]
    )
    asyncio.events._set_running_loop(loop)
    try:
        while not task.done():
            run_once()
        if getattr(loop, "_ready", None):
            # What the last turn queued (a deferred Ctrl+C among it) runs now, as in the turn
            # that run_until_complete's stop callback takes: only an idle loop stops at once.
            run_once()
    finally:
        asyncio.events._set_running_loop(None)
        sys.set_asyncgen_hooks(*hooks)
    return task.result()


def _raise_keyboard_interrupt() -> None:
    raise KeyboardInterrupt


# Every open SyncScheduler, weakly, in the order they opened: at interpreter exit (after Ctrl+C in
# a loop that used neither `with` nor try/finally, say) each one still open is closed, so every
# run ends with its end hooks and the motors stop.
_OPEN: weakref.WeakValueDictionary[int, SyncScheduler] = weakref.WeakValueDictionary()


@atexit.register
def _close_open_schedulers() -> None:
    here = threading.get_ident()
    for sched in reversed(list(_OPEN.values())):
        if sched._closed or sched._thread != here or sched._in_loop():
            continue  # another thread's (that thread may still be running it)
        try:
            sched.close()
        except BaseException:  # exiting anyway: report it, close the others
            logger.exception("closing %r at interpreter exit failed", sched)


# -- the robot loop's door: IvyRobot makes, starts and ticks its scheduler through these ----------


def robot_scheduler(ticked_by: str, **options: Any) -> SyncScheduler:
    """A scheduler for a robot loop named ``ticked_by``, made now (bindings, defaults and
    subsystems may be added at once) and started by `start_robot_scheduler` in the loop's own
    thread; a ``tick()`` of anyone else's raises."""
    return SyncScheduler._unstarted(ticked_by, **options)


def start_robot_scheduler(sched: SyncScheduler) -> None:
    """Open ``sched``'s event loop in the calling thread (the robot loop's)."""
    sched._start()


def robot_tick(sched: SyncScheduler) -> None:
    """The robot loop's own tick of ``sched`` (the one ``tick()`` refuses to double)."""
    sched._tick()
