"""Per-tick cost of a commands2 command wrapped by ``from_commands2``, against commands2 itself.

Both sides run the same never-ending ``commands2.Command`` (``execute()`` bumps a counter,
``isFinished()`` is False, no requirements: commands2's cheapest path). The ivy_async side
schedules ``from_commands2(cmd)`` on a ``SyncScheduler`` with a virtual clock and times
``tick()``, the call ``IvyRobot`` makes every loop; the commands2 side schedules the command on a
fresh ``CommandScheduler`` (simulated robot enabled) and times ``run()``. Every sample checks that
each command executed once per tick.

The idle row (``measure_idle``) is a robot with nothing to do: ``subsystems`` subsystems whose
``periodic()`` does nothing and ``bindings`` button bindings that never fire, and no command
running. The ivy_async side registers ivy ``Subsystem``s and ``bind()``s on a ``SyncScheduler``
and times ``tick()``; the commands2 side registers ``commands2.Subsystem``s and ``Trigger``
bindings and times ``run()``. The bare figure is an idle ``tick()`` of a scheduler with nothing
registered at all. Every sample checks that each periodic() ran once per tick.

    python -m benchmarks.bench_robotpy            # a small table
"""

from __future__ import annotations

import asyncio
import statistics
from dataclasses import dataclass

from ivy_async import Scheduler
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

from .peers._timing import clock_ns, gc_paused

__all__ = ["IdleCost", "WrapCost", "measure", "measure_idle"]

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


@dataclass(frozen=True)
class IdleCost:
    """Median microseconds per tick of an idle robot on each side."""

    subsystems: int
    bindings: int
    ivy_us: float
    commands2_us: float
    bare_us: float
    """An idle ``SyncScheduler.tick()`` with nothing registered."""
    async_us: float
    """The same idle robot under ``await sched.tick()``: the scheduler's own part, without the
    sync bridge (a task and turns of its event loop)."""

    @property
    def ratio(self) -> float:
        """ivy_async / commands2: below 1.0 an idle ivy_async tick is the cheaper."""
        return self.ivy_us / self.commands2_us


class _Counting:
    count = 0

    def periodic(self) -> None:
        self.count += 1


def _check_periodics(parts: list[_Counting], ticks: int) -> None:
    counts = {part.count for part in parts}
    if parts and counts != {_WARMUP_TICKS + ticks}:
        raise RuntimeError(f"periodic() ran {counts} times, expected {_WARMUP_TICKS + ticks}")


def _idle_robot(
    sched: Scheduler | SyncScheduler, subsystems: int, bindings: int
) -> list[_Counting]:
    from ivy_async import Command, Context, Subsystem

    class Idle(_Counting, Subsystem):
        pass

    async def never(ctx: Context) -> None:  # pragma: no cover - never scheduled
        await ctx.tick()

    parts: list[_Counting] = [Idle(name=f"s{i}").register(sched) for i in range(subsystems)]
    for i in range(bindings):
        sched.bind(lambda: False).rise(Command(never, name=f"b{i}"))
    return parts


def _ivy_idle_sample(subsystems: int, bindings: int, ticks: int) -> float:
    with SyncScheduler(clock=VirtualClock()) as sched:
        parts = _idle_robot(sched, subsystems, bindings)
        for _ in range(_WARMUP_TICKS):
            sched.tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                sched.tick()
            elapsed = clock_ns() - start
    _check_periodics(parts, ticks)
    return elapsed / ticks / 1000.0


async def _ivy_async_idle_sample(subsystems: int, bindings: int, ticks: int) -> float:
    from ivy_async import Scheduler

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        parts = _idle_robot(sched, subsystems, bindings)
        for _ in range(_WARMUP_TICKS):
            await sched.tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                await sched.tick()
            elapsed = clock_ns() - start
    _check_periodics(parts, ticks)
    return elapsed / ticks / 1000.0


def _commands2_idle_sample(subsystems: int, bindings: int, ticks: int) -> float:
    import commands2
    from commands2.button import Trigger

    from .peers._commands2_impl import fresh_scheduler

    class Idle(_Counting, commands2.Subsystem):
        pass

    scheduler = fresh_scheduler()
    parts: list[_Counting] = [Idle() for _ in range(subsystems)]
    for _ in range(bindings):
        Trigger(lambda: False).onTrue(commands2.cmd.none())
    for _ in range(_WARMUP_TICKS):
        scheduler.run()
    with gc_paused():
        start = clock_ns()
        for _ in range(ticks):
            scheduler.run()
        elapsed = clock_ns() - start
    _check_periodics(parts, ticks)
    return elapsed / ticks / 1000.0


def measure_idle(
    subsystems: int = 3, bindings: int = 4, ticks: int = 2000, rounds: int = 5
) -> IdleCost:
    """Median per-tick time of an idle robot on each side over ``rounds`` interleaved samples."""
    ivy: list[float] = []
    peer: list[float] = []
    bare: list[float] = []
    inner: list[float] = []
    for _ in range(rounds):
        ivy.append(_ivy_idle_sample(subsystems, bindings, ticks))
        peer.append(_commands2_idle_sample(subsystems, bindings, ticks))
        bare.append(_ivy_idle_sample(0, 0, ticks))
        inner.append(asyncio.run(_ivy_async_idle_sample(subsystems, bindings, ticks)))
    return IdleCost(
        subsystems,
        bindings,
        statistics.median(ivy),
        statistics.median(peer),
        statistics.median(bare),
        statistics.median(inner),
    )


def main() -> None:
    idle = measure_idle()
    print(
        f"idle robot ({idle.subsystems} subsystems, {idle.bindings} bindings): "
        f"SyncScheduler.tick() {idle.ivy_us:.2f} us, commands2 run() {idle.commands2_us:.2f} us, "
        f"ratio {idle.ratio:.2f}; nothing registered: {idle.bare_us:.2f} us; "
        f"await sched.tick(): {idle.async_us:.2f} us"
    )
    print("commands   SyncScheduler.tick()   commands2 run()   ratio   (await tick())")
    for commands in (1, 10, 100):
        cost = measure(commands)
        print(
            f"{commands:8d}   {cost.ivy_us:17.2f} us   {cost.commands2_us:12.2f} us   "
            f"{cost.ratio:5.2f}   ({cost.ivy_async_us:.2f} us)"
        )


if __name__ == "__main__":
    main()
