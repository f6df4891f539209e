"""The scheduler's shared state, and the rooms that work on it.

`Scheduler` is the public facade; the work is done in rooms below it, each in a module of its
own: `Lifecycle` (the jobs, decisions and the stopping of a run), `Starter` (beginning and
resuming a run), `Hooks` (hook sequencing), `Ticker` (the tick, the periodic loop, step
programs and the tick statistics) and `Fatal` (a ``KeyboardInterrupt`` or other base exception
raised in user code). What more than one room reads
or writes lives here, in declared fields; a room's own state stays in the room. Rooms call each
other's public methods through this object.
"""

from __future__ import annotations

from collections.abc import Hashable
from typing import TYPE_CHECKING, Any

from ._arbiter import Arbiter
from ._enums import RunState
from ._ledger import Ledger
from ._park import TickGate, Timers
from ._snapshot import SchedulerStatistics

if TYPE_CHECKING:
    import anyio
    import anyio.abc

    from ._backends import Backend, Spawn
    from ._command import Command
    from ._events import EventBus
    from ._fatal import Fatal
    from ._hooks import Hooks
    from ._reactor import Lifecycle
    from ._run import Run
    from ._scheduler import Scheduler
    from ._starting import Starter
    from ._ticking import Ticker
    from ._watchdog import Unwatched, Watchdog

__all__ = ["Core"]


class Core:
    """What the rooms of one scheduler share (see the module docstring)."""

    __slots__ = (
        "arbiter",
        "backend",
        "cancelled_exc",
        "closing",
        "events",
        "fatal",
        "freed",
        "gate",
        "hook_timeout",
        "hooks",
        "in_step",
        "ledger",
        "lifecycle",
        "live",
        "loop_scope",
        "record",
        "sched",
        "spawn",
        "starter",
        "step_active",
        "tasks",
        "tg",
        "ticker",
        "timers",
        "watch",
    )

    def __init__(
        self,
        sched: Scheduler,
        hook_timeout: float,
        watch: Watchdog | None,
        record: Watchdog | Unwatched,
    ) -> None:
        self.sched = sched
        """The facade: its ``time`` and its runs' handle."""
        self.events: EventBus  # set by the scheduler, whose bus needs the rooms first
        self.hook_timeout = hook_timeout
        self.watch = watch
        """The stall watchdog (None when off): its slice record is written where slices run."""
        self.record = record
        """The watchdog, or a record that ignores everything: for the rarer sites."""
        self.arbiter = Arbiter()
        self.live: dict[Command, Run] = {}
        """Each command's live run: scheduling it again returns that run."""
        self.backend: Backend | None = None
        """The event loop's backend, chosen on entry (its gate and timers replace these)."""
        self.gate = TickGate()
        self.timers = Timers()
        self.ledger = Ledger()
        self.step_active: dict[Run, None] = {}
        """Step programs owed a step at every tick."""
        self.freed: list[Hashable] = []
        """Requirements freed and not yet served to the waiting line."""
        self.in_step = False
        """While a tick's slices run: freed requirements are served once, after them."""
        self.closing = False
        """Shutting down (or stopping everything): nothing starts or resumes."""
        self.tg: anyio.abc.TaskGroup | None = None
        self.spawn: Spawn | None = None
        """Starts a body's task (the backend's `Backend.spawner`, made on entry)."""
        self.tasks: set[Any] = set()
        """Body tasks the backend started outside the task group, till they are done."""
        self.loop_scope: anyio.CancelScope | None = None
        """The periodic loop's scope (None when ticked by hand)."""
        self.cancelled_exc: type[BaseException] = BaseException
        """The backend's cancellation exception, from ``__aenter__`` on."""
        # The rooms, set by the scheduler right after this (each takes this object).
        self.lifecycle: Lifecycle
        self.starter: Starter
        self.hooks: Hooks
        self.ticker: Ticker
        self.fatal: Fatal

    def take_backend(self, backend: Backend) -> Backend:
        """On entry: the backend's gate, timers, body spawns and events from now on."""
        self.backend = backend
        self.gate = backend.tick_gate()
        self.timers = backend.timers()
        self.spawn = backend.spawner(self)
        self.ledger.event = backend.event
        return backend

    async def join_tasks(self) -> None:
        """At the shutdown, every run ended: wait for the body tasks still ending (`tasks`)."""
        if self.backend is not None:
            await self.backend.join(self)

    def statistics(self) -> SchedulerStatistics:
        """Counts of now: ticks, runs, tables and owed work (``Scheduler.statistics``)."""
        running = suspended = queued = 0
        for run in self.live.values():
            state = run.state
            if state is RunState.RUNNING:
                running += 1
            elif state is RunState.SUSPENDED:
                suspended += 1
            else:
                queued += 1
        tables = self.timers.table_sizes()
        return SchedulerStatistics(
            ticks=self.ticker.statistics(),
            running=running,
            suspended=suspended,
            queued=queued,
            held=len(self.arbiter.owner),
            owed=self.ledger.owed,
            stepped=len(self.step_active),
            parked=len(self.gate),
            sleeping=tables["timers"],
            predicates=tables["predicates"],
            jobs=len(self.lifecycle.jobs),
        )
