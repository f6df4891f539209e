"""``ctx.run(child)``: run a command inline, inside the body of the run that owns its requirements.

The child gets no run of its own and is not arbitrated: it executes under the parent's ownership,
in the parent's task. It is one *frame* of the parent run, so suspending the parent suspends it
(``end(SUSPENDED)``, then ``on_resume`` on the way back) and ending the parent ends it
(``end(INTERRUPTED)``, as the cancellation unwinds through ``ctx.run``).
"""

from __future__ import annotations

import contextvars
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import anyio

from ._command import check_command
from ._enums import EndCondition, RunState
from ._errors import CompositionError, RequirementError

if TYPE_CHECKING:
    from ._command import Activation, Command
    from ._context import Context

__all__ = ["run_inline"]

# Far deeper than any real routine nests, well short of Python's recursion limit: a command that
# contains itself (a lazy whose factory returns it) fails with a clear error at this depth. The
# depth is per task (each concurrent child has its own), so a wide parallel does not count.
MAX_NESTING = 64
_nesting: contextvars.ContextVar[int] = contextvars.ContextVar("ivy_async_nesting", default=0)


async def run_inline(ctx: Context, cmd: Command) -> RunState:
    run = ctx._run
    check_command(cmd, f"ctx.run in {run.command.name!r}")
    depth = _nesting.get()
    if depth >= MAX_NESTING:
        raise CompositionError(
            f"ctx.run({cmd.name!r}) in {run.command.name!r}: children nested {MAX_NESTING} deep; "
            f"{cmd.name!r} seems to contain itself (say, a lazy whose factory returns it)"
        )
    missing = cmd.requires - run._requires
    if missing:
        names = ", ".join(sorted(repr(r) for r in missing))
        raise RequirementError(
            f"ctx.run({cmd.name!r}) in {run.command.name!r}: the child requires {names}, "
            f"which {run.command.name!r} does not hold; add it with .requiring(...)"
        )
    sched = run._sched
    if run._paused or not run.state.live:
        # Suspended or ended earlier in this slice (by a schedule or cancel it made): no child
        # starts now. Like any checkpoint, this one parks (the child starts at the first tick
        # after the resumption) or delivers the end.
        await ctx.tick()
    activation = cmd._activate(run)
    activation.parent, ctx._frame = ctx._frame, activation
    run._frames.append(activation)
    condition = EndCondition.INTERRUPTED
    token = _nesting.set(depth + 1)
    try:
        try:
            if activation.body is not None:
                await activation.body(ctx)
            else:
                await _drive_program(ctx, activation)
        except anyio.get_cancelled_exc_class():
            raise
        except BaseException:  # KeyboardInterrupt too: the child raised it, so it ends ERROR
            condition = EndCondition.ERROR
            raise
        else:
            condition = EndCondition.NATURALLY
    finally:
        _nesting.reset(token)
        ctx._frame = activation.parent
        run._frames.remove(activation)
        with anyio.CancelScope(shield=True):
            await _end_frame(sched, run, activation, condition, ctx._strand)
    return RunState.FINISHED


async def _drive_program(ctx: Context, activation: Activation) -> None:
    program = activation.program
    assert program is not None
    result: Any = program.start()
    while result is not True:
        if result is False:
            await ctx.tick()
        else:
            await ctx.sleep(max(0.0, float(result) - ctx.time))
        result = program.step()


async def _end_frame(
    sched: Any, run: Any, activation: Activation, condition: EndCondition, strand: Any
) -> None:
    calls: list[tuple[str, Callable[..., Any], tuple[Any, ...]]] = []
    # The child is named in the label, so a hook that raises is reported as the child's.
    name = activation.command.name if activation.command is not None else "child"
    if activation.program is not None and condition is not EndCondition.NATURALLY:
        calls.append((f"stop of {name!r}", activation.program.stop, (condition,)))
    if activation.on_end is not None:
        calls.append((f"end({condition.name}) of {name!r}", activation.on_end, (condition,)))
    for label, awaitable in sched._call_hooks(run, calls):
        await sched._await_hook(run, label, awaitable, strand)
