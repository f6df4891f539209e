"""The error hierarchy.

Every error ivy_async raises for misuse derives from :class:`IvyError` *and* from the stdlib error
it means, so ``except ValueError`` keeps working. Messages name the command, the requirement and
the value at fault, built once at construction.
"""

from __future__ import annotations

__all__ = [
    "CommandTypeError",
    "CompositionError",
    "HookTimeoutError",
    "IvyError",
    "IvyTypeError",
    "IvyValueError",
    "RequirementError",
    "SchedulerNotRunningError",
]


class IvyError(Exception):
    """Root of every error ivy_async raises on purpose."""


class IvyTypeError(IvyError, TypeError):
    """A value of the wrong type was passed (a non-command, a non-callable, a bool priority...)."""


class CommandTypeError(IvyTypeError):
    """Something that is not a :class:`~ivy_async.Command` was given where a command is needed."""

    def __init__(self, value: object, where: str, call_hint: str = "") -> None:
        self.value = value
        self.where = where
        self.call_hint = call_hint
        """``robot.arm_to()`` when ``value`` looks like a function that makes a command."""
        guess = f"did you mean `{call_hint}`? Otherwise " if call_hint else ""
        super().__init__(
            f"{where}: expected a Command, got {value!r} ({type(value).__name__}); {guess}"
            "wrap an async function with @command or build one with Command.build()"
        )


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
