"""``sched.snapshot()``: a frozen picture of the scheduler at one instant.

What a programmer asks when the robot misbehaves: which command holds the arm right now, who
waits for it and for how long, what the composition is doing inside, and whether the loop keeps
its period. A snapshot answers from the scheduler's own bookkeeping (nothing is recorded ahead of
time), costs a walk over the live runs, and is made of frozen values, so it can be kept,
compared, printed or sent to a dashboard while the scheduler moves on.

Children of a run are read from its *frames* (``run._frames``: the activations running inline in
it, for ``ctx.run`` and compositions), nested by the frame each runs inside (``parent``). A step
program that runs children of its own that are not frames may expose them with an optional
``children()`` method returning activations (the `HasChildren` protocol); the snapshot then
shows them nested under that frame. Nothing else about compositions is assumed.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from ._enums import RunState
from ._events import requirement_label
from ._protocols import HasChildren
from ._validate import callable_name

if TYPE_CHECKING:
    from ._arbiter import Arbiter
    from ._command import Activation
    from ._run import Run

__all__ = [
    "FrameSnapshot",
    "RequirementSnapshot",
    "RunFacts",
    "RunSnapshot",
    "Snapshot",
    "TickStatistics",
    "take_snapshot",
]

_MAX_DEPTH = 32  # a runaway children() chain must not hang a debugging aid


@dataclass(frozen=True)
class FrameSnapshot:
    """One child running inline in a run (a composition's child, or a ``ctx.run``)."""

    name: str
    """The child command's name."""
    children: tuple[FrameSnapshot, ...] = ()
    """Its own active children, when its step program exposes them."""


@dataclass(frozen=True)
class RunSnapshot:
    """One live run: what it is, where it stands, since when."""

    name: str
    state: RunState
    priority: int
    requires: tuple[str, ...]
    """Its requirements, by label (see `requirement_label`), sorted."""
    since: float
    """Scheduler time at which it entered ``state``."""
    time_in_state: float
    """Seconds of scheduler time spent in ``state`` so far."""
    blocked_by: str | None
    """For a queued run: the command it waits behind."""
    scheduled_at: str
    """``file:line`` that scheduled it."""
    children: tuple[FrameSnapshot, ...] = ()
    """Its active inline children, outermost first."""
    run: Run | None = field(default=None, repr=False, compare=False)
    """The live [`Run`][ivy_async.Run] itself (for tools; it keeps changing)."""

    def describe(self) -> str:
        """One line: ``"raise arm  RUNNING  p1  [arm]  2.40 s"``."""
        reqs = ", ".join(self.requires)
        line = (
            f"{self.name}  {self.state.name}  p{self.priority}  [{reqs}]  "
            f"{self.time_in_state:.2f} s"
        )
        if self.blocked_by is not None:
            line += f"  behind {self.blocked_by}"
        return line


@dataclass(frozen=True)
class RequirementSnapshot:
    """One requirement: who holds it, and who waits for it in serving order."""

    requirement: Hashable = field(compare=False)
    label: str
    holder: str | None
    """The command of the running run that holds it, or None when it is free."""
    waiters: tuple[str, ...]
    """Queued and suspended runs that want it, in the order they would be served."""
    draining: str | None = None
    """A run that held it last and is still finishing its end or suspension hook."""


@dataclass(frozen=True)
class TickStatistics:
    """How the loop keeps its period (durations in real seconds)."""

    count: int
    last: float
    mean: float
    max: float
    overruns: int
    period: float | None
    """The periodic loop's period, or None for manual ticking."""


@dataclass(frozen=True)
class SchedulerStatistics:
    """What ``sched.statistics()`` returns: counts of now, cheap to take (no per-run records).

    >>> stats = sched.statistics()                      # doctest: +SKIP
    >>> stats.owed == 0 and stats.ticks.overruns == 0   # settled, and keeping its period
    True
    """

    ticks: TickStatistics
    running: int
    """Runs that hold their requirements now."""
    suspended: int
    queued: int
    held: int
    """Requirements held by a running run."""
    owed: int
    """Work still owed before the scheduler is quiet: 0 once ``settle()`` has returned."""
    stepped: int
    """Step programs (built commands, utilities) stepped at every tick."""
    parked: int
    """Bodies parked at ``ctx.tick()``."""
    sleeping: int
    """Live timers (``ctx.sleep``, built commands waiting for a deadline)."""
    predicates: int
    """Pending ``ctx.wait_until`` predicates, evaluated at every tick."""
    jobs: int
    """Consequences of decisions not yet carried out."""
    parked_withdrawn: int = 0
    """Entries of the tick gate whose body left before the tick (its run was cancelled), not
    yet dropped: they are dropped in bulk once they outnumber the parked ones, and at the tick."""
    sleeping_withdrawn: int = 0
    """Timer entries withdrawn (a cancelled sleep), not yet dropped: bounded the same way."""
    predicates_withdrawn: int = 0
    """Withdrawn ``wait_until`` predicates, not yet dropped: bounded the same way."""
    bindings: int = 0
    """Live bindings (``sched.bind``, ``ctx.bind``; one made by a run that has ended is dropped
    at the next tick's poll)."""
    closing: bool = False
    """Shutting down, or stopped by a base exception or a failed clock: nothing starts or
    resumes any more, and every run is ending."""
    closed: bool = False
    """The ``async with`` block has been left: the scheduler takes no more calls. An entered
    scheduler that is neither closing nor closed is open."""


@dataclass(frozen=True)
class Snapshot:
    """What ``sched.snapshot()`` returns.

    ``running`` in scheduling order; ``suspended`` and ``queued`` in the order the waiting line
    would serve them (priority, then arrival).
    """

    time: float
    running: tuple[RunSnapshot, ...]
    suspended: tuple[RunSnapshot, ...]
    queued: tuple[RunSnapshot, ...]
    requirements: tuple[RequirementSnapshot, ...]
    """Every requirement that is held, draining or waited for, sorted by label."""
    ticks: TickStatistics

    @property
    def runs(self) -> tuple[RunSnapshot, ...]:
        """Every live run: running, then suspended, then queued."""
        return self.running + self.suspended + self.queued

    def run(self, name: str) -> RunSnapshot | None:
        """The live run of the command called ``name``, if any."""
        return next((r for r in self.runs if r.name == name), None)

    def holder(self, requirement: Hashable) -> str | None:
        """The command holding ``requirement`` (a requirement object or its label), if any."""
        for req in self.requirements:
            if req.label == requirement or req.requirement == requirement:
                return req.holder
        return None

    def __str__(self) -> str:
        """The tables of [`render_snapshot`][ivy_async.live.render_snapshot], in plain text:
        ``print(sched.snapshot())``.

        >>> print(sched.snapshot())                         # doctest: +SKIP
        ivy_async at 2.40 s
        command    state      prio  requires  for     inside / waiting for
        score      running    1     arm       0.40 s  raise arm
        hold arm   suspended  0     arm       2.00 s
        <BLANKLINE>
        requirement  holder  waiting
        arm          score   hold arm
        <BLANKLINE>
        ticks 120  last 0.05 ms  mean 0.04 ms  max 0.30 ms  overruns 0
        """
        runs = [
            [
                run.name,
                run.state.name.lower(),
                str(run.priority),
                ", ".join(run.requires),
                f"{run.time_in_state:.2f} s",
                f"behind {run.blocked_by}" if run.blocked_by is not None else _inside(run.children),
            ]
            for run in self.runs
        ] or [["(nothing running)", "", "", "", "", ""]]
        reqs = [
            [
                req.label,
                req.holder or (f"({req.draining} finishing)" if req.draining else "free"),
                ", ".join(req.waiters),
            ]
            for req in self.requirements
        ]
        t = self.ticks
        columns = ["command", "state", "prio", "requires", "for", "inside / waiting for"]
        return "\n\n".join(
            [
                f"ivy_async at {self.time:.2f} s\n" + _table(columns, runs),
                _table(["requirement", "holder", "waiting"], reqs),
                f"ticks {t.count}  last {t.last * 1e3:.2f} ms  mean {t.mean * 1e3:.2f} ms  "
                f"max {t.max * 1e3:.2f} ms  overruns {t.overruns}",
            ]
        )


def _inside(frames: tuple[FrameSnapshot, ...]) -> str:
    """Inline children as ``"parallel > intake, shooter"``."""
    parts = []
    for frame in frames:
        inner = _inside(frame.children)
        parts.append(f"{frame.name} > {inner}" if inner else frame.name)
    return ", ".join(parts)


def _table(header: list[str], rows: list[list[str]]) -> str:
    """Left-aligned columns two spaces apart, no trailing blanks."""
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
        for row in [header, *rows]
    )


class RunFacts(Protocol):
    """What a snapshot asks the kernel of each run (the kernel's door: `ivy_async._kernel`)."""

    def since(self, run: Run) -> float: ...

    def frames(self, run: Run) -> Sequence[Activation]: ...

    def activation(self, run: Run) -> Activation | None: ...


def take_snapshot(
    now: float, live: Iterable[Run], arbiter: Arbiter, ticks: TickStatistics, facts: RunFacts
) -> Snapshot:
    """A snapshot of ``live`` runs and ``arbiter``'s tables at ``now`` (fed by the scheduler,
    which gives its kernel as the ``facts`` of each run)."""
    running = tuple(_run_snapshot(run, now, facts) for run in live if run.state is RunState.RUNNING)
    waiting = arbiter.waiting()
    suspended = tuple(
        _run_snapshot(r, now, facts) for r in waiting if r.state is RunState.SUSPENDED
    )
    queued = tuple(_run_snapshot(r, now, facts) for r in waiting if r.state is RunState.QUEUED)

    wanted: dict[Hashable, list[str]] = {}
    for run in waiting:
        for req in run._requires:
            wanted.setdefault(req, []).append(run.command.name)
    reqs: dict[Hashable, None] = dict.fromkeys(arbiter.owner)
    reqs.update(dict.fromkeys(arbiter.draining))
    reqs.update(dict.fromkeys(wanted))
    requirements = sorted(
        (
            RequirementSnapshot(
                requirement=req,
                label=requirement_label(req),
                holder=_command_name(arbiter.owner.get(req)),
                waiters=tuple(wanted.get(req, ())),
                draining=_command_name(arbiter.draining.get(req)),
            )
            for req in reqs
        ),
        key=lambda r: r.label,
    )
    return Snapshot(now, running, suspended, queued, tuple(requirements), ticks)


def _command_name(run: Run | None) -> str | None:
    return None if run is None else run.command.name


def _run_snapshot(run: Run, now: float, facts: RunFacts) -> RunSnapshot:
    blocked_by = run.blocked_by
    since = facts.since(run)
    return RunSnapshot(
        name=run.command.name,
        state=run.state,
        priority=run._priority,
        requires=tuple(sorted(requirement_label(r) for r in run._requires)),
        since=since,
        time_in_state=max(0.0, now - since),
        blocked_by=None if blocked_by is None else blocked_by.command.name,
        scheduled_at=run._scheduled_at,
        children=_children_of(run, facts),
        run=run,
    )


def _children_of(run: Run, facts: RunFacts) -> tuple[FrameSnapshot, ...]:
    frames = list(facts.frames(run))
    if not frames:
        root = facts.activation(run)
        nested = None if root is None else _program_children(root, 0)
        return nested or ()
    # Each frame knows the frame it runs inside: nest by that, so a deadline's children appear
    # under the deadline, not beside it.
    inside: dict[int, list[Activation]] = {}
    for frame in frames:
        parent = frame.parent
        inside.setdefault(0 if parent is None or parent not in frames else id(parent), []).append(
            frame
        )
    return tuple(_nested(frame, inside, 0) for frame in inside.get(0, ()))


def _nested(
    activation: Activation, inside: dict[int, list[Activation]], depth: int
) -> FrameSnapshot:
    children = inside.get(id(activation))
    if children is None or depth >= _MAX_DEPTH:
        return _frame(activation, depth)
    return FrameSnapshot(
        name=_frame_name(activation),
        children=tuple(_nested(child, inside, depth + 1) for child in children),
    )


def _program_children(activation: Activation, depth: int) -> tuple[FrameSnapshot, ...] | None:
    program = activation.program
    if not isinstance(program, HasChildren) or depth >= _MAX_DEPTH:
        return None
    try:
        return tuple(_frame(child, depth + 1) for child in program.children())
    except Exception:  # a debugging aid must not fail because a composition is mid-change
        return None


def _frame_name(activation: Activation) -> str:
    command = activation.command
    if command is not None:
        return command.name
    if activation.body is not None:
        return callable_name(activation.body, "<lambda>")
    return type(activation.program).__name__


def _frame(activation: Activation, depth: int) -> FrameSnapshot:
    return FrameSnapshot(
        name=_frame_name(activation), children=_program_children(activation, depth) or ()
    )
