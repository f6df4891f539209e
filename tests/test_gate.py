"""The tick gate (``ivy_async._kernel._park`` and each backend's): generations, release,
withdrawal, and asyncio's shared wake-up.

The behaviour suites (suspension, lifecycle...) see the gate through ``ctx.tick()``; these
tests look at the gate itself: what it holds (``len(gate)``, the parked count the statistics
report) and, on asyncio, the one shared future every parked strand waits on. Every test is
bounded by ``anyio.fail_after``: a gate that loses a strand hangs the tick that waits for it.
"""

from __future__ import annotations

import asyncio

import anyio
import pytest

from ivy_async import Command, Context, RunState, Scheduler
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
