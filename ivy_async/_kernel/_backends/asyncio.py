"""The asyncio backend: one shared future per tick for every strand parked at the gate.

Every strand parked at the gate awaits one shared plain future per tick generation, the cheapest
wake-up asyncio has (one callback per waiter, no future per waiter, the Task's fast path for
exact futures). The driver yields that future itself (`AsyncioGate.fast_park`): the busy
coroutine benchmark parks every strand once per tick, so a generator per park would show.

Cancelling a task cancels the future it awaits, here the one every parked strand awaits, so each
parked task then receives a ``CancelledError``; the one whose task really is being cancelled
(``Task.cancelling()``) lets it through, every other one swallows it and parks again, on a future
of its own until the release (it was not released, and no body code runs), so cancelling many
parked runs at once costs one wake-up each. (Python 3.10 has no ``Task.cancelling()``: there
asyncio gets the portable backend.) A sleeper awaits a plain future of its own.

A body's task is the loop's own task (`AsyncioBackend.open_spawner`), not an anyio task-group child,
and the scheduler's internal events are plain futures (`FutureEvent`): anyio's task handle and
``anyio.Event`` are most of a run's memory and a sixth of a handover.

Invariants
----------
- The shared future and every strand's own future complete only in `AsyncioGate.release` (or
  are cancelled): a strand that wakes normally was released.
- A strand never parks on a done shared future: `AsyncioGate.join` (and `park`) replace a
  cancelled one before parking on it, so does the first strand its cancellation wakes
  collaterally (`AsyncioGate.collateral`), and `AsyncioGate.release` replaces a resolved one.
"""

from __future__ import annotations

import asyncio
import logging
import types
from collections.abc import Callable, Coroutine, Generator
from typing import TYPE_CHECKING, Any

import anyio

from ivy_async._kernel._backends import Backend, Closer, Spawn
from ivy_async._kernel._park import FastPark, Sleep, TickGate, Timers

if TYPE_CHECKING:
    import anyio.abc

    from ivy_async._kernel._driver import Strand

__all__ = ["AsyncioBackend", "AsyncioGate", "AsyncioTimers", "FutureEvent", "backend"]

logger = logging.getLogger("ivy_async")


def _task_cancelling() -> bool:
    """True when someone asked to cancel the current asyncio task (and it is not undone).

    A parked task that receives the shared future's cancellation without this being true was
    not the one being cancelled: the cancellation was collateral.
    """
    task = asyncio.current_task()
    return task is None or task.cancelling() > 0  # type: ignore[attr-defined,unused-ignore]


class AsyncioGate(TickGate):
    """The tick gate on asyncio: one shared future per generation (see the module docstring).

    `park` and the driver's fast park (`join`, then `rejoin` for each exception) are the same
    wait: keep them alike.
    """

    __slots__ = ("_fast", "_future", "_own", "_own_cap")

    def __init__(self) -> None:
        super().__init__()
        self._future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._own: list[asyncio.Future[None]] = []  # strands off the shared future
        self._own_cap = 64  # past this many, the cancelled ones are dropped (see own_future)
        self._fast: FastPark = (self.join, self.rejoin)  # one pair for every driver: less memory

    @types.coroutine
    def park(self, strand: Strand) -> Generator[Any, Any, None]:
        gen = self._enter(strand)
        try:
            future = self._future
            if future.cancelled():
                future = self._renew(future)
            while strand.park_gen == gen:
                try:
                    yield from future
                except BaseException as exc:
                    if not self.collateral(future, exc):
                        raise
                    future = self.own_future()
        except BaseException:
            self.left(strand, gen)
            raise

    def fast_park(self) -> FastPark:
        return self._fast

    def join(self, strand: Strand) -> asyncio.Future[None]:
        """Park ``strand`` in this generation; return the future its driver yields (as
        ``yield from future`` would: marked blocking)."""
        gen = self._gen  # _enter, inlined: this is the hottest path there is
        strand.park_gen = gen
        self._parked.append(strand)
        future = self._future
        if future.cancelled():  # a parked task was cancelled since: never park on that one
            future = self._renew(future)
        future._asyncio_future_blocking = True
        return future

    def rejoin(
        self, strand: Strand, future: asyncio.Future[None], exc: BaseException
    ) -> asyncio.Future[None] | None:
        """``exc`` was thrown at ``strand``, parked on ``future``: the future to yield next if
        it was collateral, else ``None`` (``strand`` has left the gate)."""
        if self.collateral(future, exc):
            own = self.own_future()
            own._asyncio_future_blocking = True
            return own
        if strand.park_gen >= 0:  # still parked (in the current generation): withdraw it
            self.withdraw(strand)
        return None

    def park_alone(self, strand: Strand) -> Generator[Any, Any, None]:
        # A future of its own, not the shared one: cancelling another parked task cancels the
        # shared future, and a task whose held result is a cancellation still reads as being
        # cancelled, so `park` would take that wake-up for its own. Only the driver's hold
        # cancels this task here.
        return self._park_own(strand)

    @types.coroutine
    def _park_own(self, strand: Strand) -> Generator[Any, Any, None]:
        gen = self._enter(strand)
        try:
            while strand.park_gen == gen:
                yield from self.own_future()
        except BaseException:
            self.left(strand, gen)
            raise

    def collateral(self, future: asyncio.Future[None], exc: BaseException) -> bool:
        """Is ``exc``, thrown at a strand awaiting ``future``, aimed at another task?

        Cancelling a task cancels the future it awaits: here the one every parked strand awaits,
        so every parked task receives a ``CancelledError``. Only the task that is really being
        cancelled (``Task.cancelling()``) takes it; the others swallow it and park again, on a
        future of their own (`own_future`). No body code runs for them, and it happens only
        when a parked strand is cancelled.
        """
        if not (isinstance(exc, asyncio.CancelledError) and future.cancelled()):
            return False
        if _task_cancelling():
            return False  # its own (the next strand to park renews the future: `join`)
        if self._future is future:
            self._renew(future)
        return True

    def _renew(self, cancelled: asyncio.Future[None]) -> asyncio.Future[None]:
        """The shared future was cancelled (a task parked on it was): a fresh one for the
        strands that park from now on (those on the old one are awake already)."""
        self._future = future = cancelled.get_loop().create_future()
        return future

    def own_future(self) -> asyncio.Future[None]:
        """A future of its own for a strand woken collaterally, till the release.

        Parking such a strand on the shared future again would let the next cancellation wake
        every parked strand again: anyio does not cancel a task whose awaited future is already
        done (it expects the task to wake and see it), so cancelling many parked runs at once
        would take one round of collateral wake-ups per run. On a future of its own, a strand
        that was in fact about to be cancelled is cancelled alone.
        """
        own = self._own
        if len(own) >= self._own_cap:
            # Cancelled ones belong to strands that have left: with cancellations and no
            # release between (schedule-and-cancel churn), they would pile up till the tick.
            own[:] = [future for future in own if not future.done()]
            self._own_cap = max(64, 2 * len(own))
        future = self._future.get_loop().create_future()
        own.append(future)
        return future

    def _wake(self) -> None:
        future = self._future
        self._future = future.get_loop().create_future()
        if not future.cancelled():  # else its waiters are awake already (collateral)
            future.set_result(None)
        if self._own:
            own, self._own = self._own, []
            self._own_cap = 64
            for future in own:
                if not future.done():
                    future.set_result(None)


def _cancel(scope: anyio.CancelScope) -> None:
    scope.cancel()


class AsyncioTimers(Timers):
    """Timers on asyncio: a sleeper awaits a plain future of its own."""

    __slots__ = ()

    def _sleep_wait(self, entry: Sleep) -> Generator[Any, Any, None]:
        entry.waker = future = asyncio.get_running_loop().create_future()
        yield from future

    def _wake(self, waker: Any) -> None:
        if not waker.done():  # else cancelled: it wakes for that, and is counted
            waker.set_result(None)


class FutureEvent:
    """A one-shot event on one plain future (``anyio.Event`` builds an ``asyncio.Event``, its
    deque and a future per waiter, behind two wrappers). One task waits on it at most, and
    only ivy_async's own waits use it; a cancelled wait cancels the future, and ``set()``
    after that does nothing."""

    __slots__ = ("_future",)

    def __init__(self, future: asyncio.Future[None]) -> None:
        self._future = future

    def set(self) -> None:
        """Wake the waiter (once; later calls do nothing)."""
        if not self._future.done():
            self._future.set_result(None)

    def is_set(self) -> bool:
        """Whether `set` was called (a cancelled wait does not count)."""
        return self._future.done() and not self._future.cancelled()

    def wait(self) -> asyncio.Future[None]:
        """The awaitable that completes on `set`."""
        return self._future


class AsyncioBackend(Backend):
    """asyncio (Python 3.11 and later)."""

    name = "asyncio"

    async def open_spawner(
        self,
        task_group: anyio.abc.TaskGroup,
        abort: Callable[[BaseException], None],
        tasks: set[Any],
    ) -> tuple[Spawn, Closer | None]:
        """A run's task straight on the loop, without anyio's task handle (its own cancel
        scope, event, wrapper coroutine and done callback: half a coroutine run's memory, a
        sixth of a handover). The run's own cancel scope (a group child's own scope) is what
        cancels it, as before: the task group's scope never reached into a run's task but
        through it. The task is kept in ``tasks`` until it is done; the shutdown ends every
        run, then `join` waits for the tasks still ending, so none outlives the scheduler."""
        create_task = asyncio.get_running_loop().create_task

        def done(task: asyncio.Task[None]) -> None:
            tasks.discard(task)
            if task.cancelled():
                return
            exc = task.exception()
            if exc is None:
                return
            if isinstance(exc, Exception):  # pragma: no cover - a bug in ivy_async itself
                logger.error("ivy_async internal error in a body task", exc_info=exc)
            else:  # pragma: no cover - the body task hands base exceptions to Fatal itself
                abort(exc)

        def spawn(fn: Callable[..., Coroutine[Any, Any, None]], *args: Any, name: str) -> None:
            task = create_task(fn(*args), name=name)
            tasks.add(task)
            task.add_done_callback(done)

        return spawn, None

    def event(self) -> FutureEvent:
        return FutureEvent(asyncio.get_running_loop().create_future())

    def cancelled_exc(self) -> type[BaseException]:
        return asyncio.CancelledError

    def call_soon(self) -> Callable[..., object]:
        return asyncio.get_running_loop().call_soon

    def cancel(self, scope: anyio.CancelScope) -> None:
        """From a callback of the loop's own, not from the task that decided: anyio's
        ``cancel()`` formats the calling task's repr into its reason (a tenth of a
        handover), and a callback has no current task. The cancellation lands at the start
        of the loop's next round, before any wake-up queued after the decision; a body that
        a wake-up queued earlier reaches first waits for it (`ivy_async._kernel._driver`)."""
        asyncio.get_running_loop().call_soon(_cancel, scope)

    async def join(self, tasks: set[Any]) -> None:
        if tasks:
            with anyio.CancelScope(shield=True):
                await asyncio.wait(list(tasks))

    def tick_gate(self) -> AsyncioGate:
        return AsyncioGate()

    def timers(self) -> AsyncioTimers:
        return AsyncioTimers()


backend = AsyncioBackend()
