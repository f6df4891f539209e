"""ivy_async: command-based control flow for robots, on anyio (asyncio and trio).

Commands are ``async def`` bodies (or Ivy-style built commands) with requirements and a priority;
the scheduler arbitrates who runs, who waits in line, who is suspended and resumed, and who ends.
"""

from __future__ import annotations

from ._bindings import Binding as Binding
from ._clock import Clock as Clock
from ._clock import MonotonicClock as MonotonicClock
from ._command import Command as Command
from ._command import StepProgram as StepProgram
from ._command import command as command
from ._compose import deadline as deadline
from ._compose import loop as loop
from ._compose import parallel as parallel
from ._compose import race as race
from ._compose import repeat as repeat
from ._compose import sequential as sequential
from ._context import Context as Context
from ._enums import BlockedBehavior as BlockedBehavior
from ._enums import ConflictBehavior as ConflictBehavior
from ._enums import EndCondition as EndCondition
from ._enums import InterruptedBehavior as InterruptedBehavior
from ._enums import RunState as RunState
from ._errors import ClockError as ClockError
from ._errors import CommandTypeError as CommandTypeError
from ._errors import CompositionError as CompositionError
from ._errors import HookTimeoutError as HookTimeoutError
from ._errors import IvyError as IvyError
from ._errors import IvyTypeError as IvyTypeError
from ._errors import IvyValueError as IvyValueError
from ._errors import RequirementError as RequirementError
from ._errors import SchedulerNotRunningError as SchedulerNotRunningError
from ._errors import StallError as StallError
from ._kernel import Run as Run
from ._scheduler import Scheduler as Scheduler
from ._scheduler import current_scheduler as current_scheduler
from ._subsystem import Subsystem as Subsystem
from ._utilities import NOOP as NOOP
from ._utilities import branch as branch
from ._utilities import conditional as conditional
from ._utilities import infinite as infinite
from ._utilities import instant as instant
from ._utilities import lazy as lazy
from ._utilities import match as match
from ._utilities import on_interrupt as on_interrupt
from ._utilities import wait as wait
from ._utilities import wait_ms as wait_ms
from ._utilities import wait_until as wait_until

__all__ = (
    "NOOP",
    "Binding",
    "BlockedBehavior",
    "Clock",
    "ClockError",
    "Command",
    "CommandTypeError",
    "CompositionError",
    "ConflictBehavior",
    "Context",
    "EndCondition",
    "HookTimeoutError",
    "InterruptedBehavior",
    "IvyError",
    "IvyTypeError",
    "IvyValueError",
    "MonotonicClock",
    "RequirementError",
    "Run",
    "RunState",
    "Scheduler",
    "SchedulerNotRunningError",
    "StallError",
    "StepProgram",
    "Subsystem",
    "branch",
    "command",
    "conditional",
    "current_scheduler",
    "deadline",
    "infinite",
    "instant",
    "lazy",
    "loop",
    "match",
    "on_interrupt",
    "parallel",
    "race",
    "repeat",
    "sequential",
    "wait",
    "wait_ms",
    "wait_until",
)

# The one place the version is written: pyproject.toml reads it from here at build time.
__version__ = "0.1.0"

for _name in __all__:
    _obj = globals()[_name]
    if getattr(_obj, "__module__", "").startswith("ivy_async."):
        try:
            _obj.__module__ = "ivy_async"
        except (AttributeError, TypeError):  # pragma: no cover
            pass
del _name, _obj
