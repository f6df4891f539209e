"""The kernel's door (``ivy_async._kernel``): what the rest of ivy_async may ask of the owner of
a run's life, each part of it pinned here the way its users (bindings, mirrors, compositions,
the snapshot, replays) rely on it.

The life of a run itself (admission, grant, suspension, resumption, the end) is the behaviour
suites' (``test_lifecycle``, ``test_suspension``, ``test_arbitration``...): they go through the
public API, so they hold whatever shape the kernel takes.
"""

from __future__ import annotations

import anyio
import pytest

from ivy_async import Command, Context, EndCondition, InterruptedBehavior, RunState, Scheduler
from ivy_async._kernel import Kernel, kernel_of, kernel_of_run, scheduler_of
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

LIMIT = 5.0


def test_a_scheduler_and_its_runs_lead_to_one_kernel() -> None:
    sched = Scheduler(period=None, clock=VirtualClock())
    kernel = kernel_of(sched)
    assert isinstance(kernel, Kernel)
    assert kernel.sched is sched
    assert not kernel.accepting()  # not entered yet


async def test_runs_know_their_kernel_and_scheduler(sched: Scheduler) -> None:
    run = sched.schedule(ticking(Log(), "r"))
    assert kernel_of_run(run) is kernel_of(sched)
    assert scheduler_of(run) is sched
    assert kernel_of(sched).accepting()


async def test_pre_tick_hooks_run_in_order_at_every_tick_until_removed(sched: Scheduler) -> None:
    kernel = kernel_of(sched)
    calls: list[str] = []
    first = kernel.add_pre_tick(lambda: calls.append("first"))
    kernel.add_pre_tick(lambda: calls.append("second"))
    await sched.tick()
    first()
    first()  # idempotent
    await sched.tick()
    assert calls == ["first", "second", "second"]
    assert len(kernel.pre_tick_hooks()) == 1


async def test_a_kept_failure_is_raised_by_the_next_host_call_when_failures_propagate() -> None:
    async with Scheduler(period=None, clock=VirtualClock(), propagate_failures=True) as sched:
        kernel_of(sched).keep_failure(ValueError("from a binding"))
        with pytest.raises(ValueError, match="^from a binding$"):
            await sched.settle()
        await sched.settle()  # raised once


async def test_a_kept_failure_is_dropped_when_failures_do_not_propagate(sched: Scheduler) -> None:
    kernel_of(sched).keep_failure(ValueError("from a binding"))
    await sched.settle()


async def test_a_service_task_runs_beside_the_runs_and_is_cancelled_at_the_shutdown() -> None:
    ran: list[str] = []

    async def service() -> None:
        ran.append("started")
        try:
            await anyio.sleep_forever()
        finally:
            ran.append("cancelled")

    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            kernel_of(sched).start_service(service, name="a service")
            await anyio.wait_all_tasks_blocked()
    assert ran == ["started", "cancelled"]


async def test_abort_stops_every_run_and_the_exception_leaves_the_host_call() -> None:
    log = Log()
    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            sched.schedule(ticking(log, "r"))
            await sched.settle()
            kernel_of(sched).abort(KeyboardInterrupt())
            with pytest.raises(KeyboardInterrupt):
                await sched.settle()
    assert log.of("r") == ["start", "end INTERRUPTED"]


async def test_what_a_run_holds_is_read_through_the_door(sched: Scheduler) -> None:
    kernel = kernel_of(sched)
    seen: list[object] = []

    async def child(ctx: Context) -> None:
        run = ctx.run_handle
        seen.append([frame.command.name for frame in kernel.frames(run) if frame.command])
        await ctx.tick()

    async def parent(ctx: Context) -> None:
        await ctx.run(Command(child, name="child"))
        await ctx.tick()

    with anyio.fail_after(LIMIT):
        run = sched.schedule(Command(parent, name="parent", interrupted=InterruptedBehavior.END))
        await sched.settle()
        assert seen == [["child"]]
        assert len(kernel.strands(run)) == 1
        assert kernel.since(run) == sched.time
        assert not kernel.is_paused(run)
        assert not kernel.is_finalized(run)
        told: list[RunState] = []
        kernel.on_done(run, lambda: told.append(run.state))
        run.cancel()
        await sched.settle()
        assert told == [RunState.INTERRUPTED]
        assert kernel.is_finalized(run)
        assert list(kernel.frames(run)) == []  # dropped with the run


async def test_a_suspended_run_reads_as_paused_until_it_resumes(sched: Scheduler) -> None:
    log = Log()
    kernel = kernel_of(sched)
    with anyio.fail_after(LIMIT):
        low = sched.schedule(
            ticking(log, "low", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
        )
        await sched.settle()
        high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
        assert kernel.is_paused(low)  # decided at once
        await sched.settle()
        high.cancel()
        await sched.settle()
        assert not kernel.is_paused(low)
        assert log.of("low") == ["start", "end SUSPENDED", "resume"]


async def test_a_sleeping_step_program_says_when_it_wakes(sched: Scheduler) -> None:
    from ivy_async import wait

    with anyio.fail_after(LIMIT):
        run = sched.schedule(wait(1.0))
        await sched.settle()
        assert kernel_of(sched).wake_at(run) == 1.0


async def test_the_end_of_a_run_ends_its_group_children_at_once(sched: Scheduler) -> None:
    """A group's child strands have tasks of their own: the run's end ends them too."""
    from ivy_async import parallel

    ends: list[str] = []

    def child(name: str) -> Command:
        async def body(ctx: Context) -> None:
            while True:
                await ctx.tick()

        def on_end(condition: EndCondition) -> None:
            ends.append(f"{name} {condition.name}")

        return Command(body, name=name, on_end=on_end)

    with anyio.fail_after(LIMIT):
        run = sched.schedule(parallel(child("a"), child("b")))
        await sched.settle()
        assert len(kernel_of(sched).strands(run)) == 3  # the root and two children
        run.cancel()
        await sched.settle()
    assert sorted(ends) == ["a INTERRUPTED", "b INTERRUPTED"]
    assert sched.statistics().owed == 0
