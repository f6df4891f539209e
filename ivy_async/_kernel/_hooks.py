"""Hook sequencing: a run's suspension, resume and end hooks, in order, never overlapping.

A hook is called where it is decided; an awaitable it returns is awaited afterwards, bounded by
``hook_timeout``, as owed work. A run has one *line* of hooks (`Run._hook_tail` is its end): hooks
decided while an async hook of the same run still runs wait their turn in a task of their own, so
a run's hooks never overlap and run in the order they were decided.

The calls are `HookCall` records: the label a failure is reported under, the function, its
arguments, and whether the call belongs to a suspension or a resumption (``passing``). Once the
run has ended, the passing calls not yet begun are skipped: only its terminal end follows.
"""

from __future__ import annotations

import inspect
from collections.abc import Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Any

import anyio

from ivy_async._current import Inside, inside, scheduler_var
from ivy_async._enums import EndCondition
from ivy_async._errors import HookTimeoutError

if TYPE_CHECKING:
    from ivy_async._command import Activation

    from ._core import Kernel
    from ._driver import Strand
    from ._run import Run

__all__ = [
    "HookCall",
    "Hooks",
    "Pending",
    "end_calls",
    "resume_calls",
    "suspension_calls",
]


class HookCall:
    """One hook to call: ``fn(*args)``, reported as ``label``; ``passing`` for a suspension's or a
    resumption's (skipped once the run has ended)."""

    __slots__ = ("args", "fn", "label", "passing")

    def __init__(
        self, label: str, fn: Callable[..., Any], args: tuple[Any, ...] = (), passing: bool = False
    ) -> None:
        self.label = label
        self.fn = fn
        self.args = args
        self.passing = passing


Pending = list[tuple[HookCall, Awaitable[Any]]]
"""The awaitables hook calls returned, still to await, each with its call."""


def end_calls(activation: Activation, condition: EndCondition, frame: bool) -> list[HookCall]:
    """The calls that end ``activation`` with ``condition``: its program's ``stop``, its end hook.

    A run's own activation (``frame=False``) is stopped however it ends; a frame (a child running
    inline in its run) is named in the labels, so a hook that raises is reported as the child's,
    and a step program child that finished by itself is not stopped.
    """
    calls: list[HookCall] = []
    program = activation.program
    if frame:
        name = activation.command.name if activation.command is not None else "child"
        if program is not None and condition is not EndCondition.NATURALLY:
            calls.append(HookCall(f"stop of {name!r}", program.stop, (condition,)))
        if activation.on_end is not None:
            label = f"end({condition.name}) of {name!r}"
            calls.append(HookCall(label, activation.on_end, (condition,)))
        return calls
    if program is not None:
        calls.append(HookCall("stop", program.stop, (condition,)))
    if activation.on_end is not None:
        calls.append(HookCall(_END_LABELS[condition], activation.on_end, (condition,)))
    return calls


_END_LABELS = {condition: f"end({condition.name})" for condition in EndCondition}


def suspension_calls(activation: Activation, frames: Sequence[Activation]) -> list[HookCall]:
    """A suspension's calls: the program's ``suspend``, then the frames' innermost first."""
    calls: list[HookCall] = []
    suspended = (EndCondition.SUSPENDED,)
    if activation.program is not None:
        calls.append(HookCall("suspend", activation.program.suspend, (), True))
    for frame in reversed(frames):
        if frame.program is not None:
            calls.append(HookCall("suspend", frame.program.suspend, (), True))
        if frame.on_end is not None:
            calls.append(HookCall("end(SUSPENDED)", frame.on_end, suspended, True))
    if activation.on_end is not None:
        calls.append(HookCall("end(SUSPENDED)", activation.on_end, suspended, True))
    return calls


def resume_calls(activation: Activation, frames: Sequence[Activation]) -> list[HookCall]:
    """A resumption's calls: the run's ``on_resume``, then the frames' outermost first."""
    calls: list[HookCall] = []
    if activation.on_resume is not None:
        calls.append(HookCall("resume", activation.on_resume, (), True))
    for frame in frames:
        if frame.on_resume is not None:
            calls.append(HookCall("resume", frame.on_resume, (), True))
        if frame.program is not None:
            calls.append(HookCall("resume", frame.program.resume, (), True))
    if activation.program is not None:
        calls.append(HookCall("resume", activation.program.resume, (), True))
    return calls


class Hooks:
    """Calls and awaits hooks in each run's line (see the module docstring)."""

    __slots__ = ("_kernel",)

    def __init__(self, kernel: Kernel) -> None:
        self._kernel = kernel

    def call(self, run: Run, calls: list[HookCall]) -> Pending:
        """Call each hook; report the ones that raise; return the awaitables still to await.

        A suspension or resume hook is skipped once the run has ended (an earlier hook in the
        line may have cancelled it).
        """
        kernel = self._kernel
        record = kernel.record
        pending: Pending = []
        for call in calls:
            if call.passing and not run.state.live:
                continue
            held = record.enter(run, call.label)
            try:
                result = call.fn(*call.args)
            except BaseException as exc:
                if isinstance(exc, kernel.cancelled_exc):
                    raise
                kernel.lifecycle.report(run, f"raised in {call.label}", exc)
                if not isinstance(exc, Exception):
                    kernel.fatal.abort(exc)
                continue
            finally:
                record.leave(held)
            if result is not None and inspect.isawaitable(result):
                pending.append((call, result))
        return pending

    def then(self, run: Run, calls: list[HookCall], then: Callable[[Run], None]) -> None:
        """Call ``calls`` in ``run``'s line of hooks, then ``then(run)`` once they all returned."""
        kernel = self._kernel
        tail = run._rec.hook_tail
        if tail is not None:
            # An async hook of this run is still running: these wait their turn, so a run's
            # hooks never overlap and run in the order they were decided (and whoever waits
            # for this run to stop waits for all of them).
            run._rec.hook_tail = done = anyio.Event()
            assert kernel.tg is not None
            kernel.ledger.start_owed(kernel.tg, self._await_then, run, [], then, done, tail, calls)
            return
        pending = self.call(run, calls)
        if not pending:
            then(run)
            return
        run._rec.hook_tail = done = anyio.Event()
        assert kernel.tg is not None
        kernel.ledger.start_owed(kernel.tg, self._await_then, run, pending, then, done)

    async def _await_then(
        self,
        run: Run,
        pending: Pending,
        then: Callable[[Run], None],
        done: anyio.Event,
        after: anyio.Event | None = None,
        calls: list[HookCall] | None = None,
    ) -> None:
        inside.set(Inside(run, None))  # a hook's task runs the run's code too
        scheduler_var.set(self._kernel.sched)  # ... on the run's scheduler (see `drive`)
        try:
            with anyio.CancelScope(shield=True):
                if after is not None:
                    await after.wait()
                    pending = self.call(run, calls or [])
                for call, awaitable in pending:
                    if call.passing and not run.state.live:
                        # Ended before this async suspension or resume hook began: none of the
                        # hook's code runs (its terminal end hook comes next).
                        close = getattr(awaitable, "close", None)
                        if callable(close):
                            close()
                        continue
                    await self.await_hook(run, call.label, awaitable)
            then(run)
            self._kernel.lifecycle.serve_freed()
        finally:
            if run._rec.hook_tail is done:
                run._rec.hook_tail = None
            done.set()

    async def await_all(self, run: Run, pending: Pending, strand: Strand | None = None) -> None:
        """Await every pending hook in turn (see `await_hook`)."""
        for call, awaitable in pending:
            await self.await_hook(run, call.label, awaitable, strand)

    async def await_hook(
        self, run: Run, label: str, awaitable: Awaitable[Any], strand: Strand | None = None
    ) -> None:
        """Await one async hook, bounded by ``hook_timeout``; report failures, never raise.

        The hook is owed work (the ledger) while it runs: a child's hook awaited inside a body
        would otherwise look like a foreign await, and the tick would return before it (and the
        hand-off to the next child) had happened. Inside a body (``strand`` given) it is owed
        only while the run is not suspended: suspending the run releases it (``suspend``) and
        the driver owes it again when the run continues.
        """
        ledger = self._kernel.ledger
        if strand is None:
            with ledger.owing():
                scope = await self._bounded(run, label, awaitable)
        else:
            strand.hook_owed = True
            try:
                if not run._rec.paused:
                    ledger.owe_hook(strand)
                scope = await self._bounded(run, label, awaitable)
            finally:
                strand.hook_owed = False
                ledger.pay_hook(strand)
        if scope.cancelled_caught:
            timeout = self._kernel.hook_timeout
            error = HookTimeoutError(label, run.command.name, timeout)
            self._kernel.lifecycle.report(run, "hung", error)

    async def _bounded(self, run: Run, label: str, awaitable: Awaitable[Any]) -> anyio.CancelScope:
        kernel = self._kernel
        with anyio.move_on_after(kernel.hook_timeout) as scope:
            try:
                await kernel.record.watched(run, label, awaitable)
            except kernel.cancelled_exc:
                raise
            except BaseException as exc:
                kernel.lifecycle.report(run, f"raised in {label}", exc)
                if not isinstance(exc, Exception):
                    kernel.fatal.abort(exc)
        return scope
