"""Compositions: ``sequential``, ``parallel``, ``race``, ``deadline``, ``repeat`` and ``loop``.

How a composition runs
----------------------
A composition is an ordinary command whose children run *inline*, under its ownership: they are
not runs of their own and are never arbitrated against each other. While a child is active it is
a *frame* of the run (``run._frames``), so suspending the composition suspends exactly the
children active at that instant (each gets ``end(SUSPENDED)``, later ``on_resume``), and the
composition gives every child that started exactly one terminal end.

Each composition has two implementations, chosen at construction:

- when every child is a step program whose hooks are plain functions (built commands, the
  synchronous utilities, other such compositions), the composition is itself a step program: no
  task, stepped inline in the tick; a waiting child's deadline becomes the composition's own, so
  a ``sequential(wait(2), ...)`` costs nothing per tick while it waits;
  (`ivy_async._steps`);
- otherwise it is a coroutine body: ``sequential``, ``repeat`` and ``loop`` run their children one
  after another in the composition's own strand (as ``ctx.run`` does); ``parallel``, ``race`` and
  ``deadline`` run each child in a strand of its own (`ivy_async._concurrent`).

Both follow the same rules: a hand-off costs no tick; children start in argument
order; no child starts while the composition is suspended (it starts at the first tick after the
resumption); in one tick every due child runs before the outcome is decided; a failing child
ends its siblings INTERRUPTED and the composition fails with that child's own exception.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Hashable, Iterable
from typing import TYPE_CHECKING

from ._command import Body, Command, StepProgram, check_command
from ._concurrent import run_group
from ._context import run_inline
from ._enums import GroupKind
from ._errors import CompositionError, IvyTypeError, IvyValueError
from ._events import requirement_label
from ._kernel import kernel_of_run
from ._requirements import Requirements, union_of
from ._steps import Choose, GroupProgram, SequenceProgram, is_step
from ._validate import callable_name

if TYPE_CHECKING:
    from ._context import Context
    from ._run import Run

__all__ = [
    "deadline",
    "loop",
    "parallel",
    "race",
    "repeat",
    "sequence_of",
    "sequential",
]


# -- building compositions ---------------------------------------------------------------------


def _children(kind: str, commands: tuple[object, ...]) -> tuple[Command, ...]:
    return tuple(check_command(c, f"{kind}(): argument {i + 1}") for i, c in enumerate(commands))


def _union(options: Iterable[Command]) -> Requirements:
    return union_of(c.requires for c in options)  # in the children's order, not hash order


def _top(options: Iterable[Command]) -> int:
    return max((c.priority for c in options), default=0)


def _label(requirement: Hashable) -> str:
    return repr(requirement) if isinstance(requirement, str) else requirement_label(requirement)


def _check_disjoint(kind: str, children: tuple[Command, ...]) -> None:
    for i, first in enumerate(children):
        for second in children[i + 1 :]:
            shared = first.requires & second.requires
            if shared:
                labels = ", ".join(sorted(_label(r) for r in shared))
                raise CompositionError(
                    f"{kind}({first.name}, {second.name}): both require {labels}; the children "
                    f"of a {kind} run at the same time, so a requirement can belong to one of "
                    "them only (run them in a sequential, or split the subsystem)"
                )


def _operand(cmd: Command) -> str:
    """A child's name inside ``&``/``|``: a sequence is parenthesised so it reads unambiguously."""
    name = cmd.name
    return f"({name})" if " -> " in name and not name.startswith("(") else name


def sequence_of(
    name: str, options: tuple[Command, ...], choose: Choose, *, loop: bool = False
) -> Command:
    """A command running the children ``choose()`` picks at its start, one after another.

    ``options`` are every child it might run (requirements are their union, priority their
    maximum). The base of ``sequential``, ``repeat``, ``loop``, ``conditional``, ``branch`` and
    ``match``.
    """

    def program(run: Run) -> StepProgram:
        return SequenceProgram(run, choose, loop)

    async def body(ctx: Context) -> None:
        run = ctx.run_handle
        kernel = kernel_of_run(run)
        for child in choose():
            if kernel.is_paused(run):
                await ctx.tick()  # no child starts while suspended: the first tick after
            await run_inline(ctx, child)
            if loop:
                await ctx.tick()

    return _composed(name, options, program, body)


def _group(kind: GroupKind, children: tuple[Command, ...], name: str) -> Command:
    def program(run: Run) -> StepProgram:
        return GroupProgram(run, kind, children)

    async def body(ctx: Context) -> None:
        await run_group(ctx, kind, children)

    return _composed(name, children, program, body)


def _composed(
    name: str,
    children: tuple[Command, ...],
    program: Callable[[Run], StepProgram],
    body: Body,
) -> Command:
    """A step program when every child is one (it runs inside the tick), else a coroutine body;
    requirements are the children's union, priority their maximum."""
    requires, priority = _union(children), _top(children)
    if all(is_step(child) for child in children):
        return Command._from_program(program, name=name, requires=requires, priority=priority)
    return Command._from_body(body, name=name, requires=requires, priority=priority)


def sequential(*commands: Command) -> Command:
    """Run ``commands`` one after another; the next starts in the tick the previous one ends.

    Named ``a -> b -> c``. Requirements are the union of the children's, priority their maximum.

    >>> auto = sequential(drive_to_shelf, raise_arm, open_claw)      # doctest: +SKIP
    """
    children = _children("sequential", commands)
    name = " -> ".join(child.name for child in children) or "sequential()"
    return sequence_of(name, children, lambda: children)


def parallel(*commands: Command) -> Command:
    """Run ``commands`` at the same time; finish when all of them have finished.

    Named ``(a & b)``. Children may not share a requirement
    ([`CompositionError`][ivy_async.CompositionError]).
    """
    children = _children("parallel", commands)
    _check_disjoint("parallel", children)
    name = f"({' & '.join(_operand(c) for c in children)})" if children else "parallel()"
    return _group(GroupKind.PARALLEL, children, name)


def race(*commands: Command) -> Command:
    """Run ``commands`` at the same time; finish when the first one finishes, ending the rest.

    Named ``(a | b)``. Children may not share a requirement
    ([`CompositionError`][ivy_async.CompositionError]).
    """
    children = _children("race", commands)
    _check_disjoint("race", children)
    name = f"({' | '.join(_operand(c) for c in children)})" if children else "race()"
    return _group(GroupKind.RACE, children, name)


def deadline(dl: Command, *others: Command) -> Command:
    """Run ``dl`` and ``others`` at the same time; finish when ``dl`` finishes, ending the rest.

    Named ``deadline(dl, others...)``. Children may not share a requirement.

    >>> score = deadline(follow(path_to_basket), spin_up_shooter)     # doctest: +SKIP
    """
    children = _children("deadline", (dl, *others))
    _check_disjoint("deadline", children)
    return _group(GroupKind.DEADLINE, children, f"deadline({', '.join(c.name for c in children)})")


def _check_count(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise IvyTypeError(f"{where}: the count must be an int, got {value!r}")
    if value < 0:
        raise IvyValueError(f"{where}: the count must be >= 0, got {value!r}")
    return value


def repeat(cmd: Command, times: int | Callable[[], int]) -> Command:
    """Run ``cmd`` ``times`` times in sequence (each a fresh run of it, no tick in between).

    ``times`` may be a function, called in the start segment (say, the number of game pieces
    still to shoot).
    """
    cmd = check_command(cmd, "repeat(): the command")
    if isinstance(times, bool) or not (isinstance(times, int) or callable(times)):
        raise IvyTypeError(
            f"repeat({cmd.name}, ...): times must be an int or a function returning one, "
            f"got {times!r}"
        )
    if isinstance(times, int):
        count = _check_count(times, f"repeat({cmd.name}, {times!r})")
        return sequence_of(f"repeat({cmd.name}, {count})", (cmd,), lambda: (cmd,) * count)
    counter = times
    name = f"repeat({cmd.name}, {callable_name(counter, 'count')})"

    def choose() -> Iterable[Command]:
        value = counter()
        return itertools.repeat(cmd, _check_count(value, f"{name}: its count function"))

    return sequence_of(name, (cmd,), choose)


def loop(cmd: Command) -> Command:
    """Run ``cmd`` forever, restarting it at the next tick each time it finishes.

    A loop of an instant runs it once per tick instead of spinning.
    """
    cmd = check_command(cmd, "loop(): the command")
    return sequence_of(f"loop({cmd.name})", (cmd,), lambda: itertools.repeat(cmd), loop=True)
