"""Random schedule/cancel/tick sequences against a small model of the decision table.

The model knows which runs are RUNNING and what they hold, predicts each ``schedule`` verdict from
the decision table (docs/arbitration.md), and the instruments in the command bodies check the
invariants as the runs execute:
exclusive ownership while executing, nothing executed while suspended, and exactly one terminal
end per started run.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass, field

import anyio
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ivy_async import (
    BlockedBehavior,
    Command,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    Run,
    RunState,
    Scheduler,
)
from ivy_async.testing import VirtualClock

REQS = ("arm", "wrist", "drive")


@dataclass(frozen=True)
class Spec:
    requires: frozenset[str]
    priority: int
    interrupted: InterruptedBehavior
    blocked: BlockedBehavior
    conflict: ConflictBehavior
    ticks: int
    built: bool


specs = st.builds(
    Spec,
    requires=st.frozensets(st.sampled_from(REQS), max_size=2),
    priority=st.integers(0, 2),
    interrupted=st.sampled_from(InterruptedBehavior),
    blocked=st.sampled_from(BlockedBehavior),
    conflict=st.sampled_from(ConflictBehavior),
    ticks=st.integers(0, 3),
    built=st.booleans(),
)
ops = st.lists(
    st.one_of(
        st.tuples(st.just("schedule"), st.integers(0, 5)),
        st.tuples(st.just("cancel"), st.integers(0, 5)),
        st.tuples(st.just("tick"), st.just(0)),
        st.tuples(st.just("settle"), st.just(0)),
    ),
    max_size=40,
)


@dataclass
class Monitor:
    executing: dict[Hashable, str] = field(default_factory=dict)
    terminal_ends: dict[str, int] = field(default_factory=dict)
    starts: dict[str, int] = field(default_factory=dict)
    violations: list[str] = field(default_factory=list)
    runs: dict[int, Run] = field(default_factory=dict)


def make_command(index: int, spec: Spec, mon: Monitor) -> Command:
    name = f"c{index}"

    def check_slice(run: Run) -> None:
        if run.state is not RunState.RUNNING:
            mon.violations.append(f"{name} executed while {run.state.name}")
        for req in spec.requires:
            holder = mon.executing.get(req)
            if holder is not None and holder != name:
                mon.violations.append(f"{name} and {holder} both execute on {req}")

    def on_end(condition: EndCondition) -> None:
        if condition is not EndCondition.SUSPENDED:
            mon.terminal_ends[name] = mon.terminal_ends.get(name, 0) + 1

    def started() -> None:
        mon.starts[name] = mon.starts.get(name, 0) + 1

    async def body(ctx: Context) -> None:
        run = ctx.run_handle
        started()
        for _ in range(spec.ticks):
            check_slice(run)
            await ctx.tick()
        check_slice(run)

    if spec.built:
        count = [0]

        def start() -> None:
            count[0] = 0
            started()

        def execute() -> None:
            count[0] += 1

        cmd = (
            Command.build()
            .set_start(start)
            .set_execute(execute)
            .set_done(lambda: count[0] >= spec.ticks)
            .set_end(on_end)
        )
        cmd = cmd.requiring(*spec.requires) if spec.requires else cmd
        return (
            cmd.set_priority(spec.priority)
            .set_interrupted_behavior(spec.interrupted)
            .set_blocked_behavior(spec.blocked)
            .set_conflict_behavior(spec.conflict)
            .named(name)
        )
    return Command(
        body,
        name=name,
        requires=spec.requires,
        priority=spec.priority,
        interrupted=spec.interrupted,
        blocked=spec.blocked,
        conflict=spec.conflict,
        on_end=on_end,
    )


def predict(spec: Spec, running: list[tuple[Spec, Run]]) -> RunState:
    holders = [s for s, r in running if s.requires & spec.requires]
    if not holders:
        return RunState.RUNNING
    top = max(s.priority for s in holders)
    if top > spec.priority:
        return RunState.QUEUED if spec.blocked is BlockedBehavior.QUEUE else RunState.REJECTED
    if top == spec.priority and spec.conflict is not ConflictBehavior.OVERRIDE:
        return RunState.QUEUED if spec.conflict is ConflictBehavior.QUEUE else RunState.REJECTED
    return RunState.RUNNING


async def scenario(pool: list[Spec], steps: list[tuple[str, int]]) -> None:
    mon = Monitor()
    cmds = [make_command(i, s, mon) for i, s in enumerate(pool)]
    all_runs: list[Run] = []
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for op, arg in steps:
            if op == "schedule":
                index = arg % len(cmds)
                live = sched.run_of(cmds[index])
                running = [
                    (pool[cmds.index(r.command)], r)
                    for r in all_runs
                    if r.state is RunState.RUNNING
                ]
                run = sched.schedule(cmds[index])
                if live is not None:
                    assert run is live
                else:
                    assert run.state is predict(pool[index], running), (pool[index], running)
                    all_runs.append(run)
            elif op == "cancel":
                sched.cancel(cmds[arg % len(cmds)])
            elif op == "tick":
                await sched.tick()
            else:
                await sched.settle()
            # Exclusive ownership among RUNNING runs, at every step.
            owners: dict[Hashable, Run] = {}
            for run in all_runs:
                if run.state is RunState.RUNNING:
                    for req in run.requires:
                        assert req not in owners, f"{req} held by {owners[req]} and {run}"
                        owners[req] = run
    assert not mon.violations, mon.violations
    for run in all_runs:
        assert run.done, run
    # Every started run got exactly one terminal end (a run of a command starts only after the
    # previous one ended, so counting per command is exact).
    assert mon.terminal_ends == mon.starts


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
@given(pool=st.lists(specs, min_size=1, max_size=6), steps=ops)
def test_random_sequences_keep_the_invariants(
    backend: str, pool: list[Spec], steps: list[tuple[str, int]]
) -> None:
    anyio.run(scenario, pool, steps, backend=backend)
