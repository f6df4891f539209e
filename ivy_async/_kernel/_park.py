"""Where waiting strands park: the bookkeeping of the tick gate, the timer heap and the pending
predicates, shared by every backend.

A parked strand costs nothing per tick unless it asked to be woken at that tick: tick-parked
strands share one wake-up per tick, sleepers sit in a heap ordered by deadline and only the due
ones are touched, and only ``wait_until`` predicates are evaluated every tick (they must be).

Each release marks the strand *counted* (the tick waits for its slice) and returns how many it
released, so the scheduler's busy count stays exact even when a parked strand is cancelled
before or after its release.

How a strand waits is the backend's business (``_backends``): each backend subclasses
`TickGate` and `Timers` with its own wake-up. Here is what they share: the generations and the
parked list of the gate, the timer heap, the predicates. The waits are generators a driver runs
with ``yield from`` inside the strand's own task (a body's ``await ctx.tick()`` only yields
`TICK` up to its driver, which parks it at the gate).

Invariants
----------
- A strand parked at the gate in generation ``g`` has ``park_gen == g`` (generations count from
  0) and is on the gate's list until `TickGate.release` ends ``g``; it is then released exactly
  once (``park_gen == RELEASED``). A strand that leaves before (cancelled) is *withdrawn*
  (``park_gen == WITHDRAWN``) and is never released; it may park again in the same generation.
- The gate's list holds at most ``max(64, 2 * parked)`` withdrawn entries: when they outnumber
  the parked ones they are dropped (`TickGate.withdraw`), so schedule-and-cancel churn with no
  tick between keeps nothing of the cancelled runs alive. The same holds for the timer heap's
  withdrawn entries and the withdrawn ``wait_until`` predicates.
- ``release`` returns the number of strands it released, and each of them is *counted* from its
  release until its driver ends the slice that follows.
- A sleeper's heap entry is ``live`` until it is woken or withdrawn, never both.
"""

from __future__ import annotations

import heapq
import types
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, Any

import anyio

if TYPE_CHECKING:
    from ._driver import Strand
    from ._run import Run

__all__ = ["RELEASED", "TICK", "WITHDRAWN", "FastPark", "TickGate", "Timers"]


class _TickRequest:
    """The value a body yields to its driver to say "park me at the gate until the next tick"."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "<ivy_async tick request>"


TICK = _TickRequest()

RELEASED = -1  # Strand.park_gen of a strand not parked at the gate (released, or never parked)
WITHDRAWN = -2  # ... of one that left the gate unreleased (it was cancelled)

# A backend's gate may let the driver park a strand without a generator of its own (see
# `TickGate.fast_park`): ``join(strand)`` parks it and returns what the driver yields to the
# event loop; the strand is released when that wakes it normally. When ``exc`` is thrown at the
# strand instead, ``rejoin(strand, token, exc)`` returns what to yield next (the exception was
# aimed elsewhere: the strand waits on, unless it was released meanwhile, ``park_gen < 0``), or
# ``None``: the exception is the strand's own, and the strand has left the gate.
FastPark = tuple[
    Callable[["Strand"], Any],
    Callable[["Strand", Any, BaseException], Any],
]


class TickGate:
    """All strands waiting for the next tick, released together by `release`.

    A strand parks for the current *generation* (``park_gen``); `release` ends it, marking
    each strand still parked in it released and counted. Others rely on a released strand being
    counted at once (it owes the tick a slice), before it has even woken.

    This class keeps the generations and the parked list; a backend's subclass provides the
    wait (`park`) and the wake-up (`_wake`, or `_wake_one` for each released strand's task). A
    scheduler holds a bare ``TickGate`` until it is entered (nothing parks before), then its
    backend's.
    """

    __slots__ = ("_gen", "_parked", "_wake_one", "withdrawn")

    def __init__(self) -> None:
        self._gen = 0
        self._parked: list[Strand] = []
        self.withdrawn = 0
        """Entries of the list whose strand left before the release (dropped in bulk)."""
        # A backend that wakes each released strand's task by itself (trio) sets this; the
        # others wake them all at once in `_wake`.
        self._wake_one: Callable[[Any], None] | None = None

    def _enter(self, strand: Strand) -> int:
        """Put ``strand`` on the list for the current generation; return the generation."""
        gen = self._gen
        strand.park_gen = gen
        self._parked.append(strand)
        return gen

    def left(self, strand: Strand, gen: int) -> None:
        """``strand``, parked in ``gen``, woke with an exception: withdraw it unless released."""
        if strand.park_gen == gen:
            self.withdraw(strand)

    def withdraw(self, strand: Strand) -> None:
        """``strand``, parked in the current generation, leaves the gate unreleased (its run
        was cancelled). Its entry stays on the list until the withdrawn entries outnumber the
        parked ones, then they are dropped together: amortised constant time, and a cancelled
        run is not kept alive by the gate until the next tick."""
        strand.park_gen = WITHDRAWN
        self.withdrawn = withdrawn = self.withdrawn + 1
        if withdrawn > 64 and withdrawn * 2 > len(self._parked):
            gen = self._gen
            # A strand withdrawn and parked again in this generation is listed twice: once.
            kept = dict.fromkeys(s for s in self._parked if s.park_gen == gen)
            self._parked = list(kept)
            self.withdrawn = 0

    @types.coroutine
    def park(self, strand: Strand) -> Generator[Any, Any, None]:
        """Park ``strand`` until the next `release` (``await`` it or ``yield from`` it)."""
        raise NotImplementedError("the scheduler's gate parks once the scheduler is entered")

    def park_alone(self, strand: Strand) -> Generator[Any, Any, None]:
        """Like `park`, for a strand that must not share a wake-up with the others: one that
        may be woken, before the tick, by a cancellation aimed at it alone (`_driver`'s
        ``_next_tick``). Only the run's end or a resumption wakes it before the release."""
        return self.park(strand)

    def fast_park(self) -> FastPark | None:
        """The gate's way for a driver to park a strand without a generator of its own, or
        ``None`` when the driver must ``yield from`` `park` (see `FastPark`)."""
        return None

    def release(self) -> int:
        """End the generation: wake every strand parked in it; return how many."""
        parked, gen = self._parked, self._gen
        if not parked:
            return 0
        self._gen = gen + 1
        self._parked = []
        self.withdrawn = 0
        count = 0
        wake_one = self._wake_one
        # A withdrawn strand may be listed twice (it parked again in the same generation);
        # marking it released on its first entry skips the second.
        for strand in parked:
            if strand.park_gen == gen:
                strand.park_gen = RELEASED
                strand.counted = True
                count += 1
                if wake_one is not None:
                    wake_one(strand.task)
        self._wake()
        return count

    def _wake(self) -> None:
        """Wake the strands `release` has just released (all at once)."""

    def __len__(self) -> int:
        """Strands parked now (each once, however often it was withdrawn and parked again)."""
        gen = self._gen
        return len({id(strand) for strand in self._parked if strand.park_gen == gen})


class Sleep:
    """A sleeper's heap entry: a strand (``ctx.sleep``) or a step program's wake-up."""

    __slots__ = ("deadline", "live", "run", "seq", "strand", "waker")

    def __init__(self, deadline: float, seq: int, strand: Strand | None, run: Run | None) -> None:
        self.deadline = deadline
        self.seq = seq
        self.strand = strand
        self.run = run
        self.live = True
        # What wakes the strand, the backend's: an asyncio future, a trio task, an anyio.Event.
        self.waker: Any = None

    def __lt__(self, other: Sleep) -> bool:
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
    """Sleepers (strands and step programs) by deadline, and pending ``wait_until`` predicates.

    A backend's subclass provides the sleeper's wait (`_sleep_wait`) and its wake-up (`_wake`).
    A scheduler holds bare ``Timers`` until it is entered (nothing sleeps before), then its
    backend's.
    """

    __slots__ = ("_heap", "_seq", "_stale", "_until", "_until_stale")

    def __init__(self) -> None:
        self._heap: list[Sleep] = []
        self._seq = 0
        self._stale = 0  # withdrawn entries still in the heap
        self._until: list[_Until] = []
        self._until_stale = 0  # withdrawn predicates still in the list

    # -- strands ---------------------------------------------------------------------------------

    @types.coroutine
    def sleep(self, strand: Strand, deadline: float) -> Generator[Any, Any, None]:
        """Park ``strand`` until the first tick at or after ``deadline``; ``yield from`` it."""
        entry = self._push(deadline, strand, None)
        try:
            yield from self._sleep_wait(entry)
        except BaseException:
            if entry.live:
                self.cancel(entry)
            raise

    def _sleep_wait(self, entry: Sleep) -> Generator[Any, Any, None]:
        """Wait until `_wake` is called with what this sets as ``entry.waker``."""
        raise NotImplementedError("the scheduler's timers wait once the scheduler is entered")

    def _wake(self, waker: Any) -> None:
        """Wake the sleeper whose ``waker`` this is (`release_due` has counted it)."""
        raise NotImplementedError

    async def wait_until(self, strand: Strand, pred: Callable[[], object]) -> None:
        entry = _Until(pred, strand)
        self._until.append(entry)
        try:
            await entry.event.wait()
        except BaseException:
            if entry.live:
                entry.live = False
                self._drop_predicate()
            raise
        if entry.error is not None:
            error, entry.error = entry.error, None
            raise error

    def _drop_predicate(self) -> None:
        """A pending predicate was withdrawn: drop the withdrawn ones once they are the most."""
        self._until_stale = stale = self._until_stale + 1
        if stale > 64 and stale * 2 > len(self._until):
            self._until = [entry for entry in self._until if entry.live]
            self._until_stale = 0

    # -- step programs ---------------------------------------------------------------------------

    def _push(self, deadline: float, strand: Strand | None, run: Run | None) -> Sleep:
        self._seq += 1
        entry = Sleep(deadline, self._seq, strand, run)
        heapq.heappush(self._heap, entry)
        return entry

    def wake_run_at(self, run: Run, deadline: float) -> Sleep:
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
        """Wake every sleeper whose deadline has come; step programs go into ``due_runs`` (their
        timers have fired: the caller clears what the runs remember of them)."""
        heap = self._heap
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
                self._wake(entry.waker)
            elif entry.run is not None:
                due_runs.append(entry.run)
        return count

    def poll_predicates(self) -> int:
        """Evaluate every pending ``wait_until``; wake those that are true (or raised)."""
        if not self._until:
            return 0
        pending = self._until
        self._until = keep = []
        self._until_stale = 0  # (the withdrawn are not kept)
        count = 0
        for entry in pending:
            if not entry.live:
                continue
            if entry.strand.run._rec.paused:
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

    def live_sleepers(self) -> int:
        """Sleepers still waiting (the heap also keeps withdrawn entries until it compacts)."""
        return len(self._heap) - self._stale

    def live_predicates(self) -> int:
        """``wait_until`` predicates still pending."""
        return len(self._until) - self._until_stale

    def table_sizes(self) -> dict[str, int]:
        """Live and withdrawn entries: ``timers``, ``timers_withdrawn``, ``predicates``,
        ``predicates_withdrawn``."""
        return {
            "timers": len(self._heap) - self._stale,
            "timers_withdrawn": self._stale,
            "predicates": len(self._until) - self._until_stale,
            "predicates_withdrawn": self._until_stale,
        }
