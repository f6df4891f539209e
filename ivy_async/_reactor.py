"""The life of a run: decisions, the jobs that follow them, and the reactor that drains the jobs.

Decisions are synchronous and never run user code: ``schedule``, ``cancel`` and the end of a run
change states and ownership at once (the arbiter decides) and put the work that follows on a FIFO
of *jobs*: begin a run, deliver suspension or end hooks, resume. One reactor task drains the
jobs, so a ``schedule`` called from a hook, a body or a binding is just another decision followed
by more jobs: re-entrancy never recurses. Each queued job is owed work until it has run. The
host's ``settle()`` and ``tick()`` drain the queue themselves before they wait (the same jobs in
the same order, one hop fewer: `ivy_async._ledger.Ledger.quiet`); a command's own task never
does.

Invariants
----------
- A run's state is decided before any of its consequences run; once terminal it is off ``live``
  (so scheduling its command again makes a new run) and holds nothing.
- A RUNNING run does not begin or resume until every run it displaced has stopped
  (``_pending_preds`` reaches zero): that is the handover. A displaced run owes the ledger from
  the decision (`Lifecycle.drain`) until it has stopped (`Lifecycle.stopped`).
- While a tick's slices run (``in_step``), freed requirements are collected, and the waiting
  line is served once when they have all parked; outside it, right after each operation.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ._arbiter import Verdict
from ._enums import EndCondition, InterruptedBehavior, RunState
from ._events import Ended, Failed, HookFailed, Queued, Rejected, Resumed, Suspended
from ._hooks import HookCall, end_calls, suspension_calls

if TYPE_CHECKING:
    from ._core import Core
    from ._ledger import Event
    from ._run import Run

__all__ = ["Job", "Lifecycle"]

logger = logging.getLogger("ivy_async")

Job = Callable[..., None]


class Lifecycle:
    """Decides what happens to runs, and runs the jobs that follow (see the module docstring)."""

    __slots__ = ("_core", "_reactor_idle", "failures", "jobs", "propagate")

    def __init__(self, core: Core, propagate: bool) -> None:
        self._core = core
        self.jobs: deque[tuple[Job, tuple[Any, ...]]] = deque()
        self._reactor_idle: Event | None = None
        self.propagate = propagate
        """Keep command failures (``failures``) for the next host call to raise."""
        self.failures: list[BaseException] = []

    # -- jobs ------------------------------------------------------------------------------------

    def enqueue(self, job: Job, *args: Any) -> None:
        """Queue ``job(*args)`` for the reactor; it is owed work until it has run."""
        self.jobs.append((job, args))
        self._core.ledger.owe()  # paid when the job has run (drain_jobs)
        idle = self._reactor_idle
        if idle is not None:
            self._reactor_idle = None
            idle.set()
        elif self._core.closing:
            self._core.ledger.nudge()  # the shutdown drains the jobs itself

    def drain_jobs(self) -> None:
        """Run every queued job, in order, each paid however it ends."""
        core = self._core
        jobs = self.jobs
        while jobs:
            job, args = jobs.popleft()
            try:
                job(*args)
                self.serve_freed()
            except Exception:  # pragma: no cover - a bug in ivy_async itself
                logger.exception("ivy_async internal error in %s", job)
            except BaseException as exc:
                if isinstance(exc, core.cancelled_exc):
                    raise
                core.fatal.abort(exc)
            finally:
                core.ledger.pay()

    async def reactor(self) -> None:
        """The reactor task: drain the jobs, then sleep until the next one."""
        make_event = self._core.ledger.event
        while True:
            self.drain_jobs()
            self._reactor_idle = event = make_event()
            await event.wait()

    # -- decisions -------------------------------------------------------------------------------

    def admit(self, run: Run) -> None:
        """Decide a newly scheduled ``run``: rejected, queued, or granted (displacing holders)."""
        core = self._core
        events = core.events
        sched = core.sched
        if core.closing:
            run.state = RunState.REJECTED
            if events:
                events.emit(Rejected(sched.time, run, by=None))
            self.finalize(run)
            return
        verdict, holders = core.arbiter.decide(run)
        if verdict is Verdict.REJECT:
            run.state = RunState.REJECTED
            run.blocked_by = max(holders, key=lambda h: h._priority)
            if events:
                events.emit(Rejected(sched.time, run, by=run.blocked_by))
            self.finalize(run)
            return
        core.live[run.command] = run
        if verdict is Verdict.QUEUE:
            run.blocked_by = max(holders, key=lambda h: h._priority)
            core.arbiter.enqueue(run)
            if events:
                events.emit(Queued(sched.time, run, behind=run.blocked_by))
            return
        for holder in holders:
            if holder.command.interrupted is InterruptedBehavior.SUSPEND:
                self.suspend(holder, by=run)
            else:
                self.end(holder, RunState.INTERRUPTED, EndCondition.INTERRUPTED, by=run)
        self.grant(run)
        self.serve_freed()

    def serve_freed(self) -> None:
        """Serve the waiting line for the requirements freed so far (not during a tick's slices)."""
        core = self._core
        if not core.freed or core.in_step:
            return
        freed, core.freed = core.freed, []
        if core.closing:
            return
        for run in core.arbiter.serve(freed):
            self.grant(run)

    def grant(self, run: Run) -> None:
        """``run`` gets its requirements: it begins or resumes once its predecessors stopped."""
        core = self._core
        resuming = run.state is RunState.SUSPENDED
        run.state = RunState.RUNNING
        run._rec.since = core.sched.time
        run._rec.epoch += 1
        run.blocked_by = None
        epoch = run._rec.epoch
        preds = core.arbiter.claim(run)
        run._rec.pending_preds = len(preds)
        for pred in preds:
            if pred._rec.drain_waiters is None:
                pred._rec.drain_waiters = []
            pred._rec.drain_waiters.append((run, epoch))
        if resuming and run._rec.begun and core.events:
            core.events.emit(Resumed(core.sched.time, run))
        if not preds:
            self.enqueue(self._core.starter.go, run, epoch)

    def drain(self, run: Run) -> None:
        """``run`` was displaced: it owes the ledger until it has stopped (`stopped`)."""
        if not run._rec.draining:
            run._rec.draining = True
            self._core.ledger.owe()

    def _stop_program(self, run: Run) -> None:
        """A step program that stops executing: off the step list and the timers."""
        core = self._core
        core.step_active.pop(run, None)
        if run._rec.timer is not None:
            core.timers.cancel(run._rec.timer)
            run._rec.timer = None

    def suspend(self, run: Run, by: Run | None) -> None:
        """Decide that ``run`` is suspended; its suspension hooks follow as a job."""
        core = self._core
        run.state = RunState.SUSPENDED
        run._rec.since = core.sched.time
        run._rec.epoch += 1
        run._rec.paused = True
        core.freed.extend(core.arbiter.release(run, keep_draining=run._rec.begun))
        core.arbiter.enqueue(run)
        if core.events:
            core.events.emit(Suspended(core.sched.time, run, by=by))
        if not run._rec.begun:
            return
        self.drain(run)
        if run._rec.activation is not None and run._rec.activation.program is not None:
            self._stop_program(run)
        ledger = core.ledger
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
        runs = list(self._core.live.values())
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
    ) -> None:
        """Decide that ``run`` ends; its hooks follow (in its task, or as a job)."""
        core = self._core
        prev = run.state
        if not prev.live:
            return
        run.state = state
        run._rec.since = core.sched.time
        run._rec.epoch += 1
        run._rec.end_condition = condition
        if core.live.get(run.command) is run:
            del core.live[run.command]
        if prev is not RunState.RUNNING:
            core.arbiter.withdraw(run)
        else:
            core.freed.extend(core.arbiter.release(run, keep_draining=run._rec.begun))
        run._rec.paused = False
        if core.events:
            event = Ended(core.sched.time, run, state=state, condition=condition, by=by)
            core.events.emit(event)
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
            if not from_task:
                strand.cancel_task()  # a group's child strand: its own task ends at once
        if not from_task and run._rec.scope is not None:
            run._rec.scope.cancel()

    def fail(self, run: Run, exc: BaseException, from_task: bool = True) -> None:
        """``run``'s code raised ``exc``: it fails (reported; only reported if already ended)."""
        if not run.state.live:
            self.report(run, "while ending", exc)
            return
        run.exception = exc
        self.report(run, "failed", exc)
        events = self._core.events
        if events:
            events.emit(
                Failed(
                    self._core.sched.time,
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
        events = self._core.events
        if what != "failed" and events:
            events.emit(HookFailed(self._core.sched.time, run, what=what, exception=exc))
        if self.propagate and isinstance(exc, Exception):
            self.failures.append(exc)  # a BaseException is raised as itself (see Fatal)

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
            calls = suspension_calls(activation, run._rec.frames)
        self._core.hooks.then(run, calls, self._suspension_done)

    def _suspension_done(self, run: Run) -> None:
        if run.state.live and run._rec.draining:
            self.stopped(run, terminal=False)

    def _step_end_hooks(self, run: Run) -> None:
        self._core.hooks.then(run, self.terminal_calls(run), self._stopped_terminal)

    def terminal_calls(self, run: Run) -> list[HookCall]:
        activation = run._rec.activation
        assert activation is not None
        return end_calls(
            activation, run._rec.end_condition or EndCondition.INTERRUPTED, frame=False
        )

    def _stopped_terminal(self, run: Run) -> None:
        self.stopped(run, terminal=True)
        self.serve_freed()

    # -- stopping --------------------------------------------------------------------------------

    def stopped(self, run: Run, terminal: bool) -> None:
        """``run`` has stopped executing: release the handover to whoever waits for it."""
        if run._rec.draining:
            run._rec.draining = False
            self._core.ledger.pay()  # owed since it began to drain (drain)
        self._core.arbiter.stopped(run)
        waiters, run._rec.drain_waiters = run._rec.drain_waiters, None
        for waiter, epoch in waiters or ():
            if waiter._rec.epoch == epoch:
                waiter._rec.pending_preds -= 1
                if waiter._rec.pending_preds == 0:
                    self.enqueue(self._core.starter.go, waiter, epoch)
        if terminal:
            self.finalize(run)

    def finalize(self, run: Run) -> None:
        """``run`` is over for good: drop its frames and strands, wake its waiters."""
        run._rec.finalized = True
        run._rec.strands.clear()
        run._rec.frames.clear()
        if run._rec.done_event is not None:
            run._rec.done_event.set()
