"""The gate and the timers (``_park``, ``_backends``): waking one parked strand never disturbs
the others, and each scheduler parks its strands with the backend it chose once.

On asyncio every strand parked at the gate awaits one shared future, and cancelling a task
cancels the future it awaits; these tests pin that the cancellation still reaches only the run
it was meant for, on both backends.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from typing import Any

import anyio
import pytest

import ivy_async._kernel as backends
from ivy_async import Command, Context, EndCondition, InterruptedBehavior, RunState, Scheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


async def test_cancelling_one_parked_run_leaves_the_others_parked(sched: Scheduler) -> None:
    log = Log()
    runs = [sched.schedule(ticking(log, f"r{i}")) for i in range(5)]
    await sched.settle()
    await sched.tick()
    runs[2].cancel()
    await sched.settle()
    assert runs[2].state is RunState.INTERRUPTED
    assert log.of("r2") == ["start", "tick 1", "end INTERRUPTED"]
    await sched.tick()
    await sched.tick()
    for i in (0, 1, 3, 4):
        assert log.of(f"r{i}") == ["start", "tick 1", "tick 2", "tick 3"]
        assert runs[i].state is RunState.RUNNING


async def test_cancelling_parked_runs_one_by_one_between_ticks(sched: Scheduler) -> None:
    log = Log()
    runs = [sched.schedule(ticking(log, f"r{i}")) for i in range(4)]
    await sched.settle()
    for victim in runs[:3]:
        victim.cancel()
        await sched.settle()
        await sched.tick()
    assert [r.state for r in runs] == [RunState.INTERRUPTED] * 3 + [RunState.RUNNING]
    assert log.of("r3") == ["start", "tick 1", "tick 2", "tick 3"]
    assert log.of("r0") == ["start", "end INTERRUPTED"]


async def test_a_body_cancel_scope_around_tick_cancels_only_that_body(sched: Scheduler) -> None:
    log = Log()

    async def impatient(ctx: Context) -> None:
        with anyio.CancelScope() as scope:
            scope.cancel()
            await ctx.tick()
        log.add("impatient", f"scope caught {scope.cancelled_caught}")
        await ctx.tick()
        log.add("impatient", "ticked")

    others = [sched.schedule(ticking(log, f"r{i}")) for i in range(3)]
    await sched.settle()
    run = sched.schedule(Command(impatient))
    await sched.settle()
    await sched.tick()
    await sched.tick()
    assert log.of("impatient") == ["scope caught True", "ticked"]
    assert run.state is RunState.FINISHED
    for i, other in enumerate(others):
        assert other.state is RunState.RUNNING
        assert log.of(f"r{i}") == ["start", "tick 1", "tick 2"]


async def test_displacing_a_parked_run_hands_over_while_others_keep_ticking(
    sched: Scheduler,
) -> None:
    log = Log()
    bystanders = [sched.schedule(ticking(log, f"b{i}")) for i in range(3)]
    low = sched.schedule(ticking(log, "low", requires=("arm",)))
    await sched.settle()
    await sched.tick()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
    assert high.state is RunState.RUNNING
    await sched.settle()
    assert low.state is RunState.INTERRUPTED
    assert log.of("low") == ["start", "tick 1", "end INTERRUPTED"]
    assert log.of("high") == ["start"]
    await sched.tick()
    assert log.of("high") == ["start", "tick 1"]
    assert all(log.of(f"b{i}") == ["start", "tick 1", "tick 2"] for i in range(3))
    assert all(b.state is RunState.RUNNING for b in bystanders)


async def test_suspending_a_parked_run_holds_it_and_resumes_it(sched: Scheduler) -> None:
    log = Log()
    bystander = sched.schedule(ticking(log, "b"))
    low = sched.schedule(
        ticking(log, "low", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    )
    await sched.settle()
    high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1, ticks=1))
    await sched.settle()
    assert low.state is RunState.SUSPENDED
    await sched.tick()  # high finishes; low resumes, and runs at the next tick
    assert high.state is RunState.FINISHED
    await sched.tick()
    assert log.of("low") == ["start", "end SUSPENDED", "resume", "tick 1"]
    assert log.of("b") == ["start", "tick 1", "tick 2"]
    assert bystander.state is RunState.RUNNING


async def test_cancelling_one_sleeper_leaves_the_other_sleepers(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()

    def sleeper(name: str, seconds: float) -> Command:
        async def body(ctx: Context) -> None:
            await ctx.sleep(seconds)
            log.add(name, "woke")

        return Command(body, name=name, on_end=lambda c: log.add(name, f"end {c.name}"))

    a = sched.schedule(sleeper("a", 1.0))
    b = sched.schedule(sleeper("b", 1.0))
    c = sched.schedule(sleeper("c", 2.0))
    await sched.settle()
    b.cancel()
    await sched.settle()
    clock.advance(1.0)
    await sched.tick()
    assert log.of("a") == ["woke", "end NATURALLY"]
    assert log.of("b") == ["end INTERRUPTED"]
    assert c.state is RunState.RUNNING
    clock.advance(1.0)
    await sched.tick()
    assert log.of("c") == ["woke", "end NATURALLY"]
    assert a.state is RunState.FINISHED
    assert sched.statistics().sleeping == 0


async def test_cancel_all_of_many_parked_runs_ends_each_once() -> None:
    ends: list[EndCondition] = []

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        runs = [sched.schedule(Command(body, name=f"r{i}", on_end=ends.append)) for i in range(50)]
        await sched.settle()
        await sched.tick()
        sched.cancel_all()
        await sched.settle()
        assert all(r.state is RunState.INTERRUPTED for r in runs)
    assert ends == [EndCondition.INTERRUPTED] * 50


@pytest.mark.parametrize("anyio_backend", ["asyncio"])
async def test_cancelling_many_parked_runs_wakes_each_a_bounded_number_of_times(
    anyio_backend: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    from ivy_async._kernel._backends.asyncio import AsyncioGate

    calls = [0]
    collateral = AsyncioGate.collateral

    def counting(self: AsyncioGate, future: Any, exc: BaseException) -> bool:
        calls[0] += 1
        return collateral(self, future, exc)

    monkeypatch.setattr(AsyncioGate, "collateral", counting)

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    n = 200
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        runs = [sched.schedule(Command(body, name=f"r{i}")) for i in range(n)]
        await sched.settle()
        await sched.tick()
        sched.cancel_all()
        await sched.settle()
        assert all(r.state is RunState.INTERRUPTED for r in runs)
    # Each parked strand is woken by the cancellation at most twice (once collaterally, once
    # for its own); parking again on the shared future would make this about n * n / 2.
    assert calls[0] <= 2 * n


@pytest.fixture
def portable() -> Iterator[None]:
    """Make the schedulers entered in the test take the portable (anyio.Event) backend."""
    with backends.forced(backends.portable_backend()):
        yield


@pytest.mark.usefixtures("portable")
async def test_the_portable_gate_releases_withdraws_and_counts(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock) as sched:
        runs = [sched.schedule(ticking(log, f"r{i}")) for i in range(3)]
        await sched.settle()
        assert backends.backend_of(sched) is backends.portable_backend()
        assert len(backends.kernel_of(sched).gate) == 3
        runs[1].cancel()
        await sched.settle()
        assert len(backends.kernel_of(sched).gate) == 2
        await sched.tick()
        assert log.of("r0") == log.of("r2") == ["start", "tick 1"]
        assert log.of("r1") == ["start", "end INTERRUPTED"]


@pytest.mark.usefixtures("portable")
async def test_portable_sleepers_wake_when_due_and_can_be_cancelled(clock: VirtualClock) -> None:
    woke: list[str] = []

    def sleeper(name: str) -> Command:
        async def body(ctx: Context) -> None:
            await ctx.sleep(1.0)
            woke.append(name)

        return Command(body, name=name)

    async with Scheduler(period=None, clock=clock) as sched:
        a = sched.schedule(sleeper("a"))
        b = sched.schedule(sleeper("b"))
        await sched.settle()
        b.cancel()
        await sched.settle()
        clock.advance(1.0)
        await sched.tick()
        assert woke == ["a"]
        assert a.state is RunState.FINISHED
        assert b.state is RunState.INTERRUPTED


def test_the_tick_request_names_itself() -> None:
    from ivy_async._kernel import TICK

    assert repr(TICK) == "<ivy_async tick request>"


async def test_a_scheduler_chooses_its_backend_once_on_entry(anyio_backend_name: str) -> None:
    sched = Scheduler(period=None, clock=VirtualClock())
    assert backends.backend_of(sched) is None
    async with sched:
        chosen = backends.backend_of(sched)
        assert chosen is backends.current_backend()  # one object per library
        assert chosen is not None
        fast = anyio_backend_name != "asyncio" or sys.version_info >= (3, 11)
        assert chosen.name == (anyio_backend_name if fast else "portable")  # the matching one
        with backends.forced(backends.portable_backend()):
            assert backends.current_backend() is backends.portable_backend()
            run = sched.schedule(ticking(Log(), "r"))  # parks after entry, at its own gate
            await sched.settle()
            await sched.tick()
        assert backends.backend_of(sched) is chosen  # kept: not asked again
        assert run.state is RunState.RUNNING
        run.cancel()
        await sched.settle()
    async with Scheduler(period=None, clock=VirtualClock()) as other:
        assert backends.backend_of(other) is chosen
