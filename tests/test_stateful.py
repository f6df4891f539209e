"""Stateful property suite: nothing is ever lost (docs/reliability.md).

Hypothesis generates a *scenario*, a list of operations: schedule a command drawn from a small
space of shapes (requirements, priority, behaviours; a body script, a built lifecycle or a
composition of such children; hooks; injected faults), schedule one again, cancel, cancel
everything, tick, advance virtual time, flip a ``wait_until`` predicate, fire a foreign event a
body is parked on, a burst of decisions with no settling in between, and shutdowns (normal, by an
exception, by outside cancellation, possibly in the middle of a handover). Bodies and hooks
schedule and cancel commands themselves, and bodies run children inline with ``ctx.run``.

An interpreter runs the scenario inside one anyio test per backend and checks, against a model of
its own:

- every piece of user code (body slices, ``start/execute/done``, hooks, and the same for every
  child of a composition or of ``ctx.run``, which executes as its parent's run) is instrumented:
  a run executes only while RUNNING (never while suspended, never after its end), and never while
  another run that shares a requirement is still executing or has not yet finished its end or
  suspension hook (the handover); a run's hooks never overlap;
- every started run and every started child gets exactly one terminal ``end`` matching its state,
  after its ``finally`` blocks, and one ``end(SUSPENDED)`` per suspension, followed by
  ``on_resume`` before it continues; a run or child that never started gets no hooks;
- at each decision made by the scenario itself the states of *all* runs are predicted exactly
  from the rules of docs/arbitration.md (verdict, who is interrupted or suspended, which waiters
  go, by priority then arrival); decisions made from bodies and hooks are checked for their
  verdict; each resumption is checked against the waiting line at that instant;
- after every step (once settled) ownership is exclusive, no waiter could go, the scheduler's own
  tables agree, and a fresh probe command still runs (the scheduler survived the fault);
- after every shutdown every run is terminal, nothing started or resumed during it, every
  injected failure was reported, and the scheduler's tables are empty.

Operations name earlier commands by index (modulo how many exist), so a scenario replays the
same way whatever the outcome of earlier steps, and Hypothesis can shrink it. Trio's scheduling
order is seeded by Hypothesis (trio registers its random generator), so trio runs replay too.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import anyio
import anyio.lowlevel
import hypothesis
import pytest
from hypothesis import event, given, note, settings
from hypothesis import strategies as st

from benchmarks.soak import counted_reports
from ivy_async import (
    BlockedBehavior,
    Command,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyError,
    Run,
    RunState,
    Scheduler,
    deadline,
    loop,
    parallel,
    race,
    repeat,
    sequential,
)
from ivy_async._kernel import kernel_of, scheduler_of
from ivy_async.events import Ended, Event, Queued, Resumed, Suspended
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio

REQS = ("arm", "lift", "claw")
HOOK_TIMEOUT = 0.02  # real seconds: an async hook that hangs is abandoned after this
BLOCK = 0.0005  # real seconds of synchronous work for "block briefly"
TERMINAL_CONDITION = {
    RunState.FINISHED: EndCondition.NATURALLY,
    RunState.INTERRUPTED: EndCondition.INTERRUPTED,
    RunState.FAILED: EndCondition.ERROR,
}
WAITING = (RunState.QUEUED, RunState.SUSPENDED)
COMPOSE: dict[str, Callable[..., Command]] = {
    "seq": sequential,
    "par": parallel,
    "race": race,
    "deadline": deadline,
}


class InjectedFault(Exception):
    """Raised on purpose by a body, a lifecycle function or a hook."""


# -- what a scenario is made of ------------------------------------------------------------------


@dataclass(frozen=True)
class Step:
    """One step of a body script (for built commands: one ``execute()``)."""

    kind: str  # tick sleep until foreign block raise cancel schedule inline
    arg: float = 0
    child: Spec | None = None

    def __repr__(self) -> str:
        if self.kind in ("schedule", "inline"):
            return f"{self.kind}({self.child!r})"
        if self.kind in ("sleep", "until", "foreign", "cancel"):
            return f"{self.kind}({self.arg:g})"
        return self.kind


@dataclass(frozen=True)
class Hook:
    """An end or resume hook: plain or async, and what it does besides recording."""

    mode: str  # sync | async
    fault: str | None = None  # raise hang block cancel schedule self
    child: Spec | None = None
    target: int = 0

    def __repr__(self) -> str:
        extra = "" if self.fault is None else f":{self.fault}"
        if self.fault == "schedule":
            extra += f"({self.child!r})"
        elif self.fault == "cancel":
            extra += f"({self.target})"
        return f"{self.mode}{extra}"


@dataclass(frozen=True)
class Spec:
    """The shape of one command (or of one child of a composition)."""

    requires: frozenset[str]
    priority: int
    interrupted: InterruptedBehavior
    blocked: BlockedBehavior
    conflict: ConflictBehavior
    kind: str  # body | built | seq | par | race | deadline | repeat | loop
    steps: tuple[Step, ...]
    ending: str  # finish | forever | raise
    start_fault: str | None  # built only: raise | block
    on_end: Hook | None
    on_resume: Hook | None
    children: tuple[Spec, ...] = ()
    times: int = 1  # repeat only

    @property
    def composed(self) -> bool:
        return bool(self.kind not in ("body", "built"))

    def __repr__(self) -> str:
        parts = [
            self.kind,
            "{" + ",".join(sorted(self.requires)) + "}",
            f"p{self.priority}",
            self.interrupted.name[:4],
            f"b:{self.blocked.name[:4]}",
            f"c:{self.conflict.name[:4]}",
        ]
        if self.composed:
            if self.kind == "repeat":
                parts.append(f"x{self.times}")
            parts.append("(" + ", ".join(map(repr, self.children)) + ")")
        else:
            parts += ["[" + " ".join(map(repr, self.steps)) + "]", self.ending]
        if self.start_fault:
            parts.append(f"start:{self.start_fault}")
        if self.on_end:
            parts.append(f"end={self.on_end!r}")
        if self.on_resume:
            parts.append(f"resume={self.on_resume!r}")
        return "Spec(" + " ".join(parts) + ")"


@dataclass(frozen=True)
class Schedule:
    spec: Spec


@dataclass(frozen=True)
class Reschedule:
    index: int


@dataclass(frozen=True)
class Bump:
    """Schedule ``spec`` at top priority on the requirements of earlier command ``index``, so that
    a running holder is interrupted (suspended, if it can be) and resumes when the bump ends."""

    index: int
    spec: Spec


@dataclass(frozen=True)
class Cancel:
    index: int
    via_run: bool


@dataclass(frozen=True)
class CancelAll:
    pass


@dataclass(frozen=True)
class Tick:
    count: int


@dataclass(frozen=True)
class Advance:
    seconds: float


@dataclass(frozen=True)
class Jump:
    """The clock steps by ``seconds`` (back when negative) without time passing, then a tick."""

    seconds: float


@dataclass(frozen=True)
class Flag:
    index: int
    value: bool


@dataclass(frozen=True)
class Fire:
    index: int


Decision = Schedule | Reschedule | Cancel | Bump


@dataclass(frozen=True)
class Burst:
    """Several decisions back to back, with no settling in between."""

    ops: tuple[Decision, ...]


@dataclass(frozen=True)
class Shutdown:
    """Leave ``async with Scheduler()`` right after ``burst`` (so possibly mid-handover)."""

    mode: str  # normal | raise | cancel | interrupt (a base exception raised by a command)
    burst: tuple[Decision, ...]


Op = Decision | CancelAll | Tick | Advance | Jump | Flag | Fire | Burst | Shutdown

# -- strategies ----------------------------------------------------------------------------------

_plain_steps = st.one_of(
    st.just(Step("tick")),
    st.builds(Step, st.just("sleep"), st.sampled_from([0.0, 0.01, 0.05])),
    st.builds(Step, st.just("until"), st.integers(0, 1)),
    st.builds(Step, st.just("foreign"), st.integers(0, 1)),
    st.just(Step("block")),
    st.just(Step("raise")),
    st.just(Step("tick inside")),
    st.builds(Step, st.just("cancel"), st.integers(0, 7)),
)
_FAULTS = (None, None, None, None, "raise", "hang", "block", "cancel", "self")
_CHILD_FAULTS = (None, None, None, "raise", "hang", "block", "cancel")
_modes = st.sampled_from(["sync", "async"])
_priorities = st.integers(0, 2)
_interrupted = st.sampled_from(InterruptedBehavior)
_blocked = st.sampled_from(BlockedBehavior)
_conflict = st.sampled_from(ConflictBehavior)


def _hooks(
    children: st.SearchStrategy[Spec] | None, faults: tuple[str | None, ...] = _FAULTS
) -> st.SearchStrategy[Hook | None]:
    plain = st.builds(Hook, mode=_modes, fault=st.sampled_from(faults), target=st.integers(0, 7))
    if children is None:
        return st.none() | plain
    nested = st.builds(Hook, mode=_modes, fault=st.just("schedule"), child=children)
    return st.none() | plain | plain | nested


_requires = st.frozensets(st.sampled_from(REQS), max_size=2)


def _leaves(
    steps: st.SearchStrategy[Step],
    hooks: st.SearchStrategy[Hook | None],
    *,
    requires: st.SearchStrategy[frozenset[str]] = _requires,
    interrupted: st.SearchStrategy[InterruptedBehavior] = _interrupted,
) -> st.SearchStrategy[Spec]:
    return st.builds(
        Spec,
        requires=requires,
        kind=st.sampled_from(["body", "built"]),
        steps=st.lists(steps, max_size=4).map(tuple),
        ending=st.sampled_from(["finish", "forever", "forever", "finish", "raise"]),
        start_fault=st.sampled_from([None, None, None, "raise", "block"]),
        on_end=hooks,
        on_resume=hooks,
        priority=_priorities,
        interrupted=interrupted,
        blocked=_blocked,
        conflict=_conflict,
    )


# Children of compositions and of ctx.run: no schedules of their own (those are exercised by
# top-level commands), so every child is one instrumented activation of a known parent.
child_specs = _leaves(_plain_steps, _hooks(None, _CHILD_FAULTS))
leaf_specs = _leaves(_plain_steps, _hooks(None))


@st.composite
def _compositions(
    draw: st.DrawFn,
    interrupted: st.SearchStrategy[InterruptedBehavior] = _interrupted,
    min_extra: int = 0,
) -> Spec:
    kind = draw(st.sampled_from(["seq", "par", "race", "deadline", "repeat", "loop"]))
    count = 1 if kind in ("repeat", "loop") else draw(st.integers(1, 3))
    children: list[Spec] = []
    used: frozenset[str] = frozenset()
    for _ in range(count):
        child = draw(child_specs)
        if kind in ("par", "race", "deadline"):  # children may not share
            child = dataclasses.replace(child, requires=child.requires - used)
            used |= child.requires
        children.append(child)
    union = frozenset().union(*(c.requires for c in children))
    extra = draw(st.frozensets(st.sampled_from(REQS), min_size=min_extra, max_size=1))
    return Spec(
        requires=union | extra,
        kind=kind,
        steps=(),
        ending="finish",
        start_fault=None,
        on_end=draw(_hooks(None)),
        on_resume=draw(_hooks(None)),
        children=tuple(children),
        times=draw(st.integers(0, 2)),
        priority=draw(_priorities),
        interrupted=draw(interrupted),
        blocked=draw(_blocked),
        conflict=draw(_conflict),
    )


_top_steps = (
    _plain_steps
    | st.builds(Step, st.just("schedule"), st.just(0), leaf_specs)
    | st.builds(Step, st.just("inline"), st.just(0), child_specs)
)
specs = _leaves(_top_steps, _hooks(leaf_specs)) | _compositions()

_bump = st.builds(Bump, st.integers(0, 7), leaf_specs)
decisions: st.SearchStrategy[Decision] = st.one_of(
    st.builds(Schedule, specs),
    st.builds(Reschedule, st.integers(0, 7)),
    st.builds(Cancel, st.integers(0, 7), st.booleans()),
    _bump,
)
# Weights by repetition (one_of picks a branch uniformly): mostly schedules and ticks, so that
# runs pile up, conflict, suspend and resume before the (rarer) shutdowns and cancel_all.
_schedule = st.builds(Schedule, specs)
_reschedule = st.builds(Reschedule, st.integers(0, 7))
_tick = st.builds(Tick, st.integers(1, 3))
_burst = st.builds(Burst, st.lists(decisions, min_size=2, max_size=4).map(tuple))
operations: st.SearchStrategy[Op] = st.one_of(
    _schedule,
    _schedule,
    _schedule,
    _schedule,
    _reschedule,
    _reschedule,
    _bump,
    _bump,
    st.builds(Cancel, st.integers(0, 7), st.booleans()),
    st.just(CancelAll()),
    _tick,
    _tick,
    _tick,
    st.builds(Advance, st.sampled_from([0.01, 0.03, 0.1])),
    st.builds(Jump, st.sampled_from([-1.0, -0.02, 0.02, 1.0])),
    st.builds(Flag, st.integers(0, 1), st.booleans()),
    st.builds(Fire, st.integers(0, 1)),
    _burst,
    _burst,
    st.builds(
        Shutdown,
        st.sampled_from(["normal", "raise", "cancel", "interrupt"]),
        st.lists(decisions, max_size=3).map(tuple),
    ),
)
scenarios = st.lists(operations, min_size=8, max_size=30)

# Suspension scenarios: every command the scenario schedules holds a requirement and suspends
# when interrupted, and the operations are mostly bumps (a top-priority command on an earlier
# one's requirements), ticks and cancels, so that most scenarios suspend runs, resume them,
# suspend them again and cancel them in every phase of that cycle. Children, and commands that
# bodies and hooks schedule, are drawn as in the general suite.
_suspending = st.just(InterruptedBehavior.SUSPEND)
suspending_specs = _leaves(
    _top_steps,
    _hooks(leaf_specs),
    requires=st.frozensets(st.sampled_from(REQS), min_size=1, max_size=2),
    interrupted=_suspending,
) | _compositions(interrupted=_suspending, min_extra=1)
_s_schedule = st.builds(Schedule, suspending_specs)
_s_cancel = st.builds(Cancel, st.integers(0, 7), st.booleans())
_s_decisions: st.SearchStrategy[Decision] = st.one_of(
    _s_schedule, _bump, _bump, _s_cancel, st.builds(Reschedule, st.integers(0, 7))
)
suspension_operations: st.SearchStrategy[Op] = st.one_of(
    _s_schedule,
    _s_schedule,
    _s_schedule,
    _reschedule,
    _bump,
    _bump,
    _bump,
    _s_cancel,
    _s_cancel,
    _tick,
    _tick,
    _tick,
    st.builds(Advance, st.sampled_from([0.01, 0.03, 0.1])),
    st.builds(Jump, st.sampled_from([-1.0, -0.02, 0.02, 1.0])),
    st.builds(Flag, st.integers(0, 1), st.booleans()),
    st.builds(Fire, st.integers(0, 1)),
    st.builds(Burst, st.lists(_s_decisions, min_size=2, max_size=4).map(tuple)),
    st.builds(Burst, st.lists(_s_decisions, min_size=2, max_size=4).map(tuple)),
    st.builds(
        Shutdown,
        st.sampled_from(["normal", "raise", "cancel", "interrupt"]),
        st.lists(_s_decisions, max_size=3).map(tuple),
    ),
)
suspension_scenarios = st.lists(suspension_operations, min_size=8, max_size=24)

# -- the model -----------------------------------------------------------------------------------


@dataclass(eq=False)
class Child:
    """One child (of a composition or of ``ctx.run``) across the activations of one parent run."""

    name: str
    spec: Spec
    starts: int = 0
    ends: int = 0
    live: bool = False  # started, terminal end not yet called
    body_exited: bool = True
    pending_resume: bool = False
    in_hook: str = ""


@dataclass(eq=False)
class Rec:
    """What the model knows about one run."""

    run: Run
    cmd: Command
    spec: Spec
    segment: int
    began: bool = False
    active: bool = False  # executing, or not yet past the end/suspension hook that stops it
    depth: int = 0  # user code of this run (or of its children) on the stack right now
    body_exited: bool = False
    pending_resume: bool = False  # end(SUSPENDED) delivered, not yet resumed
    parked: bool = False  # suspended and has not executed since (hooks aside)
    unwinding: bool = False  # ended while parked: its finally/end run without holding
    terminal: list[EndCondition] = field(default_factory=list)
    suspensions: int = 0
    resumes: int = 0
    in_hook: str = ""  # the hook of this run executing now
    terminal_entered: bool = False
    granted_back: bool = False  # resumed (a Resumed event) since the last end(SUSPENDED)
    regrants: int = 0  # Resumed events
    held: bool = False  # suspended while a child's async terminal end hook ran (see frozen())
    children: dict[str, Child] = field(default_factory=dict)
    log: list[str] = field(default_factory=list)

    @property
    def started(self) -> bool:
        # A composition has no code of its own to see it begin: ask the scheduler.
        return self.began or (self.spec.composed and self.run._rec.begun)

    def __repr__(self) -> str:
        return f"{self.cmd.name}#{id(self.run) % 10000}({self.run.state.name})"


class Code:
    """One activation of instrumented code: whose run it executes as, and whether it is inside."""

    __slots__ = ("child", "inside", "rec")

    def __init__(self, rec: Rec, child: Child | None) -> None:
        self.rec = rec
        self.child = child
        self.inside = False


class Shut(Exception):
    """Raised inside ``async with Scheduler()`` by a shutdown-by-exception step."""


def self_fault(world: World, message: str) -> InjectedFault:
    """An injected failure, counted so the test can check every one was reported."""
    world.faults_fired += 1
    return InjectedFault(message)


class World:
    """The scenario's model, its instruments and its checks."""

    def __init__(self) -> None:
        self.clock = SteppingClock()
        self.sched: Scheduler | None = None
        self.segment = 0
        self.recs: list[Rec] = []
        self.by_run: dict[Run, Rec] = {}
        self.by_cmd: dict[Command, list[Rec]] = {}
        self.spec_of: dict[Command, Spec] = {}
        self.cmd_by_name: dict[str, Command] = {}
        self.scheduled_children: dict[tuple[str, Spec], Command] = {}
        self.rule_cmds: list[Command] = []
        self.flags = [False, False]
        self.foreign: list[anyio.Event | None] = [None, None]
        self.arrival: dict[Run, int] = {}
        self.arrivals = 0
        self.closing = False
        self.violations: list[str] = []
        self.names = 0
        self.probes = 0
        self.faults_fired = 0
        self.budget = 12
        self.probe_cmds: set[Command] = set()

    # -- reporting -------------------------------------------------------------------------------

    def fail(self, message: str) -> None:
        self.violations.append(message)

    def assert_clean(self, where: str) -> None:
        if self.violations:
            raise AssertionError(f"{where}: " + "; ".join(self.violations[:5]))

    # -- building commands -----------------------------------------------------------------------

    def make(self, spec: Spec) -> Command:
        """A top-level command: scheduled by the scenario, a body or a hook."""
        self.names += 1
        name = f"c{self.names}"
        if spec.composed:
            kids = [self.make_child(name, f"{name}.{i}", c) for i, c in enumerate(spec.children)]
            if spec.kind == "repeat":
                cmd = repeat(kids[0], spec.times)
            elif spec.kind == "loop":
                cmd = loop(kids[0])
            else:
                cmd = COMPOSE[spec.kind](*kids)
        elif spec.kind == "built":
            cmd = self._built(name, spec, None)
        else:
            cmd = self._body(name, spec, None)
        if spec.requires - cmd.requires:
            cmd = cmd.requiring(*sorted(spec.requires - cmd.requires))
        cmd = (
            cmd.set_priority(spec.priority)
            .set_interrupted_behavior(spec.interrupted)
            .set_blocked_behavior(spec.blocked)
            .set_conflict_behavior(spec.conflict)
            .named(name)
        )
        if spec.on_end is not None:
            cmd = cmd.set_end(self._end_hook(name, spec.on_end, None))
        if spec.on_resume is not None:
            cmd = cmd.set_resume(self._resume_hook(name, spec.on_resume, None))
        assert cmd.requires == spec.requires, (cmd.requires, spec)
        self.spec_of[cmd] = spec
        self.cmd_by_name[name] = cmd
        return cmd

    def make_child(self, parent: str, name: str, spec: Spec) -> Command:
        """A child that runs inline under ``parent``'s run (one per parent command)."""
        cmd = (
            self._built(name, spec, parent)
            if spec.kind == "built"
            else self._body(name, spec, parent)
        )
        if spec.requires:
            cmd = cmd.requiring(*sorted(spec.requires))
        cmd = cmd.named(name)
        if spec.on_end is not None:
            cmd = cmd.set_end(self._end_hook(name, spec.on_end, parent))
        if spec.on_resume is not None:
            cmd = cmd.set_resume(self._resume_hook(name, spec.on_resume, parent))
        self.spec_of[cmd] = spec
        self.cmd_by_name[name] = cmd
        return cmd

    def scheduled_child(self, parent: str, spec: Spec) -> Command:
        """The command a parent schedules from its body or hook (one per parent and spec)."""
        key = (parent, spec)
        cmd = self.scheduled_children.get(key)
        if cmd is None:
            cmd = self.scheduled_children[key] = self.make(spec)
        return cmd

    def inline_child(self, parent: str, spec: Spec) -> Command:
        """The command a parent body runs with ``ctx.run`` (within the parent's requirements)."""
        key = (parent + "/inline", spec)
        cmd = self.scheduled_children.get(key)
        if cmd is None:
            parent_spec = self.spec_of[self.cmd_by_name[parent]]
            inner = dataclasses.replace(spec, requires=spec.requires & parent_spec.requires)
            self.names += 1
            cmd = self.make_child(parent, f"{parent}.i{self.names}", inner)
            self.scheduled_children[key] = cmd
        return cmd

    def code_for(self, name: str, parent: str | None, run: Run | None, what: str) -> Code | None:
        """Which run (and child) a piece of code executes as."""
        if parent is None:
            rec = self.rec_of(run, what) if run is not None else self.live_rec(name, what)
            return None if rec is None else Code(rec, None)
        rec = self.rec_of(run, what) if run is not None else self.parent_rec(parent, what)
        if rec is None:
            return None
        child = rec.children.get(name)
        if child is None:
            child = rec.children[name] = Child(name, self.spec_of[self.cmd_by_name[name]])
        return Code(rec, child)

    def _body(self, name: str, spec: Spec, parent: str | None) -> Command:
        world = self

        async def body(ctx: Context) -> None:
            code = world.code_for(name, parent, ctx.run_handle, "body")
            assert code is not None
            world.enter(code, "start", start=True)
            try:
                for step in spec.steps:
                    await world.body_step(ctx, code, step, name)
                if spec.ending == "raise":
                    raise self_fault(world, f"{name}: body raised")
                if spec.ending == "forever":
                    while True:
                        world.leave(code)
                        await ctx.tick()
                        world.enter(code, "slice")
            finally:
                if not code.inside:
                    world.enter(code, "finally", need_running=False)
                if code.child is not None:
                    code.child.body_exited = True
                    if code.child.spec.on_end is None:
                        code.child.live = False  # no end hook to see it end
                else:
                    code.rec.body_exited = True
                world.leave(code)

        return Command(body, name=name)

    async def body_step(self, ctx: Context, code: Code, step: Step, name: str) -> None:
        kind = step.kind
        if kind == "tick":
            self.leave(code)
            await ctx.tick()
            self.enter(code, "slice")
        elif kind == "sleep":
            self.leave(code)
            await ctx.sleep(step.arg)
            self.enter(code, "slice")
        elif kind == "until":
            index = int(step.arg)
            if self.flags[index]:
                await ctx.wait_until(lambda: self.flags[index])  # true: returns in this slice
            else:
                self.leave(code)
                await ctx.wait_until(lambda: self.flags[index])
                self.enter(code, "slice")
        elif kind == "foreign":
            index = int(step.arg)
            event = self.foreign[index]
            if event is None:
                event = self.foreign[index] = anyio.Event()
            self.leave(code)
            await event.wait()
            self.enter(code, "foreign slice")
        elif kind == "block":
            time.sleep(BLOCK)
        elif kind == "raise":
            raise self_fault(self, f"{name}: body raised")
        elif kind == "tick inside":
            # A call from the wrong place fails at once, in the caller: like any failure.
            try:
                await ctx.scheduler.tick()
            except IvyError as exc:
                if "inside command" not in str(exc):
                    self.fail(f"{name}: a tick from inside was refused unclearly: {exc}")
                hypothesis.event("a tick from inside a command was refused")
                raise self_fault(self, f"{name}: tick from inside refused") from exc
            self.fail(f"{name}: a tick from inside a command was not refused")
        elif kind == "cancel":
            self.cancel_from(int(step.arg), f"{name} body")
        elif kind == "schedule" and self.spend():
            assert step.child is not None
            self.schedule_from(self.scheduled_child(name, step.child), f"{name} body")
        elif kind == "inline":
            assert step.child is not None
            child = self.inline_child(name, step.child)
            self.leave(code)  # the child's code is its own activation
            try:
                state = await ctx.run(child)
            finally:
                self.enter(code, "after ctx.run", need_running=False)
            if state is not RunState.FINISHED:
                self.fail(f"{name}: ctx.run({child.name}) returned {state.name}")

    def _built(self, name: str, spec: Spec, parent: str | None) -> Command:
        world = self
        count = [0]
        stepping: list[Code | None] = [None]  # the activation whose execute() done() follows

        def start() -> None:
            code = world.code_for(name, parent, None, "start")
            if code is None:
                return
            world.enter(code, "start", start=True)
            try:
                count[0] = 0
                if spec.start_fault == "raise":
                    raise self_fault(world, f"{name}: start raised")
                if spec.start_fault == "block":
                    time.sleep(BLOCK)
            finally:
                world.leave(code)

        def execute() -> None:
            code = stepping[0] = world.code_for(name, parent, None, "execute")
            if code is None:
                return
            world.enter(code, "execute")
            try:
                i = count[0]
                count[0] += 1
                if i < len(spec.steps):
                    step = spec.steps[i]
                    if step.kind == "raise":
                        raise self_fault(world, f"{name}: execute raised")
                    if step.kind == "block":
                        time.sleep(BLOCK)
                    elif step.kind == "cancel":
                        world.cancel_from(int(step.arg), f"{name} execute")
                    elif step.kind == "schedule" and world.spend():
                        assert step.child is not None
                        world.schedule_from(world.scheduled_child(name, step.child), name)
            finally:
                world.leave(code)

        def done() -> bool:
            code, stepping[0] = stepping[0], None
            if code is None:
                world.fail(f"{name}: done() without an execute() before it")
                return False
            # done() follows execute() in the same step, even when execute() just ended or
            # suspended this run (like the rest of a body's slice), so it may see any state.
            world.enter(code, "done", need_running=False)
            try:
                finished = count[0] >= max(1, len(spec.steps))
                if spec.ending == "raise" and finished:
                    raise self_fault(world, f"{name}: done raised")
                return spec.ending == "finish" and finished
            finally:
                world.leave(code)

        return Command.build().set_start(start).set_execute(execute).set_done(done)

    # Top-level hooks are plain functions returning a coroutine when async, so they are
    # attributed to their run when the scheduler *calls* them; their code runs when the
    # coroutine is awaited. Children's async hooks are real ``async def`` (what makes a
    # composition run as a coroutine body) and are attributed when their code starts.

    def _end_hook(self, name: str, hook: Hook, parent: str | None) -> Callable[[EndCondition], Any]:
        world = self
        if parent is not None and hook.mode == "async":

            async def child_on_end(condition: EndCondition) -> None:
                code = world.end_called(name, parent, condition)
                await world.async_hook_code(code, f"end({condition.name})", hook, name)

            return child_on_end

        def on_end(condition: EndCondition) -> Any:
            code = world.end_called(name, parent, condition)
            label = f"end({condition.name})"
            if hook.mode == "sync":
                world.hook_code(code, label, hook, name)
                return None
            return world.async_hook_code(code, label, hook, name)

        return on_end

    def _resume_hook(self, name: str, hook: Hook, parent: str | None) -> Callable[[], Any]:
        world = self
        if parent is not None and hook.mode == "async":

            async def child_on_resume() -> None:
                code = world.resume_called(name, parent)
                await world.async_hook_code(code, "on_resume", hook, name)

            return child_on_resume

        def on_resume() -> Any:
            code = world.resume_called(name, parent)
            if hook.mode == "sync":
                world.hook_code(code, "on_resume", hook, name)
                return None
            return world.async_hook_code(code, "on_resume", hook, name)

        return on_resume

    def hook_code(self, code: Code | None, label: str, hook: Hook, name: str) -> None:
        if code is not None:
            self.enter_hook(code, label)
        try:
            self.hook_effect(name, hook, label)
        finally:
            if code is not None:
                self.leave_hook(code, label)

    async def async_hook_code(self, code: Code | None, label: str, hook: Hook, name: str) -> None:
        if code is not None:
            self.enter_hook(code, label)
        try:
            await anyio.lowlevel.checkpoint()
            self.hook_effect(name, hook, label)
            if hook.fault == "hang":
                self.faults_fired += 1
                await anyio.sleep_forever()
        finally:
            if code is not None:
                self.leave_hook(code, label)

    def enter_hook(self, code: Code, label: str) -> None:
        rec, child = code.rec, code.child
        owner = child if child is not None else rec
        if owner.in_hook:
            self.fail(
                f"{rec}/{_who(code)}: {label} runs while its {owner.in_hook} has not returned"
            )
        terminal = _terminal_label(label)
        if terminal and child is None:
            if rec.terminal_entered:
                self.fail(f"{rec}: {label} entered twice")
            rec.terminal_entered = True
            live = [c.name for c in rec.children.values() if c.live and c.spec.on_end]
            if live:
                self.fail(f"{rec}: {label} before its children {live} got their terminal end")
        if label == "on_resume" and not rec.run.state.live:
            # (It may run while SUSPENDED: resumed, then suspended again before its async code
            # began; its end(SUSPENDED) waits for it.)
            self.fail(f"{rec}/{_who(code)}: on_resume code runs after the run ended")
        self.enter(code, label, need_running=False, hook=True)
        owner.in_hook = label

    def leave_hook(self, code: Code, label: str) -> None:
        owner = code.child if code.child is not None else code.rec
        owner.in_hook = ""
        self.leave(code)
        if code.child is not None and _terminal_label(label):
            code.rec.held = False
        if label.startswith("end("):
            # Stopped (for now): the handover may proceed. A composition's hooks and its
            # children's run one after another, in any order: the last one to return counts.
            code.rec.active = False

    def hook_effect(self, name: str, hook: Hook, which: str) -> None:
        fault = hook.fault
        if fault == "raise":
            raise self_fault(self, f"{name}: {which} hook raised")
        if fault == "block":
            time.sleep(BLOCK)
        elif fault == "cancel":
            self.cancel_from(hook.target, f"{name} {which} hook")
        elif fault == "schedule" and self.spend():
            assert hook.child is not None
            self.schedule_from(self.scheduled_child(name, hook.child), f"{name} {which} hook")
        elif fault == "self" and self.spend():
            self.schedule_from(self.cmd_by_name[name], f"{name} {which} hook (itself)")

    def spend(self) -> bool:
        """Schedules made from bodies and hooks are budgeted: a command that reschedules itself
        from its own end hook is a legitimate infinite loop, not something to wait for."""
        self.budget -= 1
        return self.budget >= 0

    # -- attributing code to runs ----------------------------------------------------------------

    def rec_of(self, run: Run, what: str) -> Rec:
        rec = self.by_run.get(run)
        if rec is None:  # pragma: no cover - a run the model never saw scheduled
            raise AssertionError(f"{what} of unknown run {run!r}")
        return rec

    def live_rec(self, name: str, what: str) -> Rec | None:
        assert self.sched is not None
        run = self.sched.run_of(self.cmd_by_name[name])
        if run is None:
            self.fail(f"{name}: {what}() called but the command has no live run")
            return None
        return self.rec_of(run, what)

    def parent_rec(self, parent: str, what: str) -> Rec | None:
        """The run a child's code executes as: its parent's live run, or the last one."""
        assert self.sched is not None
        cmd = self.cmd_by_name[parent]
        run = self.sched.run_of(cmd)
        if run is not None:
            return self.rec_of(run, what)
        recs = [r for r in self.by_cmd.get(cmd, []) if r.segment == self.segment and r.started]
        if not recs:
            self.fail(f"{parent}: a child's {what} with no run of its parent")
            return None
        return recs[-1]

    def end_called(self, name: str, parent: str | None, condition: EndCondition) -> Code | None:
        if parent is not None:
            return self.child_end_called(name, parent, condition)
        cmd = self.cmd_by_name[name]
        if condition is EndCondition.SUSPENDED:
            rec = self.live_rec(name, "end(SUSPENDED)")
            if rec is None:
                return None
            if not rec.started:
                self.fail(f"{rec}: end(SUSPENDED) before it ever started")
            # Without on_resume the resumption itself is not observable: a Resumed event since
            # the last end(SUSPENDED) has to do.
            resumed_unseen = rec.spec.on_resume is None and rec.granted_back
            if rec.pending_resume and not resumed_unseen:
                self.fail(f"{rec}: a second end(SUSPENDED) without a resume in between")
            if rec.terminal:
                self.fail(f"{rec}: end(SUSPENDED) called after its terminal end")
            rec.pending_resume = True
            # Hooks follow decisions: a run granted back before its end(SUSPENDED) was called
            # (the holder that suspended it was cancelled before it began, say) is already
            # RUNNING here, and its resumption comes after this hook.
            rec.granted_back = rec.run.state is RunState.RUNNING
            return Code(rec, None)
        candidates = [
            r
            for r in self.by_cmd.get(cmd, [])
            if r.segment == self.segment and r.started and not r.terminal and not r.run.state.live
        ]
        if not candidates:
            self.fail(f"{name}: end({condition.name}) with no ended run owed one")
            return None
        matching = [r for r in candidates if TERMINAL_CONDITION.get(r.run.state) is condition]
        # A hook does not say which run it ends. Two ended runs of one command may unwind at once
        # (a suspended run that was cancelled holds nothing, so a new run of the same command may
        # begin meanwhile): the one whose body has already exited is the one ending now.
        exited = [r for r in matching if r.spec.kind != "body" or r.body_exited]
        rec = (exited or matching or candidates)[0]
        if rec.spec.kind == "body" and not rec.body_exited:
            self.fail(f"{rec}: end({condition.name}) before the body's finally blocks ran")
        rec.terminal.append(condition)
        return Code(rec, None)

    def child_end_called(self, name: str, parent: str, condition: EndCondition) -> Code | None:
        code: Code | None = None
        if condition is not EndCondition.SUSPENDED:
            # The parent's run that has this child running: after a cancel and a reschedule of
            # a composition without requirements, the old run may still be ending its children
            # while the new one runs the same ones. The condition tells them apart.
            cmd = self.cmd_by_name[parent]
            owners = [
                r
                for r in self.by_cmd.get(cmd, [])
                if r.segment == self.segment and name in r.children and r.children[name].live
            ]
            if len(owners) > 1:
                ending = condition is EndCondition.INTERRUPTED
                owners.sort(key=lambda r: r.run.state.live is ending)
            if owners:
                code = Code(owners[0], owners[0].children[name])
        if code is None:
            code = self.code_for(name, parent, None, f"end({condition.name})")
        if code is None:
            return None
        child = code.child
        assert child is not None
        if not child.live:
            self.fail(f"{code.rec}/{name}: end({condition.name}) but the child is not running")
        if condition is EndCondition.SUSPENDED:
            if child.pending_resume and child.spec.on_resume is not None:
                self.fail(f"{code.rec}/{name}: a second end(SUSPENDED) without a resume")
            child.pending_resume = True
        else:
            if child.spec.kind == "body" and not child.body_exited:
                self.fail(f"{code.rec}/{name}: end({condition.name}) before its finally ran")
            child.live = False
            child.ends += 1
        return code

    def resume_called(self, name: str, parent: str | None) -> Code | None:
        if parent is not None:
            code = self.code_for(name, parent, None, "on_resume")
            if code is None:
                return None
            assert code.child is not None
            owed = code.child.pending_resume or code.child.spec.on_end is None
            if not (code.child.live and owed):
                self.fail(f"{code.rec}/{name}: on_resume without an end(SUSPENDED) before it")
            code.child.pending_resume = False
            return code
        rec = self.live_rec(name, "on_resume")
        if rec is None:
            return None
        if rec.spec.on_end is not None and not rec.pending_resume:
            self.fail(f"{rec}: on_resume without an end(SUSPENDED) before it")
        if rec.resumes >= rec.suspensions:
            self.fail(f"{rec}: on_resume more often than it was suspended")
        rec.resumes += 1
        rec.pending_resume = False
        return Code(rec, None)

    # -- the execution instruments ---------------------------------------------------------------

    def enter(
        self,
        code: Code,
        what: str,
        *,
        need_running: bool = True,
        start: bool = False,
        hook: bool = False,
    ) -> None:
        rec, child = code.rec, code.child
        rec.log.append(what if child is None else f"{child.name}:{what}")
        state = rec.run.state
        who = f"{rec}/{_who(code)}"
        if rec.in_hook and not (hook and child is not None and rec.in_hook == "end(SUSPENDED)"):
            self.fail(f"{who}: {what} runs while the run's {rec.in_hook} has not returned")
        if child is not None and child.in_hook and not hook:
            self.fail(f"{who}: {what} runs while its {child.in_hook} has not returned")
        terminal_hook = hook and _terminal_label(what)
        if rec.terminal and not (terminal_hook and child is None) and not (hook and child):
            self.fail(f"{who}: {what} after the run's terminal end {rec.terminal[0].name}")
        if start:
            if child is not None:
                if child.live and child.spec.on_end is not None:
                    self.fail(f"{who}: child started again before its terminal end")
                child.live, child.body_exited = True, child.spec.kind != "body"
                child.starts += 1
                child.pending_resume = False
            elif rec.began:
                self.fail(f"{who}: started twice")
            else:
                rec.began = True
            if self.closing:
                self.fail(f"{who}: started during shutdown")
        if need_running and state is not RunState.RUNNING:
            self.fail(f"{who}: {what} executed while {state.name}")
        if what in ("slice", "foreign slice", "execute"):
            if rec.pending_resume:
                if rec.spec.on_resume is not None:
                    self.fail(f"{who}: {what} continued before the run's on_resume")
                rec.pending_resume = False
            if child is not None and child.pending_resume:
                if child.spec.on_resume is not None:
                    self.fail(f"{who}: {what} continued before its on_resume")
                child.pending_resume = False
        if what == "on_resume" and self.closing:
            self.fail(f"{who}: resumed during shutdown")
        # (done() follows execute() in the same step even when execute() just suspended the
        # run: it does not make a parked run active again.)
        if not hook and what not in ("finally", "after ctx.run", "done"):
            rec.parked = False
        if not rec.unwinding:
            self.check_exclusive(rec, who, what)
            rec.active = True
        rec.depth += 1
        code.inside = True

    def leave(self, code: Code) -> None:
        code.inside = False
        code.rec.depth -= 1
        if code.rec.depth < 0:  # pragma: no cover - instrument bug
            raise AssertionError(f"{code.rec}: negative depth")

    def frozen(self, rec: Rec) -> bool:
        """The run was suspended while a child's async terminal end hook, awaited by its body,
        was in progress: the driver holds that hook with the body, so it executes nothing until
        the run has resumed and the next tick has come (or the run is ended)."""
        if not rec.held or rec.in_hook:
            return False
        return rec.run.state is RunState.SUSPENDED or rec.run.state is RunState.RUNNING

    def busy(self, rec: Rec) -> bool:
        if rec.unwinding or self.frozen(rec):
            return False
        if rec.depth > 0:
            return True
        return rec.spec.on_end is not None and rec.active

    def check_exclusive(self, rec: Rec, who: str, what: str) -> None:
        reqs = rec.spec.requires
        if not reqs:
            return
        for other in self.current():
            if other is rec or not (other.spec.requires & reqs):
                continue
            if self.busy(other):
                common = ",".join(sorted(other.spec.requires & reqs))
                self.fail(
                    f"{who} {what} on {{{common}}} while {other} has not stopped "
                    f"(its log: {other.log[-4:]})"
                )

    def current(self) -> list[Rec]:
        return [r for r in self.recs if r.segment == self.segment]

    # -- events (observed, never trusted for decisions) ------------------------------------------

    def on_event(self, event: Event) -> None:
        run = event.run
        if run is None:
            return
        rec = self.by_run.get(run)
        if isinstance(event, (Queued, Suspended)):
            self.arrivals += 1
            self.arrival[run] = self.arrivals
            if isinstance(event, Suspended) and rec is not None:
                rec.parked = True
                rec.held = rec.held or any(
                    _terminal_label(c.in_hook) for c in rec.children.values()
                )
                rec.suspensions += 1
        elif isinstance(event, Resumed):
            if rec is not None:
                rec.granted_back = True
                rec.regrants += 1
            self.check_served_in_order(run)
        elif isinstance(event, Ended) and rec is not None:
            rec.unwinding = rec.parked

    def line_key(self, run: Run) -> tuple[int, int]:
        return (-run.priority, self.arrival.get(run, 0))

    def check_served_in_order(self, resumed: Run) -> None:
        """At a resumption, every waiter ahead of it in line must still be blocked."""
        running = [r.run for r in self.current() if r.run.state is RunState.RUNNING]
        for rec in self.current():
            waiter = rec.run
            if waiter.state not in WAITING or waiter is resumed:
                continue
            if self.line_key(waiter) >= self.line_key(resumed):
                continue
            # The scheduler's own table, too: the resumption may come from inside the very
            # schedule() call whose newcomer the model has not recorded yet.
            blocked = any(
                other is not resumed and other.requires & waiter.requires for other in running
            ) or any(
                scheduler_of(waiter).holder(req) not in (None, resumed) for req in waiter.requires
            )
            if not blocked:
                self.fail(
                    f"{resumed!r} resumed while {waiter!r}, ahead of it in line, could have gone"
                )

    # -- decisions -------------------------------------------------------------------------------

    def register(self, cmd: Command, run: Run) -> Rec:
        rec = self.by_run.get(run)
        if rec is None:
            rec = Rec(run, cmd, self.spec_of[cmd], self.segment)
            self.by_run[run] = rec
            self.recs.append(rec)
            self.by_cmd.setdefault(cmd, []).append(rec)
        return rec

    def holders_of(self, reqs: frozenset[str]) -> list[Rec]:
        return [
            r for r in self.current() if r.run.state is RunState.RUNNING and r.spec.requires & reqs
        ]

    def predict_verdict(self, spec: Spec) -> tuple[RunState, list[Rec]]:
        holders = self.holders_of(spec.requires)
        if not holders:
            return RunState.RUNNING, []
        top = max(h.spec.priority for h in holders)
        if top > spec.priority:
            queue = spec.blocked is BlockedBehavior.QUEUE
            return (RunState.QUEUED if queue else RunState.REJECTED), []
        if top == spec.priority and spec.conflict is not ConflictBehavior.OVERRIDE:
            queue = spec.conflict is ConflictBehavior.QUEUE
            return (RunState.QUEUED if queue else RunState.REJECTED), []
        return RunState.RUNNING, holders

    def schedule_from(self, cmd: Command, where: str, *, exact: bool = False) -> Run | None:
        """``sched.schedule(cmd)`` checked against the model (exactly, from the scenario)."""
        sched = self.sched
        assert sched is not None
        spec = self.spec_of[cmd]
        live = sched.run_of(cmd)
        before = {r: r.run.state for r in self.current()} if exact else {}
        verdict, holders = self.predict_verdict(spec)
        run = sched.schedule(cmd)
        if live is not None:
            if run is not live:
                self.fail(f"{where}: scheduling live {cmd.name} returned a new run")
            if exact:
                self.compare(before, where)
            return run
        rec = self.register(cmd, run)
        if self.closing or kernel_of(sched).closing:
            if run.state is not RunState.REJECTED:
                self.fail(f"{where}: schedule({rec}) during shutdown was not rejected")
            return run
        if run.state is not verdict:
            self.fail(f"{where}: schedule({rec}) -> {run.state.name}, expected {verdict.name}")
        for holder in holders:
            want = (
                RunState.SUSPENDED
                if holder.spec.interrupted is InterruptedBehavior.SUSPEND
                else RunState.INTERRUPTED
            )
            if holder.run.state is not want:
                self.fail(
                    f"{where}: schedule({rec}) left holder {holder} {holder.run.state.name}, "
                    f"expected {want.name}"
                )
        if exact:
            expected = dict(before)
            expected[rec] = verdict
            for holder in holders:
                expected[holder] = (
                    RunState.SUSPENDED
                    if holder.spec.interrupted is InterruptedBehavior.SUSPEND
                    else RunState.INTERRUPTED
                )
            self.serve(expected, exclude={*holders, rec})
            self.compare(expected, where)
        return run

    def cancel_from(
        self, index: int, where: str, *, via_run: bool = False, exact: bool = False
    ) -> None:
        if not self.rule_cmds:
            return
        sched = self.sched
        assert sched is not None
        cmd = self.rule_cmds[index % len(self.rule_cmds)]
        before = {r: r.run.state for r in self.current()} if exact else {}
        run = sched.run_of(cmd)
        if via_run:
            recs = [r for r in self.by_cmd.get(cmd, []) if r.segment == self.segment]
            if not recs:
                return
            run = recs[-1].run
            run.cancel()
        else:
            sched.cancel(cmd)
        if run is None:
            if exact:
                self.compare(before, where)
            return
        rec = self.rec_of(run, "cancel")
        prior = before.get(rec)
        if exact and prior is not None:
            expected = dict(before)
            if prior is RunState.QUEUED:
                expected[rec] = RunState.CANCELLED
            elif prior.live:
                expected[rec] = RunState.INTERRUPTED
            self.serve(expected, exclude={rec})
            self.compare(expected, where)
        elif run.state.live:
            self.fail(f"{where}: cancel({rec}) left it {run.state.name}")

    def serve(self, expected: dict[Rec, RunState], exclude: set[Rec]) -> None:
        """The waiting line on the predicted states: by priority then arrival, all-or-nothing."""
        held: set[str] = set()
        for rec, state in expected.items():
            if state is RunState.RUNNING:
                held |= rec.spec.requires
        line = sorted(
            (r for r, s in expected.items() if s in WAITING and r not in exclude),
            key=lambda r: self.line_key(r.run),
        )
        for rec in line:
            if not (rec.spec.requires & held):
                expected[rec] = RunState.RUNNING
                held |= rec.spec.requires

    def compare(self, expected: dict[Rec, RunState], where: str) -> None:
        wrong = [
            f"{rec.cmd.name}: {rec.run.state.name} (expected {state.name})"
            for rec, state in expected.items()
            if rec.run.state is not state
        ]
        if wrong:
            self.fail(f"{where}: " + ", ".join(wrong))

    # -- checks at rest --------------------------------------------------------------------------

    def check_rec_at_rest(self, rec: Rec, where: str) -> None:
        state = rec.run.state
        if rec.depth and not self.frozen(rec):
            self.fail(f"{where}: {rec} still executing at rest")
        if state.live:
            return
        if rec.started:
            want = TERMINAL_CONDITION.get(state)
            if rec.spec.on_end is not None and rec.terminal != [want]:
                self.fail(f"{where}: {rec} got terminal ends {rec.terminal}, expected [{want}]")
            if rec.active and rec.spec.on_end is not None and not rec.unwinding:
                self.fail(f"{where}: {rec} ended but never stopped")
            for child in rec.children.values():
                if child.spec.on_end is None:
                    continue  # its end is not observable
                if child.live or child.ends != child.starts:
                    self.fail(
                        f"{where}: {rec} ended but child {child.name} started {child.starts} "
                        f"times and ended {child.ends}"
                    )
        elif rec.terminal or rec.pending_resume or rec.children:
            self.fail(f"{where}: {rec} never started but got hooks or ran children")
        if state is RunState.FAILED and not isinstance(rec.run.exception, InjectedFault):
            self.fail(f"{where}: {rec} FAILED with {rec.run.exception!r}")

    def check_quiet(self, where: str) -> None:
        """After ``settle()``: ownership, service, hooks owed, the scheduler's own tables."""
        sched = self.sched
        assert sched is not None
        owners: dict[str, Rec] = {}
        recs = self.current()
        for rec in recs:
            run, state = rec.run, rec.run.state
            self.check_rec_at_rest(rec, where)
            if state is RunState.RUNNING:
                for req in rec.spec.requires:
                    if req in owners:
                        self.fail(f"{where}: {req} held by both {owners[req]} and {rec}")
                    owners[req] = rec
            if state.live and sched.run_of(rec.cmd) is not run:
                self.fail(f"{where}: {rec} live but not the command's live run")
            if state is RunState.SUSPENDED and rec.started:
                if rec.spec.on_end is not None and not rec.pending_resume:
                    self.fail(f"{where}: {rec} SUSPENDED but end(SUSPENDED) never delivered")
                for child in rec.children.values():
                    if child.live and child.spec.on_end is not None and not child.pending_resume:
                        self.fail(f"{where}: {rec} SUSPENDED but its child {child.name} was not")
        for rec in recs:
            if rec.run.state in WAITING and not (rec.spec.requires & set(owners)):
                self.fail(f"{where}: {rec} waits although all its requirements are free")
        for req in REQS:
            holder = sched.holder(req)
            expect = owners.get(req)
            if (holder is None) != (expect is None) or (expect and holder is not expect.run):
                self.fail(f"{where}: holder({req}) is {holder!r}, model says {expect}")
        live_cmds = {r.cmd for r in recs if r.run.state.live}
        for cmd in live_cmds:
            if not sched.is_scheduled(cmd):
                self.fail(f"{where}: {cmd.name} live but is_scheduled() is False")
        stats = sched.statistics()
        live = stats.running + stats.suspended + stats.queued
        probes = sum(1 for cmd in self.probe_cmds if sched.is_scheduled(cmd))
        if live != len(live_cmds) + probes:
            self.fail(f"{where}: scheduler has {live} live runs, the model {len(live_cmds)}")
        if stats.owed != 0:
            self.fail(f"{where}: scheduler owes {stats.owed} after settle()")
        watch = sched._watch  # on by default; every slice and hook it was told of has ended
        if watch is None or watch.who is not None or watch.what is not None:
            record = None if watch is None else (watch.who, watch.what)
            self.fail(f"{where}: the stall watchdog's record is {record!r} at rest")

    async def probe(self, where: str) -> None:
        """A fresh command on a fresh requirement must still run: the scheduler survived."""
        sched = self.sched
        assert sched is not None
        self.probes += 1
        seen: list[EndCondition] = []

        async def body(ctx: Context) -> None:
            return None

        cmd = Command(
            body, name=f"probe{self.probes}", requires=(f"probe{self.probes}",), on_end=seen.append
        )
        self.probe_cmds.add(cmd)
        run = sched.schedule(cmd)
        await sched.settle()
        self.probe_cmds.discard(cmd)
        if run.state is not RunState.FINISHED or seen != [EndCondition.NATURALLY]:
            self.fail(f"{where}: probe ended {run.state.name} with {seen}: scheduler unusable")

    def check_after_shutdown(self, sched: Scheduler, where: str) -> None:
        for rec in self.current():
            if rec.run.state.live:
                self.fail(f"{where}: {rec} still {rec.run.state.name} after shutdown")
            else:
                self.check_rec_at_rest(rec, where)
        arbiter = kernel_of(sched).arbiter
        stats = sched.statistics()
        tables = {
            "live": stats.running + stats.suspended + stats.queued,
            **arbiter.table_sizes(),
            "stepped": stats.stepped,
            "jobs": stats.jobs,
            "parked": stats.parked,
            "owed": stats.owed,
        }
        leftover = {k: v for k, v in tables.items() if v}
        if leftover:
            self.fail(f"{where}: tables not empty after shutdown: {leftover}")


def _terminal_label(label: str) -> bool:
    return label.startswith("end(") and label != "end(SUSPENDED)"


def _who(code: Code) -> str:
    return code.child.name if code.child is not None else "run"


# -- the interpreter -----------------------------------------------------------------------------


async def apply(world: World, op: Op, where: str) -> None:
    sched = world.sched
    assert sched is not None
    if isinstance(op, (Schedule, Reschedule, Cancel, Bump)):
        decide(world, op, where, exact=True)
    elif isinstance(op, Burst):
        for i, sub in enumerate(op.ops):
            decide(world, sub, f"{where}.{i}", exact=True)
    elif isinstance(op, CancelAll):
        before = {r: r.run.state for r in world.current()}
        sched.cancel_all()
        expected = {
            r: (RunState.CANCELLED if s is RunState.QUEUED else RunState.INTERRUPTED)
            if s.live
            else s
            for r, s in before.items()
        }
        world.compare(expected, f"{where} cancel_all")
    elif isinstance(op, Tick):
        for _ in range(op.count):
            await sched.tick()
    elif isinstance(op, Advance):
        world.clock.advance(op.seconds)
        await sched.tick()
    elif isinstance(op, Jump):
        world.clock.jump(op.seconds)
        hypothesis.event("the clock stepped back" if op.seconds < 0 else "the clock jumped ahead")
        await sched.tick()
    elif isinstance(op, Flag):
        world.flags[op.index] = op.value
    elif isinstance(op, Fire):
        event = world.foreign[op.index]
        world.foreign[op.index] = None
        if event is not None:
            event.set()
            await anyio.wait_all_tasks_blocked()
    await sched.settle()


def decide(world: World, op: Decision, where: str, *, exact: bool) -> None:
    if isinstance(op, Schedule):
        cmd = world.make(op.spec)
        world.rule_cmds.append(cmd)
        world.schedule_from(cmd, f"{where} schedule", exact=exact)
    elif isinstance(op, Reschedule):
        if world.rule_cmds:
            cmd = world.rule_cmds[op.index % len(world.rule_cmds)]
            world.schedule_from(cmd, f"{where} reschedule {cmd.name}", exact=exact)
    elif isinstance(op, Bump):
        if world.rule_cmds:
            target = world.spec_of[world.rule_cmds[op.index % len(world.rule_cmds)]]
            spec = dataclasses.replace(
                op.spec, requires=target.requires, priority=3, conflict=ConflictBehavior.OVERRIDE
            )
            cmd = world.make(spec)
            world.rule_cmds.append(cmd)
            world.schedule_from(cmd, f"{where} bump", exact=exact)
    else:
        world.cancel_from(op.index, f"{where} cancel", via_run=op.via_run, exact=exact)


async def run_segment(world: World, ops: list[Op], start: int) -> int:
    """Open a scheduler, run operations until a shutdown step (or the end); return where."""
    world.segment += 1
    world.closing = False
    world.foreign = [None, None]
    index = start
    shutdown: Shutdown | None = None
    with anyio.CancelScope() as outer:
        try:
            async with Scheduler(
                period=None, clock=world.clock, hook_timeout=HOOK_TIMEOUT
            ) as sched:
                world.sched = sched
                sched.events.subscribe(world.on_event)
                while index < len(ops):
                    op = ops[index]
                    where = f"step {index} {type(op).__name__}"
                    index += 1
                    if isinstance(op, Shutdown):
                        shutdown = op
                        for i, sub in enumerate(op.burst):
                            decide(world, sub, f"{where}.{i}", exact=True)
                        world.assert_clean(where)
                        if op.mode == "raise":
                            world.closing = True
                            raise Shut()
                        if op.mode == "interrupt":
                            await interrupt(world, sched, where)
                            break
                        if op.mode == "cancel":
                            # Delivering the cancellation lets other tasks run first: those
                            # may legitimately still begin, so "closing" is not set here.
                            outer.cancel()
                            await anyio.lowlevel.checkpoint()
                        world.closing = True
                        break
                    await apply(world, op, where)
                    world.check_quiet(where)
                    await world.probe(where)
                    world.assert_clean(where)
                world.closing = True
        except Shut as exc:
            raised: BaseException | None = exc
        else:
            raised = None
    if shutdown is not None and shutdown.mode == "raise":
        assert type(raised) is Shut, f"propagated as {raised!r}, not unchanged"
    if shutdown is not None and shutdown.mode == "cancel":
        assert outer.cancelled_caught, "outside cancellation did not end the scheduler"
    world.check_after_shutdown(sched, f"after shutdown at step {index - 1}")
    world.assert_clean(f"shutdown at step {index - 1}")
    return index


class SteppingClock:
    """A virtual clock that can also step, back or ahead, the way a robot's clock may."""

    def __init__(self) -> None:
        self.inner = VirtualClock()
        self.offset = 0.0

    def now(self) -> float:
        return self.inner.now() + self.offset

    def advance(self, seconds: float) -> None:
        self.inner.advance(seconds)

    def jump(self, seconds: float) -> None:
        self.offset += seconds

    async def sleep_until(self, deadline: float) -> None:
        await self.inner.sleep_until(deadline - self.offset)


class Interrupt(BaseException):
    """Ctrl+C in miniature: a base exception of the scenario's own."""


async def interrupt(world: World, sched: Scheduler, where: str) -> None:
    """A command raises a base exception: everything ends, and it leaves ``settle()``."""
    await sched.settle()  # the burst's effects first: from here on nothing may begin
    world.check_quiet(where)
    world.closing = True
    raised = Interrupt()

    async def interrupter(ctx: Context) -> None:
        raise raised

    sched.schedule(Command(interrupter, name="interrupter"))
    hypothesis.event("a base exception stopped the scheduler")
    try:
        await sched.settle()
    except Interrupt as exc:
        if exc is not raised:
            world.fail(f"{where}: a different base exception left settle(): {exc!r}")
    else:
        world.fail(f"{where}: the base exception raised by a command did not leave settle()")


async def run_scenario(ops: list[Op]) -> World:
    world = World()
    index = 0
    while True:
        index = await run_segment(world, ops, index)
        if index >= len(ops):
            break
    return world


# -- the tests -----------------------------------------------------------------------------------

CI = os.environ.get("HYPOTHESIS_PROFILE") == "ci"
EXAMPLES = int(os.environ.get("IVY_STATEFUL_EXAMPLES", "2000" if CI else "200"))
# The suspension-focused scenarios: half as many again (on top of the general ones).
SUSPENSION_EXAMPLES = max(1, EXAMPLES // 2)


# Real seconds: a scenario takes milliseconds; one still running after this has deadlocked.
SCENARIO_BOUND = float(os.environ.get("IVY_STATEFUL_BOUND", "30"))


async def check_scenario(ops: list[Op]) -> None:
    """Run ``ops`` (the model checks after every step), then tag what the scenario exercised."""
    for i, op in enumerate(ops):
        note(f"{i}: {op!r}")
    # Injected failures are reported through logging: count them instead of formatting them.
    with counted_reports(logging.ERROR) as reports, anyio.move_on_after(SCENARIO_BOUND) as bound:
        world = await run_scenario(ops)
    assert not bound.cancelled_caught, f"the scenario hung: unfinished after {SCENARIO_BOUND} s"
    assert reports.count >= world.faults_fired, "an injected failure was not reported"
    # What the scenario exercised (see --hypothesis-show-statistics).
    recs = world.recs
    event(f"runs: {min(len(recs), 20) // 5 * 5}+")
    for label, seen in (
        ("a run was suspended", any(r.suspensions for r in recs)),
        ("a suspended run resumed", any(r.resumes or r.regrants for r in recs)),
        ("a run was suspended twice", any(r.suspensions > 1 for r in recs)),
        ("a run waited in the queue", any(r.run.state is RunState.CANCELLED for r in recs)),
        ("a composition ran", any(r.spec.composed and r.started for r in recs)),
        ("a ctx.run child ran", any(".i" in c for r in recs for c in r.children)),
        ("a failure was injected", world.faults_fired > 0),
        ("a run failed", any(r.run.state is RunState.FAILED for r in recs)),
        ("several schedulers", world.segment > 1),
    ):
        if seen:
            event(label)


@pytest.mark.timeout(int(os.environ.get("IVY_STATEFUL_TIMEOUT", "900")))
@settings(max_examples=EXAMPLES, deadline=None, derandomize=CI)
@given(ops=scenarios)
async def test_nothing_is_ever_lost(ops: list[Op]) -> None:
    await check_scenario(ops)


@pytest.mark.timeout(int(os.environ.get("IVY_STATEFUL_TIMEOUT", "900")))
@settings(max_examples=SUSPENSION_EXAMPLES, deadline=None, derandomize=CI)
@given(ops=suspension_scenarios)
async def test_nothing_is_ever_lost_across_suspensions(ops: list[Op]) -> None:
    await check_scenario(ops)
