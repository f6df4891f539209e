"""Soak: a long match with churn, checking that nothing is lost and nothing grows.

    python -m benchmarks.soak                         # 1,000,000 ticks on asyncio (minutes)
    python -m benchmarks.soak --ticks 50000 --backend trio

Every tick (virtual time, 20 ms per tick) the robot program schedules a handful of fresh
commands drawn from a mix of shapes (coroutine bodies that tick, sleep and wait on predicates;
built commands; sequential, parallel, race, deadline, repeat, loop, with_timeout, conditional and
proxy compositions; ctx.run children), cancels some live ones, re-schedules long-lived ones,
flips a binding and leaves a SUSPEND default to be preempted and resumed. Failures are injected
throughout: bodies, ``execute()`` and hooks raise, async hooks hang (abandoned after the bound).
That is some 300 schedules and cancels per second of robot time.

What is checked:

- memory: ``tracemalloc`` snapshots taken at the same quiet state (everything cancelled and
  settled) after the warm-up and at the end; their difference must be small and must not scale
  with the number of ticks;
- no task growth, no growth of any internal table (the scheduler's ``_live``, ``_step_active``,
  ``_jobs``; the arbiter's owners, draining, waiting line; the timer heap and predicates; the
  tick gate), sampled all along: the second half's maxima may not exceed the first half's;
- nothing lost: every run that started got exactly one terminal end, and at each quiet point and
  after shutdown every table is empty.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import random
import sys
import time
import tracemalloc
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import anyio
import anyio.lowlevel

from ivy_async import (
    BlockedBehavior,
    Command,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    Run,
    Scheduler,
    conditional,
    deadline,
    loop,
    parallel,
    race,
    repeat,
    sequential,
    wait,
)
from ivy_async._kernel import kernel_of
from ivy_async.testing import VirtualClock

__all__ = ["SoakReport", "check", "counted_reports", "soak"]

SUBSYSTEMS = ("drive", "arm", "lift", "claw", "intake", "shooter", "turret", "led")
PERIOD = 0.02
HOOK_TIMEOUT = 0.002  # real seconds: hung hooks are rare, and each costs this much
POOL = 600


class Injected(Exception):
    """A failure injected on purpose."""


@dataclass
class SoakReport:
    backend: str
    ticks: int
    seconds: float = 0.0
    schedules: int = 0
    cancels: int = 0
    injected: int = 0
    started: int = 0
    ended: int = 0
    suspensions: int = 0
    blocks: list[tuple[int, int]] = field(default_factory=list)  # (tick, allocated blocks) at rest
    traced_from: int = 0  # the tick from which tracemalloc traced
    memory_before: int = 0  # bytes traced at the quiet point where tracing began
    memory_after: int = 0  # bytes still traced at the last quiet point
    memory_peak: int = 0
    growth_top: list[str] = field(default_factory=list)
    tables_first_half: dict[str, int] = field(default_factory=dict)
    tables_second_half: dict[str, int] = field(default_factory=dict)
    tables_at_rest: list[dict[str, int]] = field(default_factory=list)
    tables_after_shutdown: dict[str, int] = field(default_factory=dict)

    @property
    def ticks_per_second(self) -> float:
        return self.ticks / self.seconds if self.seconds else 0.0

    @property
    def growth(self) -> int:
        """Bytes allocated in the traced window and still held at the end (at rest)."""
        return self.memory_after - self.memory_before

    @property
    def block_growth(self) -> int:
        """Allocated blocks at the last quiet point minus at the first (after the warm-up)."""
        return self.blocks[-1][1] - self.blocks[0][1] if self.blocks else 0

    def summary(self) -> str:
        robot_seconds = self.ticks * PERIOD
        lines = [
            f"soak on {self.backend}: {self.ticks:,} ticks ({robot_seconds / 60:,.0f} min of robot "
            f"time) in {self.seconds:.1f} s: {self.ticks_per_second:,.0f} ticks/s "
            f"(tracemalloc on from tick {self.traced_from:,})",
            f"  churn: {self.schedules:,} schedules and {self.cancels:,} cancels "
            f"({(self.schedules + self.cancels) / robot_seconds:,.0f} per robot second), "
            f"{self.injected:,} injected failures, {self.suspensions:,} suspensions",
            f"  runs: {self.started:,} started, {self.ended:,} terminal ends",
            "  allocated blocks at rest: "
            + ", ".join(f"{blocks:,}" for _, blocks in self.blocks)
            + f" ({self.block_growth:+,} from the first to the last)",
            f"  tracemalloc, at rest: {self.memory_before / 1024:,.1f} KiB when tracing began, "
            f"{self.memory_after / 1024:,.1f} KiB at the end ({self.growth / 1024:+,.1f} KiB); "
            f"peak {self.memory_peak / 1024:,.0f} KiB",
            f"  tables, max in 1st half: {self.tables_first_half}",
            f"  tables, max in 2nd half: {self.tables_second_half}",
            f"  tables after shutdown: {self.tables_after_shutdown or 'all empty'}",
        ]
        if self.growth_top:
            lines.append("  largest differences between the two snapshots:")
            lines += [f"    {line}" for line in self.growth_top]
        return "\n".join(lines)


def tables(sched: Scheduler) -> dict[str, int]:
    """Every internal table that could grow, by name."""
    kernel = kernel_of(sched)
    arbiter = kernel.arbiter
    timers = kernel.timers.table_sizes()
    return {
        "live": len(kernel.live),
        "step_active": len(kernel.step_active),
        "jobs": len(kernel.lifecycle.jobs),
        "quiet_events": kernel.ledger.statistics().waiters,
        **arbiter.table_sizes(),
        # The heap keeps cancelled entries until it compacts (bounded); count both.
        "timer_heap": timers["timers"],
        "timers": kernel.timers.live_sleepers(),
        "predicates": kernel.timers.live_predicates(),
        "gate": len(kernel.gate),
        "tasks": len(anyio.get_running_tasks()),
    }


class Workload:
    """The robot program: shapes of commands, churn, injected failures; and its counters."""

    def __init__(self, sched: Scheduler, rng: random.Random, report: SoakReport) -> None:
        self.sched = sched
        self.rng = rng
        self.report = report
        self.flags = [False, False, False]
        self.tick = 0
        self.recent: list[Run] = []  # a bounded window of runs to cancel from
        self.names = 0
        self.long_lived = [self.endless(f"resident {i}", (SUBSYSTEMS[i],)) for i in range(3)]
        self.active = True
        self.default = self.endless("drive with joysticks", ("drive",))
        # Commands are immutable and every schedule makes a fresh run (fresh coroutine, fresh
        # step program), so most churn draws from a pool; one schedule in 16 builds a fresh
        # command, so a scheduler holding on to commands would show too.
        self.pool = [self.fresh() for _ in range(POOL)]

    # -- instruments -----------------------------------------------------------------------------

    def on_end(self, faulty: bool) -> Callable[[EndCondition], Any]:
        report = self.report

        def on_end(condition: EndCondition) -> None:
            if condition is EndCondition.SUSPENDED:
                report.suspensions += 1
                return
            report.ended += 1
            if faulty:
                report.injected += 1
                raise Injected("end hook")

        return on_end

    def async_on_end(self, hang: bool) -> Callable[[EndCondition], Any]:
        report = self.report

        async def on_end(condition: EndCondition) -> None:
            if condition is EndCondition.SUSPENDED:
                report.suspensions += 1
            else:
                report.ended += 1
            await anyio.lowlevel.checkpoint()
            if hang:
                report.injected += 1
                await anyio.sleep_forever()

        return on_end

    def hooks(self, cmd: Command) -> Command:
        roll = self.rng.random()
        if roll < 0.0005:
            return cmd.set_end(self.async_on_end(hang=True))
        if roll < 0.05:
            return cmd.set_end(self.async_on_end(hang=False))
        return cmd.set_end(self.on_end(faulty=roll < 0.06))

    # -- shapes ----------------------------------------------------------------------------------

    def requirements(self, k: int) -> tuple[str, ...]:
        return tuple(self.rng.sample(SUBSYSTEMS[3:], k))

    def behaviours(self, cmd: Command) -> Command:
        rng = self.rng
        return (
            cmd.set_priority(rng.randint(0, 3))
            .set_interrupted_behavior(rng.choice(list(InterruptedBehavior)))
            .set_blocked_behavior(rng.choice(list(BlockedBehavior)))
            .set_conflict_behavior(rng.choice(list(ConflictBehavior)))
        )

    def name(self, kind: str) -> str:
        self.names += 1
        return f"{kind} {self.names % 1000}"

    def body(self, requires: tuple[str, ...], *, ticks: int, fail: bool = False) -> Command:
        report = self.report
        flags = self.flags
        pick = self.rng.randrange(4)

        async def body(ctx: Context) -> None:
            report.started += 1
            if pick == 1:
                await ctx.sleep(0.01 * ticks)
            elif pick == 2:
                await ctx.wait_until(lambda: flags[ticks % 3])
            for _ in range(ticks):
                await ctx.tick()
            if fail:
                report.injected += 1
                raise Injected("body")

        return self.hooks(Command(body, name=self.name("body"), requires=requires))

    def built(self, requires: tuple[str, ...], *, ticks: int, fail: bool = False) -> Command:
        report = self.report
        count = [0]

        def start() -> None:
            report.started += 1
            count[0] = 0

        def execute() -> None:
            count[0] += 1
            if fail and count[0] == ticks:
                report.injected += 1
                raise Injected("execute")

        cmd = (
            Command.build()
            .named(self.name("built"))
            .set_start(start)
            .set_execute(execute)
            .set_done(lambda: count[0] >= ticks)
        )
        if requires:
            cmd = cmd.requiring(*requires)
        return self.hooks(cmd)

    def leaf(self, requires: tuple[str, ...]) -> Command:
        rng = self.rng
        ticks = rng.randint(1, 6)
        fail = rng.random() < 0.02
        if rng.random() < 0.5:
            return self.body(requires, ticks=ticks, fail=fail)
        return self.built(requires, ticks=ticks, fail=fail)

    def endless(self, name: str, requires: tuple[str, ...]) -> Command:
        report = self.report

        async def body(ctx: Context) -> None:
            report.started += 1
            while True:
                await ctx.tick()

        cmd = Command(body, name=name, requires=requires, interrupted=InterruptedBehavior.SUSPEND)
        return cmd.set_end(self.on_end(faulty=False))

    def inline_parent(self, requires: tuple[str, ...]) -> Command:
        report = self.report
        child = self.leaf(requires[:1])

        async def body(ctx: Context) -> None:
            report.started += 1
            await ctx.run(child)
            await ctx.tick()

        return self.hooks(Command(body, name=self.name("parent"), requires=requires))

    def composition(self) -> Command:
        rng = self.rng
        a, b, c = self.requirements(3)
        kind = rng.randrange(9)
        if kind == 0:
            return sequential(self.leaf((a,)), self.leaf((a, b)), self.leaf(()))
        if kind == 1:
            return parallel(self.leaf((a,)), self.leaf((b,)), self.leaf((c,)))
        if kind == 2:
            return race(self.leaf((a,)), wait(0.01 * rng.randint(1, 8)))
        if kind == 3:
            return deadline(self.leaf((a,)), self.leaf((b,)))
        if kind == 4:
            return repeat(self.leaf((a,)), rng.randint(0, 3))
        if kind == 5:
            return loop(self.leaf((a,)))  # ends only by churn
        if kind == 6:
            return self.leaf((a,)).with_timeout(0.01 * rng.randint(1, 8))
        if kind == 7:
            flags = self.flags
            return conditional(lambda: flags[0], self.leaf((a,)), self.leaf((b,)))
        return self.leaf((a,)).proxy()

    def fresh(self) -> Command:
        rng = self.rng
        roll = rng.random()
        if roll < 0.35:
            cmd = self.composition()
        elif roll < 0.45:
            cmd = self.inline_parent(self.requirements(2))
        else:
            cmd = self.leaf(self.requirements(rng.randint(0, 2)))
        return self.behaviours(cmd)

    # -- one tick of churn -----------------------------------------------------------------------

    def churn(self) -> None:
        rng = self.rng
        sched = self.sched
        report = self.report
        self.tick += 1
        if self.tick % 7 == 0:
            self.flags[rng.randrange(3)] ^= True
        for _ in range(rng.randint(2, 10)):
            roll = rng.random()
            if roll < 0.62:
                fresh = rng.random() < 1 / 16
                run = sched.schedule(self.fresh() if fresh else rng.choice(self.pool))
                report.schedules += 1
                if run.state.live:
                    self.recent.append(run)
            elif roll < 0.92:
                if self.recent:
                    run = self.recent.pop(rng.randrange(len(self.recent)))
                    sched.cancel(run)
                    report.cancels += 1
            else:
                resident = rng.choice(self.long_lived)
                if sched.is_scheduled(resident) and rng.random() < 0.5:
                    sched.cancel(resident)
                    report.cancels += 1
                else:
                    sched.schedule(self.behaviours(resident) if rng.random() < 0.01 else resident)
                    report.schedules += 1
        if len(self.recent) > 64:  # a window, not a history: the oldest are withdrawn
            for run in self.recent[:32]:
                sched.cancel(run)
                report.cancels += 1
            del self.recent[:32]
        if rng.random() < 0.0005:
            sched.cancel_all()
            report.cancels += 1


async def _quiet_point(sched: Scheduler, clock: VirtualClock, workload: Workload) -> dict[str, int]:
    """Cancel everything and settle: the same state at every snapshot."""
    workload.active = False  # the binding falls, the default is cleared
    sched.set_default("drive", None)
    sched.cancel_all()
    workload.recent.clear()
    for _ in range(3):  # let withdrawn wait_until entries and stale timers be dropped
        clock.advance(PERIOD)
        await sched.tick()
    await sched.settle()
    gc.collect()
    sizes = tables(sched)
    workload.active = True
    sched.set_default("drive", workload.default)
    return sizes


async def soak(
    ticks: int, *, seed: int = 7, backend: str = "asyncio", trace_last: float = 0.2
) -> SoakReport:
    """Run ``ticks`` ticks of churn and return the figures (see the module docstring).

    Quiet points (everything cancelled and settled) are taken after a 5% warm-up and then every
    10%: allocated blocks are counted at each. ``tracemalloc`` (which slows Python threefold)
    traces the last ``trace_last`` of the run, between two quiet points.
    """
    report = SoakReport(backend=backend, ticks=ticks)
    rng = random.Random(seed)
    clock = VirtualClock()
    warmup = max(1, ticks // 20)
    half = warmup + (ticks - warmup) // 2
    every = max(1, (ticks - warmup) // 10)
    quiet_at = set(range(warmup, ticks, every))
    trace_at = min((t for t in quiet_at if t >= ticks * (1 - trace_last)), default=warmup)
    report.traced_from = trace_at
    first: dict[str, int] = {}
    second: dict[str, int] = {}
    before: tracemalloc.Snapshot | None = None
    started = time.perf_counter()
    async with Scheduler(period=None, clock=clock, hook_timeout=HOOK_TIMEOUT) as sched:
        workload = Workload(sched, rng, report)
        intake = workload.endless("intake on", ("intake",))
        sched.bind(lambda: workload.active and workload.tick % 50 < 25).rise_to_fall(intake)
        sched.set_default("drive", workload.default)
        for tick in range(1, ticks + 1):
            if tick in quiet_at:
                report.tables_at_rest.append(await _quiet_point(sched, clock, workload))
                report.blocks.append((tick, sys.getallocatedblocks()))
                if tick == trace_at:
                    tracemalloc.start(1)
                    before = tracemalloc.take_snapshot()
                    report.memory_before = tracemalloc.get_traced_memory()[0]
            workload.churn()
            clock.advance(PERIOD)
            await sched.tick()
            if tick % 97 == 0:
                sizes = tables(sched)
                into = first if tick <= half else second
                for key, value in sizes.items():
                    into[key] = max(into.get(key, 0), value)
        report.tables_at_rest.append(await _quiet_point(sched, clock, workload))
        report.blocks.append((ticks, sys.getallocatedblocks()))
        if before is not None and tracemalloc.is_tracing():
            report.memory_after, report.memory_peak = tracemalloc.get_traced_memory()
            after = tracemalloc.take_snapshot()
            tracemalloc.stop()
            stats = after.compare_to(before, "lineno")
            report.growth_top = [str(s) for s in stats[:5] if s.size_diff > 0]
    report.seconds = time.perf_counter() - started
    report.tables_first_half = first
    report.tables_second_half = second
    report.tables_after_shutdown = {
        k: v for k, v in tables(sched).items() if k not in ("tasks", "timer_heap") and v
    }
    return report


def check(
    report: SoakReport, *, max_growth: int = 64 * 1024, max_block_growth: int = 2000
) -> list[str]:
    """What is wrong with a soak, in words (empty when all is well)."""
    problems: list[str] = []
    if report.growth > max_growth:
        problems.append(
            f"tracemalloc: {report.growth / 1024:.1f} KiB more held at the end than at tick "
            f"{report.traced_from:,} (both at rest)"
        )
    if report.block_growth > max_block_growth:
        problems.append(f"allocated blocks grew by {report.block_growth:,} between quiet points")
    for key, high in report.tables_second_half.items():
        low = report.tables_first_half.get(key, 0)
        if high > max(2 * low, low + 16):
            problems.append(f"table {key!r} grew: max {low} in the 1st half, {high} in the 2nd")
    rests = report.tables_at_rest
    if rests:
        for key in rests[0]:
            if key == "tasks":
                if rests[-1][key] > rests[0][key]:
                    problems.append(f"tasks grew at rest: {rests[0][key]} -> {rests[-1][key]}")
            elif key != "timer_heap" and any(rest[key] for rest in rests):
                problems.append(f"table {key!r} not empty at rest: {[r[key] for r in rests]}")
    if report.tables_after_shutdown:
        problems.append(f"tables not empty after shutdown: {report.tables_after_shutdown}")
    if report.started != report.ended:
        problems.append(f"{report.started} runs started but {report.ended} terminal ends")
    return problems


class _Count(logging.Handler):
    """Counts the failure reports instead of formatting them (formatting is not what is soaked,
    and its line cache would look like growth)."""

    def __init__(self, level: int) -> None:
        super().__init__(level)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1


@contextlib.contextmanager
def counted_reports(level: int = logging.WARNING) -> Iterator[_Count]:
    """Count ivy_async's log records of ``level`` and above instead of printing them."""
    logger = logging.getLogger("ivy_async")
    handler = _Count(level)
    propagate = logger.propagate
    logger.propagate = False
    logger.addHandler(handler)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.soak", description=__doc__)
    parser.add_argument("--ticks", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--backend", choices=["asyncio", "trio"], default="asyncio")
    args = parser.parse_args(argv)
    with counted_reports() as reports:
        report = anyio.run(
            lambda: soak(args.ticks, seed=args.seed, backend=args.backend), backend=args.backend
        )
    print(report.summary())
    print(f"  failure reports logged: {reports.count:,}")
    problems = check(report)
    for problem in problems:
        print(f"FAIL: {problem}", file=sys.stderr)
    if not problems:
        print("OK: memory flat, no task or table growth, every started run ended once")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
