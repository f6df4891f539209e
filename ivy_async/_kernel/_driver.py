"""The driver: runs one body coroutine one slice at a time, and makes suspension real.

Why a driver
------------
A suspended command must execute *no* code until it resumes, including when it was parked in an
await that is not ours (``anyio.sleep``, an ``Event``, a socket read) and that completes during
the suspension. No await can be "paused" from outside, so instead the body coroutine is stepped by
a small delegating driver that sits between it and the event loop: every value the body yields
passes up through the driver unchanged, and every result the event loop sends back passes down
through it. When a result arrives while the run is suspended, the driver *holds* it (a value or an
exception) and waits for the resumption; only then does it hand the result to the body, at the
next tick. The body cannot tell, except that time has passed.

The same vantage point gives the tick its accounting: each time the body yields, a slice has
ended, and if the tick had released that slice, the tick learns it is done.

Invariants
----------
- ``strand.executing`` is true exactly while body code of this strand runs.
- A strand is *counted* when a tick (or a start) has released it and is waiting for its slice;
  the driver pays it to the ledger exactly once, when the slice ends (yield, return or raise).
- While the run is suspended, nothing is sent or thrown into the body.
- The wait for resumption is shielded (trio's cancel-scope stack demands the body's own scopes be
  left alone); ending a suspended run wakes the wait, and the driver delivers the cancellation to
  the body itself with a checkpoint of its own (sending it first if the backend's is still on
  its way).
"""

from __future__ import annotations

import types
from collections.abc import Coroutine, Generator
from time import perf_counter
from typing import TYPE_CHECKING, Any

import anyio
import anyio.lowlevel

from ivy_async._current import Inside, inside, scheduler_var
from ivy_async._enums import RunState

from ._park import RELEASED, TICK

if TYPE_CHECKING:
    from ._core import Kernel
    from ._ledger import Event
    from ._run import Run

__all__ = ["Strand", "drive"]

# Tested by identity: a strand's run is never QUEUED, so these two tell whether it still lives.
_RUNNING = RunState.RUNNING
_SUSPENDED = RunState.SUSPENDED


class Strand:
    """One body coroutine of a run (a run has one, or one per concurrent child)."""

    __slots__ = (
        "counted",
        "executing",
        "gate_abort",
        "hook_counted",
        "hook_owed",
        "park_gen",
        "resume_event",
        "run",
        "task",
    )

    def __init__(self, run: Run) -> None:
        self.run = run
        self.counted = False
        self.executing = False
        # A child's async end hook that this strand's body awaits (``end_frame``) is owed work
        # while it runs, except while the run is suspended: a suspended run owes nothing, and
        # the tick must not wait for a hook whose next result the driver holds.
        self.hook_owed = False
        self.hook_counted = False
        self.park_gen = RELEASED  # the gate's generation it is parked in (see _park)
        # Set while the strand holds a result: the resumption or the run's end sets it.
        # (The scheduler's own event, `Ledger.event`: a plain future's on asyncio.)
        self.resume_event: Event | _Hold | None = None
        self.task: Any = None  # trio: the strand's task, for the gate (see _backends.trio)
        self.gate_abort: Any = None  # trio: its abort function at the gate

    own_task = False
    """A strand with a task of its own, not its run's (a group's child): see `cancel_task`."""

    def cancel_task(self) -> None:
        """The run ended: end this strand's own task at once, if it is not the run's (a
        group's child); the run's own task is ended through the run's scope."""


@types.coroutine
def drive(strand: Strand, coro: Coroutine[Any, Any, Any]) -> Generator[Any, Any, Any]:
    """Step ``coro`` to completion on behalf of ``strand``; see the module docstring."""
    run = strand.run
    rec = run._rec  # the scheduler's record of the run
    kernel = _enter(run, strand)
    gate = kernel.gate
    fast = gate.fast_park()  # the backend's way to park without a generator (asyncio), if any
    join, rejoin = fast if fast is not None else (None, None)
    slow = kernel.slow_threshold
    # Slices are timed only where a slow one is reported: the periodic loop's overrun report
    # names the slowest (a tick by hand reports no overrun). The stall watchdog needs the start.
    timed = kernel.period is not None
    watch = kernel.watch  # the stall watchdog reads what the loop executes from this record
    ledger = kernel.ledger
    clock = perf_counter
    send: Any = None
    error: BaseException | None = None
    started = 0.0
    while True:
        strand.executing = True
        rec.executing += 1
        if watch is not None:
            watch.since = started = clock()
            watch.who = run
        elif timed:
            started = clock()
        try:
            yielded = coro.send(send) if error is None else coro.throw(error)
        except StopIteration as stop:
            return stop.value
        finally:
            # The slice is over however it ended.
            if watch is not None:
                watch.who = None
                if not timed and watch.reported:  # (a read, not a call per slice)
                    watch.flush()  # the stall watchdog reported this slice while it ran
            strand.executing = False
            rec.executing -= 1
            if timed:
                elapsed = clock() - started
                if elapsed > slow:
                    kernel.ticker.note_slow_slice(run, elapsed)
            if strand.counted:
                ledger.pay_slice(strand)
            if rec.suspend_when_quiet and not rec.executing:
                rec.suspend_when_quiet = False
                kernel.lifecycle.run_quiet(run)
        send = None
        error = None
        if yielded is TICK and join is not None:
            # ``await ctx.tick()`` with the backend's fast park (`TickGate.fast_park`): yield
            # what it gives to the event loop, no generator of our own (the hottest path there
            # is: on asyncio, one shared future per tick, awaited by every parked strand).
            token = join(strand)
            while True:
                try:
                    yield token
                    break  # woken normally: released (only a release completes its futures)
                except BaseException as exc:
                    assert rejoin is not None
                    token = rejoin(strand, token, exc)
                    if token is None:  # the strand's own exception: it has left the gate
                        error = exc
                        break
                    if strand.park_gen < 0:  # aimed at another task, and released meanwhile
                        break
        else:
            try:
                if yielded is TICK:  # ``await ctx.tick()``: park at the gate, in this task
                    yield from gate.park(strand)
                else:
                    send = yield yielded
            except BaseException as exc:  # a result like any other: held, forwarded
                error = exc
        if rec.paused:  # woken while suspended: hold the result, execute nothing
            send, error = yield from _hold(strand, send, error)
        state = run.state
        if state is not _RUNNING and state is not _SUSPENDED:  # ended while it waited
            error = yield from _ended(strand, error)


def _enter(run: Run, strand: Strand) -> Kernel:
    """This task runs ``run``'s code from now on (so a tick from here is refused), on
    ``run``'s scheduler: whichever task ran the job that started it (the host of another
    scheduler nested inside this one's block, or a task older than the block), the task copied
    that task's context, and ``current_scheduler()`` must not answer for it. Returns the
    run's kernel."""
    inside.set(Inside(run, strand))
    kernel = run._kernel
    if scheduler_var.get() is not kernel.sched:  # (most often it is: no context entry per run)
        scheduler_var.set(kernel.sched)
    return kernel


@types.coroutine
def _hold(
    strand: Strand, send: Any, error: BaseException | None
) -> Generator[Any, Any, tuple[Any, BaseException | None]]:
    """The driver's hold: ``strand``'s run is suspended and its body's next result (``send``
    or ``error``) has arrived. Execute nothing until the run resumes (then wait for the next
    tick) or ends; return the result to hand the body then."""
    run = strand.run
    rec = run._rec
    ledger = run._kernel.ledger
    while rec.paused:
        ledger.pay_slice(strand)
        strand.resume_event = event = ledger.event()
        with anyio.CancelScope(shield=True):
            yield from event.wait().__await__()
        strand.resume_event = None
        if not run.state.live:
            # Ended while suspended: the task's scope is cancelled; deliver that to the body.
            if error is None:
                error = yield from _cancellation(strand)
            break
        # Resumed: continue where it stopped, at the next tick. The scheduler counted the
        # resumption; it is accounted for once this strand is parked at the gate again (and
        # again after each further resumption that wakes it there before the tick).
        while True:
            ledger.pay_slice(strand)
            try:
                released = yield from _next_tick(strand)
            except BaseException as exc:  # pragma: no cover - a shielded park raises nothing
                send, error = None, exc
                break
            if released or rec.paused or not run.state.live:
                break
        if strand.hook_owed and not rec.paused:
            ledger.owe_hook(strand)  # the held hook goes on: owed again
    return send, error


@types.coroutine
def _ended(
    strand: Strand, error: BaseException | None
) -> Generator[Any, Any, BaseException | None]:
    """``strand``'s run has ended while its body waited: return what to throw into the body
    (``error`` if it already has one, else the cancellation of the run's scope)."""
    tail = strand.run._rec.hook_tail
    if tail is not None:
        # An async end(SUSPENDED) of this run still runs: its finally blocks wait for it (a
        # run's code never overlaps its own hooks).
        with anyio.CancelScope(shield=True):
            yield from tail.wait().__await__()
    if error is None:
        # Ended while its wake-up was already on its way (released by this tick before another
        # slice cancelled it, or a foreign await that completed): the body must not run another
        # slice. Its task's scope is cancelled; deliver that instead.
        error = yield from _cancellation(strand)
    else:
        _sent(strand)  # what the body gets now must meet the run's own cancellation
    return error


def _sent(strand: Strand) -> None:
    """Make sure the cancellation of ``strand``'s ended run has been sent before the body gets
    anything: the backend may send it a moment after the decision (asyncio's comes from a
    callback of the loop, `Backend.cancel`), and a body woken before that must meet it now,
    not run another slice (nor take a cancellation of its own scope for the last word)."""
    scope = strand.run._rec.scope
    if scope is not None and not scope.cancel_called:
        scope.cancel()  # the backend's own, still on its way, then does nothing


@types.coroutine
def _cancellation(strand: Strand) -> Generator[Any, Any, BaseException | None]:
    """The cancellation of ``strand``'s ended run, taken at a checkpoint of the driver's own:
    what to throw into the body, or ``None`` when the body's own shielded scope keeps it out
    (the body then goes on, as it asked)."""
    _sent(strand)
    try:
        yield from anyio.lowlevel.checkpoint().__await__()
    except BaseException as exc:
        return exc
    return None


class _Hold:
    """What the run's end, or a resumption, pulls to wake a strand in `_next_tick`.

    It stands in `Strand.resume_event` (whose ``set()`` both call), so the strand reads as
    held to everyone who asks: it owes no slice until the tick releases it.
    """

    __slots__ = ("scope",)

    def __init__(self, scope: anyio.CancelScope) -> None:
        self.scope = scope

    def set(self) -> None:
        self.scope.cancel()


@types.coroutine
def _next_tick(strand: Strand) -> Generator[Any, Any, bool]:
    """After a resumption: park ``strand`` at the gate until the next tick, shielded from the
    cancel scopes around it; return whether the tick released it (else the hold woke it).

    The shield is for the body's own scopes: a deadline that passed while the run was
    suspended (trio's ``sleep`` is one) leaves its scope cancelled, and an unshielded park would
    take that cancellation at once, so the body would continue during the resuming call
    instead of at the tick, and a value held for it would be dropped for the cancellation. The
    held result goes first; the body meets the pending cancellation at its next await. What
    must reach the strand before the tick, the run's end or another resumption, wakes it
    through `_Hold`; a cancellation from anywhere else is delivered after the tick.
    """
    gate = strand.run._kernel.gate
    released = False
    with anyio.CancelScope(shield=True) as hold:  # swallows its own cancellation: the hold's
        strand.resume_event = _Hold(hold)
        try:
            yield from gate.park_alone(strand)
            released = True
        finally:
            strand.resume_event = None
    return released
