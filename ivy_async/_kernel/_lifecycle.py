"""The life of a run, written in one place: admission, grant, suspension, resumption, the end.

Decisions are synchronous and never run user code: ``schedule``, ``cancel`` and the end of a run
change states and ownership at once (the arbiter decides) and put the work that follows on a FIFO
of *jobs*: begin a run, deliver suspension or end hooks, resume. One reactor task drains the
jobs, so a ``schedule`` called from a hook, a body or a binding is just another decision followed
by more jobs: re-entrancy never recurses. Each queued job is owed work until it has run. The
host's ``settle()`` and ``tick()`` drain the queue themselves before they wait (the same jobs in
the same order, one hop fewer: `ivy_async._kernel._ledger.Ledger.quiet`); a command's own task
never does.

When every run a newcomer displaced has stopped (the handover), the newcomer goes (`go`): a
fresh run is activated and begins, a coroutine body in a task of its own stepped by the driver,
a step program inline, its start segment at once; a suspended run resumes, its resume hooks
first. Ending is one path: `end` decides, the run's hooks follow (in the body's own task, after
its code has left, or as a job for a step program), and `stopped` hands the requirements over
and `finalize` wakes the waiters.

The sections read top to bottom: jobs and the reactor; decisions; suspension; the end;
stopping; starting and resuming.

Invariants
----------
- A run's state is decided before any of its consequences run; once terminal it is off ``live``
  (so scheduling its command again makes a new run) and holds nothing.
- A RUNNING run does not begin or resume until every run it displaced has stopped
  (``pending_preds`` reaches zero): that is the handover. A displaced run owes the ledger from
  the decision (`Lifecycle.drain`) until it has stopped (`Lifecycle.stopped`).
- A run's start segment, and each resumption of its strands, is owed work from the moment it is
  decided until the strand is parked again (the driver pays it).
- A body's end hooks run in its own task, after its code has left (shielded from cancellation),
  and a suspension or resume hook still running goes first.
- While a tick's slices run (``in_step``), freed requirements are collected, and the waiting
  line is served once when they have all parked; outside it, right after each operation.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from time import perf_counter
from typing import TYPE_CHECKING, Any

import anyio

from ivy_async._arbiter import Verdict
from ivy_async._current import inside
from ivy_async._enums import EndCondition, InterruptedBehavior, RunState
from ivy_async._events import (
    Ended,
    Failed,
    HookFailed,
    Queued,
    Rejected,
    Resumed,
    Started,
    Suspended,
)

from ._driver import Strand, drive
from ._hooks import HookCall, end_calls, resume_calls, suspension_calls

if TYPE_CHECKING:
    from ._core import Kernel
    from ._ledger import Event
    from ._run import Run

__all__ = ["Job", "Lifecycle"]

logger = logging.getLogger("ivy_async")

Job = Callable[..., None]

# The states the hot paths test a run against, by identity.
_RUNNING = RunState.RUNNING
_SUSPENDED = RunState.SUSPENDED
_QUEUED = RunState.QUEUED


class Lifecycle:
    """Decides what happens to runs, and runs the jobs that follow (see the module docstring)."""

    __slots__ = ("_here", "_kernel", "_reactor_idle", "failures", "jobs", "propagate_failures")

    def __init__(self, kernel: Kernel, propagate: bool) -> None:
        self._kernel = kernel
        self.jobs: deque[tuple[Job, tuple[Any, ...]]] = deque()
        self._reactor_idle: Event | None = None
        # Set while a body's task, its code and hooks over, drains the jobs its end queued
        # (`_body_task`): the reactor need not be woken for them.
        self._here = False
        self.propagate_failures = propagate
        """Keep command failures (``failures``) for the next host call to raise."""
        self.failures: list[BaseException] = []

    # -- jobs ------------------------------------------------------------------------------------

    def enqueue(self, job: Job, *args: Any) -> None:
        """Queue ``job(*args)`` for the reactor; it is owed work until it has run."""
        self.jobs.append((job, args))
        self._kernel.ledger.owe()  # paid when the job has run (drain_jobs)
        if self._here:
            return  # drained where it was queued, right after (see _body_task)
        idle = self._reactor_idle
        if idle is not None:
            self._reactor_idle = None
            soon = self._kernel.call_soon
            if soon is None:
                idle.set()
            else:
                # Woken from the loop's next round, if the jobs are still there then: the host
                # queued them most often, and its settle() or tick() runs them before that.
                soon(self._wake_reactor, idle)
        elif self._kernel.closing:
            self._kernel.ledger.nudge()  # the shutdown drains the jobs itself

    def drain_jobs(self) -> None:
        """Run every queued job, in order, each paid however it ends."""
        kernel = self._kernel
        jobs = self.jobs
        while jobs:
            job, args = jobs.popleft()
            try:
                job(*args)
                if kernel.freed:  # (no call after the many jobs that free nothing)
                    self.serve_freed()
            except Exception:  # pragma: no cover - a bug in ivy_async itself
                logger.exception("ivy_async internal error in %s", job)
            except BaseException as exc:
                if isinstance(exc, kernel.cancelled_exc):
                    raise
                kernel.fatal.abort(exc)
            finally:
                kernel.ledger.pay()

    def _wake_reactor(self, idle: Event) -> None:
        if self.jobs:
            idle.set()
        elif self._reactor_idle is None:
            self._reactor_idle = idle  # run meanwhile: the reactor sleeps on

    async def reactor(self) -> None:
        """The reactor task: drain the jobs, then sleep until the next one."""
        make_event = self._kernel.ledger.event
        while True:
            self.drain_jobs()
            self._reactor_idle = event = make_event()
            await event.wait()

    # -- decisions -------------------------------------------------------------------------------

    def admit(self, run: Run, now: float, observed: bool) -> None:
        """Decide a newly scheduled ``run`` (at ``now``): rejected, queued, or granted
        (displacing holders). ``observed``: the events reach someone (asked once by the
        caller, for the whole decision)."""
        kernel = self._kernel
        events = kernel.events
        if kernel.closing:
            run.state = RunState.REJECTED
            if observed:
                events.emit(Rejected(now, run, by=None))
            self.finalize(run)
            return
        verdict, holders = kernel.arbiter.decide(run)
        if verdict is Verdict.REJECT:
            run.state = RunState.REJECTED
            run.blocked_by = max(holders, key=lambda h: h._priority)
            if observed:
                events.emit(Rejected(now, run, by=run.blocked_by))
            self.finalize(run)
            return
        kernel.live[run.command] = run
        if verdict is Verdict.QUEUE:
            run.blocked_by = max(holders, key=lambda h: h._priority)
            kernel.arbiter.enqueue(run)
            if observed:
                events.emit(Queued(now, run, behind=run.blocked_by))
            return
        for holder in holders:
            if holder.command.interrupted is InterruptedBehavior.SUSPEND:
                self.suspend(holder, by=run, now=now, observed=observed)
            else:
                self.end(
                    holder,
                    RunState.INTERRUPTED,
                    EndCondition.INTERRUPTED,
                    by=run,
                    now=now,
                    observed=observed,
                )
        self.grant(run, now, observed)
        if kernel.freed:
            self.serve_freed()

    def serve_freed(self) -> None:
        """Serve the waiting line for the requirements freed so far (not during a tick's slices)."""
        kernel = self._kernel
        if not kernel.freed or kernel.in_step:
            return
        freed, kernel.freed = kernel.freed, []
        if kernel.closing:
            return
        for run in kernel.arbiter.serve(freed):
            self.grant(run)

    def grant(self, run: Run, now: float | None = None, observed: bool | None = None) -> None:
        """``run`` gets its requirements: it begins or resumes once its predecessors stopped
        (``observed``: whether the events reach anyone, if the caller asked already)."""
        kernel = self._kernel
        resuming = run.state is RunState.SUSPENDED
        run.state = RunState.RUNNING
        run._rec.since = now = kernel.now() if now is None else now
        run._rec.epoch += 1
        run.blocked_by = None
        epoch = run._rec.epoch
        preds = kernel.arbiter.claim(run, run._rec.draining)
        run._rec.pending_preds = len(preds)
        for pred in preds:
            if pred._rec.drain_waiters is None:
                pred._rec.drain_waiters = []
            pred._rec.drain_waiters.append((run, epoch))
        if resuming and run._rec.begun and (kernel.events if observed is None else observed):
            kernel.events.emit(Resumed(now, run))
        if not preds:
            self.enqueue(self.go, run, epoch)

    def drain(self, run: Run) -> None:
        """``run`` was displaced: it owes the ledger until it has stopped (`stopped`)."""
        if not run._rec.draining:
            run._rec.draining = True
            self._kernel.ledger.owe()

    def _stop_program(self, run: Run) -> None:
        """A step program that stops executing: off the step list and the timers."""
        kernel = self._kernel
        kernel.step_active.pop(run, None)
        if run._rec.timer is not None:
            kernel.timers.cancel(run._rec.timer)
            run._rec.timer = None

    def suspend(
        self, run: Run, by: Run | None, now: float | None = None, observed: bool | None = None
    ) -> None:
        """Decide that ``run`` is suspended; its suspension hooks follow as a job
        (``observed``: whether the events reach anyone, if the caller asked already)."""
        kernel = self._kernel
        run.state = RunState.SUSPENDED
        run._rec.since = now = kernel.now() if now is None else now
        run._rec.epoch += 1
        run._rec.paused = True
        kernel.freed.extend(kernel.arbiter.release(run, keep_draining=run._rec.begun))
        kernel.arbiter.enqueue(run)
        if kernel.events if observed is None else observed:
            kernel.events.emit(Suspended(now, run, by=by))
        if not run._rec.begun:
            return
        self.drain(run)
        if run._rec.activation is not None and run._rec.activation.program is not None:
            self._stop_program(run)
        ledger = kernel.ledger
        for strand in run._rec.strands:
            ledger.pay_hook(strand)  # a suspended run owes nothing (see Hooks.await_hook)
        if run._rec.executing:
            run._rec.suspend_when_quiet = True
        else:
            self.enqueue(self._suspension_hooks, run)

    def run_quiet(self, run: Run) -> None:
        """The driver says ``run`` left its slice: its pending suspension hook may run now."""
        self.enqueue(self._suspension_hooks, run)

    def cancel_run(self, run: Run) -> None:
        """End ``run``: CANCELLED if queued, INTERRUPTED if it started."""
        if run.state is RunState.QUEUED:
            self.end(run, RunState.CANCELLED, None)
        elif run.state.live:
            self.end(run, RunState.INTERRUPTED, EndCondition.INTERRUPTED)

    def cancel_everything(self) -> None:
        """End every live run at once, the queued first; no waiter starts or resumes for it."""
        runs = list(self._kernel.live.values())
        for run in runs:
            if run.state is RunState.QUEUED:
                self.cancel_run(run)
        for run in runs:
            self.cancel_run(run)
        self.serve_freed()

    def end(
        self,
        run: Run,
        state: RunState,
        condition: EndCondition | None,
        by: Run | None = None,
        from_task: bool = False,
        now: float | None = None,
        observed: bool | None = None,
    ) -> None:
        """Decide that ``run`` ends (at ``now``, the scheduler's time if not given); its hooks
        follow (in its task, or as a job). ``observed``: whether the events reach anyone, if
        the caller asked already."""
        kernel = self._kernel
        prev = run.state
        if prev is not _RUNNING and prev is not _SUSPENDED and prev is not _QUEUED:
            return  # over already
        run.state = state
        run._rec.since = now = kernel.now() if now is None else now
        run._rec.epoch += 1
        run._rec.end_condition = condition
        if kernel.live.get(run.command) is run:
            del kernel.live[run.command]
        if prev is not RunState.RUNNING:
            kernel.arbiter.withdraw(run)
        else:
            kernel.freed.extend(kernel.arbiter.release(run, keep_draining=run._rec.begun))
        run._rec.paused = False
        if kernel.events if observed is None else observed:
            event = Ended(now, run, state=state, condition=condition, by=by)
            kernel.events.emit(event)
        if not run._rec.begun:
            if not run._rec.task_spawned:
                self.finalize(run)
            return  # the task, when it starts, sees the run is over and finalizes it
        self.drain(run)
        activation = run._rec.activation
        assert activation is not None
        if activation.program is not None:
            self._stop_program(run)
            self.enqueue(self._step_end_hooks, run)
            return
        for strand in run._rec.strands:
            if strand.resume_event is not None:
                strand.resume_event.set()
            if strand.own_task and not from_task:
                strand.cancel_task()  # a group's child strand: its own task ends at once
        if not from_task and run._rec.scope is not None:
            kernel.cancel_scope(run._rec.scope)

    def fail(self, run: Run, exc: BaseException, from_task: bool = True) -> None:
        """``run``'s code raised ``exc``: it fails (reported; only reported if already ended)."""
        if not run.state.live:
            self.report(run, "while ending", exc)
            return
        run.exception = exc
        self.report(run, "failed", exc)
        events = self._kernel.events
        if events:
            events.emit(
                Failed(
                    self._kernel.now(),
                    run,
                    exception=exc,
                    where=run._scheduled_at,
                    origin=run.command.origin,
                )
            )
        self.end(run, RunState.FAILED, EndCondition.ERROR, from_task=from_task)

    def report(self, run: Run, what: str, exc: BaseException) -> None:
        """Log ``exc`` of ``run`` (``what`` happened), emit it, and keep it if propagating."""
        logger.error(
            "command %r %s: %s: %s (scheduled at %s, created at %s)",
            run.command.name,
            what,
            type(exc).__name__,
            exc,
            run._scheduled_at,
            run.command.origin,
            exc_info=exc if isinstance(exc, Exception) else None,  # Ctrl+C needs no traceback
        )
        events = self._kernel.events
        if what != "failed" and events:
            events.emit(HookFailed(self._kernel.now(), run, what=what, exception=exc))
        if isinstance(exc, Exception):
            self.keep_failure(exc)  # a BaseException is raised as itself (see Fatal)

    def keep_failure(self, exc: BaseException) -> None:
        """Keep ``exc`` for the next host call to raise, if failures propagate."""
        if self.propagate_failures:
            self.failures.append(exc)

    def raise_failure(self) -> None:
        """Raise the first failure kept (``propagate_failures``), forgetting the rest."""
        if self.failures:
            exc = self.failures[0]
            self.failures.clear()
            raise exc

    # -- stopping: the hooks that end or suspend a run -----------------------------------------

    def _suspension_hooks(self, run: Run) -> None:
        if not run.state.live or not run._rec.draining:
            return  # ended meanwhile: the terminal path stops it
        calls: list[HookCall] = []
        if not run._rec.hooks_suspended:
            run._rec.hooks_suspended = True
            activation = run._rec.activation
            assert activation is not None
            calls = suspension_calls(activation, run._rec.frames or ())
        self._kernel.hooks.then(run, calls, self._suspension_done)

    def _suspension_done(self, run: Run) -> None:
        if run.state.live and run._rec.draining:
            self.stopped(run, terminal=False)

    def _step_end_hooks(self, run: Run) -> None:
        self._kernel.hooks.then(run, self.terminal_calls(run), self._stopped_terminal)

    def terminal_calls(self, run: Run) -> list[HookCall]:
        activation = run._rec.activation
        assert activation is not None
        return end_calls(
            activation, run._rec.end_condition or EndCondition.INTERRUPTED, frame=False
        )

    def _stopped_terminal(self, run: Run) -> None:
        self.stopped(run, terminal=True)
        if self._kernel.freed:
            self.serve_freed()

    # -- stopping --------------------------------------------------------------------------------

    def stopped(self, run: Run, terminal: bool) -> None:
        """``run`` has stopped executing: release the handover to whoever waits for it.

        The newcomers' starts are queued before the stopped run's debt is paid, so the count
        does not touch zero in between (a waiter woken for that would only wait again)."""
        rec = run._rec
        self._kernel.arbiter.stopped(run)
        waiters, rec.drain_waiters = rec.drain_waiters, None
        for waiter, epoch in waiters or ():
            if waiter._rec.epoch == epoch:
                waiter._rec.pending_preds -= 1
                if waiter._rec.pending_preds == 0:
                    self.enqueue(self.go, waiter, epoch)
        if rec.draining:
            rec.draining = False
            self._kernel.ledger.pay()  # owed since it began to drain (drain)
        if terminal:
            self.finalize(run)

    def finalize(self, run: Run) -> None:
        """``run`` is over for good: drop its frames and strands, wake its waiters."""
        run._rec.finalized = True
        run._rec.strands.clear()
        if run._rec.frames is not None:
            run._rec.frames.clear()
        if run._rec.done_event is not None:
            run._rec.done_event.set()

    # -- starting and resuming: the job that follows once a run may go ---------------------

    def go(self, run: Run, epoch: int) -> None:
        """All predecessors stopped: begin a fresh run, or resume a suspended one."""
        if run._rec.epoch != epoch or run.state is not RunState.RUNNING:
            return
        if run._rec.begun:
            self._resume(run, epoch)
            return
        run._rec.paused = False  # suspended before it began: nothing to hold, it simply begins now
        if run._rec.task_spawned:
            return  # its task has not run yet: it begins when it does, now that it may
        kernel = self._kernel
        held = kernel.record.enter(run, "start")  # a lazy command's factory runs here
        try:
            activation = run.command._activate(run)
        except BaseException as exc:
            kernel.fatal.raised(run, exc)
            return
        finally:
            kernel.record.leave(held)
        run._rec.activation = activation
        if kernel.events:
            kernel.events.emit(Started(kernel.now(), run))
        if activation.body is not None:
            strand = Strand(run)
            kernel.ledger.owe_slice(strand)  # the start segment
            run._rec.strands.append(strand)
            run._rec.task_spawned = True
            kernel.spawn(self._body_task, run, strand, name=f"ivy_async: {run.command.name}")
            return
        self._start_program(run)

    def _start_program(self, run: Run) -> None:
        """A step program's start segment, inline."""
        kernel = self._kernel
        activation = run._rec.activation
        assert activation is not None
        program = activation.program
        assert program is not None
        run._rec.begun = True
        ticker = kernel.ticker
        started = perf_counter()
        held = kernel.record.enter(run, "start")
        try:
            result = program.start()
        except BaseException as exc:
            kernel.fatal.raised(run, exc)
            return
        finally:
            kernel.record.leave(held)
            elapsed = perf_counter() - started
            if elapsed > ticker.slow_threshold:
                ticker.note_slow_slice(run, elapsed)
        ticker.after_step(run, result)

    async def _body_task(self, run: Run, strand: Strand) -> None:
        """A coroutine body's task: its start segment, its slices, then its end hooks."""
        kernel = self._kernel
        state = run.state
        if state is not _RUNNING and state is not _SUSPENDED:  # ended before its task ran
            kernel.ledger.pay_slice(strand)
            self.finalize(run)  # no hooks at all
            return
        if state is _SUSPENDED:  # suspended before its task ran: begin when resumed
            kernel.ledger.pay_slice(strand)
            run._rec.strands.remove(strand)
            run._rec.task_spawned = False
            return
        run._rec.begun = True
        activation = run._rec.activation
        assert activation is not None
        assert activation.body is not None
        outer: BaseException | None = None
        try:
            with kernel.new_scope() as scope:
                run._rec.scope = scope
                await drive(strand, activation.body(kernel.make_context(run, strand)))
        except kernel.cancelled_exc as exc:  # cancelled from outside the scheduler
            outer = exc
            self.end(run, RunState.INTERRUPTED, EndCondition.INTERRUPTED, from_task=True)
        except BaseException as exc:
            kernel.fatal.raised(run, exc)
        else:
            self.end(run, RunState.FINISHED, EndCondition.NATURALLY, from_task=True)
        kernel.ledger.pay_slice(strand)  # (the driver has paid it on every exit)
        await self._end_hooks(run)
        if outer is not None or kernel.fatal.exc is not None:
            # Cancelled from outside, or the program is stopping: the reactor (or the
            # shutdown) takes what follows, in its own time.
            self.stopped(run, terminal=True)
            self.serve_freed()
            if outer is not None:
                raise outer
            return
        # The run's code and hooks are over: this task is as free of command code as the
        # reactor, so it runs what the end queued (the newcomer's start, most often) itself,
        # in order, with no hop to the reactor task.
        inside.set(None)
        self._here = True
        try:
            self.stopped(run, terminal=True)
            if kernel.freed:
                self.serve_freed()
            self.drain_jobs()
        finally:
            self._here = False

    async def _end_hooks(self, run: Run) -> None:
        """A body's end hooks, in its own task once its code has left, shielded from
        cancellation while they await (a sync hook awaits nothing: no scope for it)."""
        hooks = self._kernel.hooks
        tail = run._rec.hook_tail
        if tail is None:
            pending = hooks.call(run, self.terminal_calls(run))
            if not pending:
                return
            with anyio.CancelScope(shield=True):
                await hooks.await_all(run, pending)
            return
        with anyio.CancelScope(shield=True):
            await tail.wait()  # a suspension or resume hook still running goes first
            await hooks.await_all(run, hooks.call(run, self.terminal_calls(run)))

    def _resume(self, run: Run, epoch: int) -> None:
        """Resume a suspended run: its resume hooks, then its strands and program go on."""
        kernel = self._kernel
        calls: list[HookCall] = []
        if run._rec.hooks_suspended:
            run._rec.hooks_suspended = False
            activation = run._rec.activation
            assert activation is not None
            calls = resume_calls(activation, run._rec.frames or ())

        def unpause(run: Run) -> None:
            if run._rec.epoch != epoch or run.state is not RunState.RUNNING:
                return
            run._rec.paused = False
            ledger = kernel.ledger
            for strand in run._rec.strands:
                if strand.resume_event is not None:
                    ledger.owe_slice(strand)  # owed: until it is parked at the gate again
                    strand.resume_event.set()
                elif strand.hook_owed:
                    ledger.owe_hook(strand)  # its hook, not held meanwhile, is owed again
            activation = run._rec.activation
            if activation is not None and activation.program is not None:
                wake_at = run._rec.wake_at
                if wake_at is None or wake_at <= kernel.now():
                    kernel.step_active[run] = None
                else:
                    run._rec.timer = kernel.timers.wake_run_at(run, wake_at)

        kernel.hooks.then(run, calls, unpause)
