"""Step-program compositions: children run inline in the tick, with no task at all.

When every child of a composition is a step program whose hooks are plain functions, the
composition is a step program too (`is_step` decides, at construction). Its children are
activated as they start and are *frames* of the run while active, so the scheduler suspends and
resumes exactly the active ones; the program ends them itself (``end(NATURALLY)`` when one
finishes, ``end(INTERRUPTED)`` when a race is decided, ``end(ERROR)`` for one that raised).

- `SequenceProgram` steps its current child and starts the next one in the same step;
  a waiting child's deadline is passed up unchanged, so the run sleeps on the timer heap.
- `GroupProgram` steps every due child in argument order, then decides; its own deadline
  is the earliest of its children's.

Neither starts a child while the run is suspended: the start waits for the first tick after the
resumption. A step cannot await, so an async end hook returned by a plain function is awaited in
a counted task, in the run's line of hooks (``_end_now``); from ``stop()`` it is handed to the
scheduler, which awaits it before the handover.
"""

from __future__ import annotations

import inspect
from collections.abc import Awaitable, Callable, Iterable, Iterator
from typing import TYPE_CHECKING

from ._command import Activation, Command, Step, _class_api_kind
from ._enums import EndCondition, GroupKind, RunState
from ._kernel import HookCall, end_calls, kernel_of_run, scheduler_of
from ._outcome import won_early

if TYPE_CHECKING:
    from ._kernel import Run

__all__ = ["Choose", "GroupProgram", "SequenceProgram", "is_step"]

Choose = Callable[[], Iterable[Command]]
"""Called in the start segment: the children to run one after another, in order."""


# -- what kind of child a command is -----------------------------------------------------------


def is_step(cmd: Command) -> bool:
    """True if ``cmd`` runs as a step program whose hooks are plain functions.

    Only such children let a composition be a step program itself: an async hook must be awaited
    before the next child starts, and a step program cannot await.
    """
    kind = _class_api_kind(type(cmd))
    if kind == "run":
        return False
    if kind == "lifecycle":
        cls = type(cmd)
        hooks = (
            cmd.on_end or getattr(cls, "end", None),
            cmd.on_resume or getattr(cls, "resume", None),
        )
    else:
        if cmd._body is not None or cmd._program_factory is None:
            return False
        hooks = (cmd.on_end, cmd.on_resume)
    hooks += tuple(fn for fn, _ in cmd._finally)  # finally_do / handle_interrupt
    return not any(hook is not None and _is_async(hook) for hook in hooks)


def _is_async(fn: object) -> bool:
    return inspect.iscoroutinefunction(fn) or inspect.iscoroutinefunction(
        getattr(fn, "__call__", None)  # noqa: B004 - an object with an async __call__
    )


# -- children inline in a step program ---------------------------------------------------------


def _begin(run: Run, child: Command, owner: object) -> Activation:
    """Activate ``child`` of the step program ``owner`` for this run and make it a frame."""
    activation = child._activate(run)
    kernel = kernel_of_run(run)
    activation.parent = next((f for f in kernel.frames(run) if f.program is owner), None)
    kernel.push_frame(run, activation)
    return activation


def _end_calls(run: Run, activation: Activation, condition: EndCondition) -> list[HookCall]:
    """Take ``activation`` off the frames; return the calls of its end hooks."""
    kernel_of_run(run).pop_frame(run, activation)
    return end_calls(activation, condition, frame=True)


def _end_now(run: Run, activations: Iterable[Activation], condition: EndCondition) -> None:
    """End children in the middle of a step. Their hooks join the run's own line of hooks, so
    they run in order and never overlap; an async one (a plain function that returned an
    awaitable) is awaited in a counted task, since a step cannot await."""
    calls: list[HookCall] = []
    for activation in activations:
        calls += _end_calls(run, activation, condition)
    if calls:
        kernel_of_run(run).hooks.then(run, calls, _nothing)


def _end_later(
    run: Run, activations: Iterable[Activation], condition: EndCondition
) -> Awaitable[None] | None:
    """End children from ``stop()``, itself called in the run's line of hooks: the scheduler
    awaits what this returns before the handover."""
    calls: list[HookCall] = []
    for activation in activations:
        calls += _end_calls(run, activation, condition)
    hooks = kernel_of_run(run).hooks
    pending = hooks.call(run, calls)
    return hooks.await_all(run, pending) if pending else None


def _nothing(run: Run) -> None:
    pass


def _halted(run: Run) -> bool:
    """True once the run is suspended or ended, possibly by a child's end hook in this very
    step: from then on no child may start or be stepped (the scheduler ends or suspends those
    that are active)."""
    return run.state is not RunState.RUNNING or kernel_of_run(run).is_paused(run)


class SequenceProgram:
    """Children one after another inside the tick; with ``loop``, the next start waits a tick."""

    __slots__ = ("_active", "_children", "_choose", "_loop", "_next", "_run")

    def __init__(self, run: Run, choose: Choose, loop: bool) -> None:
        self._run = run
        self._choose = choose
        self._loop = loop
        self._children: Iterator[Command] = iter(())
        self._next: Command | None = None  # taken from the iterator, not started yet
        self._active: Activation | None = None

    def start(self) -> Step:
        self._children = iter(self._choose())
        return self.step()

    def step(self) -> Step:
        active = self._active
        while True:
            stepping = active is not None
            if active is None:  # the start, one deferred by a suspension, or a loop's next turn
                run = self._run
                child, self._next = self._next or next(self._children, None), None
                if child is None:
                    return True  # even if suspended in this step: nothing is left to run
                if _halted(run):
                    self._next = child  # it starts at the first tick after the resumption
                    return False
                self._active = active = _begin(run, child, self)
            program = active.program
            assert program is not None
            try:
                result = program.step() if stepping else program.start()
            except BaseException:
                self._close(EndCondition.ERROR)
                raise
            if result is not True:
                return result
            self._close(EndCondition.NATURALLY)
            if self._loop:
                return False
            active = None

    def _close(self, condition: EndCondition) -> None:
        active, self._active = self._active, None
        if active is not None:
            _end_now(self._run, (active,), condition)

    def children(self) -> list[Activation]:
        return [] if self._active is None else [self._active]

    def suspend(self) -> None:
        pass  # the active child is a frame: the scheduler suspends it

    def resume(self) -> None:
        pass

    def stop(self, condition: EndCondition) -> Awaitable[None] | None:
        active, self._active = self._active, None
        return None if active is None else _end_later(self._run, (active,), condition)


class _Slot:
    __slots__ = ("activation", "done", "wake")

    def __init__(self, activation: Activation) -> None:
        self.activation = activation
        self.done = False
        self.wake: float | None = None  # None: step at every tick


class GroupProgram:
    """Children side by side inside the tick: each due child is stepped, then the outcome."""

    __slots__ = ("_children", "_kind", "_next", "_run", "_slots")

    def __init__(self, run: Run, kind: GroupKind, children: tuple[Command, ...]) -> None:
        self._run = run
        self._kind = kind
        self._children = children
        self._next = 0
        self._slots: list[_Slot] = []

    def start(self) -> Step:
        return self._start_more()

    def step(self) -> Step:
        run = self._run
        now = scheduler_of(run).time
        for slot in self._slots:
            if _halted(run):
                break  # the rest run at the first tick after the resumption
            if slot.done or (slot.wake is not None and slot.wake > now):
                continue
            assert slot.activation.program is not None
            try:
                result = slot.activation.program.step()
            except BaseException:
                self._fail(slot)
                raise
            self._note(slot, result)
        return self._start_more()

    def _start_more(self) -> Step:
        run = self._run
        children = self._children
        while self._next < len(children) and not _halted(run) and not self._determined():
            child = children[self._next]
            self._next += 1
            try:
                activation = _begin(run, child, self)
            except BaseException:
                self._fail(None)
                raise
            slot = _Slot(activation)
            self._slots.append(slot)
            assert activation.program is not None
            try:
                result = activation.program.start()
            except BaseException:
                self._fail(slot)
                raise
            self._note(slot, result)
        return self._outcome()

    def _note(self, slot: _Slot, result: Step) -> None:
        if result is True:
            slot.done = True
            _end_now(self._run, (slot.activation,), EndCondition.NATURALLY)
        else:
            slot.wake = None if result is False else float(result)

    def _determined(self) -> bool:
        return won_early(self._kind, [slot.done for slot in self._slots])

    def _outcome(self) -> Step:
        active = [slot for slot in self._slots if not slot.done]
        if self._determined() or (not active and self._next >= len(self._children)):
            self._slots = [slot for slot in self._slots if slot.done]
            _end_now(self._run, [slot.activation for slot in active], EndCondition.INTERRUPTED)
            return True
        if self._next < len(self._children):
            return False  # starts deferred by a suspension
        wakes = [slot.wake for slot in active]
        if any(wake is None for wake in wakes):
            return False
        return min(wake for wake in wakes if wake is not None)

    def _fail(self, failed: _Slot | None) -> None:
        """A child raised: it ends ERROR, every other active child INTERRUPTED."""
        others = [s.activation for s in self._slots if not s.done and s is not failed]
        if failed is not None:
            failed.done = True
            _end_now(self._run, (failed.activation,), EndCondition.ERROR)
        _end_now(self._run, others, EndCondition.INTERRUPTED)
        for slot in self._slots:
            slot.done = True

    def children(self) -> list[Activation]:
        return [slot.activation for slot in self._slots if not slot.done]

    def suspend(self) -> None:
        pass  # the active children are frames: the scheduler suspends them

    def resume(self) -> None:
        pass

    def stop(self, condition: EndCondition) -> Awaitable[None] | None:
        active = self.children()
        for slot in self._slots:
            slot.done = True
        return _end_later(self._run, active, condition) if active else None
