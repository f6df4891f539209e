"""The tick gate (``ivy_async._kernel._park`` and each backend's): generations, release,
withdrawal, and asyncio's shared wake-up.

The behaviour suites (suspension, lifecycle...) see the gate through ``ctx.tick()``; these
tests look at the gate itself: what it holds (``len(gate)``, the parked count the statistics
report) and, on asyncio, the one shared future every parked strand waits on. Every test is
bounded by ``anyio.fail_after``: a gate that loses a strand hangs the tick that waits for it.
"""

from __future__ import annotations

import asyncio
import dataclasses
import gc
from collections.abc import Callable, Coroutine
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from ivy_async import Command, Context, Run, RunState, Scheduler
from ivy_async._kernel import kernel_of
from ivy_async._kernel._backends.asyncio import AsyncioGate
from ivy_async._kernel._park import RELEASED, WITHDRAWN

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

LIMIT = 10.0  # seconds: a hang fails with this, far above what any test here takes


async def test_a_release_wakes_every_strand_parked_in_its_generation_once(
    sched: Scheduler,
) -> None:
    log = Log()
    with anyio.fail_after(LIMIT):
        for i in range(3):
            sched.schedule(ticking(log, f"r{i}"))
        await sched.settle()
        gate = kernel_of(sched).gate
        assert len(gate) == 3
        assert sched.statistics().parked == 3
        await sched.tick()
        assert [log.of(f"r{i}") for i in range(3)] == [["start", "tick 1"]] * 3
        assert len(gate) == 3  # parked again, in the next generation
        assert sched.statistics().owed == 0


async def test_a_cancelled_strand_is_withdrawn_and_never_released(sched: Scheduler) -> None:
    log = Log()
    with anyio.fail_after(LIMIT):
        runs = [sched.schedule(ticking(log, f"r{i}")) for i in range(3)]
        await sched.settle()
        gate = kernel_of(sched).gate
        runs[1].cancel()
        await sched.settle()
        assert len(gate) == 2
        await sched.tick()
        assert log.of("r1") == ["start", "end INTERRUPTED"]
        assert log.of("r0") == log.of("r2") == ["start", "tick 1"]
        assert sched.statistics().owed == 0


async def test_a_parked_strand_marks_its_generation_and_a_release_marks_it_released(
    sched: Scheduler,
) -> None:
    strands = []

    async def body(ctx: Context) -> None:
        strands.extend(kernel_of(sched).strands(ctx.run_handle))
        while True:
            await ctx.tick()

    with anyio.fail_after(LIMIT):
        run = sched.schedule(Command(body, name="r"))
        await sched.settle()
        (strand,) = strands
        assert strand.park_gen >= 0  # parked in the current generation
        await sched.tick()
        assert strand.park_gen >= 0  # released, ran its slice, parked again
        run.cancel()
        await sched.settle()
        assert strand.park_gen in (RELEASED, WITHDRAWN)  # left the gate, unreleased or not
        assert run.state is RunState.INTERRUPTED


@pytest.mark.parametrize("anyio_backend", ["asyncio"])
async def test_the_shared_future_is_renewed_when_its_only_waiter_is_cancelled(
    anyio_backend: str, sched: Scheduler
) -> None:
    """The bug: cancelling the one parked task cancels the shared future, no collateral waiter
    renews it, and the next strand parks on a future that has already fired (a spurious
    wake-up, then an extra round)."""
    log = Log()
    with anyio.fail_after(LIMIT):
        sched.schedule(ticking(log, "low", requires=("arm",)))
        await sched.settle()
        await sched.tick()
        gate = kernel_of(sched).gate
        assert isinstance(gate, AsyncioGate)
        sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
        await sched.settle()
        assert log.of("low") == ["start", "tick 1", "end INTERRUPTED"]
        assert log.of("high") == ["start"]
        (task,) = [t for t in asyncio.all_tasks() if t.get_name() == "ivy_async: high"]
        waiter = task._fut_waiter  # type: ignore[attr-defined]
        assert waiter is not None
        assert not waiter.done(), "the newcomer parked on a wake-up that has already fired"
        await sched.tick()
        assert log.of("high") == ["start", "tick 1"]


@pytest.mark.parametrize("anyio_backend", ["asyncio"])
async def test_a_strand_never_parks_on_a_cancelled_shared_future(
    anyio_backend: str, sched: Scheduler
) -> None:
    log = Log()
    with anyio.fail_after(LIMIT):
        sched.schedule(ticking(log, "a"))
        await sched.settle()
        gate = kernel_of(sched).gate
        assert isinstance(gate, AsyncioGate)
        (task,) = [t for t in asyncio.all_tasks() if t.get_name() == "ivy_async: a"]
        shared = task._fut_waiter  # type: ignore[attr-defined]
        shared.cancel()  # as a task's cancellation would: the strand's own, or another's
        sched.schedule(ticking(log, "b"))
        await sched.settle()
        (other,) = [t for t in asyncio.all_tasks() if t.get_name() == "ivy_async: b"]
        assert not other._fut_waiter.done()  # type: ignore[attr-defined]
        await sched.tick()
        assert log.of("b") == ["start", "tick 1"]


# -- churn: schedule and cancel with no tick between --------------------------------------------

CYCLES = 2_000
BOUND = 130  # withdrawn entries are dropped once they pass 64 and outnumber the parked ones


def live_runs() -> int:
    """Run handles alive now (a ``Run`` has no weak references: it is counted through gc)."""
    gc.collect()
    return sum(1 for obj in gc.get_objects() if isinstance(obj, Run))


async def churn(
    sched: Scheduler, body: Callable[[Context], Coroutine[Any, Any, None]], table: str
) -> None:
    """Schedule ``body`` and cancel it, ``CYCLES`` times, settling between and never ticking:
    after every cycle the ``table`` entries of the statistics (live and withdrawn) stay within
    `BOUND`, and at the end the cancelled runs are freed."""
    cmd = Command(body, name="churner")
    before = live_runs()
    for _ in range(CYCLES):
        run = sched.schedule(cmd)
        await sched.settle()
        run.cancel()
        await sched.settle()
        counts = dataclasses.asdict(sched.statistics())
        assert counts[table] + counts[f"{table}_withdrawn"] <= BOUND, counts
    del run
    stats = sched.statistics()
    assert stats.ticks.count == 0
    assert stats.owed == 0
    assert (stats.running, stats.parked, stats.sleeping, stats.predicates) == (0, 0, 0, 0)
    assert live_runs() - before <= BOUND  # not one per cycle: the cancelled runs are freed


async def test_cancelled_runs_parked_at_the_tick_leave_the_gate_without_a_tick(
    sched: Scheduler,
) -> None:
    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    with anyio.fail_after(60):
        await churn(sched, body, "parked")


async def test_cancelled_sleeps_leave_the_timers_without_a_tick(sched: Scheduler) -> None:
    async def body(ctx: Context) -> None:
        await ctx.sleep(10.0)

    with anyio.fail_after(60):
        await churn(sched, body, "sleeping")


async def test_cancelled_predicates_leave_without_a_tick(sched: Scheduler) -> None:
    async def body(ctx: Context) -> None:
        await ctx.wait_until(lambda: False)

    with anyio.fail_after(60):
        await churn(sched, body, "predicates")


async def test_churn_beside_a_parked_run_keeps_it_parked_and_released_once(
    sched: Scheduler,
) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    with anyio.fail_after(60):
        keeper = sched.schedule(ticking(log, "keeper"))
        await sched.settle()
        cmd = Command(body, name="churner")
        for _ in range(300):  # enough for several drops of the withdrawn entries
            run = sched.schedule(cmd)
            await sched.settle()
            run.cancel()
            await sched.settle()
        stats = sched.statistics()
        assert stats.parked == 1
        assert stats.parked_withdrawn <= BOUND
        await sched.tick()
        assert log.of("keeper") == ["start", "tick 1"]
        assert keeper.state is RunState.RUNNING
        stats = sched.statistics()
        assert (stats.parked, stats.parked_withdrawn, stats.owed) == (1, 0, 0)


async def test_a_strand_withdrawn_and_parked_again_many_times_is_released_once(
    sched: Scheduler,
) -> None:
    # The body's own cancelled scope throws it out of the gate at once, every time, before any
    # tick: the withdrawn entries pile up in one generation and are dropped; the last park holds.
    # (Those wake-ups are the body's own business, not owed work: the test waits for them.)
    ticks: list[int] = []
    settled = anyio.Event()

    async def body(ctx: Context) -> None:
        for _ in range(200):
            with anyio.CancelScope() as scope:
                scope.cancel()
                await ctx.tick()
        settled.set()
        n = 0
        while True:
            await ctx.tick()
            n += 1
            ticks.append(n)

    with anyio.fail_after(LIMIT):
        sched.schedule(Command(body, name="restless"))
        await settled.wait()
        while sched.statistics().parked == 0:
            await anyio.lowlevel.checkpoint()
        stats = sched.statistics()
        assert stats.parked == 1
        assert stats.parked_withdrawn <= BOUND
        await sched.tick()
        await sched.tick()
        assert ticks == [1, 2]
        assert sched.statistics().owed == 0
