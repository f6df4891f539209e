"""Starting a run, and resuming one: the job that follows once a run may go.

When every run a newcomer displaced has stopped (the handover), `Lifecycle` queues `Starter.go`.
A fresh run is activated (its command makes its per-run state) and begins: a coroutine body in a
task of its own, stepped by the driver; a step program inline, its start segment at once. A
suspended run resumes: its resume hooks first, then its held strands and its program go on from
the next tick.

Invariants
----------
- A run's start segment, and each resumption of its strands, is owed work from the moment it is
  decided until the strand is parked again (the driver pays it).
- A body's end hooks run in its own task, after its code has left (shielded from cancellation),
  and a suspension or resume hook still running goes first.
"""

from __future__ import annotations

from time import perf_counter
from typing import TYPE_CHECKING

import anyio

from ._context import Context
from ._driver import Strand, drive
from ._enums import EndCondition, RunState
from ._events import Started
from ._hooks import HookCall, resume_calls

if TYPE_CHECKING:
    from ._core import Core
    from ._run import Run

__all__ = ["Starter"]


class Starter:
    """Begins runs and resumes them (see the module docstring)."""

    __slots__ = ("_core",)

    def __init__(self, core: Core) -> None:
        self._core = core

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
        core = self._core
        held = core.record.enter(run, "start")  # a lazy command's factory runs here
        try:
            activation = run.command._activate(run)
        except BaseException as exc:
            core.fatal.raised(run, exc)
            return
        finally:
            core.record.leave(held)
        run._rec.activation = activation
        if core.events:
            core.events.emit(Started(core.sched.time, run))
        if activation.body is not None:
            strand = Strand(run)
            core.ledger.owe_slice(strand)  # the start segment
            run._rec.strands.append(strand)
            run._rec.task_spawned = True
            spawn = core.spawn
            assert spawn is not None
            spawn(self._body_task, run, strand, name=f"ivy_async: {run.command.name}")
            return
        self._start_program(run)

    def _start_program(self, run: Run) -> None:
        """A step program's start segment, inline."""
        core = self._core
        activation = run._rec.activation
        assert activation is not None
        program = activation.program
        assert program is not None
        run._rec.begun = True
        ticker = core.ticker
        started = perf_counter()
        held = core.record.enter(run, "start")
        try:
            result = program.start()
        except BaseException as exc:
            core.fatal.raised(run, exc)
            return
        finally:
            core.record.leave(held)
            elapsed = perf_counter() - started
            if elapsed > ticker.slow_threshold:
                ticker.note_slow_slice(run, elapsed)
        ticker.after_step(run, result)

    async def _body_task(self, run: Run, strand: Strand) -> None:
        """A coroutine body's task: its start segment, its slices, then its end hooks."""
        core = self._core
        lifecycle = core.lifecycle
        if not run.state.live:  # ended before its task ever ran: no hooks at all
            core.ledger.pay_slice(strand)
            lifecycle.finalize(run)
            return
        if run.state is RunState.SUSPENDED:  # suspended before its task ran: begin when resumed
            core.ledger.pay_slice(strand)
            run._rec.strands.remove(strand)
            run._rec.task_spawned = False
            return
        run._rec.begun = True
        activation = run._rec.activation
        assert activation is not None
        assert activation.body is not None
        outer: BaseException | None = None
        try:
            with anyio.CancelScope() as scope:
                run._rec.scope = scope
                await drive(strand, activation.body(Context(run, strand)))
        except core.cancelled_exc as exc:  # cancelled from outside the scheduler
            outer = exc
            if run.state.live:
                lifecycle.end(run, RunState.INTERRUPTED, EndCondition.INTERRUPTED, from_task=True)
        except BaseException as exc:
            core.fatal.raised(run, exc)
        else:
            if run.state.live:
                lifecycle.end(run, RunState.FINISHED, EndCondition.NATURALLY, from_task=True)
        core.ledger.pay_slice(strand)  # (the driver has paid it on every exit)
        with anyio.CancelScope(shield=True):
            tail = run._rec.hook_tail
            if tail is not None:  # a suspension or resume hook still running goes first
                await tail.wait()
            hooks = core.hooks
            await hooks.await_all(run, hooks.call(run, lifecycle.terminal_calls(run)))
        lifecycle.stopped(run, terminal=True)
        lifecycle.serve_freed()
        if outer is not None:
            raise outer

    def _resume(self, run: Run, epoch: int) -> None:
        """Resume a suspended run: its resume hooks, then its strands and program go on."""
        core = self._core
        calls: list[HookCall] = []
        if run._rec.hooks_suspended:
            run._rec.hooks_suspended = False
            activation = run._rec.activation
            assert activation is not None
            calls = resume_calls(activation, run._rec.frames)

        def unpause(run: Run) -> None:
            if run._rec.epoch != epoch or run.state is not RunState.RUNNING:
                return
            run._rec.paused = False
            ledger = core.ledger
            for strand in run._rec.strands:
                if strand.resume_event is not None:
                    ledger.owe_slice(strand)  # owed: until it is parked at the gate again
                    strand.resume_event.set()
                elif strand.hook_owed:
                    ledger.owe_hook(strand)  # its hook, not held meanwhile, is owed again
            activation = run._rec.activation
            if activation is not None and activation.program is not None:
                wake_at = run._rec.wake_at
                if wake_at is None or wake_at <= core.sched.time:
                    core.step_active[run] = None
                else:
                    run._rec.timer = core.timers.wake_run_at(run, wake_at)

        core.hooks.then(run, calls, unpause)
