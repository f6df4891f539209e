"""The kernel object: one per scheduler, the owner of every piece of a run's life.

`Kernel` holds the state that a run's life touches (the arbiter, the live runs, the ledger, the
gate and the timers, the step set, the freed requirements, the closing flag, the task group) and
the kernel's parts that work on it: `Lifecycle` (decisions, jobs, starting, suspending, resuming
and ending runs), `Hooks` (hook sequencing), `Ticker` (the tick) and `Fatal` (base exceptions
raised in user code). The parts live in the modules of this package and reach each other through
this object; nothing outside the package writes any of it.

What the rest of ivy_async may use of the kernel is the door: the methods of this class under
"the door" below, and the functions of `ivy_async._kernel` (`kernel_of`, `scheduler_of`, ...).
"""

from __future__ import annotations

import contextvars
import logging
from collections.abc import Callable, Coroutine, Hashable, Sequence
from typing import TYPE_CHECKING, Any

import anyio
import anyio.lowlevel

from ivy_async._arbiter import Arbiter
from ivy_async._current import scheduler_var
from ivy_async._enums import RunState
from ivy_async._errors import ClockError
from ivy_async._events import EventBus
from ivy_async._protocols import listen
from ivy_async._snapshot import SchedulerStatistics

from ._backends import current_backend
from ._ledger import Ledger
from ._park import TickGate, Timers
from ._run import Frames

if TYPE_CHECKING:
    import anyio.abc

    from ivy_async._clock import Clock
    from ivy_async._command import Activation, Command
    from ivy_async._current import Inside
    from ivy_async._scheduler import Scheduler
    from ivy_async._watchdog import Unwatched, Watchdog

    from ._backends import Backend, Closer, Spawn
    from ._driver import Strand
    from ._fatal import Fatal
    from ._hooks import Hooks
    from ._lifecycle import Lifecycle
    from ._run import Run
    from ._ticking import Ticker

__all__ = ["ContextFactory", "Kernel"]

logger = logging.getLogger("ivy_async")

_UNREAD: Any = object()  # (the clock has not returned yet)

ContextFactory = Callable[["Run", "Strand"], Any]
"""Makes what a body receives (`ivy_async.Context`) for a run's strand: given by the scheduler,
so the kernel starts bodies without knowing the floors above it."""


class Kernel:
    """A scheduler's kernel (see the module docstring)."""

    __slots__ = (
        "arbiter",
        "backend",
        "call_soon",
        "cancel_scope",
        "cancelled_exc",
        "clock",
        "clock_fault",
        "close_spawns",
        "closing",
        "events",
        "fatal",
        "freed",
        "gate",
        "hook_timeout",
        "hooks",
        "in_step",
        "last_time",
        "ledger",
        "lifecycle",
        "live",
        "loop_scope",
        "make_context",
        "new_scope",
        "period",
        "record",
        "sched",
        "slow_threshold",
        "spawn",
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
        *,
        clock: Clock,
        period: float | None,
        hook_timeout: float,
        slow_threshold: float,
        watch: Watchdog | None,
        record: Watchdog | Unwatched,
        make_context: ContextFactory,
    ) -> None:
        self.sched = sched
        """The facade: its ``time``, and the scheduler a run's code sees."""
        self.events: EventBus  # set by `build`: the bus needs the kernel's abort first
        self.clock = clock
        """Where the scheduler's time comes from: read through `now` and `read_clock` only."""
        self.last_time = 0.0
        """The clock's last good reading: the scheduler's time while the clock fails."""
        self.clock_fault: ClockError | None = None
        """What the last reading of the clock went wrong with (None: it read well)."""
        self.period = period
        """The periodic loop's period (None: ticked by hand). Only then are slices timed."""
        self.hook_timeout = hook_timeout
        self.slow_threshold = slow_threshold
        """A slice or step longer than this is named in an overrun's report."""
        self.watch = watch
        """The stall watchdog (None when off): its slice record is written where slices run."""
        self.record = record
        """The watchdog, or a record that ignores everything: for the rarer sites."""
        self.make_context = make_context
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
        self.spawn: Spawn = _not_entered
        """Starts a task of a run (a body, a group's child): the backend's, made on entry."""
        self.close_spawns: Closer | None = None
        """What closes what the backend opened to spawn into (trio: its nursery), first at the
        exit."""
        self.tasks: set[Any] = set()
        """Tasks the backend started outside the task group, till they are done."""
        self.loop_scope: anyio.CancelScope | None = None
        """The periodic loop's scope (None when ticked by hand)."""
        self.cancelled_exc: type[BaseException] = BaseException
        """The backend's cancellation exception, from the entry on."""
        self.cancel_scope: Callable[[anyio.CancelScope], None] = _cancel_now
        """Ends what runs in a run's own scope (the body's task): the backend's, from the entry
        on (on asyncio, without anyio's per-cancel repr of the calling task)."""
        self.new_scope: Callable[..., anyio.CancelScope] = anyio.CancelScope
        self.call_soon: Callable[..., object] | None = None
        """Calls ``fn(*args)`` from the event loop's next round (the backend's; None: no such
        thing, the reactor is woken at once)."""
        """Makes a run's cancel scope (the backend's class, without anyio's dispatch)."""
        # The parts, set right after this by `build` (each takes this object).
        self.lifecycle: Lifecycle
        self.hooks: Hooks
        self.ticker: Ticker
        self.fatal: Fatal

    @classmethod
    def build(cls, sched: Scheduler, *, propagate: bool, **options: Any) -> Kernel:
        """A kernel with its parts (``options``: the arguments of `Kernel`)."""
        from ._fatal import Fatal
        from ._hooks import Hooks
        from ._lifecycle import Lifecycle
        from ._ticking import Ticker

        kernel = cls(sched, **options)
        kernel.lifecycle = Lifecycle(kernel, propagate)
        kernel.hooks = Hooks(kernel)
        kernel.ticker = Ticker(kernel)
        kernel.fatal = fatal = Fatal(kernel)
        kernel.events = EventBus(on_fatal=fatal.abort)
        return kernel

    # -- time ------------------------------------------------------------------------------------

    def now(self) -> float:
        """The scheduler's time (``Scheduler.time``): the clock's reading, or, when it raises or
        reads a time that is not finite, the last good one (the fault is logged once, until
        the clock reads well again). Never raises for the clock: the decisions that stamp
        their time with this must not be left half made by a failing clock."""
        now: Any = _UNREAD
        try:
            now = self.clock.now()
            if now - now == 0:  # a finite time (NaN and the infinities give NaN)
                if self.clock_fault is not None:
                    self._clock_reads_again(now)
                self.last_time = now
                return now  # type: ignore[no-any-return]
        except Exception as exc:
            self._clock_failed(exc if now is _UNREAD else None, now)
            return self.last_time
        except BaseException as exc:
            fatal = self.fatal
            if not fatal.stops_program(exc):
                raise
            fatal.abort(exc)  # Ctrl+C inside the clock: stop, with the last time read
            return self.last_time
        self._clock_failed(None, now)
        return self.last_time

    def read_clock(self, what: str, then: str) -> float:
        """The clock's reading, for what cannot go on without one (a tick, the periodic loop):
        raises `ClockError` (naming ``what``, the clock, its fault and ``then``, what happens
        now) when it fails."""
        now = self.now()
        fault = self.clock_fault
        if fault is not None:
            raise ClockError(f"{what}: {fault}; {then}", self.clock) from fault.__cause__
        return now

    def _clock_failed(self, exc: Exception | None, value: object) -> None:
        clock = self.clock
        if exc is not None:
            fault = ClockError(f"the clock {clock!r} raised {type(exc).__name__}: {exc}", clock)
            fault.__cause__ = exc
        else:
            fault = ClockError(f"the clock {clock!r} read {value!r}, not a finite time", clock)
        if self.clock_fault is None:
            logger.error(
                "%s; the scheduler's time holds at %.3f s until it reads again",
                fault,
                self.last_time,
            )
        self.clock_fault = fault

    def _clock_reads_again(self, now: float) -> None:
        logger.warning("the clock %r reads again (%.3f s)", self.clock, now)
        self.clock_fault = None

    # -- entry and exit --------------------------------------------------------------------------

    async def open(self) -> Backend:
        """On entry: the task group, and the running event loop's backend (`take_backend`)."""
        tg = anyio.create_task_group()
        await tg.__aenter__()
        backend = self.take_backend(current_backend(), tg)
        self.spawn, self.close_spawns = await backend.open_spawner(tg, self.fatal.abort, self.tasks)
        return backend

    def start_tasks(self, clock: Clock) -> None:
        """Once entered: the reactor, and the periodic loop on ``clock`` (if it has a period)."""
        tg = self.tg
        assert tg is not None
        tg.start_soon(self.lifecycle.reactor, name="ivy_async reactor")
        if self.period is not None:
            self.loop_scope = anyio.CancelScope()
            tg.start_soon(self.ticker.periodic, clock, name="ivy_async periodic loop")

    async def shutdown(self) -> None:
        """End every started run (hooks included), withdraw the queued, start nothing; return
        once nothing is owed."""
        self.closing = True
        if self.loop_scope is not None:
            self.loop_scope.cancel()
        lifecycle = self.lifecycle
        lifecycle.cancel_everything()
        ledger = self.ledger
        while True:
            lifecycle.drain_jobs()
            if ledger.owed == 0:
                break
            await ledger.next_quiet()

    async def close(self) -> None:
        """After the shutdown: wait for the tasks still ending, then close the task group."""
        tg = self.tg
        assert tg is not None
        await self.join_tasks()
        try:
            if self.close_spawns is not None:
                await self.close_spawns()
        finally:
            tg.cancel_scope.cancel()
            await tg.__aexit__(None, None, None)

    async def settle(self, caller: Inside | None) -> None:
        """``Scheduler.settle()`` (its checks made), from ``caller``'s code (None: the host)."""
        fatal = self.fatal
        if fatal.exc is not None:  # (no coroutine per call on the hot path)
            await fatal.raise_fatal()
        lifecycle = self.lifecycle
        if caller is not None and caller.strand is not None and caller.run._kernel is self:
            # From a body: every effect but this very slice (see Ledger.settle_inside). A body
            # of another scheduler waits as a hook's task does: its slice is not this one's.
            if await self.ledger.settle_inside(caller.strand, lifecycle.serve_freed):
                lifecycle.raise_failure()
            return
        fatal.host_calls += 1
        token = None if scheduler_var.get() is self.sched else self._be_current()
        try:
            if self.freed:
                lifecycle.serve_freed()
            # The host runs queued jobs itself (Ledger.quiet); a hook's task (no strand) may not.
            if not await self.ledger.quiet(None if caller else lifecycle.drain_jobs):
                await anyio.lowlevel.checkpoint()
        finally:
            fatal.host_calls -= 1
            if token is not None:
                scheduler_var.reset(token)
        if fatal.exc is not None:  # (no coroutine per call on the hot path)
            await fatal.raise_fatal()
        lifecycle.raise_failure()

    async def host_tick(self) -> None:
        """``Scheduler.tick()`` (its checks made): one tick, and what it raises."""
        fatal = self.fatal
        if fatal.exc is not None:  # (no coroutine per call on the hot path)
            await fatal.raise_fatal()
        fatal.host_calls += 1
        token = None if scheduler_var.get() is self.sched else self._be_current()
        try:
            await self.ticker.tick()
        finally:
            fatal.host_calls -= 1
            if token is not None:
                scheduler_var.reset(token)
        if fatal.exc is not None:  # (no coroutine per call on the hot path)
            await fatal.raise_fatal()
        self.lifecycle.raise_failure()

    def _be_current(self) -> contextvars.Token[Scheduler | None]:
        """For a host call, when this scheduler is not ``current_scheduler()`` already (the
        callers test that inline: it is the common case, and costs no call): make it current
        while the call runs, for the user code it runs inline (sync hooks, step programs,
        bindings) and the bodies it starts, even from a task inside another scheduler's block or
        older than this one's. Returns what undoes it."""
        return scheduler_var.set(self.sched)

    def take_backend(self, backend: Backend, tg: anyio.abc.TaskGroup) -> Backend:
        """On entry: the backend's gate, timers, events and cancellation from now on (its
        spawns follow: `open`)."""
        self.backend = backend
        self.tg = tg
        self.cancelled_exc = backend.cancelled_exc()
        self.gate = backend.tick_gate()
        self.timers = backend.timers()
        self.cancel_scope = backend.cancel
        self.new_scope = backend.cancel_scope_class()
        self.call_soon = backend.call_soon()
        self.ledger.event = backend.event
        return backend

    async def join_tasks(self) -> None:
        """At the shutdown, every run ended: wait for the tasks still ending (`tasks`)."""
        if self.backend is not None:
            await self.backend.join(self.tasks)

    def statistics(self, *, bindings: int, closed: bool) -> SchedulerStatistics:
        """Counts of now: ticks, runs, tables and owed work (``Scheduler.statistics``, which
        knows its ``bindings`` and whether it is ``closed``)."""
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
            parked_withdrawn=self.gate.withdrawn,
            sleeping_withdrawn=tables["timers_withdrawn"],
            predicates_withdrawn=tables["predicates_withdrawn"],
            bindings=bindings,
            closing=self.closing and not closed,
            closed=closed,
        )

    # -- the door: what the rest of ivy_async may ask of the kernel -------------------------------

    def add_pre_tick(self, fn: Callable[[], None], *, first: bool = False) -> Callable[[], None]:
        """Call ``fn()`` at the start of every tick, after those added before (``first``: before
        every other, as a replay log's cycle must begin before anything reads an input); returns
        what stops that (idempotent). Bindings, default commands, mirrors and replay use it."""
        remove = listen(self.ticker.pre_tick, fn)
        if first:
            hooks = self.ticker.pre_tick
            hooks.insert(0, hooks.pop())
        return remove

    def pre_tick_hooks(self) -> tuple[Callable[[], None], ...]:
        """The functions called at the start of every tick now, in order."""
        return tuple(self.ticker.pre_tick)

    def start_service(
        self, fn: Callable[..., Coroutine[Any, Any, Any]], *args: Any, name: str
    ) -> None:
        """Start ``fn(*args)`` as a service task of the scheduler (a mirror's publisher): it
        runs no command's code and is cancelled at the shutdown."""
        assert self.tg is not None
        self.tg.start_soon(fn, *args, name=name)

    def accepting(self) -> bool:
        """Open and not shutting down: nothing stops a new run or a handle attaching itself."""
        return self.tg is not None and not self.closing

    def report(self, run: Run, what: str, exc: BaseException) -> None:
        """Log ``exc`` of ``run`` (``what`` happened), emit it, keep it if failures propagate."""
        self.lifecycle.report(run, what, exc)

    def keep_failure(self, exc: BaseException) -> None:
        """Keep ``exc`` for the next host call to raise, if this scheduler propagates failures
        (a binding's predicate that raised, say)."""
        self.lifecycle.keep_failure(exc)

    def abort(self, exc: BaseException, run: Run | None = None) -> None:
        """A base exception (``KeyboardInterrupt``...) was raised in user code: stop everything
        (``run``: the raiser's run, when the raiser is not that run's own task)."""
        self.fatal.abort(exc, run)

    def is_paused(self, run: Run) -> bool:
        """``run`` is suspended: nothing of it executes until it resumes."""
        return run._rec.paused

    def is_finalized(self, run: Run) -> bool:
        """``run``'s end hook has returned and its waiters were told."""
        return run._rec.finalized

    def frames(self, run: Run) -> Sequence[Activation]:
        """``run``'s frames (its children running inline), outermost first, to read (`push_frame`
        and `pop_frame` change them; `watched_frames` tells of each change)."""
        frames = run._rec.frames
        return () if frames is None else frames

    def watched_frames(self, run: Run) -> Frames:
        """``run``'s frames as the object that tells its watchers of each frame that starts or
        ends (the trace recorder watches it), made if the run has none yet."""
        frames = run._rec.frames
        if frames is None:
            frames = run._rec.frames = Frames()
        return frames

    def push_frame(self, run: Run, activation: Activation) -> None:
        """A child starts running inline in ``run``."""
        self.watched_frames(run).append(activation)

    def pop_frame(self, run: Run, activation: Activation) -> None:
        """That child has ended (nothing if it is no longer a frame of ``run``)."""
        frames = run._rec.frames
        if frames is not None and activation in frames:
            frames.remove(activation)

    def strands(self, run: Run) -> list[Strand]:
        """``run``'s body coroutines now (read only: `add_strand`, `drop_strand` change it)."""
        return run._rec.strands

    def add_strand(self, run: Run, strand: Strand) -> None:
        """A new body coroutine of ``run`` (a group's child): it owes its start segment."""
        self.ledger.owe_slice(strand)
        run._rec.strands.append(strand)

    def drop_strand(self, run: Run, strand: Strand) -> None:
        """That coroutine is over: its debts are paid and the run forgets it."""
        self.ledger.pay_slice(strand)
        strands = run._rec.strands
        if strand in strands:
            strands.remove(strand)

    def on_done(self, run: Run, callback: Callable[[], None]) -> Callable[[], None]:
        """Call ``callback()`` when ``run`` is over, before its waiters wake; returns what
        forgets it (a proxy counts its own wake-up so)."""
        return run._on_done(callback)

    def wake_at(self, run: Run) -> float | None:
        """A step program's next wake-up time while it sleeps, else None."""
        return run._rec.wake_at

    def since(self, run: Run) -> float:
        """Scheduler time of ``run``'s last state change."""
        return run._rec.since

    def activation(self, run: Run) -> Activation | None:
        """``run``'s own activation (its command's per-run state) from its start on, else None."""
        return run._rec.activation


def _cancel_now(scope: anyio.CancelScope) -> None:
    scope.cancel()  # pragma: no cover - no body runs before the entry


def _not_entered(*args: Any, **kwargs: Any) -> None:
    raise RuntimeError("the scheduler starts tasks only once it is entered")  # pragma: no cover
