"""Clocks: where the scheduler reads time, and how its periodic loop waits.

Everything that measures time in ivy_async (``ctx.sleep``, ``wait``, ``with_timeout``, the periodic
loop) reads one clock, the scheduler's. The default [`MonotonicClock`][ivy_async.MonotonicClock] is
wall time; [`VirtualClock`][ivy_async.testing.VirtualClock] only moves when told to, which makes
every timing test deterministic.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import anyio

__all__ = ["Clock", "MonotonicClock", "VirtualClock"]


@runtime_checkable
class Clock(Protocol):
    """What the scheduler needs of a clock."""

    def now(self) -> float:
        """Current time in seconds (any epoch; only differences matter)."""
        ...

    async def sleep_until(self, deadline: float) -> None:
        """Return once ``now() >= deadline``."""
        ...


class MonotonicClock:
    """Wall time from `time.monotonic`; the periodic loop really sleeps."""

    def now(self) -> float:
        return time.monotonic()

    async def sleep_until(self, deadline: float) -> None:
        delay = deadline - time.monotonic()
        if delay > 0:
            await anyio.sleep(delay)
        else:
            await anyio.lowlevel.checkpoint()

    def __repr__(self) -> str:
        return "MonotonicClock()"


class VirtualClock:
    """A clock whose time moves only by [`advance`][ivy_async.testing.VirtualClock.advance].

    With ``Scheduler(clock=VirtualClock(), period=p)`` the scheduler's own loop advances it by
    ``p`` per tick and never sleeps in real time, so a two-minute match replays in milliseconds.

    >>> clock = VirtualClock()
    >>> clock.advance(0.5)
    >>> clock.now()
    0.5
    """

    def __init__(self, start: float = 0.0) -> None:
        self._now = float(start)

    def now(self) -> float:
        return self._now

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (never backwards)."""
        if seconds < 0:
            raise ValueError(f"VirtualClock.advance: cannot go back in time ({seconds!r} s)")
        self._now += seconds

    async def sleep_until(self, deadline: float) -> None:
        if deadline > self._now:
            self._now = deadline
        # Let every other task run once, so a virtual-time loop never starves the event loop.
        await anyio.lowlevel.checkpoint()

    def __repr__(self) -> str:
        return f"VirtualClock(now={self._now!r})"
