"""Clocks: where the scheduler reads time, and how its periodic loop waits.

Everything that measures time in ivy_async (``ctx.sleep``, ``wait``, ``with_timeout``, the periodic
loop) reads one clock, the scheduler's. The default [`MonotonicClock`][ivy_async.MonotonicClock] is
wall time; [`VirtualClock`][ivy_async.testing.VirtualClock] only moves when told to, which makes
every timing test deterministic.
"""

from __future__ import annotations

import math
import time
from fractions import Fraction
from typing import Protocol, runtime_checkable

import anyio

__all__ = ["Clock", "MonotonicClock", "TickGrid", "VirtualClock", "exact_seconds"]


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
    """Wall time from `time.monotonic`, in seconds since the clock started; the periodic loop
    really sleeps.

    It counts from when it was made, as the robot's FPGA timestamp counts from the robot's start,
    so logs read ``0.437 s``, not the machine's uptime. The clock a `Scheduler` makes for itself
    (``clock=None``) counts from the scheduler's entry; one you pass in keeps its own start (two
    schedulers sharing it share one time).

    >>> clock = MonotonicClock()
    >>> 0.0 <= clock.now() < 1.0
    True
    """

    __slots__ = ("_origin",)

    def __init__(self) -> None:
        self._origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._origin

    async def sleep_until(self, deadline: float) -> None:
        delay = deadline - self.now()
        if delay > 0:
            await anyio.sleep(delay)
        else:
            await anyio.lowlevel.checkpoint()

    def __repr__(self) -> str:
        return "MonotonicClock()"


class VirtualClock:
    """A clock whose time moves only by `advance`, and adds up exactly.

    With ``Scheduler(clock=VirtualClock(), period=p)`` the scheduler's own loop advances it by
    ``p`` per tick and never sleeps in real time, so a two-minute match replays in milliseconds.

    Time is kept as an exact fraction, and `now()` is the float nearest to it. Each step is
    taken as the fraction that the float given stands for (``0.02`` is 1/50, ``1 / 60`` is 1/60;
    otherwise the shortest decimal that reads back as that float), so 750 advances of
    0.02 read exactly 15.0, where adding floats would read 14.999999999999769 and a
    ``ctx.sleep(15.0)`` would end a tick late.

    >>> clock = VirtualClock()
    >>> clock.advance(0.5)
    >>> clock.now()
    0.5
    >>> for _ in range(750):
    ...     clock.advance(0.02)
    >>> clock.now()
    15.5
    """

    __slots__ = ("_float", "_gate", "_num", "_scale", "_step")

    def __init__(self, start: float = 0.0) -> None:
        if not math.isfinite(start):
            raise ValueError(f"VirtualClock: the start must be a finite time, not {start!r}")
        # Now is _num / _scale seconds (exactly); _scale only grows, to a multiple of every
        # denominator seen. _step is the last advance, in the same units, for sleep_until.
        self._num, self._scale = exact_seconds(start)
        self._step = 0
        self._float = float(start)
        # While set, a sleeper waits for it before moving time: testing.advance() stops a periodic
        # loop right after its last tick, with the clock still at that tick.
        self._gate: anyio.Event | None = None

    def now(self) -> float:
        return self._float

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (never backwards)."""
        if not seconds >= 0 or seconds == math.inf:
            what = "cannot go back in time" if seconds < 0 else "the step must be finite"
            raise ValueError(f"VirtualClock.advance: {what} ({seconds!r} s)")
        num, den = exact_seconds(seconds)
        step = num * self._rescale(den)
        self._step = step
        self._set(self._num + step)

    def _hold(self, gate: anyio.Event) -> None:
        """Make sleepers wait for ``gate`` before they move time (until `_release`)."""
        self._gate = gate

    def _release(self, gate: anyio.Event) -> None:
        """Let the sleepers held by ``gate`` go on."""
        if self._gate is gate:
            self._gate = None
        gate.set()

    async def sleep_until(self, deadline: float) -> None:
        gate = self._gate
        if gate is not None:
            await gate.wait()
        if deadline > self._float:
            if not math.isfinite(deadline):
                raise ValueError(f"VirtualClock.sleep_until: {deadline!r} is never")
            # A loop that ticks on a grid asks for now plus the step it took last time: that
            # exact time, not the float's own fraction (which may be a hair off the grid).
            target = self._num + self._step
            if target / self._scale != deadline:
                num, den = exact_seconds(deadline)
                target = num * self._rescale(den)
                self._step = target - self._num
            self._set(target)
        # Let every other task run once, so a virtual-time loop never starves the event loop.
        await anyio.lowlevel.checkpoint()

    def _rescale(self, den: int) -> int:
        """Make ``den`` divide the scale; return the factor from ``den`` to it."""
        scale = self._scale
        if scale % den:
            grown = scale * den // math.gcd(scale, den)
            factor = grown // scale
            self._num *= factor
            self._step *= factor
            self._scale = scale = grown
        return scale // den

    def _set(self, num: int) -> None:
        self._num = num
        self._float = num / self._scale  # int / int is correctly rounded: the nearest float

    def __repr__(self) -> str:
        return f"VirtualClock(now={self._float!r})"


class TickGrid:
    """The tick times of a periodic loop, ``anchor + k * period``, computed exactly.

    In floats, the sum drifts (750 additions of 0.02 make 14.999999999999769) and even the
    product is a hair off at some ticks (``23 * (1 / 60)`` is below ``23 / 60``), which on a
    `VirtualClock` ends a ``ctx.sleep`` of a whole number of periods a tick late. Here
    tick ``k`` is the float nearest to the exact time.

    >>> grid = TickGrid(0.0, 1 / 60)
    >>> grid.at(23) == 23 / 60, grid.at(900)
    (True, 15.0)
    >>> grid.first_after(0.5)
    31
    """

    __slots__ = ("_anchor", "_period", "_scale")

    def __init__(self, anchor: float, period: float) -> None:
        anchor_num, anchor_den = exact_seconds(anchor)
        period_num, period_den = exact_seconds(period)
        scale = anchor_den * period_den // math.gcd(anchor_den, period_den)
        # The times are (_anchor + k * _period) / _scale seconds.
        self._anchor = anchor_num * (scale // anchor_den)
        self._period = period_num * (scale // period_den)
        self._scale = scale

    def at(self, k: int) -> float:
        """The time of tick ``k`` (tick 0 is the anchor)."""
        return (self._anchor + k * self._period) / self._scale  # int / int: correctly rounded

    def first_after(self, now: float) -> int:
        """The first tick whose time (as `at` gives it) is later than ``now``: where a
        loop that fell behind goes on, keeping the phase, never ticking back to back."""
        num, den = now.as_integer_ratio()
        # The first k with anchor + k * period > now, exactly (so no earlier float is later:
        # rounding keeps the order), then past a float that rounded down to now.
        k = max(0, (num * self._scale - self._anchor * den) // (self._period * den) + 1)
        while self.at(k) <= now:
            k += 1
        return k


_EXACT: dict[float, tuple[int, int]] = {}


def exact_seconds(seconds: float) -> tuple[int, int]:
    """The fraction (numerator, denominator) that ``seconds`` stands for.

    The fraction nearest to it with a denominator up to a million, if that rounds to exactly
    this float (``0.02`` is 1/50, ``1 / 60`` is 1/60: a fraction with a small denominator is the
    only one that near), or else the shortest decimal that does (``1e-07`` is 1/10,000,000):
    the number that was meant, not the float's binary approximation of it.
    """
    found = _EXACT.get(seconds)
    if found is None:
        simple = Fraction(seconds).limit_denominator(1_000_000)
        if simple.numerator / simple.denominator != seconds:
            simple = Fraction(repr(seconds))
        found = (simple.numerator, simple.denominator)
        if len(_EXACT) >= 256:  # the periods and steps of a program are few; deadlines are not
            _EXACT.clear()
        _EXACT[seconds] = found
    return found


def hold_sleepers(clock: VirtualClock, gate: anyio.Event) -> None:
    """Make ``clock``'s sleepers wait for ``gate`` before they move time (``testing.advance``
    holds a periodic loop after its last tick this way), until `release_sleepers`."""
    clock._hold(gate)


def release_sleepers(clock: VirtualClock, gate: anyio.Event) -> None:
    """Let the sleepers that `hold_sleepers` held with ``gate`` go on."""
    clock._release(gate)


def start_clock(clock: MonotonicClock) -> None:
    """Count ``clock`` from now: a scheduler's own clock starts when the scheduler does."""
    clock._origin = time.monotonic()
