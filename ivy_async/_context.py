"""What a command body sees: ``ctx.tick()``, ``ctx.sleep()``, ``ctx.wait_until()``, ``ctx.run()``.

The checkpoint rule: every ``await ctx.<something>()`` may suspend the command or end it (the
await then raises the backend's cancellation, so ``finally`` blocks run). Code between two awaits
(a *slice*) runs to its end undisturbed. Plain functions on ``ctx`` never suspend.

``ctx.run(child)`` runs a command inline, inside the body of the run that owns its requirements.
The child gets no run of its own and is not arbitrated: it executes under the parent's ownership,
in the parent's task. It is one *frame* of the parent run, so suspending the parent suspends it
(``end(SUSPENDED)``, then ``on_resume`` on the way back) and ending the parent ends it
(``end(INTERRUPTED)``, as the cancellation unwinds through ``ctx.run``).
"""

from __future__ import annotations

import contextvars
import functools
import inspect
import types
from collections.abc import Callable, Coroutine, Generator
from typing import TYPE_CHECKING, Any

import anyio

from ._bindings import scoped_bind
from ._command import check_command
from ._enums import EndCondition, RunState
from ._errors import CompositionError, IvyError, RequirementError
from ._kernel import TICK, end_calls, kernel_of_run
from ._validate import check_callable, check_seconds, requirement_names

if TYPE_CHECKING:
    from ._bindings import Binding
    from ._command import Activation, Command
    from ._kernel import Kernel, Run, Strand
    from ._scheduler import Scheduler

__all__ = ["Context", "context_parts", "drive_program", "end_frame", "run_inline"]


def _one_yield_coroutine(
    fn: Callable[[Context], Generator[Any, Any, None]],
) -> Callable[[Context], Coroutine[Any, Any, None]]:
    """``fn``, a generator function that yields once, made a native coroutine function.

    Why not ``async def``: a native coroutine cannot ``yield``, so ``async def tick`` would have to
    ``await`` a second, generator-based awaitable, one more object and frame per ``await
    ctx.tick()`` (about 60 % more per call, several percent of a busy tick). Why not a generator
    (``types.coroutine``): Python only warns "coroutine ... was never awaited" about native
    coroutines, and a forgotten ``await ctx.tick()`` must not spin in silence. A generator's code
    object flagged as a coroutine's is both: CPython makes a coroutine of it (which warns when
    dropped unawaited) and runs the same bytecode, whose one ``yield`` reaches the driver as an
    ``await`` chain's innermost yield does. Where an interpreter does not honour the flag (the
    probe below), the two-object ``async def`` is used instead.
    """
    code = fn.__code__
    flags = code.co_flags & ~(inspect.CO_GENERATOR | inspect.CO_ITERABLE_COROUTINE)
    native = types.FunctionType(
        code.replace(co_flags=flags | inspect.CO_COROUTINE),
        fn.__globals__,
        fn.__name__,
        fn.__defaults__,
        fn.__closure__,
    )
    functools.update_wrapper(native, fn)
    probe = native(types.SimpleNamespace(_strand=types.SimpleNamespace(executing=True)))
    try:
        if isinstance(probe, types.CoroutineType) and probe.send(None) is TICK:
            return native
    finally:
        probe.close()
    return _awaiting(fn)  # pragma: no cover - interpreters without CPython's code flags


def _awaiting(
    fn: Callable[[Context], Generator[Any, Any, None]],
) -> Callable[[Context], Coroutine[Any, Any, None]]:  # pragma: no cover - see above
    @functools.wraps(fn)
    async def tick(self: Context) -> None:
        await types.coroutine(fn)(self)

    return tick


class Context:
    """The handle a body receives; only valid inside that body's own run.

    >>> async def follow_path(ctx: Context) -> None:
    ...     drivetrain.start(path)
    ...     while not drivetrain.at_end():
    ...         drivetrain.update()
    ...         await ctx.tick()
    """

    __slots__ = ("_frame", "_kernel", "_run", "_strand")

    def __init__(self, run: Run, strand: Strand, frame: Activation | None = None) -> None:
        self._run = run
        self._strand = strand
        self._kernel: Kernel = kernel_of_run(run)
        self._frame = frame
        """The frame whose code this context runs (None for the run's own body): the parent of
        the frames started from it."""

    @property
    def scheduler(self) -> Scheduler:
        """The scheduler this run belongs to."""
        return self._kernel.sched

    @property
    def run_handle(self) -> Run:
        """This run's [`Run`][ivy_async.Run]."""
        return self._run

    @property
    def time(self) -> float:
        """The scheduler's clock, in seconds."""
        return self._kernel.sched.time

    def _check(self, what: str) -> None:
        if not self._strand.executing:
            raise IvyError(
                f"ctx.{what}() of {self._run.command.name!r} used outside its run "
                f"(the run is {self._run.state.name}); a ctx is only valid inside its own body"
            )

    @_one_yield_coroutine
    def tick(self) -> Generator[Any, Any, None]:
        """Wait for the next tick: ``await ctx.tick()``.

        A native coroutine: a forgotten ``await`` gets Python's ``RuntimeWarning: coroutine
        'Context.tick' was never awaited`` at the line that forgot it, and mypy's
        ``unused-coroutine`` error.

        >>> async def hold_arm(ctx: Context) -> None:
        ...     while True:
        ...         arm.hold()
        ...         await ctx.tick()
        """
        if not self._strand.executing:
            self._check("tick")
        # The driver of this body recognises TICK by identity and parks the body at the gate:
        # one wake-up per tick, nothing else.
        yield TICK

    async def sleep(self, seconds: float) -> None:
        """Wait until ``seconds`` of scheduler time have passed (completes at a tick)."""
        self._check("sleep")
        delay = check_seconds(seconds, f"ctx.sleep in {self._run.command.name!r}")
        kernel = self._kernel
        await kernel.timers.sleep(self._strand, kernel.sched.time + delay)

    async def wait_until(self, pred: Callable[[], object]) -> None:
        """Return once ``pred()`` is true: at once if it is, else at the first tick it is."""
        self._check("wait_until")
        check_callable(pred, f"ctx.wait_until in {self._run.command.name!r}", "pred")
        if pred():
            return
        await self._kernel.timers.wait_until(self._strand, pred)

    async def run(self, cmd: Command) -> RunState:
        """Run ``cmd`` inline under this run's requirements and return its terminal state.

        ``cmd``'s requirements must be a subset of this run's. An exception in ``cmd`` propagates
        here.
        """
        self._check("run")
        return await run_inline(self, cmd)

    def bind(self, pred: Callable[[], object]) -> Binding:
        """A binding that lives as long as this run (see
        [`Scheduler.bind`][ivy_async.Scheduler.bind]).

        It acts only while this run is RUNNING (not while it is suspended) and is removed when
        the run ends, cancelling what its while-held actions started.

        >>> async def intake_mode(ctx: Context) -> None:
        ...     ctx.bind(gamepad.right_bumper).rise_to_fall(spin_intake)
        ...     await ctx.wait_until(lambda: intake.has_piece)
        """
        self._check("bind")
        return scoped_bind(self._run, pred)


# Far deeper than any real routine nests, well short of Python's recursion limit: a command that
# contains itself (a lazy whose factory returns it) fails with a clear error at this depth. The
# depth is per task (each concurrent child has its own), so a wide parallel does not count.
MAX_NESTING = 64
_nesting: contextvars.ContextVar[int] = contextvars.ContextVar("ivy_async_nesting", default=0)


async def run_inline(ctx: Context, cmd: Command) -> RunState:
    """``ctx.run(cmd)``: run ``cmd`` inline, as a frame of ``ctx``'s run (see the module)."""
    run = ctx._run
    check_command(cmd, f"ctx.run in {run.command.name!r}")
    depth = _nesting.get()
    if depth >= MAX_NESTING:
        raise CompositionError(
            f"ctx.run({cmd.name!r}) in {run.command.name!r}: children nested {MAX_NESTING} deep; "
            f"{cmd.name!r} seems to contain itself (say, a lazy whose factory returns it)"
        )
    missing = cmd.requires - run.requires
    if missing:
        names = requirement_names(missing)
        raise RequirementError(
            f"ctx.run({cmd.name!r}) in {run.command.name!r}: the child requires {names}, "
            f"which {run.command.name!r} does not hold; add it with .requiring(...)"
        )
    kernel = ctx._kernel
    if kernel.is_paused(run) or not run.state.live:
        # Suspended or ended earlier in this slice (by a schedule or cancel it made): no child
        # starts now. Like any checkpoint, this one parks (the child starts at the first tick
        # after the resumption) or delivers the end.
        await ctx.tick()
    activation = cmd._activate(run)
    activation.parent, ctx._frame = ctx._frame, activation
    kernel.push_frame(run, activation)
    condition = EndCondition.INTERRUPTED
    token = _nesting.set(depth + 1)
    try:
        try:
            if activation.body is not None:
                await activation.body(ctx)
            else:
                await drive_program(ctx, activation)
        except kernel.cancelled_exc:
            raise
        except BaseException:  # KeyboardInterrupt too: the child raised it, so it ends ERROR
            condition = EndCondition.ERROR
            raise
        else:
            condition = EndCondition.NATURALLY
    finally:
        _nesting.reset(token)
        ctx._frame = activation.parent
        kernel.pop_frame(run, activation)
        with anyio.CancelScope(shield=True):
            await end_frame(kernel, run, activation, condition, ctx._strand)
    return RunState.FINISHED


async def drive_program(ctx: Context, activation: Activation) -> None:
    """Drive a step program child from a body: a step per tick, or asleep until its deadline."""
    program = activation.program
    assert program is not None
    result: Any = program.start()
    while result is not True:
        if result is False:
            await ctx.tick()
        else:
            await ctx.sleep(max(0.0, float(result) - ctx.time))
        result = program.step()


def context_parts(ctx: Context) -> tuple[Run, Strand, Activation | None]:
    """What a composition running in ``ctx`` builds on: the run, the strand whose body holds
    ``ctx``, and the frame whose code it runs (None for the run's own body)."""
    return ctx._run, ctx._strand, ctx._frame


async def end_frame(
    kernel: Kernel, run: Run, activation: Activation, condition: EndCondition, strand: Strand
) -> None:
    """End the frame ``activation`` of ``run``, awaited in ``strand``'s body."""
    hooks = kernel.hooks
    calls = end_calls(activation, condition, frame=True)
    await hooks.await_all(run, hooks.call(run, calls), strand)
