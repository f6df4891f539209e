"""Per-tick cost of a commands2 command wrapped by ``from_commands2``, against commands2 itself.

Both sides run the same never-ending ``commands2.Command`` (``execute()`` bumps a counter,
``isFinished()`` is False, no requirements: commands2's cheapest path). The ivy_async side
schedules ``from_commands2(cmd)`` on a ``SyncScheduler`` with a virtual clock and times
``tick()``, the call ``IvyRobot`` makes every loop; the commands2 side schedules the command on a
fresh ``CommandScheduler`` (simulated robot enabled) and times ``run()``. Every sample checks that
each command executed once per tick.

    python -m benchmarks.bench_robotpy            # a small table
"""

from __future__ import annotations

import asyncio
import statistics
from dataclasses import dataclass

from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

from .peers._timing import clock_ns, gc_paused

__all__ = ["WrapCost", "measure"]

_WARMUP_TICKS = 20


@dataclass(frozen=True)
class WrapCost:
    """Median microseconds per tick on each side, for ``commands`` wrapped commands."""

    commands: int
    ivy_us: float
    commands2_us: float
    ivy_async_us: float
    """The same wrapped commands under ``await sched.tick()``: the rest is the sync bridge."""

    @property
    def ratio(self) -> float:
        """ivy_async / commands2: below 1.0 the wrapped command is cheaper under ivy_async."""
        return self.ivy_us / self.commands2_us


def _check(busy: list[object], ticks: int) -> None:
    expected = _WARMUP_TICKS + ticks
    counts = {getattr(b, "count", None) for b in busy}
    if counts != {expected}:
        raise RuntimeError(f"the commands executed {counts} times, expected {expected}")


def _ivy_sample(commands: int, ticks: int) -> float:
    from ivy_async.robotpy import from_commands2

    from .peers._commands2_impl import Busy

    busy = [Busy() for _ in range(commands)]
    with SyncScheduler(clock=VirtualClock()) as sched:
        for cmd in busy:
            sched.schedule(from_commands2(cmd))
        for _ in range(_WARMUP_TICKS):
            sched.tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                sched.tick()
            elapsed = clock_ns() - start
    _check(list(busy), ticks)
    return elapsed / ticks / 1000.0


async def _ivy_async_sample(commands: int, ticks: int) -> float:
    from ivy_async import Scheduler
    from ivy_async.robotpy import from_commands2

    from .peers._commands2_impl import Busy

    busy = [Busy() for _ in range(commands)]
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for cmd in busy:
            sched.schedule(from_commands2(cmd))
        for _ in range(_WARMUP_TICKS):
            await sched.tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                await sched.tick()
            elapsed = clock_ns() - start
    _check(list(busy), ticks)
    return elapsed / ticks / 1000.0


def _commands2_sample(commands: int, ticks: int) -> float:
    from .peers._commands2_impl import Busy, fresh_scheduler

    scheduler = fresh_scheduler()
    busy = [Busy() for _ in range(commands)]
    scheduler.schedule(*busy)
    for _ in range(_WARMUP_TICKS):
        scheduler.run()
    with gc_paused():
        start = clock_ns()
        for _ in range(ticks):
            scheduler.run()
        elapsed = clock_ns() - start
    _check(list(busy), ticks)
    return elapsed / ticks / 1000.0


def measure(commands: int = 1, ticks: int = 1000, rounds: int = 5) -> WrapCost:
    """Median per-tick time of each side over ``rounds`` interleaved samples."""
    ivy: list[float] = []
    peer: list[float] = []
    inner: list[float] = []
    for _ in range(rounds):
        ivy.append(_ivy_sample(commands, ticks))
        peer.append(_commands2_sample(commands, ticks))
        inner.append(asyncio.run(_ivy_async_sample(commands, ticks)))
    return WrapCost(
        commands, statistics.median(ivy), statistics.median(peer), statistics.median(inner)
    )


def main() -> None:
    print("commands   SyncScheduler.tick()   commands2 run()   ratio   (await tick())")
    for commands in (1, 10, 100):
        cost = measure(commands)
        print(
            f"{commands:8d}   {cost.ivy_us:17.2f} us   {cost.commands2_us:12.2f} us   "
            f"{cost.ratio:5.2f}   ({cost.ivy_async_us:.2f} us)"
        )


if __name__ == "__main__":
    main()
