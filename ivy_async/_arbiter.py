"""The requirement arbiter: who holds what, who waits, and who goes next.

Invariants (true between any two lines of user code)
----------------------------------------------------
- ``owner[r]`` is the one RUNNING run holding requirement ``r``; SUSPENDED and QUEUED runs hold
  nothing. A run holds all of its requirements or none (acquisition is all-or-nothing).
- ``draining[r]`` is the last run that held ``r`` and has not yet *stopped* (finished its end or
  suspension hook and left its slice). A run granted ``r`` does not execute until it has, nor
  until every older holder in ``_older[r]`` has: a run released before its own handover
  completed leaves its predecessors still unstopped behind it.
- Every QUEUED or SUSPENDED run is in the waiting line exactly once, indexed under each of its
  requirements; nothing else is.
- Release is owner-checked: a run only ever releases requirements it holds itself.

Prior art and the choices made
------------------------------
Ivy (Java) keeps a FIFO queue that it serves before its suspended list, so a low-priority queued
command can starve a suspended higher one, and it re-checks its lists every loop. Here queued and
suspended runs stand in one line ordered by (priority descending, arrival ascending), and only the
waiters that want a just-released requirement are looked at, so a parked waiter costs nothing per
tick and a release costs in proportion to the waiters it could possibly free.
"""

from __future__ import annotations

import enum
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
    __slots__ = ("_arrivals", "_by_requirement", "_older", "_waiting", "draining", "owner")

    def __init__(self) -> None:
        self.owner: dict[Hashable, Run] = {}
        self.draining: dict[Hashable, Run] = {}
        self._older: dict[Hashable, dict[Run, None]] = {}
        self._waiting: dict[Run, None] = {}
        self._by_requirement: dict[Hashable, dict[Run, None]] = {}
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
        holders = self.holders(run._requires)
        if not holders:
            return Verdict.START, holders
        command = run.command
        top = max(h._priority for h in holders)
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

    def claim(self, run: Run) -> list[Run]:
        """Give ``run`` its requirements; return the not-yet-stopped runs it must wait for."""
        preds: dict[Run, None] = {}
        draining = self.draining
        for req in run._requires:
            self.owner[req] = run
            prev = draining.get(req)
            if prev is not None:
                preds[prev] = None
                older = self._older.get(req)
                if older:
                    preds.update(older)
        if run._draining:
            preds[run] = None  # its own suspension hook has not run yet
        return list(preds)

    def release(self, run: Run, keep_draining: bool) -> list[Hashable]:
        """Take back what ``run`` holds (only what it holds); return the requirements freed."""
        freed: list[Hashable] = []
        owner = self.owner
        for req in run._requires:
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
        for req in run._requires:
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

    def all_free(self, run: Run) -> bool:
        owner = self.owner
        return all(req not in owner for req in run._requires)

    # -- the waiting line ---------------------------------------------------------------------

    def enqueue(self, run: Run) -> None:
        self._arrivals += 1
        run._seq = self._arrivals
        self._waiting[run] = None
        for req in run._requires:
            self._by_requirement.setdefault(req, {})[run] = None

    def withdraw(self, run: Run) -> None:
        if self._waiting.pop(run, 0) is None:
            for req in run._requires:
                line = self._by_requirement.get(req)
                if line is not None:
                    line.pop(run, None)
                    if not line:
                        del self._by_requirement[req]

    def waiting(self) -> list[Run]:
        """Every waiter, in the order it would be served."""
        return sorted(self._waiting, key=_line_order)

    def is_wanted(self, req: Hashable) -> bool:
        return req in self._by_requirement

    def serve(self, freed: Iterable[Hashable]) -> list[Run]:
        """Claim requirements for every waiter that can go now; return them in serving order.

        Only waiters wanting a freed requirement can have become free; they are considered
        highest priority first, then by arrival, and a waiter goes only if all of its
        requirements are free (it never preempts).
        """
        candidates: dict[Run, None] = {}
        for req in freed:
            line = self._by_requirement.get(req)
            if line:
                candidates.update(line)
        if not candidates:
            return []
        granted: list[Run] = []
        for run in sorted(candidates, key=_line_order):
            if self.all_free(run):
                self.withdraw(run)
                granted.append(run)
                for req in run._requires:
                    self.owner[req] = run  # provisional; the scheduler calls claim() for preds
        for run in granted:
            for req in run._requires:
                del self.owner[req]
        return granted


def _line_order(run: Run) -> tuple[int, int]:
    return (-run._priority, run._seq)
