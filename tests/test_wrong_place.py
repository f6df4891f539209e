"""Calls from the wrong place fail at once with a clear error, never a backend-internal one.

- ``await sched.tick()`` from inside a command (a body, a start segment, an async hook) is a tick
  inside a tick: an ``IvyError`` naming the command, and the host's next tick still works.
- ``await sched.settle()`` inside a body waits for every effect but its caller's own slice, the
  same on asyncio and trio (on trio it used to corrupt the wait and raise ``KeyError`` from trio's
  internals when the run was then cancelled).
- Every public method of the async scheduler that changes something or waits, called from a
  thread other than its event loop's, raises an ``IvyError`` that names the ways in
  (``anyio.from_thread``, the sync bridge). Pure reads (``is_scheduled``, ``run_of``, ``holder``,
  ``snapshot``) are allowed from anywhere, so a test thread can inspect a paused robot.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Any

import anyio
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    IvyError,
    RunState,
    Scheduler,
    instant,
)
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


# -- a tick inside a tick -------------------------------------------------------------------------


async def test_tick_from_a_body_fails_that_command_and_names_it(sched: Scheduler) -> None:
    async def body(ctx: Context) -> None:
        await ctx.tick()
        await ctx.scheduler.tick()

    run = sched.schedule(Command(body, name="sneaky"))
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, IvyError)
    assert "inside command 'sneaky'" in str(run.exception)
    assert "ctx.tick()" in str(run.exception)
    await sched.tick()  # the host's ticks are not disturbed


async def test_tick_from_a_start_segment_fails_at_once_and_the_next_tick_works(
    sched: Scheduler,
) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.scheduler.tick()

    run = sched.schedule(Command(body, name="eager"))
    other = sched.schedule(ticking(log, "drive", requires=("drive",)))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert "inside command 'eager'" in str(run.exception)
    await sched.tick()
    await sched.tick()
    assert log.of("drive") == ["start", "tick 1", "tick 2"]
    assert other.state is RunState.RUNNING


async def test_tick_from_an_async_end_hook_is_reported_and_refused(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    async def on_end(condition: EndCondition) -> None:
        await sched.tick()

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    run = sched.schedule(Command(body, name="hooky", on_end=on_end))
    await sched.settle()
    run.cancel()
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert "inside command 'hooky'" in caplog.text
    await sched.tick()


# -- settle inside a body -------------------------------------------------------------------------


@pytest.mark.parametrize("repeat", range(20))  # it failed 18 runs in 20 on trio
async def test_settle_inside_a_body_then_cancelling_the_run(sched: Scheduler, repeat: int) -> None:
    log = Log()

    async def body(ctx: Context) -> None:
        await ctx.scheduler.settle()
        log.add("body", "settled")
        while True:
            await ctx.tick()

    run = sched.schedule(Command(body, name="settler", on_end=lambda c: log.add("body", c.name)))
    await sched.settle()
    run.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert log.of("body") == ["settled", "INTERRUPTED"]


async def test_settle_inside_a_body_waits_for_the_effects_it_caused(sched: Scheduler) -> None:
    seen: list[str] = []

    async def body(ctx: Context) -> None:
        ctx.scheduler.schedule(instant(lambda: seen.append("other started")).named("other"))
        await ctx.scheduler.settle()
        seen.append("after settle")

    sched.schedule(Command(body))
    await sched.settle()
    assert seen == ["other started", "after settle"]


# -- another thread -------------------------------------------------------------------------------


def _calls(sched: Scheduler, cmd: Command) -> dict[str, Callable[[], object]]:
    def drive(coro: Coroutine[Any, Any, None]) -> None:
        try:
            coro.send(None)  # the check comes before the first await
        finally:
            coro.close()

    return {
        "schedule": lambda: sched.schedule(cmd),
        "cancel": lambda: sched.cancel(cmd),
        "cancel_all": sched.cancel_all,
        "bind": lambda: sched.bind(lambda: True),
        "set_default": lambda: sched.set_default("arm", cmd),
        "settle": lambda: drive(sched.settle()),
        "tick": lambda: drive(sched.tick()),
    }


METHODS = [
    "bind",
    "cancel",
    "cancel_all",
    "schedule",
    "set_default",
    "settle",
    "tick",
]


async def test_reads_from_another_thread_are_allowed() -> None:
    cmd = ticking(Log(), "arm", requires=("arm",))
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        run = sched.schedule(cmd)
        await sched.settle()
        reads = await anyio.to_thread.run_sync(
            lambda: (sched.is_scheduled(cmd), sched.run_of(cmd), sched.holder("arm"))
        )
        assert reads == (True, run, run)
        snapshot = await anyio.to_thread.run_sync(sched.snapshot)
        assert [r.name for r in snapshot.running] == ["arm"]


@pytest.mark.parametrize("method", METHODS)
async def test_a_call_from_another_thread_names_the_way_in(method: str) -> None:
    cmd = ticking(Log(), "arm", requires=("arm",))
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        call = _calls(sched, cmd)[method]
        with pytest.raises(IvyError, match=rf"^Scheduler\.{method}: called from thread") as caught:
            await anyio.to_thread.run_sync(call)
        assert "anyio.from_thread" in str(caught.value)
        assert "SyncScheduler" in str(caught.value)
        assert sched.run_of(cmd) is None  # nothing happened


async def test_from_thread_is_the_way_in() -> None:
    cmd = ticking(Log(), "arm", requires=("arm",))
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        run = await anyio.to_thread.run_sync(
            lambda: anyio.from_thread.run_sync(sched.schedule, cmd)
        )
        assert run.state is RunState.RUNNING
