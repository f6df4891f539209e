"""Typed events: what the scheduler did, as it did it.

Every event is a frozen dataclass carrying the scheduler time (``time``) and the run it is about
(``run``, None for tick-level events); ``str(event)`` is one readable line. There are two ways to
listen, and neither can stall or break the scheduler:

- **Callbacks** (``sched.events.subscribe(fn)``) are called synchronously, in order, from inside
  the scheduler's decision, so they see every event at the instant it happens. They must be
  quick and must only *observe*: ``schedule``, ``cancel`` and ``cancel_all`` called from a
  callback would act in the middle of another decision, so they raise
  [`IvyError`][ivy_async.IvyError] there (react from a stream instead). A callback that raises is
  reported once through ``logging`` and unsubscribed.
- **Streams** (``async with sched.events.stream() as events: async for e in events``) buffer
  events in a bounded anyio memory stream. A consumer that falls behind loses the events that do
  not fit (counted in ``stream.dropped``, warned about once) instead of slowing the robot loop.
  A stream ends when the scheduler has shut down, after the events it already holds.

Events also go to the ``ivy_async`` logger: routine ones (scheduled, started, queued, resumed,
a natural end) at DEBUG; those a driver would ask about (rejected, suspended, interrupted) at
INFO. Failures and tick overruns are logged by the scheduler itself, at ERROR and WARNING, with
the traceback and the slowest slices; the bus does not log them a second time. When nobody
subscribes and the logger is quieter than INFO, ``bool(bus)`` is false and the scheduler does
not even build the events.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from types import TracebackType
from typing import TYPE_CHECKING

import anyio
import anyio.lowlevel
from anyio.streams.memory import MemoryObjectReceiveStream, MemoryObjectSendStream

from ._enums import EndCondition, RunState
from ._errors import IvyError, IvyTypeError, IvyValueError
from ._validate import requirement_label as requirement_label

if TYPE_CHECKING:
    from ._run import Run

__all__ = [
    "EVENT_KINDS",
    "Ended",
    "Event",
    "EventBus",
    "EventStream",
    "Failed",
    "HookFailed",
    "Queued",
    "Rejected",
    "Resumed",
    "Scheduled",
    "Stalled",
    "Started",
    "Subscriber",
    "Suspended",
    "Tick",
    "TickOverrun",
    "requirement_label",
]

logger = logging.getLogger("ivy_async")


def _name(run: Run | None) -> str:
    return "?" if run is None else run.command.name


@dataclass(frozen=True)
class Event:
    """Base of every event: when it happened (scheduler time) and to which run."""

    time: float
    run: Run | None

    @property
    def name(self) -> str:
        """The name of the run's command ("" for tick-level events)."""
        return "" if self.run is None else self.run.command.name

    def __str__(self) -> str:
        return f"{self.name} {type(self).__name__.lower()}"


@dataclass(frozen=True)
class Scheduled(Event):
    """``schedule`` was called; the arbiter's decision is the next event about this run."""

    def __str__(self) -> str:
        return f"{self.name} scheduled"


@dataclass(frozen=True)
class Started(Event):
    """The run's start segment is about to execute (its handover is complete)."""

    def __str__(self) -> str:
        return f"{self.name} started"


@dataclass(frozen=True)
class Rejected(Event):
    """The arbiter refused the run; ``by`` held a requirement it wanted (None at shutdown)."""

    by: Run | None = None

    def __str__(self) -> str:
        if self.by is None:
            return f"{self.name} rejected (the scheduler is shutting down)"
        return f"{self.name} rejected: {self.by.command.name} holds {_shared(self.run, self.by)}"


@dataclass(frozen=True)
class Queued(Event):
    """The run waits in line behind ``behind``, which holds a requirement it wants."""

    behind: Run | None = None

    def __str__(self) -> str:
        return f"{self.name} queued behind {_name(self.behind)}"


@dataclass(frozen=True)
class Suspended(Event):
    """The run was suspended to make room for ``by``; it will resume when its requirements free."""

    by: Run | None = None

    def __str__(self) -> str:
        return f"{self.name} suspended by {_name(self.by)}"


@dataclass(frozen=True)
class Resumed(Event):
    """A suspended run got its requirements back and continues (after ``on_resume``)."""

    def __str__(self) -> str:
        return f"{self.name} resumed"


@dataclass(frozen=True)
class Ended(Event):
    """The run reached a terminal ``state``; ``by`` is the run that interrupted it, if any.

    ``condition`` is what its end hook receives (None for a run withdrawn from the queue, which
    never started and gets no hook).
    """

    state: RunState = RunState.FINISHED
    condition: EndCondition | None = None
    by: Run | None = None

    def __str__(self) -> str:
        if self.by is not None:
            return f"{self.name} interrupted by {self.by.command.name}"
        return f"{self.name} {self.state.name.lower()}"


@dataclass(frozen=True)
class Failed(Event):
    """The run's body or lifecycle raised ``exception``; an [`Ended`][ivy_async.events.Ended]
    (FAILED) follows.

    ``where`` is the ``file:line`` that scheduled the run; ``origin`` is where its command was
    created or composed.
    """

    exception: BaseException | None = None
    where: str = ""
    origin: str = ""

    def __str__(self) -> str:
        exc = self.exception
        what = "?" if exc is None else f"{type(exc).__name__}: {exc}"
        return f"{self.name} failed: {what} (scheduled at {self.where})"


@dataclass(frozen=True)
class HookFailed(Event):
    """A hook raised or hung (``what`` says which), or a body raised while it was being ended.

    The run's state does not change: it ends or suspends as already decided, and its
    requirements are released anyway.
    """

    what: str = ""
    exception: BaseException | None = None

    def __str__(self) -> str:
        exc = self.exception
        err = "?" if exc is None else f"{type(exc).__name__}: {exc}"
        return f"{self.name} {self.what}: {err}"


@dataclass(frozen=True)
class Tick(Event):
    """Tick number ``tick`` has completed; ``duration`` is how long it took, in real seconds."""

    tick: int = 0
    duration: float = 0.0

    def __str__(self) -> str:
        return f"tick {self.tick} ({self.duration * 1e3:.2f} ms)"


@dataclass(frozen=True)
class TickOverrun(Event):
    """A tick took longer than the period.

    ``period`` and ``actual`` are in seconds; ``slowest`` lists ``(command name, seconds)`` of
    the slices that took longest in that tick, slowest first: usually the guilty command.
    """

    tick: int = 0
    period: float = 0.0
    actual: float = 0.0
    slowest: tuple[tuple[str, float], ...] = field(default_factory=tuple)

    def __str__(self) -> str:
        named = ", ".join(f"{n} ({dt * 1e3:.1f} ms)" for n, dt in self.slowest) or "no slice"
        return (
            f"tick {self.tick} overran: {self.actual * 1e3:.1f} ms for a "
            f"{self.period * 1e3:.1f} ms period; slowest: {named}"
        )


@dataclass(frozen=True)
class ClockStep(Event):
    """The scheduler's clock stepped back, or jumped forward by more than a period.

    ``step`` is in seconds: negative when the clock went back (the periodic loop re-anchored its
    grid on the new time instead of waiting out the step), positive when it went forward (the
    loop skipped the missed ticks instead of running them back to back). A forward step may
    also be a wake-up that came that late.
    """

    step: float = 0.0

    def __str__(self) -> str:
        if self.step < 0:
            return f"clock stepped back {-self.step:.3f} s: the periodic loop re-anchored"
        return f"clock jumped forward {self.step:.3f} s: the periodic loop skipped the ticks missed"


@dataclass(frozen=True)
class Stalled(Event):
    """A slice or hook held the event loop longer than the scheduler's stall threshold.

    The stall watchdog logs it (WARNING) the moment the threshold is passed, while the code is
    still running; this event follows once the loop runs again (stream consumers and callbacks
    live on the loop, so they cannot see it sooner). ``what`` is the part that stalled:
    ``body``, ``start``, ``step`` or a hook (``end(INTERRUPTED)``, ``resume``...), or, with no
    run, ``bindings`` or ``wait_until predicates``. ``where`` (``file:line``) and ``function``
    name the user code it was executing (``via``: the body or hook that called it, when that is
    another function, else ""), ``held`` how long it had held the loop by then
    (seconds), ``threshold`` the threshold; ``failed`` is true when a
    [`StallError`][ivy_async.StallError] was raised inside it (``stall_action="fail"``).

    >>> sched.events.subscribe(print, Stalled)                          # doctest: +SKIP
    spin up (body) stalled: held the event loop for 41 ms at shooter.py:41 in spin_up()
    """

    what: str = ""
    where: str = ""
    function: str = ""
    via: str = ""
    held: float = 0.0
    threshold: float = 0.0
    failed: bool = False

    def __str__(self) -> str:
        who = f"{self.name} ({self.what})" if self.run is not None else self.what
        via = f" (from {self.via})" if self.via else ""
        tail = "; failed in place" if self.failed else ""
        return (
            f"{who} stalled: held the event loop for {self.held * 1e3:.0f} ms at {self.where} "
            f"in {self.function}(){via}{tail}"
        )


EVENT_KINDS: tuple[type[Event], ...] = (
    Scheduled,
    Started,
    Rejected,
    Queued,
    Suspended,
    Resumed,
    Ended,
    Failed,
    HookFailed,
    TickOverrun,
    Stalled,
    Tick,
    ClockStep,
)
"""Every kind of event the scheduler emits."""


def _shared(run: Run | None, by: Run) -> str:
    shared = (frozenset() if run is None else run.requires) & by.requires
    return ", ".join(sorted(requirement_label(r) for r in shared)) or "?"


def _log_level(event: Event) -> int:
    """The level at which the bus logs ``event``; 0 for events logged elsewhere or not at all."""
    kind = type(event)
    if kind is Suspended or kind is Rejected:
        return logging.INFO
    if kind is Ended:
        state = event.state  # type: ignore[attr-defined]
        if state is RunState.INTERRUPTED:
            return logging.INFO
        return 0 if state is RunState.FAILED else logging.DEBUG
    if kind is Failed or kind is HookFailed or kind is TickOverrun or kind is Tick:
        return 0  # the scheduler logs failures and overruns itself; ticks are too many
    if kind is Stalled:
        return 0  # the watchdog logged it already, while it happened
    return logging.DEBUG


Subscriber = Callable[[Event], object]
"""A callback that receives every event (its result is ignored)."""


class EventBus:
    """Fan-out of events to callbacks, streams and ``logging``; see the module docstring.

    >>> seen: list[Event] = []
    >>> unsubscribe = sched.events.subscribe(seen.append)      # doctest: +SKIP
    >>> unsubscribe()                                           # doctest: +SKIP
    """

    __slots__ = ("_closed", "_on_fatal", "_streams", "_subscribers", "delivering")

    def __init__(self, on_fatal: Callable[[BaseException], None] | None = None) -> None:
        # Called with a KeyboardInterrupt (or other BaseException) a subscriber raised: the
        # scheduler stops the program in order instead of the exception tearing through the
        # decision that emitted the event.
        self._on_fatal = on_fatal
        self._subscribers: list[tuple[Subscriber, tuple[type[Event], ...]]] = []
        self._streams: list[EventStream] = []
        self._closed = False
        self.delivering = 0
        """Above 0 while subscribers' callbacks run (the scheduler refuses re-entry then);
        read it, never set it."""

    def __bool__(self) -> bool:
        """True when an event would reach anyone (a subscriber, a stream or the log)."""
        return bool(self._subscribers or self._streams) or logger.isEnabledFor(logging.INFO)

    def subscribe(self, callback: Subscriber, *kinds: type[Event]) -> Callable[[], None]:
        """Call ``callback(event)`` for every event (or only those of ``kinds``).

        Returns a function that unsubscribes. The callback runs inside the scheduler: keep it
        quick, and observe only (see the module docstring).
        """
        if not callable(callback):
            raise IvyTypeError(f"EventBus.subscribe: callback must be callable, got {callback!r}")
        kinds = _check_kinds(kinds, "EventBus.subscribe")
        entry = (callback, kinds)
        self._subscribers.append(entry)

        def unsubscribe() -> None:
            if entry in self._subscribers:
                self._subscribers.remove(entry)

        return unsubscribe

    def stream(self, *kinds: type[Event], max_buffer: int = 1024) -> EventStream:
        """An async iterator over the events from now on (or only those of ``kinds``).

        At most ``max_buffer`` events wait for the consumer; beyond that new events are dropped
        and counted (``stream.dropped``), so a slow consumer never stalls the scheduler:

            async with sched.events.stream(Suspended, Resumed) as events:
                async for event in events:
                    print(event)
        """
        if isinstance(max_buffer, bool) or not isinstance(max_buffer, int):
            raise IvyTypeError(f"EventBus.stream: max_buffer must be an int, got {max_buffer!r}")
        if max_buffer < 1:
            raise IvyValueError(f"EventBus.stream: max_buffer must be >= 1, got {max_buffer!r}")
        stream = EventStream(self, _check_kinds(kinds, "EventBus.stream"), max_buffer)
        if self._closed:
            stream._send.close()
        else:
            self._streams.append(stream)
        return stream

    def emit(self, event: Event) -> None:
        """Deliver ``event`` to the log, every matching callback and every stream."""
        level = _log_level(event)
        if level and logger.isEnabledFor(level):
            # A string, not the event: a handler that keeps records (pytest's) must not keep
            # the run, and through it the scheduler, alive.
            logger.log(level, "%.3f s  %s", event.time, str(event))
        if self._subscribers:
            self.delivering += 1
            try:
                self._deliver(event)
            finally:
                self.delivering -= 1
        for stream in self._streams:
            stream._offer(event)

    def _deliver(self, event: Event) -> None:
        for entry in list(self._subscribers):
            callback, kinds = entry
            if kinds and not isinstance(event, kinds):
                continue
            try:
                callback(event)
            except Exception:
                logger.exception("event subscriber %r raised; unsubscribed", callback)
                if entry in self._subscribers:
                    self._subscribers.remove(entry)
            except BaseException as exc:  # Ctrl+C in a subscriber stops the program
                on_fatal = self._on_fatal
                if on_fatal is None:
                    raise
                on_fatal(exc)

    def close(self) -> None:
        """End every stream (after the events it holds); the scheduler calls this at shutdown."""
        self._closed = True
        streams, self._streams = self._streams, []
        for stream in streams:
            stream._send.close()

    def _forget(self, stream: EventStream) -> None:
        if stream in self._streams:
            self._streams.remove(stream)


def reentry_error(what: str) -> IvyError:
    """The error for a scheduler operation called from inside an event callback."""
    return IvyError(
        f"Scheduler.{what}() called from an event callback: callbacks run inside the "
        "scheduler's decisions and may only observe; react from sched.events.stream() "
        "or from a command's hooks instead"
    )


def _check_kinds(kinds: Iterable[object], where: str) -> tuple[type[Event], ...]:
    out: list[type[Event]] = []
    for kind in kinds:
        if not (isinstance(kind, type) and issubclass(kind, Event)):
            raise IvyTypeError(f"{where}: event kinds must be Event subclasses, got {kind!r}")
        out.append(kind)
    return tuple(out)


class EventStream:
    """Events as an async iterator, through a bounded buffer; made by
    [`EventBus.stream`][ivy_async.events.EventBus.stream].

    Use it as an async context manager (or call [`aclose`][ivy_async.events.EventStream.aclose]) so
    it stops listening.
    """

    __slots__ = ("_bus", "_kinds", "_receive", "_send", "_warned", "dropped", "max_buffer")

    def __init__(self, bus: EventBus, kinds: tuple[type[Event], ...], max_buffer: int) -> None:
        self._bus = bus
        self._kinds = kinds
        self.max_buffer = max_buffer
        """How many events may wait for the consumer."""
        self.dropped = 0
        """How many events did not fit in the buffer and were dropped."""
        self._warned = False
        send: MemoryObjectSendStream[Event]
        receive: MemoryObjectReceiveStream[Event]
        send, receive = anyio.create_memory_object_stream[Event](max_buffer)
        self._send = send
        self._receive = receive

    def _offer(self, event: Event) -> None:
        if self._kinds and not isinstance(event, self._kinds):
            return
        try:
            self._send.send_nowait(event)
        except anyio.WouldBlock:
            self.dropped += 1
            if not self._warned:
                self._warned = True
                logger.warning(
                    "event stream full (max_buffer=%d): dropping events until its consumer "
                    "catches up (see stream.dropped)",
                    self.max_buffer,
                )
        except (anyio.BrokenResourceError, anyio.ClosedResourceError):
            self._bus._forget(self)

    def receive_nowait(self) -> Event:
        """The next buffered event; raises ``anyio.WouldBlock`` if there is none yet."""
        return self._receive.receive_nowait()

    async def aclose(self) -> None:
        """Stop listening and drop what is still buffered."""
        self._bus._forget(self)
        self._send.close()
        self._receive.close()
        await anyio.lowlevel.checkpoint()

    def __aiter__(self) -> EventStream:
        return self

    async def __anext__(self) -> Event:
        try:
            return await self._receive.receive()
        except (anyio.EndOfStream, anyio.ClosedResourceError):
            raise StopAsyncIteration from None

    async def __aenter__(self) -> EventStream:
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.aclose()

    def __repr__(self) -> str:
        buffered = self._receive.statistics().current_buffer_used
        return f"<EventStream buffered={buffered} dropped={self.dropped}>"
