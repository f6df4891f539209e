"""Peer benchmark: the bare event-loop floor for waking N coroutines once per tick.

No scheduler at all: N tasks park on one shared wait object; each tick the
driver arms a fresh one, releases the old one and waits until the last of the N
tasks has counted back. Any tick-driven scheduler built on the same event loop
(ivy_async included) pays at least this per tick, so it is the ideal to compare
against. Timing matches the other peers: median of ``rounds`` rounds after a
throw-away round and warm-up ticks, ``_timing.clock_ns``, GC collected then paused.

Run ``python -m benchmarks.peers.floor`` for a quick self check.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import TYPE_CHECKING, Any

from ._timing import clock_ns, gc_paused, median

if TYPE_CHECKING:
    import trio

__all__ = ["asyncio_handover_floor_us", "floor_tick_us", "trio_floor_tick_us"]

_WARMUP_TICKS = 20


class _AsyncioGate:
    """One shared future per tick plus a countdown the last woken task resolves (and a
    generation, which only the floor ladder's driver reads)."""

    __slots__ = ("done", "gen", "remaining", "started", "tick")

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.tick: asyncio.Future[None] = loop.create_future()
        self.done: asyncio.Future[None] = loop.create_future()
        self.remaining = 0
        self.started = 0
        self.gen = 0


async def _asyncio_parker(gate: _AsyncioGate) -> None:
    gate.started += 1
    while True:
        await gate.tick  # re-read each time: the driver swaps it in before releasing
        gate.remaining -= 1
        if gate.remaining == 0:
            gate.done.set_result(None)


Parker = Callable[[_AsyncioGate], Coroutine[Any, Any, None]]


async def _asyncio_round(n: int, ticks: int, parker: Parker | None = None) -> float:
    """µs per tick over ``ticks`` ticks of ``n`` tasks running ``parker`` (default: the bare
    floor's); the floor ladder (`.ladder`) passes the waits it climbs."""
    loop = asyncio.get_running_loop()
    gate = _AsyncioGate(loop)
    park = _asyncio_parker if parker is None else parker
    tasks = [loop.create_task(park(gate)) for _ in range(n)]
    while gate.started < n:
        await asyncio.sleep(0)

    async def tick() -> None:
        released = gate.tick
        gate.tick = loop.create_future()
        gate.done = done = loop.create_future()
        gate.remaining = n
        released.set_result(None)
        await done

    try:
        for _ in range(_WARMUP_TICKS):
            await tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                await tick()
            elapsed = clock_ns() - start
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return elapsed / ticks / 1000.0


async def floor_tick_us(n: int, ticks: int, rounds: int) -> float:
    """Microseconds per tick to wake ``n`` asyncio tasks parked on one shared ``Future``.

    Run it under the event loop being measured, e.g. ``asyncio.run(...)`` or uvloop.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    await _asyncio_round(n, min(ticks, 10))
    return median([await _asyncio_round(n, ticks) for _ in range(rounds)])


async def asyncio_handover_floor_us(samples: int) -> float:
    """Median microseconds of the bare-asyncio floor of a coroutine handover.

    A task is parked on the tick's future; it is cancelled, its ``finally`` runs (the end
    hook) and starts the newcomer's task, whose first line ends the sample: exactly what
    ivy_async's coroutine handover must do at least, with no scheduler at all. Each sample has
    a tick future of its own (cancelling a task cancels the future it awaits), and the
    newcomers then wait on one that is never cancelled.
    """
    loop = asyncio.get_running_loop()
    parked: asyncio.Future[None] = loop.create_future()
    marks: list[int] = [0]
    first: list[asyncio.Future[None]] = [loop.create_future()]
    tasks: list[asyncio.Task[None]] = []

    async def newcomer() -> None:
        marks[0] = clock_ns()  # its first line
        first[0].set_result(None)
        await parked

    async def victim(tick: asyncio.Future[None]) -> None:
        try:
            await tick
        finally:
            tasks.append(loop.create_task(newcomer()))  # the end hook has run: hand over

    times: list[float] = []
    with gc_paused():
        for i in range(samples + _WARMUP_TICKS):
            task = loop.create_task(victim(loop.create_future()))
            await asyncio.sleep(0)  # parked on its tick's future
            first[0] = loop.create_future()
            start = clock_ns()
            task.cancel()
            await first[0]
            if i >= _WARMUP_TICKS:
                times.append((marks[0] - start) / 1000.0)
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return median(times)


class _TrioGate:
    """Parked tasks for the next tick, the countdown, and the parked driver."""

    __slots__ = ("driver", "parked", "remaining")

    def __init__(self) -> None:
        self.parked: list[trio.lowlevel.Task] = []
        self.remaining = 0
        self.driver: trio.lowlevel.Task | None = None


def _abort_ok(_: object) -> trio.lowlevel.Abort:
    import trio

    return trio.lowlevel.Abort.SUCCEEDED


async def _trio_parker(gate: _TrioGate) -> None:
    import trio

    current_task = trio.lowlevel.current_task
    park = trio.lowlevel.wait_task_rescheduled
    reschedule = trio.lowlevel.reschedule
    while True:
        gate.parked.append(current_task())
        await park(_abort_ok)
        gate.remaining -= 1
        if gate.remaining == 0 and gate.driver is not None:
            reschedule(gate.driver)


async def _trio_round(n: int, ticks: int) -> float:
    import trio

    gate = _TrioGate()
    park = trio.lowlevel.wait_task_rescheduled
    reschedule = trio.lowlevel.reschedule
    me = trio.lowlevel.current_task()

    async def tick() -> None:
        released, gate.parked = gate.parked, []
        gate.remaining = n
        gate.driver = me
        for task in released:
            reschedule(task)
        await park(_abort_ok)

    async with trio.open_nursery() as nursery:
        for _ in range(n):
            nursery.start_soon(_trio_parker, gate)
        while len(gate.parked) < n:
            await trio.sleep(0)
        for _ in range(_WARMUP_TICKS):
            await tick()
        with gc_paused():
            start = clock_ns()
            for _ in range(ticks):
                await tick()
            elapsed = clock_ns() - start
        nursery.cancel_scope.cancel()
    return elapsed / ticks / 1000.0


async def trio_floor_tick_us(n: int, ticks: int, rounds: int) -> float:
    """Microseconds per tick to wake ``n`` trio tasks, trio's lowest-level way.

    Tasks park with ``trio.lowlevel.wait_task_rescheduled`` and are released
    with ``trio.lowlevel.reschedule`` (no ``Event`` or channel overhead). Run it
    under ``trio.run``. Raises ``RuntimeError`` naming the ``bench`` extra
    when trio is not installed.
    """
    try:
        import trio  # noqa: F401
    except ModuleNotFoundError as exc:
        raise RuntimeError(
            "the trio floor needs trio; install the bench extra: pip install 'ivy-async[bench]'"
        ) from exc
    if n < 1:
        raise ValueError("n must be >= 1")
    await _trio_round(n, min(ticks, 10))
    return median([await _trio_round(n, ticks) for _ in range(rounds)])


def _main() -> None:
    ticks, rounds = 200, 5
    print("event-loop floor (median µs per tick)")
    for n in (10, 100, 1000):
        line = f"  n={n:>5}: asyncio {asyncio.run(floor_tick_us(n, ticks, rounds)):8.1f}"
        try:
            import trio
        except ModuleNotFoundError:
            line += " | trio not installed"
        else:
            line += f" | trio {trio.run(trio_floor_tick_us, n, ticks, rounds):8.1f}"
        print(line)


if __name__ == "__main__":
    _main()
