"""The event stream and the snapshot: what the scheduler did, and what it is doing now.

>>> from ivy_async.events import Suspended, Resumed
>>> unsubscribe = sched.events.subscribe(print, Suspended, Resumed)     # doctest: +SKIP

Every event is a frozen dataclass with ``time`` (scheduler time) and ``run``; ``str(event)`` is
one readable line. See ``docs/observability.md``.
"""

from __future__ import annotations

from ._events import ClockStep as ClockStep
from ._events import Ended as Ended
from ._events import Event as Event
from ._events import EventBus as EventBus
from ._events import EventStream as EventStream
from ._events import Failed as Failed
from ._events import HookFailed as HookFailed
from ._events import Queued as Queued
from ._events import Rejected as Rejected
from ._events import Resumed as Resumed
from ._events import Scheduled as Scheduled
from ._events import Stalled as Stalled
from ._events import Started as Started
from ._events import Subscriber as Subscriber
from ._events import Suspended as Suspended
from ._events import Tick as Tick
from ._events import TickOverrun as TickOverrun
from ._events import requirement_label as requirement_label
from ._snapshot import FrameSnapshot as FrameSnapshot
from ._snapshot import RequirementSnapshot as RequirementSnapshot
from ._snapshot import RunSnapshot as RunSnapshot
from ._snapshot import SchedulerStatistics as SchedulerStatistics
from ._snapshot import Snapshot as Snapshot
from ._snapshot import TickStatistics as TickStatistics

__all__ = (
    "ClockStep",
    "Ended",
    "Event",
    "EventBus",
    "EventStream",
    "Failed",
    "FrameSnapshot",
    "HookFailed",
    "Queued",
    "Rejected",
    "RequirementSnapshot",
    "Resumed",
    "RunSnapshot",
    "Scheduled",
    "SchedulerStatistics",
    "Snapshot",
    "Stalled",
    "Started",
    "Subscriber",
    "Suspended",
    "Tick",
    "TickOverrun",
    "TickStatistics",
    "requirement_label",
)

for _name in __all__:
    _obj = globals()[_name]
    if isinstance(_obj, type) and _obj.__module__.startswith("ivy_async._"):
        _obj.__module__ = "ivy_async.events"
del _name, _obj
