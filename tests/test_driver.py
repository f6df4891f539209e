"""The driver (``ivy_async._kernel._driver``): one body coroutine stepped a slice at a time.

What it promises: a strand's ``executing`` is true exactly while its body code runs; a slice is
owed work from its release until the body's next await; while the run is suspended nothing is
sent or thrown into the body, even when a foreign await completes (the result is held and
handed over at the first tick after the resumption).
"""

from __future__ import annotations

import anyio
import pytest

from ivy_async import Command, Context, InterruptedBehavior, RunState, Scheduler
from ivy_async._kernel import kernel_of

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

LIMIT = 5.0


async def test_a_strand_executes_exactly_while_its_body_code_runs(sched: Scheduler) -> None:
    kernel = kernel_of(sched)
    seen: list[bool] = []

    async def body(ctx: Context) -> None:
        (strand,) = kernel.strands(ctx.run_handle)
        seen.append(strand.executing)
        seen.append(sched.statistics().owed > 0)  # its own slice is owed while it runs
        await ctx.tick()

    with anyio.fail_after(LIMIT):
        run = sched.schedule(Command(body, name="r"))
        await sched.settle()
        (strand,) = kernel.strands(run)
        assert not strand.executing  # parked
        assert sched.statistics().owed == 0
    assert seen == [True, True]


async def test_a_foreign_result_that_arrives_during_a_suspension_is_held(
    sched: Scheduler,
) -> None:
    log: list[str] = []
    event = anyio.Event()

    async def body(ctx: Context) -> None:
        log.append("waits")
        await event.wait()  # not ours: the driver is all that stands between
        log.append("went on")
        await ctx.tick()

    with anyio.fail_after(LIMIT):
        low = sched.schedule(
            Command(body, name="low", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
        )
        await sched.settle()
        high = sched.schedule(ticking(Log(), "high", requires=("arm",), priority=1))
        await sched.settle()
        assert low.state is RunState.SUSPENDED
        event.set()  # completes while suspended
        for _ in range(3):
            await sched.tick()
        assert log == ["waits"]  # held: nothing sent into the body
        high.cancel()
        await sched.settle()
        assert low.state is RunState.RUNNING
        assert log == ["waits"]  # resumed, but the held result waits for the next tick
        await sched.tick()
        assert log == ["waits", "went on"]
        assert sched.statistics().owed == 0


async def test_a_run_ended_while_its_result_is_held_gets_the_end_not_the_result(
    sched: Scheduler,
) -> None:
    log: list[str] = []
    event = anyio.Event()

    async def body(ctx: Context) -> None:
        try:
            await event.wait()
            log.append("went on")
        finally:
            log.append("unwound")

    with anyio.fail_after(LIMIT):
        low = sched.schedule(
            Command(body, name="low", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
        )
        await sched.settle()
        sched.schedule(ticking(Log(), "high", requires=("arm",), priority=1))
        await sched.settle()
        event.set()
        await sched.tick()
        low.cancel()
        await sched.settle()
        assert low.state is RunState.INTERRUPTED
    assert log == ["unwound"]


async def test_a_slice_that_raises_ends_the_run_failed_and_pays_its_slice(
    sched: Scheduler,
) -> None:
    async def body(ctx: Context) -> None:
        await ctx.tick()
        raise ValueError("in the second slice")

    with anyio.fail_after(LIMIT):
        run = sched.schedule(Command(body, name="r"))
        await sched.settle()
        await sched.tick()
        assert run.state is RunState.FAILED
        assert isinstance(run.exception, ValueError)
        assert sched.statistics().owed == 0
