"""Concurrent children in one run: ``parallel``, ``race``, ``deadline`` with coroutine children.

What this is for
----------------
A composition whose children are all step programs is itself a step program (see
`ivy_async._compose`). As soon as one child is a coroutine, the children must run
concurrently *inside one run*: one set of requirements, one suspension, one end. The driver
supports several `Strand` objects per run, so each child gets a strand
and a task of its own, driven by `drive` like any body (so a suspended
child executes no code at all), with a cancel scope per child so that a race can end its losers.
The composition's own strand, the *root*, coordinates: it starts the children, decides the
outcome, ends the losers and waits for them.

Invariants
----------
- Children start in argument order: child ``i + 1`` is spawned only once child ``i`` has finished
  its start segment (its first await, or its end), including the start segments of the children
  of a nested group (the strand is *held* until the nested group has started all of its own).
- No child starts while the run is suspended: a child due to start then waits for the first tick
  after the resumption.
- The outcome is decided by the root, never by a child, and only once no other strand of the run
  owes a slice in this tick: every child released by a tick runs its slice before the decision,
  exactly as a step-program group steps every due child before deciding. A failure decides before
  a finish; among finishers the first in argument order wins.
- Tick accounting: a strand is *counted* from the moment it is owed a slice (spawned, woken by the
  root's signal, interrupted by a decision) until the driver sees that slice end, so ``settle()``
  and the tick wait for a start chain, a decision and the losers' unwinding. A count is taken only
  for a wake-up that is already on its way, so a suspension can never leave one owed forever.
- Child tasks are started by the scheduler's backend, as a body's task is (`Kernel.spawn`), not
  in a task group opened by the root: the root waits on a single event set by the last child,
  so its wake-up is one counted slice, with no nursery exit in between for the tick to lose
  track of.
"""

from __future__ import annotations

import enum
import types
from collections.abc import Awaitable, Generator
from typing import TYPE_CHECKING, Any

import anyio

from ._context import Context, context_parts, drive_program, end_frame
from ._enums import EndCondition, GroupKind
from ._kernel import Strand, drive, kernel_of_run
from ._outcome import won, won_early

if TYPE_CHECKING:
    from ._command import Command
    from ._kernel import Run

__all__ = ["Group", "run_group"]


class _Status(enum.Enum):
    """A child's status within one run of its group."""

    PENDING = "pending"
    RUNNING = "running"
    FINISHED = "finished"
    FAILED = "failed"
    INTERRUPTED = "interrupted"
    SKIPPED = "skipped"


_STATUS_OF = {
    EndCondition.NATURALLY: _Status.FINISHED,
    EndCondition.ERROR: _Status.FAILED,
    EndCondition.INTERRUPTED: _Status.INTERRUPTED,
}


class _ChildStrand(Strand):
    """The strand of one child of a group: which group, which child, and its start state."""

    __slots__ = ("group", "hold", "index", "starting")

    own_task = True

    def __init__(self, run: Run, group: Group, index: int) -> None:
        super().__init__(run)
        self.group = group
        self.index = index
        self.starting = True  # until the end of its start segment
        self.hold = 0  # nested groups still starting their own children in this strand

    def cancel_task(self) -> None:
        """The run ended: cancel this child's task at once, as the run's own task is, so that a
        child woken by the end (or already on its way) executes nothing before the root gets to
        end it; the root still waits for every child to unwind."""
        scope = self.group.scopes[self.index]
        if scope is not None:
            scope.cancel()


@types.coroutine
def _watch(awaitable: Awaitable[Any], strand: _ChildStrand) -> Generator[Any, Any, Any]:
    """Delegate to ``awaitable`` like ``await``, telling the group each time a slice ends."""
    steps = awaitable.__await__()
    send: Any = None
    error: BaseException | None = None
    while True:
        try:
            yielded = steps.send(send) if error is None else steps.throw(error)
        except StopIteration as stop:
            return stop.value
        strand.group._yielded(strand)
        send = None
        error = None
        try:
            send = yield yielded
        except BaseException as exc:  # a result like any other, forwarded to the child
            error = exc


class Group:
    """One run of a ``parallel``/``race``/``deadline`` body; `run` is awaited by the root."""

    __slots__ = (
        "children",
        "decided",
        "depth",
        "dirty",
        "errors",
        "failure",
        "frame",
        "holding",
        "is_dirty",
        "kernel",
        "kind",
        "live",
        "next",
        "root",
        "run_",
        "scopes",
        "signalled",
        "status",
        "strands",
        "top",
        "wake",
    )

    def __init__(self, ctx: Context, kind: GroupKind, children: tuple[Command, ...]) -> None:
        run, root, frame = context_parts(ctx)
        count = len(children)
        self.run_ = run
        self.kernel = kernel_of_run(run)
        self.root = root
        self.frame = frame  # the group's own frame: its children's parent
        self.kind = kind
        self.children = children
        self.status = [_Status.PENDING] * count
        self.errors: list[BaseException | None] = [None] * count
        self.strands: list[_ChildStrand | None] = [None] * count
        self.scopes: list[anyio.CancelScope | None] = [None] * count
        self.next = 0  # children spawned so far
        self.live = 0  # child tasks not yet over
        self.decided = False
        self.failure: BaseException | None = None
        self.wake = anyio.Event()
        self.signalled = False
        self.holding = False
        root = self.root
        parent = root.group if isinstance(root, _ChildStrand) else None
        self.depth: int = 0 if parent is None else parent.depth + 1
        self.top: Group = self if parent is None else parent.top
        self.dirty: list[Group] = []  # groups of this tree owed an evaluation (top only)
        self.is_dirty = False

    # -- the root --------------------------------------------------------------------------------

    async def run(self) -> None:
        root = self.root
        if isinstance(root, _ChildStrand) and root.starting:
            root.hold += 1  # the enclosing group's next child waits for our start chain
            self.holding = True
        try:
            self._spawn_next()
            try:
                while not (self.decided and self.live == 0):
                    await self._wait_signal()
                    self._evaluate()
                    self.top._process(root)
            except self.kernel.cancelled_exc:
                self._abort()
                with anyio.CancelScope(shield=True):
                    while self.live:
                        await self._wait_signal()
                # The run ends by this cancellation, not by a failure: report the failures it
                # overtakes (a child that raised before the decision), or they would vanish.
                for i, error in enumerate(self.errors):
                    if error is not None:
                        name = self.children[i].name
                        self.kernel.report(self.run_, f"child {name!r} raised while ending", error)
                raise
        finally:
            self._release_hold()
            if self.is_dirty:
                self.is_dirty = False
                self.top.dirty.remove(self)
        if self.failure is not None:
            for i, error in enumerate(self.errors):  # others that failed in the same tick
                if error is not None and error is not self.failure:
                    name = self.children[i].name
                    self.kernel.report(self.run_, f"child {name!r} raised too", error)
            raise self.failure

    async def _wait_signal(self) -> None:
        if not self.signalled:
            await self.wake.wait()
        self.signalled = False
        self.wake = anyio.Event()

    def _signal(self) -> None:
        """Wake the root for one counted slice (a wake-up already on its way is not repeated)."""
        if self.signalled:
            return
        self.signalled = True
        root = self.root
        if root.resume_event is None:
            self.kernel.ledger.owe_slice(root)
        self.wake.set()

    def _quiet(self) -> bool:
        """No other strand of the run owes a slice now (or none can run: the run is suspended)."""
        run = self.run_
        kernel = self.kernel
        if kernel.is_paused(run):
            return True
        root = self.root
        return not any(s.counted and s is not root for s in kernel.strands(run))

    def _evaluate(self) -> None:
        if self.decided:
            return
        if self.live and not self._quiet():
            self._mark_dirty()  # the last slice of this tick will ask again
            return
        status = self.status
        for i, state in enumerate(status):
            if state is _Status.FAILED:
                self._decide(self.errors[i])
                return
        if self._won() or self.live == 0:
            self._decide(None)

    def _won(self) -> bool:
        return won(self.kind, [state is _Status.FINISHED for state in self.status])

    def _determined(self) -> bool:
        """The outcome is known already, so no further child may start."""
        if self.decided or _Status.FAILED in self.status:
            return True
        return won_early(self.kind, [state is _Status.FINISHED for state in self.status])

    def _decide(self, failure: BaseException | None) -> None:
        self.decided = True
        self.failure = failure
        for i in range(self.next):
            if self.status[i] in (_Status.PENDING, _Status.RUNNING):
                self._interrupt(i)

    def _abort(self) -> None:
        """The root itself is being cancelled: end every child that may still run."""
        self.decided = True
        for i in range(self.next):
            if self.status[i] in (_Status.PENDING, _Status.RUNNING):
                self._interrupt(i)

    def _interrupt(self, i: int) -> None:
        strand = self.strands[i]
        scope = self.scopes[i]
        assert strand is not None
        assert scope is not None
        if strand.resume_event is None:
            self.kernel.ledger.owe_slice(strand)  # its unwinding slice is owed in this tick
        scope.cancel()

    # -- the tree of groups in one run -----------------------------------------------------------

    def _mark_dirty(self) -> None:
        if not self.is_dirty and not self.decided:
            self.is_dirty = True
            self.top.dirty.append(self)

    def _process(self, current: Strand) -> None:
        """At the end of a slice of ``current``: wake the deepest group owed an evaluation, if
        no other strand still owes a slice (inner groups decide first, so that an enclosing race
        sees a nested group that finished in this tick as finished)."""
        dirty = self.dirty
        if not dirty:
            return
        run = self.run_
        kernel = self.kernel
        if not kernel.is_paused(run) and any(
            s.counted and s is not current for s in kernel.strands(run)
        ):
            return
        group = max(dirty, key=lambda g: g.depth)
        dirty.remove(group)
        group.is_dirty = False
        group._signal()

    def _doomed(self) -> bool:
        """This group is being torn down (the run ended, or an enclosing group ended its root)."""
        if not self.run_.state.live:
            return True
        group = self
        while isinstance(group.root, _ChildStrand):
            owner = group.root.group
            scope = owner.scopes[group.root.index]
            if scope is not None and scope.cancel_called:
                return True
            group = owner
        return False

    # -- the start chain -------------------------------------------------------------------------

    def _spawn_next(self) -> None:
        if self.next < len(self.children) and not self._determined() and not self._doomed():
            i = self.next
            self.next += 1
            run = self.run_
            strand = _ChildStrand(run, self, i)
            self.kernel.add_strand(run, strand)  # owes its start segment, like a root's
            self.strands[i] = strand
            scope = self.scopes[i] = anyio.CancelScope()
            self.live += 1
            name = f"ivy_async: {run.command.name}"
            self.kernel.spawn(self._child_task, strand, scope, name=name)
            return
        self._release_hold()  # the chain is complete

    def _release_hold(self) -> None:
        if not self.holding:
            return
        self.holding = False
        root = self.root
        assert isinstance(root, _ChildStrand)
        root.hold -= 1
        if root.hold == 0 and root.starting:
            root.starting = False
            root.group._spawn_next()

    def _yielded(self, strand: _ChildStrand) -> None:
        """A slice of a child ended at an await (its first one ends its start segment)."""
        if strand.starting and strand.hold == 0:
            strand.starting = False
            self._spawn_next()
        self.top._process(strand)

    def _over(self, strand: _ChildStrand) -> None:
        """A child is over (finished, failed, interrupted or skipped)."""
        self._mark_dirty()
        if strand.starting:
            strand.starting = False
            self._spawn_next()
        self.top._process(strand)

    # -- one child -------------------------------------------------------------------------------

    async def _child_task(self, strand: _ChildStrand, scope: anyio.CancelScope) -> None:
        run = self.run_
        try:
            with scope:
                await drive(strand, self._child(strand))
        finally:
            self.kernel.drop_strand(run, strand)  # (the driver has paid its slice on every exit)
            self.live -= 1
            if self.live == 0:
                self._signal()

    async def _child(self, strand: _ChildStrand) -> None:
        run = self.run_
        kernel = self.kernel
        i = strand.index
        if kernel.is_paused(run) and not self.decided:
            try:  # start at the first tick after the resumption (the driver holds it till then)
                await kernel.gate.park(strand)
            except kernel.cancelled_exc:
                self.status[i] = _Status.SKIPPED
                self._over(strand)
                raise
        if self.decided or self._doomed():
            self.status[i] = _Status.SKIPPED  # never started: no hooks at all
            self._over(strand)
            return
        try:
            activation = self.children[i]._activate(run)
        except BaseException as exc:
            if isinstance(exc, kernel.cancelled_exc):
                raise
            if not isinstance(exc, Exception):
                kernel.abort(exc)
            self.status[i], self.errors[i] = _Status.FAILED, exc
            self._over(strand)
            return
        activation.parent = self.frame
        ctx = Context(run, strand, activation)
        body = activation.body
        coro = body(ctx) if body is not None else drive_program(ctx, activation)
        kernel.push_frame(run, activation)
        self.status[i] = _Status.RUNNING
        condition = EndCondition.INTERRUPTED
        error: BaseException | None = None
        try:
            try:
                await _watch(coro, strand)
            except kernel.cancelled_exc:
                raise
            except BaseException as exc:  # KeyboardInterrupt too: the group fails with it
                condition, error = EndCondition.ERROR, exc
                if not isinstance(exc, Exception):
                    kernel.abort(exc, run)  # the group fails with it, then everything stops
            else:
                condition = EndCondition.NATURALLY
        finally:
            kernel.pop_frame(run, activation)
            with anyio.CancelScope(shield=True):
                await end_frame(kernel, run, activation, condition, strand)
            if error is not None and self.decided:
                kernel.report(run, f"child {self.children[i].name!r} raised while ending", error)
                error = None  # reported: the cancellation branch of run() must not repeat it
            self.status[i] = _STATUS_OF[condition]
            self.errors[i] = error
            self._over(strand)


async def run_group(ctx: Context, kind: GroupKind, children: tuple[Command, ...]) -> None:
    """Run ``children`` concurrently inside ``ctx``'s run, as ``kind`` says."""
    await Group(ctx, kind, children).run()
