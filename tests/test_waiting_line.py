"""The waiting line: served by priority then arrival, all-or-nothing, in O(log N) per waiter.

The arbiter keeps one heap per requirement and parks each waiter in the line of one requirement
that blocks it. The property test below drives the arbiter the way the scheduler does (holders
start, end and are suspended into the line; waiters queue and are cancelled; the line is served
after each operation or, as during a tick, after several) and checks every serving against the
definition: sort every waiter wanting a freed requirement by (priority descending, arrival) and
let each go that finds all of its requirements free. The scheduler-level tests pin the corner
cases the heaps bring: waiters blocked on one of several requirements, moved between lines, and
withdrawn while their entries are still in a heap.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ivy_async import BlockedBehavior, Command, Context, InterruptedBehavior, RunState, Scheduler
from ivy_async._arbiter import Arbiter
from ivy_async._kernel import Run, kernel_of
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

REQS = ("arm", "wrist", "drive", "intake")
Q = BlockedBehavior.QUEUE
SUSPEND = InterruptedBehavior.SUSPEND


# -- the arbiter against the definition ----------------------------------------------------------


async def _idle(ctx: Context) -> None:
    await ctx.tick()


_OWNER = Scheduler(period=None, clock=VirtualClock())  # the runs' scheduler: never started


@dataclass
class Line:
    """The arbiter under test and what the definition says it must hold."""

    arbiter: Arbiter = field(default_factory=Arbiter)
    running: list[Run] = field(default_factory=list)
    waiting: dict[Run, None] = field(default_factory=dict)
    freed: list[Hashable] = field(default_factory=list)
    made: int = 0
    # The definition's own count of arrivals in the line (the order among equal priorities).
    arrival: dict[Run, int] = field(default_factory=dict)
    arrivals: int = 0

    def run(self, requires: frozenset[str], priority: int) -> Run:
        self.made += 1
        cmd = Command(_idle, name=f"c{self.made}", requires=tuple(sorted(requires)))
        return Run(cmd.set_priority(priority), kernel_of(_OWNER), "test")

    def claim(self, run: Run) -> None:
        self.arbiter.claim(run)
        self.running.append(run)

    def release(self, run: Run) -> None:
        self.running.remove(run)
        self.freed.extend(self.arbiter.release(run, keep_draining=False))

    def enqueue(self, run: Run) -> None:
        self.arbiter.enqueue(run)
        self.waiting[run] = None
        self.arrivals += 1
        self.arrival[run] = self.arrivals

    def serve(self) -> None:
        freed, self.freed = self.freed, []
        expected = self.definition(freed)
        granted = self.arbiter.serve(freed)
        assert granted == expected
        for run in granted:
            del self.waiting[run]
            self.claim(run)

    def definition(self, freed: list[Hashable]) -> list[Run]:
        owner = dict(self.arbiter.owner)
        candidates = [w for w in self.waiting if w._requires & set(freed)]
        granted = []
        for run in sorted(candidates, key=lambda w: (-w._priority, self.arrival[w])):
            if not any(req in owner for req in run._requires):
                granted.append(run)
                owner.update(dict.fromkeys(run._requires, run))
        return granted

    def check_at_rest(self) -> None:
        """After serving everything freed: nobody waits who could go, and the tables agree."""
        arbiter = self.arbiter
        assert arbiter.waiting() == sorted(
            self.waiting, key=lambda w: (-w._priority, self.arrival[w])
        )
        for run in self.waiting:
            assert any(req in arbiter.owner for req in run._requires) or not run._requires
        for req in REQS:
            assert arbiter.is_wanted(req) == any(req in w._requires for w in self.waiting)
        sizes = arbiter.table_sizes()
        assert sizes["waiting"] == len(self.waiting)
        assert sizes["line_entries"] <= 2 * len(self.waiting) + 17 * sizes["lines"]


KINDS = ("new", "new", "end", "cancel", "serve")
HOWS = ("queue", "suspend", "end")

# Each operation is four small integers (cheap to draw and to shrink): what it is, a set of
# requirements (a bit mask over REQS), a number and a way; each kind uses what it needs:
# - "new": a newcomer on the requirements with priority ``n % 3``: it starts if all is free,
#   else it queues or (like a higher priority) takes over, each holder it displaces suspended
#   into the line or ended, as ``how`` says;
# - "end": holder ``n`` ends; "cancel": waiter ``n`` is cancelled;
# - "serve": a tick's slices are over: the line is served.
operations = st.lists(
    st.tuples(
        st.integers(0, len(KINDS) - 1),
        st.integers(1, 2 ** len(REQS) - 1),
        st.integers(0, 30),
        st.integers(0, len(HOWS) - 1),
    ),
    min_size=10,
    max_size=60,
)


@settings(max_examples=500)  # cheap (no event loop), and the bad interleavings are rare
@given(operations, st.booleans())
def test_serving_is_the_sort_of_every_waiter_wanting_a_freed_requirement(
    ops: list[tuple[int, int, int, int]], batched: bool
) -> None:
    # ``batched``: the line is served only at "serve" (as during a tick), else after each op.
    line = Line()
    for k, mask, n, h in ops:
        kind, how = KINDS[k], HOWS[h]
        if kind == "new":
            requires = frozenset(req for i, req in enumerate(REQS) if mask >> i & 1)
            run = line.run(requires, n % 3)
            holders = [h for h in line.running if h._requires & run._requires]
            if not holders:
                line.claim(run)
            elif how == "queue":
                line.enqueue(run)
            else:
                for holder in holders:
                    line.release(holder)
                    if how == "suspend":
                        line.enqueue(holder)
                line.claim(run)
        elif kind == "end" and line.running:
            line.release(line.running[n % len(line.running)])
        elif kind == "cancel" and line.waiting:
            run = list(line.waiting)[n % len(line.waiting)]
            line.arbiter.withdraw(run)
            line.arbiter.withdraw(run)  # a no-op: it is not in the line any more
            del line.waiting[run]
        if kind == "serve" or not batched:
            line.serve()
            line.check_at_rest()
    line.serve()
    line.check_at_rest()
    for run in list(line.waiting):
        line.arbiter.withdraw(run)
    assert not any(line.arbiter.table_sizes()[k] for k in ("waiting", "wanted", "lines"))


# -- the corner cases, through the scheduler ------------------------------------------------------

pytestmark = pytest.mark.anyio


async def test_a_waiter_blocked_on_a_second_requirement_moves_on_until_both_are_free(
    sched: Scheduler,
) -> None:
    # high wants arm and wrist. The arm is freed first: high is blocked on the wrist, so low (on
    # the arm alone) goes. Then the wrist is freed: high is blocked on the arm, now low's. When
    # low ends, high goes, although the wrist was freed long before.
    log = Log()
    arm = sched.schedule(ticking(log, "arm holder", requires=("arm",), priority=9))
    wrist = sched.schedule(ticking(log, "wrist holder", requires=("wrist",), priority=9))
    high = sched.schedule(ticking(log, "high", requires=("arm", "wrist"), priority=5, blocked=Q))
    low = sched.schedule(ticking(log, "low", requires=("arm",), priority=1, blocked=Q))
    await sched.settle()
    arm.cancel()
    await sched.settle()
    assert (high.state, low.state) == (RunState.QUEUED, RunState.RUNNING)
    wrist.cancel()
    await sched.settle()
    assert (high.state, low.state) == (RunState.QUEUED, RunState.RUNNING)
    assert sched.holder("wrist") is None
    low.cancel()
    await sched.settle()
    assert high.state is RunState.RUNNING


async def test_a_requirement_wanted_only_by_a_waiter_blocked_elsewhere_gets_no_default(
    sched: Scheduler,
) -> None:
    # The waiter is in the wrist's line, not the arm's; the arm is still wanted.
    log = Log()
    sched.schedule(ticking(log, "wrist holder", requires=("wrist",), priority=9))
    waiter = sched.schedule(
        ticking(log, "waiter", requires=("arm", "wrist"), priority=1, blocked=Q)
    )
    sched.set_default("arm", ticking(log, "arm default", requires=("arm",)))
    await sched.settle()
    await sched.tick()
    await sched.settle()
    assert waiter.state is RunState.QUEUED
    assert log.of("arm default") == []


async def test_a_suspended_run_gives_up_the_requirement_its_bumper_did_not_take(
    sched: Scheduler,
) -> None:
    # Suspended from arm and wrist by a bumper on the arm: the wrist goes to its waiter at once,
    # and the suspended run comes back once both are free again, ahead of a lower waiter.
    log = Log()
    both = sched.schedule(
        ticking(log, "both", requires=("arm", "wrist"), priority=5, interrupted=SUSPEND)
    )
    await sched.settle()
    wrist = sched.schedule(ticking(log, "wrist", requires=("wrist",), priority=1, blocked=Q))
    late = sched.schedule(ticking(log, "late", requires=("arm",), priority=1, blocked=Q))
    bumper = sched.schedule(ticking(log, "bumper", requires=("arm",), priority=9))
    await sched.settle()
    assert (both.state, wrist.state, late.state) == (
        RunState.SUSPENDED,
        RunState.RUNNING,
        RunState.QUEUED,
    )
    bumper.cancel()
    await sched.settle()
    assert (both.state, late.state) == (RunState.SUSPENDED, RunState.RUNNING)
    wrist.cancel()
    await sched.settle()
    assert both.state is RunState.SUSPENDED  # the arm is late's now: a waiter never preempts
    late.cancel()
    await sched.settle()
    assert both.state is RunState.RUNNING


async def test_cancelled_waiters_at_the_front_are_skipped(sched: Scheduler) -> None:
    log = Log()
    holder = sched.schedule(ticking(log, "holder", requires=("arm",), priority=9))
    waiters = [
        sched.schedule(ticking(log, f"w{i}", requires=("arm",), priority=i % 3, blocked=Q))
        for i in range(60)
    ]
    await sched.settle()
    for run in waiters[:50]:
        run.cancel()
    assert kernel_of(sched).arbiter.table_sizes()["line_entries"] <= 2 * 10 + 16
    holder.cancel()
    await sched.settle()
    # The highest priority left (2) first, then arrival: w50, w53, w56, w59 have priority 2.
    assert [r for r in waiters if r.state is RunState.RUNNING] == [waiters[50]]
    order = []
    for _ in range(10):
        running = next(r for r in waiters if r.state is RunState.RUNNING)
        order.append(waiters.index(running))
        running.cancel()
        await sched.settle()
    assert order == [50, 53, 56, 59, 52, 55, 58, 51, 54, 57]


async def test_a_waiter_cancelled_and_scheduled_again_goes_to_the_back(sched: Scheduler) -> None:
    log = Log()
    holder = sched.schedule(ticking(log, "holder", requires=("arm",), priority=9))
    first = ticking(log, "first", requires=("arm",), blocked=Q)
    sched.schedule(first).cancel()
    second = sched.schedule(ticking(log, "second", requires=("arm",), blocked=Q))
    again = sched.schedule(first)
    await sched.settle()
    holder.cancel()
    await sched.settle()
    assert (second.state, again.state) == (RunState.RUNNING, RunState.QUEUED)
