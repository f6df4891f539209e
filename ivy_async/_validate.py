"""Input checks shared by every public entry point: fail at once, name the value."""

from __future__ import annotations

import enum
import inspect
import linecache
import math
import os
import re
import sys
from collections.abc import Callable, Hashable, Iterable
from typing import Any, TypeVar

from ._errors import CommandTypeError, IvyTypeError, IvyValueError, RequirementError
from ._events import requirement_label

E = TypeVar("E", bound=enum.Enum)

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__))
# The bundled examples (the demo) are user code: errors and traces should point into them.
_EXAMPLES_DIR = os.path.join(_PACKAGE_DIR, "examples") + os.sep


def check_command(value: object, where: str) -> Any:
    from ._command import Command

    if not isinstance(value, Command):
        raise CommandTypeError(value, where, _call_hint(value))
    return value


def _call_hint(value: object) -> str:
    """``robot.arm_to()`` for ``robot.arm_to``, a plain callable (a factory of commands, or a
    Command subclass) given where its result was meant; "" for anything else.

    The expression is taken from the user's line when it is there (``robot.arm_to``), else from
    the callable's own name.
    """
    from ._command import Command

    if isinstance(value, type):
        if not issubclass(value, Command):
            return ""
    elif not inspect.isroutine(value) or inspect.iscoroutinefunction(value):
        return ""
    name = getattr(value, "__name__", None)
    if not isinstance(name, str) or not name.isidentifier():
        return ""
    filename, _, lineno = user_location().rpartition(":")
    line = linecache.getline(filename, int(lineno)) if lineno.isdigit() else ""
    spelled = re.search(rf"((?:[A-Za-z_]\w*\s*\.\s*)*{re.escape(name)})\b(?!\s*\()", line)
    expression = re.sub(r"\s+", "", spelled.group(1)) if spelled else name
    return f"{expression}()"


def check_requirements(reqs: object, where: str) -> frozenset[Hashable]:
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
    return frozenset(out)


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
        raise IvyTypeError(
            f"{where}: body {fn!r} is not an async function; write `async def body(ctx): ...`"
        )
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


def user_location() -> str:
    """``file:line`` of the first caller frame outside this package (for error messages)."""
    frame = sys._getframe(1)
    while frame is not None:
        filename = frame.f_code.co_filename
        if not filename.startswith(_PACKAGE_DIR) or filename.startswith(_EXAMPLES_DIR):
            break
        frame = frame.f_back  # type: ignore[assignment]
    if frame is None:  # pragma: no cover - only when called from ivy_async itself at top level
        return "<unknown>"
    return f"{frame.f_code.co_filename}:{frame.f_lineno}"
