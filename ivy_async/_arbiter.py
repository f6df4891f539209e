"""The requirement arbiter: who holds what, who waits, and who goes next.

Invariants (true between any two lines of user code)
----------------------------------------------------
- ``owner[r]`` is the one RUNNING run holding requirement ``r``; SUSPENDED and QUEUED runs hold
  nothing. A run holds all of its requirements or none (acquisition is all-or-nothing).
- ``draining[r]`` is the last run that held ``r`` and has not yet *stopped* (finished its end or
  suspension hook and left its slice). A run granted ``r`` does not execute until it has, nor
  until every older holder in ``_older[r]`` has: a run released before its own handover
  completed leaves its predecessors still unstopped behind it.
- Every QUEUED or SUSPENDED run is in the waiting line exactly once, and nothing else is. It is
  *parked* in the line of exactly one of its requirements (a run with none is parked nowhere),
  one that is held, or that was freed since the line was last served: so a waiter whose
  requirements are all free is always in the line of a requirement about to be served.
- A line is a heap of (-priority, arrival, run) entries. Each parked waiter has exactly one live
  entry, in its own line; the others (waiters withdrawn since) are skipped when they reach the
  front and swept when they are most of the heap. ``_wanted[r]`` counts the waiters that want
  ``r``, parked in its line or not. A line with nobody parked in it is dropped.
- Release is owner-checked: a run only ever releases requirements it holds itself.
- Nothing here depends on hash order or addresses: a run's requirements are walked in the order
  they were declared (``Requirements``), runs are kept in insertion-ordered dicts, and every heap
  entry is unique by (priority, arrival). So ``holders`` lists a newcomer's holders in the order
  of the requirement each holds first, which is the order they are interrupted in and, among
  equal priorities, which one it is "blocked by" or "queued behind".

Prior art and the choices made
------------------------------
Ivy (Java) keeps a FIFO queue that it serves before its suspended list, so a low-priority queued
command can starve a suspended higher one, and it re-checks its lists every loop. Here queued and
suspended runs stand in one line ordered by (priority descending, arrival ascending), served only
when a requirement is freed, so a parked waiter costs nothing per tick.

Serving is the fronts of the freed requirements' lines merged into that one order (a heap of
fronts): the best waiter either goes, taking every requirement it wants (the lines of those are
then left alone: their waiters all want a requirement that is held again), or is blocked on
another requirement and moves to that one's line, where it will be looked at only when that one
is freed. So a release costs O(log N) to look at the front, O(log N) per waiter that starts or
resumes, and O(log N) per waiter moved, each of which had been waiting on what was just freed;
a release that the releaser takes straight back (a bumper scheduled over a queue) looks at
nothing. This is what a sort of every waiter wanting a freed requirement would decide, waiter
by waiter: a waiter that is not at the front of a freed line is behind one that goes (so the
requirement is taken) or behind blocked ones that move away, and a waiter parked elsewhere is
blocked where it is parked.
"""

from __future__ import annotations

import enum
import heapq
from collections.abc import Hashable, Iterable
from typing import TYPE_CHECKING

from ._enums import BlockedBehavior, ConflictBehavior

if TYPE_CHECKING:
    from ._run import Run

__all__ = ["Arbiter", "Verdict"]


class Verdict(enum.Enum):
    START = "start"
    QUEUE = "queue"
    REJECT = "reject"


class Arbiter:
    __slots__ = (
        "_arrivals",
        "_lines",
        "_older",
        "_waiting",
        "_wanted",
        "draining",
        "owner",
    )

    def __init__(self) -> None:
        self.owner: dict[Hashable, Run] = {}
        self.draining: dict[Hashable, Run] = {}
        self._older: dict[Hashable, dict[Run, None]] = {}
        # Every waiter, and the one requirement whose line it is parked in (None: it has none).
        # Every waiter: the one requirement whose line it is parked in (None: it has none), and
        # its arrival number (its place among equal priorities).
        self._waiting: dict[Run, tuple[Hashable | None, int]] = {}
        self._lines: dict[Hashable, _Line] = {}
        self._wanted: dict[Hashable, int] = {}  # how many waiters want each requirement
        self._arrivals = 0

    # -- the decision table -------------------------------------------------------------------

    def holders(self, requirements: Iterable[Hashable]) -> list[Run]:
        found: dict[Run, None] = {}
        owner = self.owner
        for req in requirements:
            holder = owner.get(req)
            if holder is not None:
                found[holder] = None
        return list(found)

    def decide(self, run: Run) -> tuple[Verdict, list[Run]]:
        """What ``schedule`` does with ``run``: the verdict, and the holders involved."""
        holders = self.holders(run._requires.declared)
        if not holders:
            return Verdict.START, holders
        command = run.command
        top = holders[0]._priority if len(holders) == 1 else max(h._priority for h in holders)
        if top > run._priority:
            blocked = command.blocked
            return (Verdict.QUEUE if blocked is BlockedBehavior.QUEUE else Verdict.REJECT), holders
        if top == run._priority:
            conflict = command.conflict
            if conflict is ConflictBehavior.CANCEL:
                return Verdict.REJECT, holders
            if conflict is ConflictBehavior.QUEUE:
                return Verdict.QUEUE, holders
        return Verdict.START, holders

    # -- ownership ------------------------------------------------------------------------------

    def claim(self, run: Run, still_draining: bool = False) -> list[Run]:
        """Give ``run`` its requirements; return the not-yet-stopped runs it must wait for
        (itself too if it is ``still_draining``: its own suspension hook has not run yet)."""
        preds: dict[Run, None] = {}
        draining = self.draining
        for req in run._requires.declared:
            self.owner[req] = run
            prev = draining.get(req)
            if prev is not None:
                preds[prev] = None
                older = self._older.get(req)
                if older:
                    preds.update(older)
        if still_draining:
            preds[run] = None  # its own suspension hook has not run yet
        return list(preds)

    def release(self, run: Run, keep_draining: bool) -> list[Hashable]:
        """Take back what ``run`` holds (only what it holds); return the requirements freed."""
        freed: list[Hashable] = []
        owner = self.owner
        for req in run._requires.declared:
            if owner.get(req) is run:
                del owner[req]
                freed.append(req)
                if keep_draining:
                    prev = self.draining.get(req)
                    if prev is not None and prev is not run:
                        # ``run`` was released before it stopped waiting for ``prev``: whoever
                        # comes next waits for both.
                        self._older.setdefault(req, {})[prev] = None
                    self.draining[req] = run
        return freed

    def stopped(self, run: Run) -> None:
        """``run`` has stopped executing: nobody needs to wait for it any more."""
        draining = self.draining
        older = self._older
        for req in run._requires.declared:
            behind = older.get(req)
            if behind is not None:
                behind.pop(run, None)
            if draining.get(req) is run:
                if behind:
                    draining[req] = behind.popitem()[0]
                else:
                    del draining[req]
            if behind is not None and not behind:
                del older[req]

    # -- the waiting line ------------------------------------------------------------------------

    def enqueue(self, run: Run) -> None:
        """``run`` joins the line (queued, or just suspended) behind every waiter already in it."""
        self._arrivals += 1
        arrival = self._arrivals
        wanted = self._wanted
        for req in run._requires.declared:
            wanted[req] = wanted.get(req, 0) + 1
        # Parked on a requirement someone holds; a suspended run holds none of its own now, but
        # all of them were freed just now and are served next, so its first one will do.
        blocker = self._blocker(run)
        if blocker is None:
            blocker = next(iter(run._requires.declared), None)
        self._waiting[run] = (blocker, arrival)
        if blocker is not None:
            self._park(run, blocker, arrival)

    def withdraw(self, run: Run) -> None:
        """``run`` leaves the line (it ends, or it is served); a no-op if it is not in it."""
        waiting = self._waiting
        if run not in waiting:
            return
        parked = waiting.pop(run)[0]
        wanted = self._wanted
        for req in run._requires.declared:
            left = wanted[req] - 1
            if left:
                wanted[req] = left
            else:
                del wanted[req]
        if parked is not None:
            line = self._lines[parked]
            line.live -= 1
            if not line.live:
                del self._lines[parked]
            elif len(line.heap) > 2 * line.live + 16:
                # Lazy deletion keeps withdrawn waiters' entries; sweep them once they are most
                # of the heap, so a line's size stays proportional to its waiters.
                line.heap = [e for e in line.heap if self._parked_here(e, parked)]
                heapq.heapify(line.heap)

    def waiting(self) -> list[Run]:
        """Every waiter, in the order it would be served."""
        waiting = self._waiting
        return sorted(waiting, key=lambda run: (-run._priority, waiting[run][1]))

    def is_wanted(self, req: Hashable) -> bool:
        return req in self._wanted

    def serve(self, freed: Iterable[Hashable]) -> list[Run]:
        """Claim requirements for every waiter that can go now; return them in serving order.

        Waiters are considered highest priority first, then by arrival, and a waiter goes only
        if all of its requirements are free (it never preempts). Only the lines of freed
        requirements that are still free are looked at, front first, merged into one order: a
        waiter blocked on another requirement moves to that requirement's line, and a line is
        left alone as soon as one of its waiters takes the requirement.
        """
        owner = self.owner
        lines = self._lines
        fronts: list[tuple[int, int, Hashable]] = []
        for req in dict.fromkeys(freed):
            if req not in owner:
                line = lines.get(req)
                if line is not None:
                    self._push_front(fronts, req, line)
        if not fronts:
            return []
        granted: list[Run] = []
        waiting = self._waiting
        while fronts:
            req = heapq.heappop(fronts)[2]
            if req in owner:
                continue  # a waiter served just now took it: the rest of its line stay parked
            line = lines[req]
            run = heapq.heappop(line.heap)[2]
            blocker = self._blocker(run)
            if blocker is None:
                self.withdraw(run)
                granted.append(run)
                for r in run._requires.declared:
                    owner[r] = run  # provisional; the scheduler calls claim() for preds
            else:
                arrival = waiting[run][1]
                waiting[run] = (blocker, arrival)
                self._park(run, blocker, arrival)
                line.live -= 1
                if not line.live:
                    del lines[req]
            line = lines.get(req)  # dropped once nobody is parked on it
            if line is not None and req not in owner:
                self._push_front(fronts, req, line)
        for run in granted:
            for r in run._requires.declared:
                del owner[r]
        return granted

    def _blocker(self, run: Run) -> Hashable | None:
        """The first of ``run``'s requirements that someone holds, if any."""
        owner = self.owner
        for req in run._requires.declared:
            if req in owner:
                return req
        return None

    def _park(self, run: Run, req: Hashable, arrival: int) -> None:
        line = self._lines.get(req)
        if line is None:
            line = self._lines[req] = _Line()
        line.live += 1
        heapq.heappush(line.heap, (-run._priority, arrival, run))

    def _push_front(
        self, fronts: list[tuple[int, int, Hashable]], req: Hashable, line: _Line
    ) -> None:
        """Put the front waiter of ``line`` (someone is parked on it) into ``fronts``, dropping
        the entries of withdrawn waiters before it."""
        heap = line.heap
        while True:
            entry = heap[0]
            if self._parked_here(entry, req):
                heapq.heappush(fronts, (entry[0], entry[1], req))
                return
            heapq.heappop(heap)

    def _parked_here(self, entry: tuple[int, int, Run], req: Hashable) -> bool:
        """Is ``entry`` of ``req``'s line live (its waiter is still parked there, since then)?"""
        run = entry[2]
        return self._waiting.get(run) == (req, entry[1])

    def table_sizes(self) -> dict[str, int]:
        """The size of every table that could grow (for the soak and the stateful suite)."""
        return {
            "owner": len(self.owner),
            "draining": len(self.draining),
            "older": len(self._older),
            "waiting": len(self._waiting),
            "wanted": len(self._wanted),
            "lines": len(self._lines),
            # Bounded by twice the waiters parked plus a little: see withdraw().
            "line_entries": sum(len(line.heap) for line in self._lines.values()),
        }


class _Line:
    """The waiters parked on one requirement: a heap of (-priority, arrival, run), with the
    entries of withdrawn waiters left in place until they reach the front or are swept."""

    __slots__ = ("heap", "live")

    def __init__(self) -> None:
        self.heap: list[tuple[int, int, Run]] = []
        self.live = 0
