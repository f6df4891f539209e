"""Base exceptions: a ``KeyboardInterrupt`` or ``SystemExit`` raised in user code stops the program.

Not a command failure: the program is being stopped. Every started run gets its one terminal end
(INTERRUPTED; the raiser's own run has already failed with ``end(ERROR)``), nothing starts or
resumes, and then the same exception leaves ``tick()``, ``settle()`` or the ``async with`` block,
whichever host call comes first; if none is waiting, the host is interrupted once every run has
ended.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import anyio

from ivy_async._errors import SchedulerNotRunningError

if TYPE_CHECKING:
    from ._core import Kernel
    from ._run import Run

__all__ = ["Fatal"]

logger = logging.getLogger("ivy_async")


class Fatal:
    """The first base exception raised in user code, and how it leaves (see the module)."""

    __slots__ = ("_kernel", "delivered", "exc", "host_calls", "why")

    def __init__(self, kernel: Kernel) -> None:
        self._kernel = kernel
        self.exc: BaseException | None = None
        """The first one (None: none yet)."""
        self.delivered = False
        """Whether a host call has raised it yet."""
        self.host_calls = 0
        """Host calls (tick, settle, the exit) running now: one of them will raise it."""
        self.why = ""
        """What stopped the scheduler, in words (the log and later host calls say it)."""

    def enter_host(self) -> None:
        """A host call (tick, settle, the exit) begins: it will raise the exception, if any."""
        self.host_calls += 1

    def leave_host(self) -> None:
        """That host call has returned (or raised)."""
        self.host_calls -= 1

    def take_undelivered(self) -> BaseException | None:
        """At the exit: the exception no host call has raised yet (now counted as raised)."""
        if self.exc is None or self.delivered:
            return None
        self.delivered = True
        return self.exc

    def stops_program(self, exc: BaseException) -> bool:
        """A KeyboardInterrupt, SystemExit...: not a failure, nor the backend's cancellation."""
        return not isinstance(exc, (Exception, self._kernel.cancelled_exc))

    def raised(self, run: Run, exc: BaseException) -> None:
        """User code of ``run`` raised ``exc``: that run fails; a BaseException stops everything."""
        if isinstance(exc, self._kernel.cancelled_exc) and not isinstance(exc, Exception):
            raise exc
        self._kernel.lifecycle.fail(run, exc)
        if not isinstance(exc, Exception):
            self.abort(exc)

    def abort(self, exc: BaseException, run: Run | None = None, why: str | None = None) -> None:
        """``exc`` (``KeyboardInterrupt``, ``SystemExit``...) was raised in user code: stop.

        The work is a job, so the decision that was running when the exception arrived finishes
        first and the bookkeeping stays whole. ``run`` is the raiser's run when the raiser is not
        that run's own task (a group's child): it fails at once. ``why`` says what stopped it
        when that is not user code (the periodic loop's clock failed: ``exc`` is its
        `ClockError`), and is logged as an error.
        """
        lifecycle = self._kernel.lifecycle
        if run is not None and run.state.live:
            lifecycle.fail(run, exc, from_task=False)
        if self.exc is not None:
            return  # the first one is the one that leaves; the shutdown is already on its way
        self.exc = exc
        self.why = why or f"{type(exc).__name__} was raised in command code"
        self._kernel.ledger.on_quiet = self.interrupt_host  # once every run has ended
        logger.critical("%s: stopping the scheduler (every run ends)", self.why)
        lifecycle.enqueue(self.stop_everything)

    def stop_everything(self) -> None:
        """The stop's job: close, stop the periodic loop, end every run."""
        kernel = self._kernel
        kernel.closing = True
        if kernel.loop_scope is not None:
            kernel.loop_scope.cancel()
        kernel.lifecycle.cancel_everything()

    def interrupt_host(self) -> None:
        """Every run has ended since the stop: interrupt the host unless a call will raise."""
        tg = self._kernel.tg
        if not self.delivered and self.host_calls == 0 and tg is not None:
            tg.cancel_scope.cancel()  # the host's await ends; __aexit__ raises the exception

    async def raise_fatal(self) -> None:
        """Raise the exception in this host call, once every run has ended (hooks included)."""
        fatal = self.exc
        if fatal is None:
            return
        if self.delivered:
            raise SchedulerNotRunningError(f"the scheduler stopped: {self.why}") from fatal
        with anyio.CancelScope(shield=True):
            await self._kernel.ledger.quiet()  # every run has ended, hooks included
        self.delivered = True
        raise fatal
