"""Input checks shared by every public entry point: fail at once, name the value."""

from __future__ import annotations

import asyncio
import enum
import inspect
import math
import os
import sys
import threading
import weakref
from collections.abc import Callable, Hashable, Iterable
from typing import Any, TypeVar

from ._errors import IvyTypeError, IvyValueError, RequirementError
from ._requirements import Requirements

E = TypeVar("E", bound=enum.Enum)

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
# The bundled examples (the demo) are user code: errors and traces should point into them.
_EXAMPLES_DIR = os.path.join(_PACKAGE_DIR, "examples") + os.sep


def requirement_label(requirement: Hashable) -> str:
    """How a requirement is named in events, snapshots, traces, logs and NetworkTables.

    A string is itself; an object with a string ``name`` attribute (a subsystem) is that name, and
    one with a ``getName()`` method that returns a string (a commands2 subsystem) its registered
    name; an object whose class has its own ``__repr__`` is that ``repr``. Anything else, a plain
    subsystem object whose ``repr`` would be a memory address, is its class name, numbered from
    the second object of that class: ``Elevator``, ``Elevator#2``. The number is given when an
    object is first labelled (in practice, when the first command requiring it is made) and
    never changes in that process; each class counts its own objects.

    >>> class Elevator: ...
    >>> left, right = Elevator(), Elevator()
    >>> requirement_label(left), requirement_label(right), requirement_label(left)
    ('Elevator', 'Elevator#2', 'Elevator')
    """
    if isinstance(requirement, str):
        return requirement
    name = getattr(requirement, "name", None)
    if isinstance(name, str):
        return name
    get_name = getattr(requirement, "getName", None)
    if callable(get_name):
        try:
            name = get_name()
        except Exception:  # a label must never fail: fall back to the rules below
            name = None
        if isinstance(name, str):
            return name
    if type(requirement).__repr__ is not object.__repr__:
        return repr(requirement)
    return _numbered_label(requirement)


def requirement_names(requirements: Iterable[Hashable]) -> str:
    """Requirements as error messages name them, sorted: a string quoted, anything else by its
    [label](#requirement_label), as compositions' errors name them.

    >>> class Arm:
    ...     name = "arm"
    >>> requirement_names([Arm(), "claw"])
    "'claw', arm"
    """
    quoted = (repr(r) if isinstance(r, str) else requirement_label(r) for r in requirements)
    return ", ".join(sorted(quoted))


class _Numbering:
    """The class-name labels given so far: per object, and how many per class."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.weak: weakref.WeakKeyDictionary[object, str] = weakref.WeakKeyDictionary()
        self.strong: dict[object, str] = {}  # objects that cannot be weakly referenced
        self.counts: weakref.WeakKeyDictionary[type, int] = weakref.WeakKeyDictionary()


_numbering = _Numbering()


def _numbered_label(requirement: object) -> str:
    book = _numbering
    table: Any = book.weak
    try:
        known: str | None = table.get(requirement)
    except TypeError:
        table = book.strong
        known = table.get(requirement)
    if known is not None:
        return known
    with book.lock:
        known = table.get(requirement)
        if known is None:
            cls = type(requirement)
            count = book.counts[cls] = book.counts.get(cls, 0) + 1
            name = cls.__name__
            known = table[requirement] = name if count == 1 else f"{name}#{count}"
    return known


def check_requirements(reqs: object, where: str) -> Requirements:
    if isinstance(reqs, (str, bytes)) or not isinstance(reqs, Iterable):
        # A lone requirement is the common mistake: `requires=arm` instead of `requires=(arm,)`.
        reqs = (reqs,)
    out: list[Hashable] = []
    for req in reqs:
        try:
            hash(req)
        except TypeError:
            raise RequirementError(
                f"{where}: requirement {req!r} ({type(req).__name__}) is not hashable; "
                "use the subsystem object itself or a string name"
            ) from None
        out.append(req)
        # Number a plain subsystem's label now, in the order commands are made, so that
        # `Elevator` and `Elevator#2` do not depend on which one a trace happens to see first.
        requirement_label(req)
    return Requirements(out)  # walked in the order declared, never in hash order


def check_priority(value: object, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise IvyTypeError(
            f"{where}: priority must be an int, got {value!r} ({type(value).__name__})"
        )
    return value


def check_enum(value: object, kind: type[E], where: str, what: str) -> E:
    if not isinstance(value, kind):
        choices = ", ".join(f"{kind.__name__}.{m.name}" for m in kind)
        raise IvyTypeError(f"{where}: {what} must be one of {choices}, got {value!r}")
    return value


def check_callable(value: object, where: str, what: str) -> Callable[..., Any]:
    if not callable(value):
        raise IvyTypeError(f"{where}: {what} must be callable, got {value!r}")
    return value


def check_optional_hook(value: object, where: str, what: str) -> Callable[..., Any] | None:
    if value is None:
        return None
    return check_callable(value, where, what)


def check_sync_callable(value: object, where: str, what: str) -> Callable[..., Any]:
    fn = check_callable(value, where, what)
    if inspect.iscoroutinefunction(fn):
        raise IvyTypeError(
            f"{where}: {what} {fn!r} is an async function; start/execute/done run inside the tick "
            "and must be plain functions (write an async command body instead)"
        )
    return fn


def check_async_body(value: object, where: str) -> Callable[..., Any]:
    fn = check_callable(value, where, "body")
    target = getattr(fn, "__func__", fn)
    if not (inspect.iscoroutinefunction(target) or inspect.iscoroutinefunction(fn)):
        raise IvyTypeError(_not_async(fn, where))
    try:
        signature = inspect.signature(fn)
    except (TypeError, ValueError):  # pragma: no cover - a callable without a signature
        return fn
    try:
        signature.bind(None)
    except TypeError:
        name = callable_name(fn, "body")
        params = ", ".join(signature.parameters)
        raise IvyTypeError(
            f"{where}: async def {name}({params}) must take the context as its one argument: "
            f"write `async def {name}(ctx: Context)` and use `await ctx.tick()` in it"
        ) from None
    return fn


def _not_async(fn: Callable[..., Any], where: str) -> str:
    """The message for a plain function given as a body: make it a body, or, for an action that
    takes nothing, run it once as a command with ``instant``."""
    try:
        inspect.signature(fn).bind()
        bare = True
    except (TypeError, ValueError):
        bare = False
    run_once = "(commands2's `runOnce`)"
    name = callable_name(fn, "")
    if not name:  # a lambda, which cannot be async
        if bare:
            return (
                f"{where}: the body is a lambda, which is not an async function (a body is an "
                f"`async def` that takes the context); to run a lambda once as a command, use "
                f"`instant(lambda: ...)` {run_once}"
            )
        return (
            f"{where}: the body is a lambda, which is not an async function (a lambda cannot be "
            f"one); write `async def body(ctx: Context)` and use `await ctx.tick()` in it"
        )
    make_it_a_body = f"`async def {name}(ctx: Context)` and use `await ctx.tick()` in it"
    if bare:
        return (
            f"{where}: body {name}() is not an async function; to run it once as a command, use "
            f"`instant({name})` {run_once}, or make it a body: {make_it_a_body}"
        )
    return f"{where}: body {name}() is not an async function; write {make_it_a_body}"


def check_seconds(value: object, where: str, what: str = "seconds") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise IvyTypeError(f"{where}: {what} must be a number, got {value!r}")
    seconds = float(value)
    if math.isnan(seconds) or seconds < 0:
        raise IvyValueError(f"{where}: {what} must be >= 0, got {value!r}")
    return seconds


def callable_name(fn: object, default: str) -> str:
    name = getattr(fn, "__name__", None)
    if not isinstance(name, str) or name == "<lambda>":
        return default
    return name


# -- where the user's code called us ---------------------------------------------------------------
# The sync bridge runs its event loop inside the caller's own call, so the user's line is further
# up the same stack, past the loop's frames; commands2 (registered by ivy_async.robotpy) calls a
# wrapper from its own scheduler. Frames of these pass-through libraries are walked through.
_PASS_THROUGH: tuple[str, ...] = (os.path.dirname(os.path.abspath(asyncio.__file__)) + os.sep,)
_site = threading.local()


def pass_through_frames_of(directory: str) -> None:
    """Walk through frames of files under ``directory`` when looking for the user's line."""
    global _PASS_THROUGH
    directory = os.path.abspath(directory) + os.sep
    if directory not in _PASS_THROUGH:
        _PASS_THROUGH = (*_PASS_THROUGH, directory)


def on_behalf_of(where: str | None) -> str | None:
    """Name ``where`` as the user's line of what this thread schedules until the next call (with
    the value this one returned, to restore it). Used only where the stack holds no user code
    before a pass-through library: a binding's action in a sync tick, commands2 starting a
    wrapper."""
    previous: str | None = getattr(_site, "where", None)
    _site.where = where
    return previous


def user_location() -> str:
    """``file:line`` of the first caller frame outside this package (for error messages).

    User code found before any pass-through frame (asyncio's, commands2's) is the answer. Past one,
    the place named by `on_behalf_of` wins if there is one; else the walk goes on to the
    user's call around the pass-through code (the line that called ``SyncScheduler.schedule``).
    """
    frame = sys._getframe(1)
    crossed: str | None = None
    while frame is not None:
        filename = frame.f_code.co_filename
        if filename.startswith(_PACKAGE_DIR) and not filename.startswith(_EXAMPLES_DIR):
            frame = frame.f_back  # type: ignore[assignment]
            continue
        if not filename.startswith(_PASS_THROUGH):
            break
        if crossed is None:
            pinned: str | None = getattr(_site, "where", None)
            if pinned is not None:
                return pinned
            crossed = f"{filename}:{frame.f_lineno}"
        frame = frame.f_back  # type: ignore[assignment]
    if frame is None:  # no user code on the stack at all (a callback from C++)
        return crossed or "<unknown>"
    return f"{frame.f_code.co_filename}:{frame.f_lineno}"
