"""Where waiting strands park: the tick gate, the timer heap and the pending predicates.

A parked strand costs nothing per tick unless it asked to be woken at that tick: tick-parked
strands share one wake-up per tick, sleepers sit in a heap ordered by deadline and only the due
ones are touched, and only ``wait_until`` predicates are evaluated every tick (they must be).

Each release marks the strand *counted* (the tick waits for its slice) and returns how many it
released, so the scheduler's busy count stays exact even when a parked strand is cancelled
before or after its release.

How a strand waits, per backend
-------------------------------
The waits here are generators a driver runs with ``yield from`` inside the strand's own task (a
body's ``await ctx.tick()`` only yields `TICK` up to its driver, which parks it here). The
backend is detected once per gate (``sniffio``), on the first wait:

- **asyncio**: every strand parked at the gate awaits one shared plain future per tick generation,
  the cheapest wake-up asyncio has (one callback per waiter, no future per waiter, the Task's
  fast path for exact futures). Cancelling a task cancels the future it awaits, here the one every
  parked strand awaits, so each parked task then receives a ``CancelledError``; the one whose
  task really is being cancelled (``Task.cancelling()``) lets it through, every other one
  swallows it and parks again, on a future of its own until the release (it was not released,
  and no body code runs), so cancelling many parked runs at once costs one wake-up each.
  (Python 3.10 has no ``Task.cancelling()``: there the gate uses the portable wait.) A sleeper
  awaits a plain future of its own.
- **trio**: ``trio.lowlevel.wait_task_rescheduled`` per strand, released with ``reschedule``; the
  abort function withdraws the strand at once, so a cancelled strand is never released.
- any other backend: portable ``anyio.Event`` waits (the reference behaviour).

Invariants
----------
- A strand parked at the gate in generation ``g`` has ``park_gen == g`` and is on the gate's list
  until `TickGate.release` ends ``g``; it is then released exactly once. A strand that
  leaves before (cancelled) is *withdrawn* (``park_gen == _WITHDRAWN``) and is never released;
  it may park again in the same generation.
- ``release`` returns the number of strands it released, and each of them is *counted* from its
  release until its driver ends the slice that follows.
- A sleeper's heap entry is ``live`` until it is woken or withdrawn, never both.
"""

from __future__ import annotations

import asyncio
import heapq
import sys
import types
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, Any

import anyio

if TYPE_CHECKING:
    from ._driver import Strand
    from ._run import Run

__all__ = ["TICK", "TickGate", "Timers", "current_backend"]


class _TickRequest:
    """The value a body yields to its driver to say "park me at the gate until the next tick"."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<ivy_async tick request>"


TICK = _TickRequest()


def current_backend() -> str:
    """``"asyncio"``, ``"trio"`` or another library name, for the running event loop."""
    try:
        import sniffio
    except ModuleNotFoundError:  # pragma: no cover - trio needs sniffio, so this is asyncio
        return "asyncio"
    return sniffio.current_async_library()


if sys.version_info >= (3, 11):
    _HAS_CANCELLING = True

    def _task_cancelling() -> bool:
        """True when someone asked to cancel the current asyncio task (and it is not undone).

        A parked task that receives the shared future's cancellation without this being true was
        not the one being cancelled: the cancellation was collateral.
        """
        task = asyncio.current_task()
        return task is None or task.cancelling() > 0

else:  # pragma: no cover - Python 3.10
    _HAS_CANCELLING = False

    def _task_cancelling() -> bool:
        return True


def _trio() -> Any:
    import trio.lowlevel

    return trio.lowlevel


_RELEASED = -1  # Strand.park_gen of a strand not parked at the gate (released, or never parked)
_WITHDRAWN = -2  # ... of one that left the gate unreleased (it was cancelled)


class TickGate:
    """All strands waiting for the next tick, released together by `release`.

    A strand parks for the current *generation* (``park_gen``); `release` ends it, marking
    each strand still parked in it released and counted. Others rely on a released strand being
    counted at once (it owes the tick a slice), before it has even woken.

    `drive` inlines the asyncio branch of `wait`: keep them alike.
    """

    __slots__ = ("_event", "_future", "_gen", "_kind", "_own", "_parked", "_reschedule")

    def __init__(self) -> None:
        self._gen = 0
        self._parked: list[Strand] = []
        self._kind = ""
        self._future: asyncio.Future[None] | None = None
        self._own: list[asyncio.Future[None]] = []  # asyncio: strands off the shared future
        self._event: anyio.Event | None = None
        self._reschedule: Callable[[Any], None] | None = None

    def bind(self) -> str:
        """Detect the backend (once, from inside the event loop); return its kind."""
        if self._kind:
            return self._kind
        kind = current_backend()
        if kind == "asyncio" and not _HAS_CANCELLING:  # pragma: no cover - Python 3.10
            kind = "portable"  # the shared future needs Task.cancelling() (see _task_cancelling)
        if kind == "asyncio":
            self._future = asyncio.get_running_loop().create_future()
        elif kind == "trio":
            self._reschedule = _trio().reschedule
        else:
            kind = "portable"
            self._event = anyio.Event()
        self._kind = kind
        return kind

    @types.coroutine
    def wait(self, strand: Strand) -> Generator[Any, Any, None]:
        """Park ``strand`` until the next `release` (``await`` it or ``yield from`` it)."""
        kind = self._kind or self.bind()
        gen = self._gen
        strand.park_gen = gen
        self._parked.append(strand)
        try:
            if kind == "asyncio":
                future = self.shared_future()
                while strand.park_gen == gen:
                    try:
                        yield from future
                    except BaseException as exc:
                        if not self.collateral(future, exc):
                            raise
                        future = self.own_future()
            elif kind == "trio":
                lowlevel = _trio()
                if strand.gate_abort is None:  # once per strand: its task and abort function
                    strand.task = lowlevel.current_task()
                    strand.gate_abort = _gate_abort(strand)
                yield from lowlevel.wait_task_rescheduled(strand.gate_abort).__await__()
            else:
                event = self._event
                assert event is not None
                yield from event.wait().__await__()
        except BaseException:
            self.left(strand, gen)
            raise

    def shared_future(self) -> asyncio.Future[None]:
        """asyncio: the future every strand parked in this generation awaits."""
        future = self._future
        assert future is not None
        return future

    @staticmethod
    def left(strand: Strand, gen: int) -> None:
        """``strand``, parked in ``gen``, woke with an exception: withdraw it unless released."""
        if strand.park_gen == gen:
            strand.park_gen = _WITHDRAWN

    def collateral(self, future: asyncio.Future[None], exc: BaseException) -> bool:
        """asyncio: is ``exc``, thrown at a strand awaiting ``future``, aimed at another task?

        Cancelling a task cancels the future it awaits: here the one every parked strand awaits,
        so every parked task receives a ``CancelledError``. Only the task that is really being
        cancelled (``Task.cancelling()``) takes it; the others swallow it and park again, on a
        future of their own (`own_future`). No body code runs for them, and it happens only
        when a parked strand is cancelled.
        """
        if not (isinstance(exc, asyncio.CancelledError) and future.cancelled()):
            return False
        if _task_cancelling():
            return False
        if self._future is future:
            self._future = future.get_loop().create_future()
        return True

    def own_future(self) -> asyncio.Future[None]:
        """asyncio: a future of its own for a strand woken collaterally, till the release.

        Parking such a strand on the shared future again would let the next cancellation wake
        every parked strand again: anyio does not cancel a task whose awaited future is already
        done (it expects the task to wake and see it), so cancelling many parked runs at once
        would take one round of collateral wake-ups per run. On a future of its own, a strand
        that was in fact about to be cancelled is cancelled alone.
        """
        future = self.shared_future().get_loop().create_future()
        self._own.append(future)
        return future

    def release(self) -> int:
        """End the generation: wake every strand parked in it; return how many."""
        parked, gen = self._parked, self._gen
        if not parked:
            return 0
        self._gen = gen + 1
        self._parked = []
        count = 0
        kind = self._kind
        # A withdrawn strand may be listed twice (it parked again in the same generation);
        # marking it released on its first entry skips the second.
        if kind == "trio":
            reschedule = self._reschedule
            assert reschedule is not None
            for strand in parked:
                if strand.park_gen == gen:
                    strand.park_gen = _RELEASED
                    strand.counted = True
                    count += 1
                    reschedule(strand.task)
            return count
        for strand in parked:
            if strand.park_gen == gen:
                strand.park_gen = _RELEASED
                strand.counted = True
                count += 1
        if kind == "asyncio":
            future = self._future
            assert future is not None
            self._future = future.get_loop().create_future()
            if not future.cancelled():  # else its waiters are awake already (collateral)
                future.set_result(None)
            if self._own:
                own, self._own = self._own, []
                for future in own:
                    if not future.done():
                        future.set_result(None)
        else:
            event = self._event
            assert event is not None
            self._event = anyio.Event()
            event.set()
        return count

    def __len__(self) -> int:
        return sum(1 for strand in self._parked if strand.park_gen == self._gen)


def _gate_abort(strand: Strand) -> Callable[[Any], Any]:
    """trio abort function: withdraw ``strand`` from the gate the moment it is cancelled."""

    def abort(_raise_cancel: Any) -> Any:
        strand.park_gen = _WITHDRAWN
        return _trio().Abort.SUCCEEDED

    return abort


class _Sleep:
    __slots__ = ("deadline", "live", "run", "seq", "strand", "waker")

    def __init__(self, deadline: float, seq: int, strand: Strand | None, run: Run | None) -> None:
        self.deadline = deadline
        self.seq = seq
        self.strand = strand
        self.run = run
        self.live = True
        # What wakes the strand: an asyncio future, a trio task, or an anyio.Event.
        self.waker: Any = None

    def __lt__(self, other: _Sleep) -> bool:
        return (self.deadline, self.seq) < (other.deadline, other.seq)


class _Until:
    __slots__ = ("error", "event", "live", "pred", "strand")

    def __init__(self, pred: Callable[[], object], strand: Strand) -> None:
        self.pred = pred
        self.strand = strand
        self.live = True
        self.error: BaseException | None = None
        self.event = anyio.Event()


class Timers:
    """Sleepers (strands and step programs) by deadline, and pending ``wait_until`` predicates."""

    __slots__ = ("_heap", "_kind", "_seq", "_stale", "_until")

    def __init__(self) -> None:
        self._heap: list[_Sleep] = []
        self._kind = ""
        self._seq = 0
        self._stale = 0
        self._until: list[_Until] = []

    # -- strands ---------------------------------------------------------------------------------

    @types.coroutine
    def sleep(self, strand: Strand, deadline: float) -> Generator[Any, Any, None]:
        """Park ``strand`` until the first tick at or after ``deadline``; ``yield from`` it."""
        kind = self._kind or self._bind()
        entry = self._push(deadline, strand, None)
        try:
            if kind == "asyncio":
                entry.waker = future = asyncio.get_running_loop().create_future()
                yield from future
            elif kind == "trio":
                lowlevel = _trio()
                entry.waker = lowlevel.current_task()
                yield from lowlevel.wait_task_rescheduled(self._sleep_abort(entry)).__await__()
            else:
                entry.waker = event = anyio.Event()
                yield from event.wait().__await__()
        except BaseException:
            if entry.live:
                self.cancel(entry)
            raise

    def _bind(self) -> str:
        self._kind = current_backend()
        return self._kind

    def _sleep_abort(self, entry: _Sleep) -> Callable[[Any], Any]:
        def abort(_raise_cancel: Any) -> Any:
            self.cancel(entry)  # withdrawn at once: release_due never wakes it
            return _trio().Abort.SUCCEEDED

        return abort

    async def wait_until(self, strand: Strand, pred: Callable[[], object]) -> None:
        entry = _Until(pred, strand)
        self._until.append(entry)
        try:
            await entry.event.wait()
        except BaseException:
            entry.live = False
            raise
        if entry.error is not None:
            error, entry.error = entry.error, None
            raise error

    # -- step programs ---------------------------------------------------------------------------

    def _push(self, deadline: float, strand: Strand | None, run: Run | None) -> _Sleep:
        self._seq += 1
        entry = _Sleep(deadline, self._seq, strand, run)
        heapq.heappush(self._heap, entry)
        return entry

    def wake_run_at(self, run: Run, deadline: float) -> _Sleep:
        return self._push(deadline, None, run)

    def cancel(self, entry: Any) -> None:
        if entry.live:
            entry.live = False
            self._stale += 1
            if self._stale > 64 and self._stale * 2 > len(self._heap):
                self._heap = [e for e in self._heap if e.live]
                heapq.heapify(self._heap)
                self._stale = 0

    # -- the tick --------------------------------------------------------------------------------

    def release_due(self, now: float, due_runs: list[Run]) -> int:
        """Wake every sleeper whose deadline has come; step programs go into ``due_runs``."""
        heap = self._heap
        kind = self._kind
        count = 0
        while heap and heap[0].deadline <= now:
            entry = heapq.heappop(heap)
            if not entry.live:
                self._stale -= 1
                continue
            entry.live = False
            if entry.strand is not None:
                entry.strand.counted = True
                count += 1
                waker = entry.waker
                if kind == "asyncio":
                    if not waker.done():  # else cancelled: it wakes for that, and is counted
                        waker.set_result(None)
                elif kind == "trio":
                    _trio().reschedule(waker)
                else:
                    waker.set()
            elif entry.run is not None:
                entry.run._wake_at = None
                due_runs.append(entry.run)
        return count

    def poll_predicates(self) -> int:
        """Evaluate every pending ``wait_until``; wake those that are true (or raised)."""
        if not self._until:
            return 0
        pending = self._until
        self._until = keep = []
        count = 0
        for entry in pending:
            if not entry.live:
                continue
            if entry.strand.run._paused:
                keep.append(entry)  # a suspended run's predicate is not its business now
                continue
            try:
                ready = entry.pred()
            except BaseException as exc:  # KeyboardInterrupt too: it leaves the waiting body
                entry.error = exc
                ready = True
            if ready:
                entry.live = False
                entry.strand.counted = True
                count += 1
                entry.event.set()
            else:
                keep.append(entry)
        # Entries added while polling (none can be: predicates are sync) would be in self._until.
        return count

    def next_deadline(self) -> float | None:
        while self._heap and not self._heap[0].live:
            heapq.heappop(self._heap)
            self._stale -= 1
        return self._heap[0].deadline if self._heap else None

    def table_sizes(self) -> dict[str, int]:
        return {"timers": len(self._heap), "predicates": len(self._until)}
