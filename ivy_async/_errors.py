"""The error hierarchy.

Every error ivy_async raises for misuse derives from [`IvyError`][ivy_async.IvyError] *and* from the
stdlib error it means, so ``except ValueError`` keeps working. Messages name the command, the
requirement and the value at fault, built once at construction.
"""

from __future__ import annotations

import inspect
import threading

__all__ = [
    "ClockError",
    "CommandTypeError",
    "CompositionError",
    "HookTimeoutError",
    "IvyError",
    "IvyTypeError",
    "IvyValueError",
    "RequirementError",
    "SchedulerNotRunningError",
    "StallError",
]


class IvyError(Exception):
    """Root of every error ivy_async raises on purpose."""


class IvyTypeError(IvyError, TypeError):
    """A value of the wrong type was passed (a non-command, a non-callable, a bool priority...)."""


class CommandTypeError(IvyTypeError):
    """Something that is not a [`Command`][ivy_async.Command] was given where a command is
    needed."""

    def __init__(self, value: object, where: str, call_hint: str = "") -> None:
        self.value = value
        self.where = where
        self.call_hint = call_hint
        """``robot.arm_to()`` when ``value`` looks like a function that makes a command."""
        super().__init__(
            f"{where}: expected a Command, got {value!r} ({type(value).__name__}); "
            + _advice(value, call_hint)
        )


_MAKE_ONE = "wrap an async function with @command or build one with Command.build()"
_RUN_ONCE = "(commands2's `runOnce`)"


def _advice(value: object, call_hint: str) -> str:
    """What to write instead of ``value`` where a command is needed, for the usual mistakes.

    A number: a pause is ``wait(2.0)``, a time limit ``.with_timeout(2.0)``. A plain function
    that makes a command (its return annotation says ``Command``): call it. One that is an action
    (annotated ``-> None``, or a lambda): ``instant(fn)`` runs it once as a command. Unannotated:
    both. Anything else: how a command is made.
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (
            f"a number is not a command: to wait {value!r} s, use `wait({value!r})`; to end a "
            f"command after {value!r} s, `cmd.with_timeout({value!r})`"
        )
    plain = inspect.isroutine(value) and not inspect.iscoroutinefunction(value)
    if not plain or isinstance(value, type):
        return f"did you mean `{call_hint}`? Otherwise {_MAKE_ONE}" if call_hint else _MAKE_ONE
    name = getattr(value, "__name__", "")
    makes, bare = _makes_a_command(value), _takes_no_arguments(value)
    if name == "<lambda>":
        if bare:
            return f"to run a lambda as a command, wrap it: `instant(lambda: ...)` {_RUN_ONCE}"
        return _MAKE_ONE
    if makes or not bare or not call_hint:
        return f"did you mean `{call_hint}`? Otherwise {_MAKE_ONE}" if call_hint else _MAKE_ONE
    once = f"instant({call_hint.removesuffix('()')})"
    if makes is False:
        return f"to run a plain function as a command, wrap it: `{once}` {_RUN_ONCE}"
    return (
        f"if `{name}` makes a command, call it: `{call_hint}`; if it is an action, wrap it: "
        f"`{once}` {_RUN_ONCE}"
    )


def _makes_a_command(fn: object) -> bool | None:
    """From ``fn``'s return annotation: True for a command, False for anything else, None when
    it has none (or no signature)."""
    try:
        returns = inspect.signature(fn).return_annotation  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    if returns is inspect.Signature.empty:
        return None
    text = returns if isinstance(returns, str) else getattr(returns, "__name__", repr(returns))
    return "Command" in text


def _takes_no_arguments(fn: object) -> bool:
    try:
        inspect.signature(fn).bind()  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False
    return True


class IvyValueError(IvyError, ValueError):
    """A value of the right type but out of range (a negative wait, a bad period...)."""


class CompositionError(IvyValueError):
    """A composition was put together in a way that cannot work (children sharing a requirement)."""


class RequirementError(IvyValueError):
    """A requirement problem: unhashable, or a child needing one its parent does not hold."""


class SchedulerNotRunningError(IvyError, RuntimeError):
    """The scheduler was used outside ``async with Scheduler()`` (before start or after stop)."""


class HookTimeoutError(IvyError, TimeoutError):
    """An async hook did not return within the scheduler's hook bound and was abandoned."""

    def __init__(self, hook: str, command: str, bound: float) -> None:
        self.hook = hook
        self.command = command
        self.bound = bound
        super().__init__(
            f"{hook} of {command!r} did not return within {bound:g} s and was abandoned; "
            "its requirements were released anyway"
        )


class StallError(IvyError, TimeoutError):
    """Raised inside a command's code that held the event loop past the stall threshold.

    Only with ``Scheduler(stall_action="fail")``: the stall watchdog raises it in the loop thread,
    in the line the command was executing, so the command ends with ``end(ERROR)`` (FAILED, with
    this as ``run.exception``) while every other command carries on. A hook that stalls is cut
    short the same way and reported; its run ends or suspends as already decided.

    >>> run.exception                                   # doctest: +SKIP
    StallError("'spin up' (body) held the event loop for 104 ms at shooter.py:41 in spin_up() ...")

    ``command``, ``what`` (body, start, step or the hook), ``where`` (``file:line``),
    ``function``, ``via`` (the body or hook that called it, if another function) and ``held``
    (seconds, when the watchdog raised) say which stall it was.
    """

    def __init__(
        self,
        command: str | None = None,
        what: str = "",
        where: str = "",
        function: str = "",
        via: str = "",
        held: float = 0.0,
    ) -> None:
        if command is None:
            # CPython raises an asynchronous exception by calling its class with no arguments,
            # in the thread it lands in: the watchdog left the details there for it to take.
            command, what, where, function, via, held = _claim_stall_details()
        self.command = command
        self.what = what
        self.where = where
        self.function = function
        self.via = via
        self.held = held
        called = f" (from {via})" if via else ""
        super().__init__(
            f"{command!r} ({what}) held the event loop for {held * 1e3:.0f} ms at {where} "
            f"in {function}(){called}; the stall watchdog raised this there (stall_action='fail')"
        )


# The details of the StallError the watchdog is about to raise, by the thread it lands in.
_stall_details: dict[int, tuple[str, str, str, str, str, float]] = {}


def leave_stall_details(thread: int, details: tuple[str, str, str, str, str, float]) -> None:
    """The watchdog: ``thread`` is about to get a StallError; these are what it says."""
    _stall_details[thread] = details


def withdraw_stall_details(thread: int) -> None:
    """The watchdog: it will not raise in ``thread`` after all."""
    _stall_details.pop(thread, None)


def _claim_stall_details() -> tuple[str, str, str, str, str, float]:
    return _stall_details.pop(threading.get_ident(), ("a command", "?", "?", "?", "", 0.0))


class ClockError(IvyError, RuntimeError):
    """The scheduler's clock failed: its ``now()`` raised, or read a time that is not finite
    (NaN, an infinity), or its ``sleep_until()`` raised. A fault of the clock, not of a command.

    ``clock`` is the clock; ``__cause__`` is what it raised, if it raised. A manual ``tick()``
    that cannot read the clock raises this and does not happen (the next one reads it again); a
    periodic scheduler whose loop cannot read it stops, ending every run with its hooks, and its
    ``async with`` block raises this.

    >>> try:                                    # doctest: +SKIP
    ...     await sched.tick()
    ... except ClockError as error:
    ...     print(error)   # Scheduler.tick: the clock FlakyClock() raised OSError: ... (no tick)
    """

    def __init__(self, message: str, clock: object) -> None:
        super().__init__(message)
        self.clock = clock
