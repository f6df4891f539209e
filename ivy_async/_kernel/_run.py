"""One execution of a command on a scheduler: the handle ``schedule`` returns.

The public face is small (``command``, ``state``, ``done``, ``exception``, ``wait()``,
``cancel()``). What the scheduler's machinery keeps about a run is apart from it, in the run's
`RunRecord` (``run._rec``): declared fields, each documented, that only the kernel reads and
writes (everyone else asks the kernel's door, `ivy_async._kernel`).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import anyio

from ivy_async._enums import EndCondition, RunState
from ivy_async._protocols import listen
from ivy_async._requirements import Requirements

if TYPE_CHECKING:
    from ivy_async._command import Activation, Command
    from ivy_async._scheduler import Scheduler

    from ._core import Kernel
    from ._driver import Strand

__all__ = ["DoneSignal", "FrameWatcher", "Frames", "Run", "RunRecord"]

FrameWatcher = Callable[["Activation", bool], None]
"""Told ``(activation, True)`` when a frame starts and ``(activation, False)`` when it ends."""


class Frames(list["Activation"]):
    """A run's frames (the children running inline in it), which tell their watchers when one
    starts or ends: the trace recorder draws children from this. Without watchers it costs one
    test per change."""

    __slots__ = ("watchers",)

    def __init__(self) -> None:
        super().__init__()
        # One shared empty tuple until something watches (no list per run).
        self.watchers: tuple[FrameWatcher, ...] = ()

    def watch(self, watcher: FrameWatcher) -> None:
        """Tell ``watcher`` of every frame that starts or ends from now on."""
        self.watchers = (*self.watchers, watcher)

    def unwatch(self, watcher: FrameWatcher) -> None:
        """Stop telling ``watcher`` (nothing if it does not watch)."""
        self.watchers = tuple(w for w in self.watchers if w is not watcher)

    def append(self, activation: Activation) -> None:
        super().append(activation)
        for watcher in self.watchers:
            watcher(activation, True)

    def remove(self, activation: Activation) -> None:
        super().remove(activation)
        for watcher in self.watchers:
            watcher(activation, False)

    def clear(self) -> None:
        if self.watchers:
            for activation in reversed(self):
                for watcher in self.watchers:
                    watcher(activation, False)
        super().clear()


class DoneSignal:
    """Stands in for a run's done event once something asked to be told first (`Run._on_done`):
    its callbacks run before its waiters wake."""

    __slots__ = ("callbacks", "event")

    def __init__(self, event: anyio.Event) -> None:
        self.event = event
        self.callbacks: list[Callable[[], None]] = []

    def set(self) -> None:
        callbacks, self.callbacks = self.callbacks, []
        for callback in callbacks:
            callback()
        self.event.set()

    async def wait(self) -> None:
        await self.event.wait()


@dataclass(slots=True, eq=False)
class RunRecord:
    """The kernel's own record of one run: what it keeps about the run, apart from the handle
    users hold. `Run` carries it as ``_rec``; only the kernel reads or writes it."""

    since: float
    """Scheduler time of the last state change (snapshots)."""
    epoch: int = 0
    """Counts suspensions and resumptions, so a stale drain or wake-up can tell it is stale."""
    activation: Activation | None = None
    """The command's per-run state, from the start on (``None`` before and after)."""
    begun: bool = False
    """The start segment has run: an end now calls the end hook."""
    task_spawned: bool = False
    """A coroutine body: the run has a task of its own."""
    finalized: bool = False
    """The end hook returned and every waiter was told."""
    done_event: anyio.Event | DoneSignal | None = None
    """Set when the run is finalized (made on the first ``wait()``)."""
    drain_waiters: list[tuple[Run, int]] | None = None
    """Runs waiting for this one to drain, each with its epoch when it started waiting (the
    list is made for the first)."""
    draining: bool = False
    """Being ended or suspended: its hooks run, its requirements are not yet free."""
    pending_preds: int = 0
    """How many predecessors this run still waits to drain before it starts or resumes."""
    end_condition: EndCondition | None = None
    """How the run ended (for the end hook), once decided."""
    hooks_suspended: bool = False
    """The suspension hooks ran and the resumption hooks have not yet."""
    suspend_when_quiet: bool = False
    """Suspend this run as soon as no slice of it executes (asked for from inside a slice)."""
    executing: int = 0
    """How many of the run's strands execute body code now."""
    paused: bool = False
    """Suspended: nothing is sent or thrown into its body until it resumes."""
    frames: Frames | None = None
    """The children running inline in it (``ctx.run``): made for the first, or the first to
    ask (`Kernel.frames`); most runs have none."""
    hook_tail: anyio.Event | None = None
    """Set when the run's last async hook returns."""
    scope: Any = None
    """The cancel scope of the run's task (a coroutine body)."""
    strands: list[Strand] = field(default_factory=list)
    """The run's body coroutines: one, or one per concurrent child."""
    wake_at: float | None = None
    """A step program's next wake-up time, when it sleeps."""
    timer: Any = None
    """Its entry in the timers while it sleeps (to cancel it)."""


class Run:
    """One run of a [`Command`][ivy_async.Command], returned by
    [`Scheduler.schedule`][ivy_async.Scheduler.schedule].

    >>> run = sched.schedule(raise_arm)        # doctest: +SKIP
    >>> run.state                              # doctest: +SKIP
    <RunState.RUNNING: 'running'>
    >>> await run.wait()                       # doctest: +SKIP
    <RunState.FINISHED: 'finished'>
    """

    __slots__ = (
        "_kernel",
        "_priority",
        "_rec",
        "_requires",
        "_scheduled_at",
        "blocked_by",
        "command",
        "exception",
        "state",
    )

    def __init__(
        self, command: Command, kernel: Kernel, scheduled_at: str, since: float | None = None
    ) -> None:
        self.command = command
        """The command this run executes."""
        self.state = RunState.QUEUED
        """Where the run is in its life (see [`RunState`][ivy_async.RunState])."""
        self.exception: BaseException | None = None
        """The error of a FAILED run, else None."""
        self.blocked_by: Run | None = None
        """For a REJECTED or QUEUED run: a run that held a requirement it wanted."""
        self._kernel = kernel
        # Always `Requirements` (the command's property promises only a frozenset): the arbiter
        # walks its ``declared`` tuple.
        self._requires: Requirements = command.requires  # type: ignore[assignment]
        self._priority = command.priority
        self._scheduled_at = scheduled_at
        self._rec = RunRecord(since=kernel.now() if since is None else since)
        """The kernel's own record of this run (only the kernel reads and writes it)."""

    @property
    def scheduler(self) -> Scheduler:
        """The scheduler this run belongs to.

        >>> run = sched.schedule(raise_arm)        # doctest: +SKIP
        >>> run.scheduler is sched                 # doctest: +SKIP
        True
        """
        return self._kernel.sched

    @property
    def done(self) -> bool:
        """True once the run is in a terminal state."""
        return not self.state.live

    @property
    def name(self) -> str:
        """The command's name."""
        return self.command.name

    @property
    def priority(self) -> int:
        """The command's priority."""
        return self._priority

    @property
    def requires(self) -> frozenset[Hashable]:
        """The requirements this run claims."""
        return self._requires

    @property
    def scheduled_at(self) -> str:
        """``file:line`` where this run was scheduled."""
        return self._scheduled_at

    async def wait(self) -> RunState:
        """Wait until the run has ended (its end hook returned) and return its terminal state.

        Never raises for the command's own failure: look at [`exception`][ivy_async.Run.exception].
        """
        if not self._rec.finalized:
            if self._rec.done_event is None:
                self._rec.done_event = anyio.Event()
            await self._rec.done_event.wait()
        return self.state

    def cancel(self) -> None:
        """End this run: INTERRUPTED if it started, CANCELLED if it was still queued."""
        self._kernel.sched.cancel(self)

    def _on_done(self, callback: Callable[[], None]) -> Callable[[], None]:
        """Call ``callback()`` when the run is over, before its waiters wake (a proxy counts
        its wake-up so); returns what forgets it."""
        signal = self._rec.done_event
        if not isinstance(signal, DoneSignal):
            signal = DoneSignal(signal if signal is not None else anyio.Event())
            self._rec.done_event = signal
        return listen(signal.callbacks, callback)

    def __repr__(self) -> str:
        return f"<Run {self.command.name!r} {self.state.name}>"
