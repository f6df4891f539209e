"""The trio backend: ``wait_task_rescheduled`` per strand, released with ``reschedule``.

The gate's abort function withdraws a strand the moment it is cancelled, so a cancelled strand
is never released; a sleeper's withdraws its heap entry the same way. trio raises Ctrl+C at once
in unprotected code, ivy_async's bookkeeping included: the backend guards it (`guard_sigint`).

Invariants
----------
- A strand's task and abort function are made once per strand (``Strand.task``,
  ``Strand.gate_abort``), on its first park.
- `TrioGate.release` marks each strand released and counted before it reschedules it.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Generator
from typing import TYPE_CHECKING, Any

import trio
import trio.lowlevel

from ivy_async._kernel._backends import Backend
from ivy_async._kernel._park import Sleep, TickGate, Timers
from ivy_async._sigint import guard_trio_sigint

if TYPE_CHECKING:
    import anyio.abc

    from ivy_async._kernel._backends import Closer, Spawn
    from ivy_async._kernel._driver import Strand

__all__ = ["TrioBackend", "TrioGate", "TrioTimers", "backend"]

_wait = trio.lowlevel.wait_task_rescheduled
_SUCCEEDED = trio.lowlevel.Abort.SUCCEEDED


class TrioGate(TickGate):
    """The tick gate on trio: each strand's task parked with ``wait_task_rescheduled``."""

    __slots__ = ()

    def __init__(self) -> None:
        super().__init__()
        self._wake_one = trio.lowlevel.reschedule  # each released strand's task

    @types.coroutine
    def park(self, strand: Strand) -> Generator[Any, Any, None]:
        gen = self._enter(strand)
        try:
            if strand.gate_abort is None:  # once per strand: its task and abort function
                strand.task = trio.lowlevel.current_task()
                strand.gate_abort = _gate_abort(self, strand)
            yield from _wait(strand.gate_abort).__await__()
        except BaseException:
            self.left(strand, gen)
            raise


def _gate_abort(gate: TrioGate, strand: Strand) -> Callable[[Any], Any]:
    """The abort function: withdraw ``strand`` from the gate the moment it is cancelled."""

    def abort(_raise_cancel: Any) -> Any:
        if strand.park_gen >= 0:  # (a released strand is rescheduled: trio aborts it no more)
            gate.withdraw(strand)
        return _SUCCEEDED

    return abort


class TrioTimers(Timers):
    """Timers on trio: a sleeper's task waits to be rescheduled; cancelling it withdraws it."""

    __slots__ = ()

    def _sleep_wait(self, entry: Sleep) -> Generator[Any, Any, None]:
        entry.waker = trio.lowlevel.current_task()

        def abort(_raise_cancel: Any) -> Any:
            self.cancel(entry)  # withdrawn at once: release_due never wakes it
            return _SUCCEEDED

        yield from _wait(abort).__await__()

    def _wake(self, waker: Any) -> None:
        trio.lowlevel.reschedule(waker)


class TrioBackend(Backend):
    """trio."""

    name = "trio"

    def tick_gate(self) -> TrioGate:
        return TrioGate()

    def timers(self) -> TrioTimers:
        return TrioTimers()

    def cancelled_exc(self) -> type[BaseException]:
        return trio.Cancelled

    def guard_sigint(self) -> Callable[[], None] | None:
        # A Ctrl+C landing in our bookkeeping, not in command code, must not leave a count
        # half-updated (the shutdown then waits for it forever): trio defers it (_sigint).
        return guard_trio_sigint()

    async def open_spawner(
        self,
        task_group: anyio.abc.TaskGroup,
        abort: Callable[[BaseException], None],
        tasks: set[Any],
    ) -> tuple[Spawn, Closer | None]:
        """A run's task in a trio nursery of the scheduler's own, opened right inside its task
        group (as anyio's task group opens its own nursery), without anyio's task handle: its
        wrapper coroutine and cancel scope are one more frame stepped at every slice and one
        more scope per task, about a fifth of a handover on trio. The run's own cancel scope is
        what cancels a run's task, as before; the nursery is closed first at the exit."""
        manager = trio.open_nursery()
        nursery = await manager.__aenter__()

        async def close() -> None:
            nursery.cancel_scope.cancel()  # every run has ended: only their tasks' ends remain
            try:
                await manager.__aexit__(None, None, None)
            except BaseException as exc:
                # Tasks cancelled from a scope outside the scheduler's (its block was
                # cancelled) hand that cancellation on: it reaches the exit's next await as
                # it would have anyway (anyio's task group does the same). Anything else is
                # a task's failure, handed on.
                if isinstance(exc, trio.Cancelled):
                    return
                split = getattr(exc, "split", None)  # an exception group
                if split is None or split(trio.Cancelled)[1] is not None:
                    raise

        return nursery.start_soon, close


backend = TrioBackend()
