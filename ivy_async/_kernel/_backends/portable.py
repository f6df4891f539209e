"""The portable backend: anyio primitives only, for any library anyio runs on.

The reference behaviour: every strand parked at the gate waits on one ``anyio.Event`` per
generation, which `PortableGate.release` sets (and replaces); a sleeper waits on an event of its
own. A cancelled strand wakes from its event wait with the cancellation and is withdrawn (the
gate's generation bookkeeping, `ivy_async._kernel._park`). Used on libraries without a fast path of
their own, and on asyncio before Python 3.11 (no ``Task.cancelling()``).
"""

from __future__ import annotations

import types
from collections.abc import Generator
from typing import TYPE_CHECKING, Any

import anyio

from ivy_async._kernel._backends import Backend
from ivy_async._kernel._park import Sleep, TickGate, Timers

if TYPE_CHECKING:
    from ivy_async._kernel._driver import Strand

__all__ = ["PortableBackend", "PortableGate", "PortableTimers", "backend"]


class PortableGate(TickGate):
    """The tick gate on anyio alone: one ``anyio.Event`` per generation."""

    __slots__ = ("_event",)

    def __init__(self) -> None:
        super().__init__()
        self._event = anyio.Event()

    @types.coroutine
    def park(self, strand: Strand) -> Generator[Any, Any, None]:
        gen = self._enter(strand)
        try:
            yield from self._event.wait().__await__()
        except BaseException:
            self.left(strand, gen)
            raise

    def _wake(self) -> None:
        event = self._event
        self._event = anyio.Event()
        event.set()


class PortableTimers(Timers):
    """Timers on anyio alone: a sleeper waits on an ``anyio.Event`` of its own."""

    __slots__ = ()

    def _sleep_wait(self, entry: Sleep) -> Generator[Any, Any, None]:
        entry.waker = event = anyio.Event()
        yield from event.wait().__await__()

    def _wake(self, waker: Any) -> None:
        waker.set()


class PortableBackend(Backend):
    """Any library anyio supports."""

    name = "portable"

    def tick_gate(self) -> PortableGate:
        return PortableGate()

    def timers(self) -> PortableTimers:
        return PortableTimers()


backend = PortableBackend()
