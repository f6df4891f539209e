"""``finally_do`` and ``handle_interrupt``: end hooks that add to the command's own, never
replace it (commands2's ``finallyDo`` and ``handleInterrupt``)."""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Any

import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    RunState,
    Scheduler,
    sequential,
    wait,
)
from ivy_async.events import HookFailed

pytestmark = pytest.mark.anyio


class Motor:
    def __init__(self) -> None:
        self.power = 0.0


async def _spin(ctx: Context) -> None:
    while True:
        await ctx.tick()


async def _one_tick(ctx: Context) -> None:
    await ctx.tick()


async def _raises(ctx: Context) -> None:
    await ctx.tick()
    raise RuntimeError("encoder unplugged")


def _recording(
    log: list[str],
    body: Callable[[Context], Coroutine[Any, Any, None]] = _spin,
    *,
    requires: tuple[str, ...] = (),
    interrupted: InterruptedBehavior = InterruptedBehavior.END,
) -> Command:
    """``intake``, whose own end hook logs ``own <condition>``."""
    return Command(
        body,
        name="intake",
        requires=requires,
        interrupted=interrupted,
        on_end=lambda c: log.append(f"own {c.name}"),
    )


async def test_a_logging_hook_added_with_finally_do_keeps_the_motor_stop(
    sched: Scheduler,
) -> None:
    motor, log = Motor(), []

    async def run_motor(ctx: Context) -> None:
        motor.power = 0.5
        await _spin(ctx)

    cmd = (
        Command(run_motor, name="intake")
        .set_end(lambda c: setattr(motor, "power", 0.0))
        .finally_do(lambda c: log.append(f"logged {c.name}"))
    )
    run = sched.schedule(cmd)
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert motor.power == 0.0
    assert log == ["logged INTERRUPTED"]


@pytest.mark.parametrize(
    ("body", "end"),
    [(_one_tick, "NATURALLY"), (_spin, "INTERRUPTED"), (_raises, "ERROR")],
    ids=["natural", "cancelled", "error"],
)
async def test_finally_do_runs_after_the_own_end_hook_on_every_terminal_end(
    sched: Scheduler, body: Callable[[Context], Coroutine[Any, Any, None]], end: str
) -> None:
    log: list[str] = []
    cmd = _recording(log, body).finally_do(lambda c: log.append(f"finally {c.name}"))
    run = sched.schedule(cmd)
    await sched.tick()
    await sched.tick()
    if run.state.live:
        sched.cancel(run)
    await sched.settle()
    assert log == [f"own {end}", f"finally {end}"]


@pytest.mark.parametrize(
    ("body", "expected"),
    [(_one_tick, []), (_spin, ["interrupted"]), (_raises, [])],
    ids=["natural", "cancelled", "error"],
)
async def test_handle_interrupt_runs_only_when_the_run_is_interrupted(
    sched: Scheduler, body: Callable[[Context], Coroutine[Any, Any, None]], expected: list[str]
) -> None:
    log: list[str] = []
    cmd = _recording(log, body).handle_interrupt(lambda: log.append("interrupted"))
    run = sched.schedule(cmd)
    await sched.tick()
    await sched.tick()
    if run.state.live:
        sched.cancel(run)
    await sched.settle()
    assert log[1:] == expected


async def test_suspension_is_not_an_end_for_finally_hooks(sched: Scheduler) -> None:
    log: list[str] = []
    hold = (
        _recording(log, requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
        .finally_do(lambda c: log.append(f"finally {c.name}"))
        .handle_interrupt(lambda: log.append("interrupted"))
    )
    held = sched.schedule(hold)
    await sched.tick()
    score = sched.schedule(Command(_one_tick, name="score", requires=("arm",), priority=1))
    await sched.settle()
    assert held.state is RunState.SUSPENDED
    assert log == ["own SUSPENDED"]
    await sched.tick()
    await sched.tick()
    assert score.state is RunState.FINISHED
    sched.cancel(held)
    await sched.settle()
    assert log == ["own SUSPENDED", "own INTERRUPTED", "finally INTERRUPTED", "interrupted"]


async def test_finally_hooks_stack_in_order_and_return_new_commands(sched: Scheduler) -> None:
    log: list[str] = []
    base = _recording(log)
    first = base.finally_do(lambda c: log.append("first"))
    both = first.handle_interrupt(lambda: log.append("second")).finally_do(
        lambda c: log.append("third")
    )
    replaced = both.set_end(lambda c: log.append("new own"))
    assert len({id(base), id(first), id(both), id(replaced)}) == 4
    run = sched.schedule(replaced)
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert log == ["new own", "first", "second", "third"]
    log.clear()
    run = sched.schedule(base)
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert log == ["own INTERRUPTED"]


async def test_a_raising_hook_does_not_skip_the_ones_after_it(sched: Scheduler) -> None:
    log: list[str] = []
    failures: list[HookFailed] = []
    sched.events.subscribe(lambda e: failures.append(e) if isinstance(e, HookFailed) else None)

    def broken(condition: EndCondition) -> None:
        raise ValueError("log server down")

    cmd = (
        Command(_spin, name="intake", on_end=broken)
        .finally_do(broken)
        .finally_do(lambda c: log.append("motor stopped"))
    )
    run = sched.schedule(cmd)
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert log == ["motor stopped"]
    assert run.state is RunState.INTERRUPTED
    [failure] = failures
    assert failure.what == "raised in end(INTERRUPTED)"
    assert str(failure.exception) == "log server down"


async def test_async_finally_hooks_are_awaited_in_turn(sched: Scheduler) -> None:
    log: list[str] = []

    async def own(condition: EndCondition) -> None:
        await sched.clock.sleep_until(0)
        log.append("own")

    async def retract() -> None:
        log.append("retract")

    cmd = (
        Command(_spin, name="intake", on_end=own)
        .handle_interrupt(retract)
        .finally_do(lambda c: log.append("finally"))
    )
    run = sched.schedule(cmd)
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert log == ["own", "retract", "finally"]


async def test_finally_do_on_a_built_child_of_a_step_sequence(sched: Scheduler) -> None:
    log: list[str] = []
    lift = (
        Command.build()
        .named("lift")
        .set_done(lambda: True)
        .set_end(lambda c: log.append(f"own {c.name}"))
        .finally_do(lambda c: log.append(f"finally {c.name}"))
    )
    run = sched.schedule(sequential(lift, wait(0.0)))
    for _ in range(3):
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert log == ["own NATURALLY", "finally NATURALLY"]


async def test_finally_do_on_the_class_api_runs_after_its_end_method(sched: Scheduler) -> None:
    log: list[str] = []

    class Climb(Command):
        def execute(self) -> None:
            pass

        def end(self, condition: EndCondition) -> None:
            log.append(f"end {condition.name}")

    run = sched.schedule(Climb().finally_do(lambda c: log.append(f"finally {c.name}")))
    await sched.tick()
    sched.cancel(run)
    await sched.settle()
    assert log == ["end INTERRUPTED", "finally INTERRUPTED"]


def test_finally_hooks_must_be_callable() -> None:
    with pytest.raises(TypeError, match=r"^intake: finally_do must be callable, got 3$"):
        Command(_spin, name="intake").finally_do(3)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^intake: handle_interrupt must be callable"):
        Command(_spin, name="intake").handle_interrupt("stop")  # type: ignore[arg-type]
