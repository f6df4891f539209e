"""The backends (``ivy_async._kernel._backends``): what differs between event loops, chosen once
per scheduler: the cancellation exception, every spawn of a run's task and the wait for them at
the shutdown, the delivery of a run's cancellation, and the cancel-scope class.

The gate and the timers each backend provides are `tests/test_gate.py`'s and
`tests/test_park.py`'s.
"""

from __future__ import annotations

import sys
from typing import Any

import anyio
import pytest

from ivy_async import Command, Context, EndCondition, RunState, Scheduler
from ivy_async._kernel import backend_of, current_backend, forced, kernel_of, portable_backend
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio

LIMIT = 5.0


def _expected(library: str) -> str:
    fast = library != "asyncio" or sys.version_info >= (3, 11)
    return library if fast else "portable"


async def test_the_cancellation_class_is_the_event_loop_s(anyio_backend_name: str) -> None:
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        backend = backend_of(sched)
        assert backend is not None
        assert backend.name == _expected(anyio_backend_name)
        assert backend.cancelled_exc() is anyio.get_cancelled_exc_class()
        assert kernel_of(sched).cancelled_exc is anyio.get_cancelled_exc_class()


async def test_the_cancel_scope_class_makes_working_scopes() -> None:
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        make = kernel_of(sched).new_scope
        with make() as scope:
            scope.cancel()
            await anyio.sleep_forever()
        assert scope.cancelled_caught
        with make(shield=True) as shielded:
            assert shielded.shield


async def test_every_run_task_is_spawned_by_the_backend_and_joined_at_the_shutdown() -> None:
    ended: list[EndCondition] = []

    async def body(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
        finally:
            with anyio.CancelScope(shield=True):
                await anyio.sleep(0)  # its unwinding takes a turn of the loop
            ended.append(EndCondition.INTERRUPTED)

    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            runs = [sched.schedule(Command(body, name=f"r{i}")) for i in range(3)]
            await sched.settle()
        assert all(run.state is RunState.INTERRUPTED for run in runs)
        assert ended == [EndCondition.INTERRUPTED] * 3
        assert not kernel_of(sched).tasks  # joined: none outlives the scheduler


async def test_a_run_ended_by_a_decision_meets_its_cancellation_at_its_await() -> None:
    """However the backend delivers the cancellation (asyncio's from a loop callback, after the
    decision), the body does not run another slice first: here its release by the tick is
    already on its way when another run's slice, in the same tick, ends it."""
    log: list[str] = []

    async def body(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
                log.append("slice")
        except anyio.get_cancelled_exc_class():
            log.append("cancelled")
            raise

    async def ender(ctx: Context) -> None:
        await ctx.tick()
        victim.cancel()  # released in the same tick as the victim (trio may run either first)
        log.append("cancel")
        await ctx.tick()

    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            sched.schedule(Command(ender, name="ender"))
            victim = sched.schedule(Command(body, name="victim"))
            await sched.settle()
            await sched.tick()
            assert victim.state is RunState.INTERRUPTED
            assert sched.statistics().owed == 0
    # Whichever slice ran first, none of the victim's runs after the decision to end it.
    assert log[log.index("cancel") :] == ["cancel", "cancelled"]
    assert log in (["cancel", "cancelled"], ["slice", "cancel", "cancelled"])


async def test_forced_makes_every_scheduler_take_the_portable_backend() -> None:
    with forced(portable_backend()):
        assert current_backend() is portable_backend()
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            assert backend_of(sched) is portable_backend()
            assert portable_backend().name == "portable"
    assert current_backend() is not portable_backend() or sys.version_info < (3, 11)


async def _open_and_close_spawns(body: object) -> BaseException | None:
    """As a scheduler does on trio: open the backend's spawns inside a task group, spawn
    ``body``, cancel everything from a scope outside, let the task end, then close the spawns
    on the way out; return what closing them raised."""
    backend = current_backend()
    raised: BaseException | None = None
    with anyio.CancelScope() as outside:
        async with anyio.create_task_group() as tg:
            spawn, close = await backend.open_spawner(tg, lambda exc: None, set())
            assert close is not None  # trio's tasks live in a nursery of the scheduler's own
            try:
                spawn(body, name="run task")
                await anyio.sleep(0)  # the task starts and waits
                outside.cancel()
                await anyio.sleep_forever()
            finally:
                with anyio.CancelScope(shield=True):  # the cancelled task ends first, as in
                    for _ in range(3):  # a scheduler's shutdown
                        await anyio.sleep(0)
                try:
                    await close()
                except BaseException as exc:  # (the task group hands it on regardless)
                    raised = exc
                    raise
    assert outside.cancelled_caught
    return raised


@pytest.mark.parametrize("anyio_backend", ["trio"])
async def test_tasks_cancelled_from_outside_close_without_an_exception_group() -> None:
    # The cancellation a run's task takes from a scope outside the scheduler's (the robot's
    # block cancelled) must reach that scope as a cancellation, caught there, not as a group
    # of them out of the nursery (which then also skipped closing the task group).
    async def waits() -> None:
        await anyio.sleep_forever()

    with anyio.fail_after(LIMIT):
        assert await _open_and_close_spawns(waits) is None


@pytest.mark.parametrize("anyio_backend", ["trio"])
async def test_a_task_s_failure_is_handed_on_by_the_spawns_closer() -> None:
    async def fails() -> None:
        try:
            await anyio.sleep_forever()
        finally:
            raise LookupError("an internal error in a run's task")

    with anyio.fail_after(LIMIT), pytest.raises(BaseException, match="Trio nursery") as caught:
        await _open_and_close_spawns(fails)
    group: Any = caught.value  # an exception group (the builtin one from Python 3.11 on)
    assert group.subgroup(LookupError) is not None


async def test_the_task_group_closes_even_when_closing_the_spawns_fails() -> None:
    # The scheduler's exit closes what the backend opened to spawn into (trio: its nursery),
    # then the task group, whatever the first raises: a task group left open corrupts the
    # entering task's cancel scopes (trio refuses every later exit).
    with anyio.fail_after(LIMIT), pytest.raises(LookupError, match="closing the spawns"):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            kernel = kernel_of(sched)
            opened = kernel.close_spawns

            async def failing() -> None:
                if opened is not None:
                    await opened()
                raise LookupError("closing the spawns failed")

            kernel.close_spawns = failing
            sched.schedule(Command(_ticking, name="r"))
            await sched.settle()
    with anyio.CancelScope():  # the task's scope stack is whole: this enters and leaves
        await anyio.sleep(0)


async def _ticking(ctx: Context) -> None:
    while True:
        await ctx.tick()
