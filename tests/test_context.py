"""What a body sees: a forgotten ``await`` on ``ctx.tick()`` is never silent."""

from __future__ import annotations

import inspect
import types

import pytest

from ivy_async import Command, Context, RunState, Scheduler

pytestmark = pytest.mark.anyio


async def test_forgotten_await_on_tick_warns_at_the_line_that_forgot_it(sched: Scheduler) -> None:
    lines: list[int] = []

    async def drive(ctx: Context) -> None:
        lines.append(inspect.currentframe().f_lineno + 1)  # type: ignore[union-attr]
        ctx.tick()  # type: ignore[unused-coroutine]
        await ctx.tick()

    run = sched.schedule(Command(drive, name="drive"))
    with pytest.warns(RuntimeWarning, match=r"^coroutine 'Context.tick' was never awaited") as seen:
        await sched.settle()
    await sched.tick()
    assert run.state is RunState.FINISHED
    [warning] = [w for w in seen if "Context.tick" in str(w.message)]
    assert (warning.filename, warning.lineno) == (__file__, lines[0])


async def test_awaited_tick_does_not_warn(
    sched: Scheduler, recwarn: pytest.WarningsRecorder
) -> None:
    async def drive(ctx: Context) -> None:
        for _ in range(3):
            await ctx.tick()

    run = sched.schedule(Command(drive, name="drive"))
    for _ in range(4):
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert [w for w in recwarn if issubclass(w.category, RuntimeWarning)] == []


def test_tick_makes_a_native_coroutine() -> None:
    # What Python's never-awaited warning needs. mypy's unused-coroutine error on a forgotten
    # await is checked by `make lint`: the `type: ignore[unused-coroutine]` above would be unused.
    assert inspect.iscoroutinefunction(Context.tick)
    ctx = object.__new__(Context)
    coro = Context.tick(ctx)
    assert isinstance(coro, types.CoroutineType)
    coro.close()
