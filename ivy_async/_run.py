"""One execution of a command on a scheduler: the handle ``schedule`` returns.

The public face is small (``command``, ``state``, ``done``, ``exception``, ``wait()``,
``cancel()``);
the slots below it are the scheduler's bookkeeping, documented where the scheduler uses them.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TYPE_CHECKING, Any

import anyio

from ._enums import EndCondition, RunState

if TYPE_CHECKING:
    from ._command import Activation, Command
    from ._driver import Strand
    from ._scheduler import Scheduler

__all__ = ["DoneSignal", "FrameWatcher", "Frames", "Run"]

FrameWatcher = Callable[["Activation", bool], None]
"""Told ``(activation, True)`` when a frame starts and ``(activation, False)`` when it ends."""


class Frames(list["Activation"]):
    """A run's frames (the children running inline in it), which tell their watchers when one
    starts or ends: the trace recorder draws children from this. Without watchers it costs one
    test per change."""

    __slots__ = ("watchers",)

    def __init__(self) -> None:
        super().__init__()
        self.watchers: list[FrameWatcher] = []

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
        "_activation",
        "_begun",
        "_done_event",
        "_drain_waiters",
        "_draining",
        "_end_condition",
        "_epoch",
        "_executing",
        "_finalized",
        "_frames",
        "_hook_tail",
        "_hooks_suspended",
        "_paused",
        "_pending_preds",
        "_priority",
        "_requires",
        "_sched",
        "_scheduled_at",
        "_scope",
        "_seq",
        "_since",
        "_strands",
        "_suspend_when_quiet",
        "_task_spawned",
        "_timer",
        "_wake_at",
        "blocked_by",
        "command",
        "exception",
        "state",
    )

    def __init__(self, command: Command, scheduler: Scheduler, scheduled_at: str) -> None:
        self.command = command
        """The command this run executes."""
        self.state = RunState.QUEUED
        """Where the run is in its life (see [`RunState`][ivy_async.RunState])."""
        self.exception: BaseException | None = None
        """The error of a FAILED run, else None."""
        self.blocked_by: Run | None = None
        """For a REJECTED or QUEUED run: a run that held a requirement it wanted."""
        self._sched = scheduler
        self._requires: frozenset[Hashable] = command.requires
        self._priority = command.priority
        self._scheduled_at = scheduled_at
        self._seq = 0
        self._since = scheduler.time  # scheduler time of the last state change (snapshots)
        self._epoch = 0
        self._activation: Activation | None = None
        self._begun = False
        self._task_spawned = False
        self._finalized = False
        self._done_event: anyio.Event | DoneSignal | None = None
        self._drain_waiters: list[tuple[Run, int]] = []
        self._draining = False
        self._pending_preds = 0
        self._end_condition: EndCondition | None = None
        self._hooks_suspended = False
        self._suspend_when_quiet = False
        self._executing = 0
        self._paused = False
        self._frames = Frames()
        self._hook_tail: anyio.Event | None = None  # set when this run's last async hook returns
        self._scope: Any = None
        self._strands: list[Strand] = []
        self._wake_at: float | None = None
        self._timer: Any = None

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
        if not self._finalized:
            if self._done_event is None:
                self._done_event = anyio.Event()
            await self._done_event.wait()
        return self.state

    def cancel(self) -> None:
        """End this run: INTERRUPTED if it started, CANCELLED if it was still queued."""
        self._sched.cancel(self)

    def _on_done(self, callback: Callable[[], None]) -> Callable[[], None]:
        """Call ``callback()`` when the run is over, before its waiters wake (a proxy counts
        its wake-up so); returns what forgets it."""
        signal = self._done_event
        if not isinstance(signal, DoneSignal):
            signal = DoneSignal(signal if signal is not None else anyio.Event())
            self._done_event = signal
        callbacks = signal.callbacks
        callbacks.append(callback)

        def forget() -> None:
            if callback in callbacks:
                callbacks.remove(callback)

        return forget

    def __repr__(self) -> str:
        return f"<Run {self.command.name!r} {self.state.name}>"
