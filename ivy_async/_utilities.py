"""Utilities: ``instant``, ``infinite``, ``wait``, ``wait_ms``, ``wait_until``, ``on_interrupt``,
``conditional``, ``branch``, ``match``, ``lazy``, ``proxy`` and ``NOOP``.

The synchronous utilities are step programs: they run inline in the tick with no task of their
own, and the waiting ones cost nothing per tick (``wait`` hands the scheduler a deadline,
``on_interrupt`` an infinite one). Only ``wait_until`` is looked at every tick, because its
predicate must be. ``conditional``, ``branch`` and ``match`` decide in their start segment and
then run the chosen command inline (a step program too when every option is one). ``lazy`` and
``proxy`` are coroutine bodies: what they run is only known once they start.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Hashable, Iterable, Mapping
from typing import TYPE_CHECKING, Any

from ._command import Command, PlainProgram, Step, StepProgram, check_command
from ._compose import race, sequence_of
from ._context import context_parts
from ._enums import EndCondition
from ._errors import IvyTypeError, RequirementError
from ._kernel import kernel_of_run, scheduler_of
from ._validate import (
    callable_name,
    check_priority,
    check_requirements,
    check_seconds,
    requirement_names,
)

if TYPE_CHECKING:
    from ._context import Context
    from ._run import Run

__all__ = [
    "NOOP",
    "branch",
    "conditional",
    "infinite",
    "instant",
    "lazy",
    "match",
    "on_interrupt",
    "proxy",
    "wait",
    "wait_ms",
    "wait_until",
]


def _plain(fn: object, where: str, what: str) -> Callable[..., Any]:
    """``fn`` must be a plain (not async) callable: it runs inside the tick."""
    if not callable(fn):
        raise IvyTypeError(f"{where}: {what} must be callable, got {fn!r}")
    if inspect.iscoroutinefunction(fn):
        raise IvyTypeError(
            f"{where}: {what} {fn!r} is an async function; it runs inside the tick and must be "
            "a plain function (write a coroutine command for async work)"
        )
    return fn


def _named(kind: str, fn: object) -> str:
    label = callable_name(fn, "")
    return f"{kind}({label})" if label else kind


class _Program(PlainProgram):
    """The parts of a step program the simple utilities do not need."""

    __slots__ = ()

    def step(self) -> Step:
        return True


class _Calling(_Program):
    """The program of a utility around one plain callable."""

    __slots__ = ("_fn",)

    def __init__(self, fn: Callable[[], object]) -> None:
        self._fn = fn


class _Instant(_Calling):
    __slots__ = ()

    def start(self) -> Step:
        self._fn()
        return True


class _Infinite(_Calling):
    __slots__ = ()

    def start(self) -> Step:
        return False

    def step(self) -> Step:
        self._fn()
        return False


class _Wait(_Program):
    __slots__ = ("_deadline", "_sched", "_seconds")

    def __init__(self, run: Run, seconds: float) -> None:
        self._sched = scheduler_of(run)
        self._seconds = seconds
        self._deadline = math.inf

    def start(self) -> Step:
        self._deadline = self._sched.time + self._seconds
        return self._deadline

    def step(self) -> Step:
        return True if self._sched.time >= self._deadline else self._deadline


class _WaitUntil(_Calling):
    __slots__ = ()

    def start(self) -> Step:
        return bool(self._fn())

    def step(self) -> Step:
        return bool(self._fn())


class _OnInterrupt(_Calling):
    __slots__ = ()

    def start(self) -> Step:
        return math.inf  # forever, at no cost per tick

    def step(self) -> Step:
        return math.inf

    def stop(self, condition: EndCondition) -> None:
        if condition is EndCondition.INTERRUPTED or condition is EndCondition.ERROR:
            self._fn()


def instant(fn: Callable[[], object]) -> Command:
    """Call ``fn()`` in the start segment and finish there (no tick).

    >>> open_claw = instant(claw.open).requiring(claw)               # doctest: +SKIP
    """
    fn = _plain(fn, "instant()", "fn")
    return Command._from_program(lambda run: _Instant(fn), name=_named("instant", fn))


def infinite(fn: Callable[[], object]) -> Command:
    """Call ``fn()`` at every tick (not in the start segment), forever, until ended."""
    fn = _plain(fn, "infinite()", "fn")
    return Command._from_program(lambda run: _Infinite(fn), name=_named("infinite", fn))


def wait(seconds: float) -> Command:
    """Finish at the first tick at which ``seconds`` of scheduler time have passed since the
    start. Costs nothing per tick while it waits."""
    delay = check_seconds(seconds, "wait()")
    return Command._from_program(lambda run: _Wait(run, delay), name=f"wait({seconds!r})")


def wait_ms(ms: float) -> Command:
    """[`wait`][ivy_async.wait], in milliseconds: ``wait_ms(250)``."""
    delay = check_seconds(ms, "wait_ms()", "ms") / 1000.0
    return Command._from_program(lambda run: _Wait(run, delay), name=f"wait_ms({ms!r})")


def wait_until(pred: Callable[[], object]) -> Command:
    """Finish once ``pred()`` is true: checked in the start segment, then at every tick."""
    pred = _plain(pred, "wait_until()", "pred")
    return Command._from_program(lambda run: _WaitUntil(pred), name=_named("wait_until", pred))


def on_interrupt(fn: Callable[[], object]) -> Command:
    """Run forever, doing nothing; call ``fn()`` when ended INTERRUPTED (or by an ERROR).

    Never on a natural end or a suspension. In a ``race`` or ``parallel`` it is a cleanup that
    fires only when the group is cut short.
    """
    fn = _plain(fn, "on_interrupt()", "fn")
    return Command._from_program(lambda run: _OnInterrupt(fn), name=_named("on_interrupt", fn))


class _Noop(_Program):
    __slots__ = ()

    def start(self) -> Step:
        return True


def _noop_program(run: Run) -> StepProgram:
    return _Noop()


NOOP: Command = Command._from_program(_noop_program, name="NOOP")
"""A command that finishes at once, in its start segment."""


def conditional(pred: Callable[[], object], on_true: Command, on_false: Command) -> Command:
    """Run ``on_true`` if ``pred()`` is true in the start segment, else ``on_false``.

    Requirements are the union of both options (they are claimed whichever runs).
    """
    pred = _plain(pred, "conditional()", "pred")
    on_true = check_command(on_true, "conditional(): on_true")
    on_false = check_command(on_false, "conditional(): on_false")
    name = f"conditional({callable_name(pred, 'pred')}, {on_true.name}, {on_false.name})"
    return sequence_of(name, (on_true, on_false), lambda: (on_true,) if pred() else (on_false,))


def branch(cases: Iterable[tuple[Callable[[], object], Command]]) -> Command:
    """Run the command of the first case whose predicate is true in the start segment.

    ``cases`` is a list of ``(pred, command)`` pairs; if no predicate is true it finishes at once.
    Requirements are the union of every case's.
    """
    if isinstance(cases, (str, bytes)) or not isinstance(cases, Iterable):
        raise IvyTypeError(
            f"branch(): cases must be a list of (pred, command) pairs, got {cases!r}"
        )
    pairs: list[tuple[Callable[[], object], Command]] = []
    for i, case in enumerate(cases):
        if not (isinstance(case, tuple) and len(case) == 2):
            raise IvyTypeError(
                f"branch(): case {i + 1} must be a (pred, command) pair, got {case!r}"
            )
        pred = _plain(case[0], f"branch(): case {i + 1}", "pred")
        pairs.append((pred, check_command(case[1], f"branch(): case {i + 1}")))
    options = tuple(cmd for _, cmd in pairs)

    def choose() -> tuple[Command, ...]:
        for pred, cmd in pairs:
            if pred():
                return (cmd,)
        return ()

    return sequence_of(f"branch({', '.join(c.name for c in options)})", options, choose)


def match(supplier: Callable[[], Hashable], cases: Mapping[Hashable, Command]) -> Command:
    """Run ``cases[supplier()]``, the key read in the start segment; no such key: finish at once.

    >>> score = match(lambda: vision.target, {"low": low_goal, "high": high_goal})  # doctest: +SKIP
    """
    supplier = _plain(supplier, "match()", "supplier")
    if not isinstance(cases, Mapping):
        raise IvyTypeError(f"match(): cases must be a mapping of value -> command, got {cases!r}")
    table = {key: check_command(cmd, f"match(): case {key!r}") for key, cmd in cases.items()}
    options = tuple(table.values())

    def choose() -> tuple[Command, ...]:
        chosen = table.get(supplier())
        return () if chosen is None else (chosen,)

    label = callable_name(supplier, "supplier")
    return sequence_of(f"match({', '.join([label, *(c.name for c in options)])})", options, choose)


def lazy(
    factory: Callable[[], Command],
    *,
    requires: Iterable[Hashable] | Hashable = (),
    priority: int = 0,
) -> Command:
    """A command built by ``factory()`` when it starts (say, a path from the robot's pose then).

    Its declared ``requires`` and ``priority`` are claimed up front, at schedule time; the built
    command must need no requirement beyond them (a [`RequirementError`][ivy_async.RequirementError]
    fails the run).
    """
    factory = _plain(factory, "lazy()", "factory")
    name = _named("lazy", factory)
    declared = check_requirements(requires, name)
    top = check_priority(priority, name)

    async def body(ctx: Context) -> None:
        built = check_command(factory(), f"{name}: the factory's result")
        missing = built.requires - declared
        if missing:
            labels = requirement_names(missing)
            raise RequirementError(
                f"{name}: the command it built, {built.name!r}, requires {labels}, which was not "
                "declared; pass it in lazy(..., requires=...)"
            )
        await ctx.run(built)

    return Command._from_body(body, name=name, requires=declared, priority=top)


async def _wait_counted(ctx: Context, inner: Run) -> None:
    """Wait until ``inner`` is over (its end hook returned); the wake-up is a counted slice.

    The run's end owes this body's slice before it wakes it, so the tick in which the inner run
    ends waits for the proxy to finish too.
    """
    kernel = kernel_of_run(inner)
    if kernel.is_finalized(inner):
        return
    strand = context_parts(ctx)[1]
    ledger = kernel.ledger

    def count() -> None:
        if strand.resume_event is None:
            ledger.owe_slice(strand)

    forget = kernel.on_done(inner, count)
    try:
        await inner.wait()
    finally:
        forget()


def proxy(cmd: Command) -> Command:
    """A command with no requirements that schedules ``cmd`` and finishes when that run is over.

    It finishes at once if ``cmd`` is rejected. If the proxy is interrupted it cancels the run,
    but only a run it started itself: a run of ``cmd`` already live when the proxy scheduled it
    is left alone. Use it to start, from a composition, a command that needs requirements the
    composition must not hold.
    """
    cmd = check_command(cmd, "proxy()")

    async def body(ctx: Context) -> None:
        sched = ctx.scheduler
        owned = not sched.is_scheduled(cmd)
        inner = sched.schedule(cmd)
        if inner.done:
            return
        try:
            await _wait_counted(ctx, inner)
        except BaseException:
            if owned and not inner.done:
                sched.cancel(inner)
            raise

    return Command._from_body(body, name=f"proxy({cmd.name})")


def until(cmd: Command, pred: Callable[[], object]) -> Command:
    """``race(cmd, wait_until(pred))``."""
    return race(cmd, wait_until(pred))


def unless(cmd: Command, pred: Callable[[], object]) -> Command:
    """``conditional(pred, NOOP, cmd)``: skip ``cmd`` if ``pred()`` is true when it starts."""
    return conditional(pred, NOOP, check_command(cmd, "unless()"))


def with_timeout(cmd: Command, seconds: float) -> Command:
    """``race(cmd, wait(seconds))``: end ``cmd`` INTERRUPTED after ``seconds``."""
    check_seconds(seconds, f"{cmd.name}.with_timeout()")
    return race(cmd, wait(seconds))
