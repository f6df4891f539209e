"""The ledger of owed work: what ``settle()`` and the tick wait for.

Owed work is whatever must still happen before the scheduler is quiet: queued jobs, slices a tick
released that have not reached their next await, start segments not yet at their first await,
displaced runs not yet stopped, async hooks not yet returned. Foreign awaits (a socket read) are
never owed, so nothing ever waits for them.

Invariants
----------
- `Ledger.owed` is changed here and nowhere else: `owe` and `pay` (and their per-strand forms)
  are the only mutators. Every other module reads it.
- Owing and paying are paired by construction. Where both happen in one frame, `owing` (a
  context manager) or `start_owed` (a task owed until it returns) pairs them, so no exception, a
  ``BaseException`` included, can leave the count unbalanced. Where they happen in different
  frames, a flag records the debt: `Strand.counted` for a slice (owed when the slice is
  released, paid by the driver when it ends) and `Strand.hook_counted` for a child's hook awaited
  in a body; `owe_slice`/`pay_slice` and `owe_hook`/`pay_hook` are idempotent on that flag, so a
  strand owes at most one of each, and paying twice pays once. (The gate's and the timers'
  releases mark their strands counted themselves and hand the number to `owe`.)
- When the count reaches zero: bodies waiting in ``settle()`` go on first, each owing its slice
  again; if that leaves nothing owed, every quiet waiter wakes, then `on_quiet` runs.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import anyio

if TYPE_CHECKING:
    import anyio.abc

    from ._driver import Strand

__all__ = ["Event", "Ledger", "LedgerStatistics"]


class Event(Protocol):
    """A one-shot event of the scheduler's own (``anyio.Event`` is one; the backend makes them,
    `ivy_async._backends.Backend.event`)."""

    def set(self) -> None:
        """Wake the waiter."""

    def wait(self) -> Awaitable[Any]:
        """What the waiter awaits."""


class LedgerStatistics(NamedTuple):
    """The ledger's counts of now."""

    owed: int
    """Owed work not yet paid."""
    waiters: int
    """Host calls waiting for quiet."""
    settlers: int
    """Bodies waiting in ``settle()``."""


class Ledger:
    """The count of owed work, its quiet waiters, and the only code that changes either."""

    __slots__ = ("_settlers", "_waiters", "event", "on_quiet", "owed")

    def __init__(self) -> None:
        self.owed = 0
        """The work owed now (read it anywhere; only this class changes it)."""
        self.on_quiet: Callable[[], None] | None = None
        """Called each time the count reaches zero, after the waiters woke (None: nothing)."""
        self.event: Callable[[], Event] = anyio.Event
        """Makes the quiet waiters' events (the backend's, from the scheduler's entry on)."""
        self._waiters: list[Event] = []
        self._settlers: list[tuple[Strand, anyio.Event, bool]] = []

    # -- the count -------------------------------------------------------------------------------

    def owe(self, count: int = 1) -> None:
        """Owe ``count`` more units of work (each paid by one `pay`)."""
        self.owed += count

    def pay(self) -> None:
        """One unit of owed work is done."""
        owed = self.owed
        if owed > 1:
            self.owed = owed - 1
        else:
            self._last()

    @contextmanager
    def owing(self) -> Iterator[None]:
        """Owe one unit for the duration of the ``with`` block, however it ends."""
        self.owed += 1
        try:
            yield
        finally:
            self.pay()

    def start_owed(
        self,
        tg: anyio.abc.TaskGroup,
        fn: Callable[..., Awaitable[Any]],
        *args: Any,
    ) -> None:
        """Start ``fn(*args)`` in ``tg`` as owed work: owed from now until the task returns."""
        self.owed += 1
        try:
            tg.start_soon(self._paid, fn, args)
        except BaseException:
            self.pay()
            raise

    async def _paid(self, fn: Callable[..., Awaitable[Any]], args: tuple[Any, ...]) -> None:
        try:
            await fn(*args)
        finally:
            self.pay()

    # -- per-strand debts ------------------------------------------------------------------------

    def owe_slice(self, strand: Strand) -> None:
        """``strand`` owes a slice (released, started, woken): paid when the slice ends."""
        if not strand.counted:
            strand.counted = True
            self.owed += 1

    def pay_slice(self, strand: Strand) -> None:
        """``strand``'s slice ended (or will not run): pay it, if it was owed."""
        if strand.counted:
            strand.counted = False
            owed = self.owed
            if owed > 1:
                self.owed = owed - 1
            else:
                self._last()

    def owe_hook(self, strand: Strand) -> None:
        """A child's async hook awaited in ``strand``'s body is owed while it runs."""
        if not strand.hook_counted:
            strand.hook_counted = True
            self.owed += 1

    def pay_hook(self, strand: Strand) -> None:
        """That hook returned, or the run was suspended (a suspended run owes nothing)."""
        if strand.hook_counted:
            strand.hook_counted = False
            self.pay()

    # -- waiting for quiet -----------------------------------------------------------------------

    async def quiet(self, run_jobs: Callable[[], None] | None = None) -> bool:
        """Wait until nothing is owed; True if it had to wait.

        ``run_jobs`` (the lifecycle's queued jobs, `Lifecycle.drain_jobs`) runs first, in the
        waiting task, when something is owed. Only the host may pass it: its ``settle()``, its
        ``tick()`` and the periodic loop, tasks that run no command's code. There it is safe:
        the jobs are synchronous and run in their FIFO order, exactly the ones the reactor
        would have run next, after the decisions that queued them returned (a decision still
        never runs user code), and a job that decides queues its consequences behind the rest
        as it would in the reactor. It saves the hop to the reactor task: a built newcomer's
        start runs in the same turn as its victim's end. Never from a command's own task (a
        body, an async hook): its code would then run in the middle of another run's job, and
        a job's hook would run in the task of the code that awaited.
        """
        if not self.owed:
            return False
        if run_jobs is not None:
            run_jobs()
            if not self.owed:
                return False
        while self.owed:
            await self.next_quiet()
        return True

    async def next_quiet(self) -> None:
        """Wait for the next time the count reaches zero (or a `nudge`)."""
        event = self.event()
        self._waiters.append(event)
        await event.wait()

    def nudge(self) -> None:
        """Wake every quiet waiter now, owed or not (the shutdown drains new jobs itself)."""
        if self._waiters:
            waiters, self._waiters = self._waiters, []
            for event in waiters:
                event.set()

    async def settle_inside(self, strand: Strand, before: Callable[[], None]) -> bool:
        """``settle()`` from a body: wait for every owed effect but this very slice.

        The slice cannot end while it waits, so its count is set aside first (the driver must not
        pay it as the wait goes by: on trio that woke the very wait it was about to block on).
        ``before`` runs once it is set aside. When everything else is quiet, the slice is owed
        again before it wakes, so a host's ``settle()`` or tick waits for the rest of it. Returns
        False if nothing else was owed (it did not wait).
        """
        owed = strand.counted
        if owed:
            strand.counted = False
            self.owed -= 1  # set aside, not paid: the slice still runs
        before()
        if not self.owed:
            if owed:
                strand.counted = True
                self.owed += 1
            return False
        entry = (strand, anyio.Event(), owed)
        self._settlers.append(entry)
        try:
            await entry[1].wait()
        finally:
            if entry in self._settlers:  # ended while it waited: nothing to owe
                self._settlers.remove(entry)
        return True

    def _last(self) -> None:
        self.owed -= 1
        if self.owed:
            return
        if self._settlers:
            # Bodies waiting in settle() go on first, their slices owed again: whoever else
            # waits for quiet waits for those slices to reach their next await.
            settlers, self._settlers = self._settlers, []
            for strand, event, owed in settlers:
                if owed:
                    strand.counted = True
                    self.owed += 1
                event.set()
            if self.owed:
                return
        self.nudge()
        if self.on_quiet is not None:
            self.on_quiet()

    def statistics(self) -> LedgerStatistics:
        """Owed work, quiet waiters and settling bodies, now."""
        return LedgerStatistics(self.owed, len(self._waiters), len(self._settlers))
