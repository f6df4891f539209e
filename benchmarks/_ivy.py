"""The ivy_async side of the benchmarks: each function measures one row, on one backend.

Every function here runs inside an event loop (see :func:`run_on`), on a fresh scheduler, and
returns plain numbers; rounds, medians and peers are the suite's business (:mod:`._suite`).
Ticks are timed the way the peers time theirs (:mod:`.peers._timing`): warm-up ticks first,
then ``clock_ns()`` around the timed ticks with the cyclic GC collected and paused.
"""

from __future__ import annotations

import gc
import os
import statistics
import sys
import time
import tracemalloc
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine
from types import CodeType, FrameType
from typing import Any, NamedTuple, TypeVar

import anyio

import ivy_async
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

from .peers._timing import clock_ns, gc_paused

__all__ = [
    "BACKENDS",
    "HandoverCalls",
    "HandoverResult",
    "PeriodicResult",
    "available_backends",
    "busy_built_us",
    "busy_coroutine_us",
    "composition_us",
    "handover",
    "handover_calls",
    "memory_per_parked_run",
    "mixed_us",
    "parked_us",
    "periodic",
    "run_on",
    "schedule_cost_us",
    "utility_us",
    "waiting_line_us",
    "watchdog_on_off_us",
]

T = TypeVar("T")
BACKENDS = ("asyncio", "uvloop", "trio")
WARMUP_TICKS = 20


def available_backends() -> list[str]:
    """The backends of :data:`BACKENDS` that are installed here."""
    found = ["asyncio"]
    try:
        import uvloop  # noqa: F401
    except ModuleNotFoundError:
        pass
    else:
        found.append("uvloop")
    try:
        import trio  # noqa: F401
    except ModuleNotFoundError:
        pass
    else:
        found.append("trio")
    return found


def run_on(backend: str, fn: Callable[..., Awaitable[T]], *args: Any) -> T:
    """Run ``fn(*args)`` in a fresh event loop of ``backend`` (asyncio, uvloop or trio)."""
    if backend == "uvloop":
        return anyio.run(fn, *args, backend="asyncio", backend_options={"use_uvloop": True})
    return anyio.run(fn, *args, backend=backend)


async def _time_ticks(sched: Scheduler, ticks: int, clock: VirtualClock | None = None) -> float:
    """Warm up, then return mean microseconds per ``sched.tick()`` over ``ticks``."""
    for _ in range(WARMUP_TICKS):
        await sched.tick()
    with gc_paused():
        start = clock_ns()
        if clock is None:
            for _ in range(ticks):
                await sched.tick()
        else:
            for _ in range(ticks):
                clock.advance(0.02)
                await sched.tick()
        elapsed = clock_ns() - start
    return elapsed / ticks / 1000.0


def _counter_body(counts: list[int], i: int) -> Callable[[Context], Coroutine[Any, Any, None]]:
    async def busy(ctx: Context) -> None:
        while True:
            counts[i] += 1
            await ctx.tick()

    return busy


def _bumper(counts: list[int], i: int) -> Callable[[], None]:
    """The synchronous twin of :func:`_counter_body`: a function that counts its calls."""

    def bump() -> None:
        counts[i] += 1

    return bump


def _check(counts: list[int], at_least: int, what: str) -> None:
    if min(counts) < at_least:
        raise RuntimeError(f"{what}: a command ran {min(counts)} times, expected {at_least}")


async def _timed(
    sched: Scheduler, ticks: int, counts: list[int], what: str, warm: bool = True
) -> float:
    """Settle what was scheduled, then time ``ticks`` ticks and check every counter ran each
    tick (the warm-up ticks too, unless ``warm`` is false)."""
    await sched.settle()
    us = await _time_ticks(sched, ticks)
    _check(counts, ticks + WARMUP_TICKS if warm else ticks, what)
    return us


# -- busy -----------------------------------------------------------------------------------------


async def busy_coroutine_us(n: int, ticks: int) -> float:
    """µs per tick with ``n`` coroutine commands, each ``n += 1; await ctx.tick()`` forever."""
    counts = [0] * n
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(n):
            sched.schedule(Command(_counter_body(counts, i), name=f"busy{i}"))
        us = await _timed(sched, ticks, counts, "busy coroutine")
        sched.cancel_all()
    return us


async def busy_built_us(n: int, ticks: int) -> float:
    """µs per tick with ``n`` built commands: ``Command.build().set_execute(bump)``."""
    counts = [0] * n

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(n):
            sched.schedule(Command.build().named(f"built{i}").set_execute(_bumper(counts, i)))
        us = await _timed(sched, ticks, counts, "busy built")
        sched.cancel_all()
    return us


def utilities() -> dict[str, Callable[[Callable[[], None]], Command]]:
    """The synchronous utilities that exist in this tree, as factories of a busy command."""
    found: dict[str, Callable[[Callable[[], None]], Command]] = {}
    infinite = getattr(ivy_async, "infinite", None)
    if infinite is not None:
        found["infinite(fn)"] = infinite
    wait_until = getattr(ivy_async, "wait_until", None)
    if wait_until is not None:

        def waiting(bump: Callable[[], None]) -> Command:
            def pred() -> bool:
                bump()
                return False

            return wait_until(pred)  # type: ignore[no-any-return]

        found["wait_until(pred)"] = waiting
    return found


async def utility_us(kind: str, n: int, ticks: int) -> float:
    """µs per tick with ``n`` runs of one synchronous utility (see :func:`utilities`)."""
    factory = utilities()[kind]
    counts = [0] * n

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(n):
            sched.schedule(factory(_bumper(counts, i)).named(f"{kind}{i}"))
        us = await _timed(sched, ticks, counts, kind)
        sched.cancel_all()
    return us


async def instant_us(n: int, rounds: int) -> float:
    """µs to schedule ``n`` fresh ``instant(fn)`` runs and settle (they finish in their start)."""
    instant = ivy_async.instant
    hits = [0]

    def hit() -> None:
        hits[0] += 1

    samples: list[float] = []
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for r in range(rounds + 1):
            cmds = [instant(hit) for _ in range(n)]
            with gc_paused():
                start = clock_ns()
                for cmd in cmds:
                    sched.schedule(cmd)
                await sched.settle()
                elapsed = clock_ns() - start
            if r:
                samples.append(elapsed / 1000.0)
    if hits[0] != n * (rounds + 1):
        raise RuntimeError(f"instant: {hits[0]} calls, expected {n * (rounds + 1)}")
    return statistics.median(samples)


# -- the stall watchdog ---------------------------------------------------------------------------


async def watchdog_on_off_us(
    kind: str, n: int, ticks: int, on_first: bool = True
) -> tuple[float, float]:
    """µs per tick of ``n`` busy commands (``kind``: "coroutine" or "built") with the stall
    watchdog on, and with it off: two schedulers in one event loop, ticked in turn, so that a
    busy neighbour slows both sides alike. Each goes first every other tick, and ``on_first``
    says which is made first (both orders cost a little: measure with both)."""
    counts = [0] * (2 * n)
    spent = [0, 0]
    thresholds = (0.1, None) if on_first else (None, 0.1)
    async with (
        Scheduler(period=None, clock=VirtualClock(), stall_threshold=thresholds[0]) as first,
        Scheduler(period=None, clock=VirtualClock(), stall_threshold=thresholds[1]) as second,
    ):
        on, off = (first, second) if on_first else (second, first)
        for side, sched in enumerate((first, second)):
            for i in range(side * n, side * n + n):
                if kind == "coroutine":
                    sched.schedule(Command(_counter_body(counts, i), name=f"busy{i}"))
                else:
                    built = Command.build().named(f"built{i}").set_execute(_bumper(counts, i))
                    sched.schedule(built)
            await sched.settle()
        for _ in range(WARMUP_TICKS):
            await on.tick()
            await off.tick()
        with gc_paused():
            for tick in range(ticks):
                for side in (0, 1) if tick % 2 else (1, 0):
                    start = clock_ns()
                    await (on, off)[side].tick()
                    spent[side] += clock_ns() - start
        _check(counts, ticks + WARMUP_TICKS, f"watchdog on/off, {kind}")
        on.cancel_all()
        off.cancel_all()
    return spent[0] / ticks / 1000.0, spent[1] / ticks / 1000.0


# -- mixed and parked -----------------------------------------------------------------------------


async def mixed_us(n: int, ticks: int) -> float:
    """µs per tick: 10% of ``n`` coroutine commands busy, 90% on ``await ctx.sleep(1e9)``."""
    n_busy = max(1, n // 10)
    counts = [0] * n_busy

    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(1e9)

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(n_busy):
            sched.schedule(Command(_counter_body(counts, i), name=f"busy{i}"))
        for i in range(n - n_busy):
            sched.schedule(Command(sleeper, name=f"sleeper{i}"))
        us = await _timed(sched, ticks, counts, "mixed")
        sched.cancel_all()
    return us


def _parked_commands(parked: int) -> list[Command]:
    """``parked`` runs that cost nothing, a third each suspended, queued and sleeping, in the
    order to schedule them: the suspendable ones (each on a requirement of its own), then a
    sleeping holder that takes all of those and ``"arm"`` (suspending them at once), then the
    queued ones (behind the holder, on ``"arm"``), then plain sleepers."""

    async def ticking(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(1e9)

    third = parked // 3
    suspendable = [
        Command(
            ticking,
            name=f"suspended{i}",
            requires=(f"r{i}",),
            interrupted=InterruptedBehavior.SUSPEND,
        )
        for i in range(third)
    ]
    holder = Command(
        sleeper, name="holder", requires=("arm", *(f"r{i}" for i in range(third))), priority=1
    )
    queued = [
        Command(ticking, name=f"queued{i}", requires=("arm",), blocked=BlockedBehavior.QUEUE)
        for i in range(third)
    ]
    sleeping = [Command(sleeper, name=f"sleeping{i}") for i in range(parked - 2 * third)]
    return [*suspendable, holder, *queued, *sleeping]


async def parked_us(working: int, parked: int, ticks: int) -> float:
    """µs per tick of ``working`` busy coroutine commands beside ``parked`` waiting runs."""
    counts = [0] * working
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        if parked:
            cmds = _parked_commands(parked)
            third = parked // 3
            for cmd in cmds[:third]:
                sched.schedule(cmd)
            await sched.settle()  # every suspendable one is parked at ctx.tick()
            for cmd in cmds[third:]:
                sched.schedule(cmd)
            await sched.settle()
            await sched.tick()  # the suspended ones, parked at the gate, move to their hold
            stats = sched.statistics()
            waiting = stats.suspended + stats.queued
            if waiting != 2 * third:
                raise RuntimeError(f"parked: {waiting} runs are waiting, expected {2 * third}")
        for i in range(working):
            sched.schedule(Command(_counter_body(counts, i), name=f"busy{i}"))
        us = await _timed(sched, ticks, counts, "parked")
        sched.cancel_all()
    return us


# -- schedule() and handover ----------------------------------------------------------------------


async def schedule_cost_us(live: int, samples: int) -> float:
    """Median µs of one ``schedule()`` of a new command on a fresh requirement, ``live`` others
    live (each holding its own requirement, asleep)."""

    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(1e9)

    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(live):
            sched.schedule(Command(sleeper, name=f"live{i}", requires=(f"r{i}",)))
        await sched.settle()
        times: list[float] = []
        schedule = sched.schedule
        for i in range(samples + WARMUP_TICKS):
            cmd = Command(sleeper, name=f"new{i}", requires=(f"new{i}",))
            gc.disable()
            start = clock_ns()
            run = schedule(cmd)
            elapsed = clock_ns() - start
            gc.enable()
            if run.state is not RunState.RUNNING:
                raise RuntimeError("schedule() did not start the new command")
            if i >= WARMUP_TICKS:
                times.append(elapsed / 1000.0)
            await sched.settle()
            run.cancel()
            await sched.settle()
        stats = sched.statistics()
        if stats.running + stats.suspended + stats.queued != live:
            raise RuntimeError("schedule cost: live runs leaked")
        sched.cancel_all()
    return statistics.median(times)


class HandoverResult(NamedTuple):
    """Median µs from ``schedule(newcomer)`` to the victim's end hook and to the newcomer's
    first line, and the most ticks any handover took (0: within the call and its settle)."""

    to_end_hook_us: float
    to_first_line_us: float
    max_ticks: int


def _handover_command(
    kind: str,
    name: str,
    body: Callable[[Context], Coroutine[Any, Any, None]],
    start: Callable[[], None] | None,
    **options: Any,
) -> Command:
    """A coroutine command of ``body``, or a built one calling ``start`` and an empty execute."""
    if kind == "coroutine":
        return Command(body, name=name, requires=("arm",), **options)
    cmd = Command.build().named(name).set_execute(lambda: None).requiring("arm")
    if start is not None:
        cmd = cmd.set_start(start)
    if "on_end" in options:
        cmd = cmd.set_end(options["on_end"])
    if "priority" in options:
        cmd = cmd.set_priority(options["priority"])
    return cmd


async def handover(
    samples: int, victim_kind: str = "coroutine", newcomer_kind: str = "coroutine"
) -> HandoverResult:
    """Schedule a higher-priority command onto a running one's requirement, ``samples`` times.

    ``victim_kind`` and ``newcomer_kind`` are ``"coroutine"`` or ``"built"``; a built
    newcomer's first line is its ``start()``."""
    marks: dict[str, int] = {}
    ticks_seen = [0]

    async def victim_body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    def victim_end(condition: EndCondition) -> None:
        marks["end"] = clock_ns()

    async def newcomer_body(ctx: Context) -> None:
        marks["first"] = clock_ns()
        marks["tick"] = ticks_seen[0]
        while True:
            await ctx.tick()

    def newcomer_start() -> None:
        marks["first"] = clock_ns()
        marks["tick"] = ticks_seen[0]

    to_end: list[float] = []
    to_first: list[float] = []
    max_ticks = 0
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for i in range(samples + WARMUP_TICKS):
            victim = _handover_command(victim_kind, "victim", victim_body, None, on_end=victim_end)
            newcomer = _handover_command(
                newcomer_kind, "newcomer", newcomer_body, newcomer_start, priority=1
            )
            sched.schedule(victim)
            await sched.settle()
            await sched.tick()  # the victim is mid-run (a coroutine parked at ctx.tick())
            ticks_seen[0] += 1
            marks.clear()
            tick_at_schedule = ticks_seen[0]
            gc.disable()
            start = clock_ns()
            run = sched.schedule(newcomer)
            while "first" not in marks:
                await sched.settle()
                if "first" not in marks:
                    await sched.tick()
                    ticks_seen[0] += 1
            gc.enable()
            if i >= WARMUP_TICKS:
                to_end.append((marks["end"] - start) / 1000.0)
                to_first.append((marks["first"] - start) / 1000.0)
                max_ticks = max(max_ticks, marks["tick"] - tick_at_schedule)
            run.cancel()
            await sched.settle()
    return HandoverResult(statistics.median(to_end), statistics.median(to_first), max_ticks)


class HandoverCalls(NamedTuple):
    """Python calls from ``schedule(newcomer)`` to the newcomer's first line, the victim's end
    hook included, counted with ``sys.setprofile`` (deterministic: no clock involved)."""

    calls: int
    """Every Python function called (ivy_async's, the event loop's, anyio's, the hooks')."""
    ivy_calls: int
    """Those of ivy_async's own modules."""
    modules: int
    """ivy_async modules crossed, the kernel (``ivy_async/_kernel/``) counted as one."""
    files: int
    """ivy_async source files crossed (each of the kernel's modules counted apart)."""
    switches: int
    """Module switches along the way (the kernel counted as one module)."""
    extra_ticks: int
    """Ticks taken before the newcomer's first line (0: within the call and its settle)."""
    path: str
    """The modules crossed, in order (the kernel as ``_kernel``)."""


_PACKAGE = os.path.join(os.path.dirname(os.path.abspath(ivy_async.__file__)), "")


def _module_of(code: CodeType, whole_kernel: bool) -> str | None:
    """``code``'s ivy_async module (relative name), or None for code outside ivy_async."""
    filename = code.co_filename
    if not filename.startswith(_PACKAGE):
        return None
    name = filename[len(_PACKAGE) :].removesuffix(".py")
    if whole_kernel and name.startswith("_kernel"):
        return "_kernel"
    return name


async def handover_calls(victim_kind: str, interrupted: str, repeat: int = 3) -> HandoverCalls:
    """Count the calls of one handover: a ``victim_kind`` (``"coroutine"`` or ``"built"``)
    victim, ended (``interrupted="end"``) or suspended (``"suspend"``), and a newcomer of the
    same kind; the last of ``repeat`` handovers is counted (the first ones warm the caches)."""
    behavior = InterruptedBehavior.SUSPEND if interrupted == "suspend" else InterruptedBehavior.END
    calls: list[CodeType] = []
    ended: list[EndCondition] = []

    def profile(frame: FrameType, event: str, arg: object) -> None:
        if event == "call":
            calls.append(frame.f_code)

    def first_line() -> None:
        sys.setprofile(None)

    async def victim_body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def newcomer_body(ctx: Context) -> None:
        first_line()
        while True:
            await ctx.tick()

    if victim_kind == "coroutine":
        victim = Command(
            victim_body, name="victim", requires=("arm",), on_end=ended.append, interrupted=behavior
        )
        newcomer = Command(newcomer_body, name="newcomer", requires=("arm",), priority=1)
    else:
        victim = (
            Command.build()
            .named("victim")
            .set_execute(_noop)
            .requiring("arm")
            .set_end(ended.append)
            .set_interrupted_behavior(behavior)
        )
        newcomer = (
            Command.build()
            .named("newcomer")
            .set_execute(_noop)
            .requiring("arm")
            .set_start(first_line)
            .set_priority(1)
        )
    ticks = 0
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        for _ in range(repeat):
            calls.clear()
            ended.clear()
            sched.schedule(victim)
            await sched.settle()
            await sched.tick()
            await sched.tick()  # the victim is mid-run
            sys.setprofile(profile)
            try:
                run = sched.schedule(newcomer)
                await sched.settle()
                ticks = 0
                while sys.getprofile() is not None and ticks < 5:
                    await sched.tick()
                    ticks += 1
            finally:
                sys.setprofile(None)
            if not ended:
                raise RuntimeError("handover calls: the victim's end hook was not called")
            run.cancel()
            sched.cancel(victim)
            await sched.settle()
    whole = [m for m in (_module_of(c, True) for c in calls) if m is not None]
    files = {m for m in (_module_of(c, False) for c in calls) if m is not None}
    path = [m for i, m in enumerate(whole) if i == 0 or whole[i - 1] != m]
    return HandoverCalls(
        calls=len(calls),
        ivy_calls=len(whole),
        modules=len(set(whole)),
        files=len(files),
        switches=len(path) - 1,
        extra_ticks=ticks,
        path=" → ".join(path),
    )


# -- the waiting line -----------------------------------------------------------------------------


async def waiting_line_us(kind: str, waiters: int, samples: int) -> float:
    """Median µs of the decision calls that serve a waiting line of ``waiters`` runs queued on
    one requirement (only the calls: the line is served inside them; the settles between them
    are not timed).

    ``bumper``: ``schedule()`` of a higher-priority command onto the requirement (its holder is
    suspended into the line) plus its ``cancel()`` (the holder resumes, ahead of every waiter).
    ``handover``: ``cancel()`` of the holder, so the waiter at the front starts; a fresh waiter
    then joins at the back, untimed, to keep the line ``waiters`` long.
    """

    async def ticking(ctx: Context) -> None:
        while True:
            await ctx.tick()

    def waiter(i: int) -> Command:
        return Command(
            ticking,
            name=f"waiter{i}",
            requires=("arm",),
            blocked=BlockedBehavior.QUEUE,
            conflict=ConflictBehavior.QUEUE,
        )

    times: list[float] = []
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        schedule, cancel = sched.schedule, sched.cancel
        if kind == "bumper":
            holder = schedule(
                Command(
                    ticking,
                    name="holder",
                    requires=("arm",),
                    priority=1,
                    interrupted=InterruptedBehavior.SUSPEND,
                )
            )
        else:
            holder = schedule(waiter(0))
        line = deque(schedule(waiter(i)) for i in range(1, waiters + 1))
        await sched.settle()
        await sched.tick()
        for run in line:
            _expect(run, RunState.QUEUED, "waiting line: a waiter is not queued")
        bumper = Command(ticking, name="bumper", requires=("arm",), priority=2)
        for i in range(samples + WARMUP_TICKS):
            gc.disable()
            if kind == "bumper":
                start = clock_ns()
                run = schedule(bumper)
                elapsed = clock_ns() - start
                gc.enable()
                await sched.settle()
                _expect(run, RunState.RUNNING, "waiting line: the bumper did not start")
                _expect(
                    holder,
                    RunState.SUSPENDED,
                    "waiting line: the bumper did not suspend the holder",
                )
                gc.disable()
                start = clock_ns()
                cancel(run)
                elapsed += clock_ns() - start
                gc.enable()
                await sched.settle()
                _expect(holder, RunState.RUNNING, "waiting line: the holder did not resume")
            else:
                start = clock_ns()
                cancel(holder)
                elapsed = clock_ns() - start
                gc.enable()
                holder = line.popleft()
                _expect(holder, RunState.RUNNING, "waiting line: the front waiter did not start")
                line.append(schedule(waiter(waiters + 1 + i)))
                await sched.settle()
            if i >= WARMUP_TICKS:
                times.append(elapsed / 1000.0)
        sched.cancel_all()
    return statistics.median(times)


def _expect(run: Run, state: RunState, what: str) -> None:
    if run.state is not state:
        raise RuntimeError(f"{what} ({run!r} is {run.state.name})")


# -- memory ---------------------------------------------------------------------------------------


def _noop() -> None:
    pass


async def memory_per_parked_run(kind: str, n: int) -> float:
    """Bytes traced by ``tracemalloc`` per run, over ``n`` live runs waiting in one of these
    ways: coroutine runs at ``ctx.tick()`` (``tick``), on a long ``ctx.sleep`` (``sleep``) or
    suspended (``suspended``); built runs executing every tick (``built``) or suspended
    (``built suspended``). The commands are made before the count starts: only the runs count."""

    async def ticking(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def sleeper(ctx: Context) -> None:
        await ctx.sleep(1e9)

    # No stall watchdog: tracemalloc slows the loop enough for it to report the settles.
    async with Scheduler(period=None, clock=VirtualClock(), stall_threshold=None) as sched:
        # Warm up every code path once so caches and free lists are not counted.
        for warm_cmd in (
            Command(ticking, name="warm"),
            Command.build().named("warm built").set_execute(_noop),
        ):
            warm = sched.schedule(warm_cmd)
            await sched.settle()
            await sched.tick()
            warm.cancel()
            await sched.settle()
        if kind == "suspended":
            cmds = [
                Command(
                    ticking,
                    name=f"s{i}",
                    requires=(f"r{i}",),
                    interrupted=InterruptedBehavior.SUSPEND,
                )
                for i in range(n)
            ]
        elif kind == "built suspended":
            cmds = [
                Command.build()
                .named(f"s{i}")
                .set_execute(_noop)
                .requiring(f"r{i}")
                .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
                for i in range(n)
            ]
        elif kind == "built":
            cmds = [Command.build().named(f"b{i}").set_execute(_noop) for i in range(n)]
        elif kind in ("tick", "sleep"):
            body = ticking if kind == "tick" else sleeper
            cmds = [Command(body, name=f"p{i}") for i in range(n)]
        else:
            raise ValueError(f"memory: no kind {kind!r}")
        if kind.endswith("suspended"):
            # Takes every requirement, so it suspends them all at once; it is not counted.
            blocker: Command | None = Command(
                sleeper, name="holder", requires=tuple(f"r{i}" for i in range(n)), priority=1
            )
        else:
            blocker = None
        gc.collect()
        tracemalloc.start()
        try:
            before = tracemalloc.get_traced_memory()[0]
            runs = [sched.schedule(cmd) for cmd in cmds]  # 8 bytes a run
            await sched.settle()
            if blocker is not None:
                sched.schedule(blocker)
            await sched.settle()
            await sched.tick()
            await sched.tick()
            gc.collect()
            after = tracemalloc.get_traced_memory()[0]
        finally:
            tracemalloc.stop()
        expected = RunState.SUSPENDED if blocker is not None else RunState.RUNNING
        for run in runs:
            _expect(run, expected, f"memory ({kind}): a run is not {expected.name}")
        sched.cancel_all()
    return (after - before) / n


# -- the periodic loop ----------------------------------------------------------------------------


class PeriodicResult(NamedTuple):
    """Tick start times of a real-time periodic loop, summarised."""

    ticks: int
    mean_period_ms: float
    period_error_pct: float
    lateness_p50_ms: float
    lateness_p99_ms: float
    overruns: int


async def periodic(period: float, ticks: int, commands: int) -> PeriodicResult:
    """Run ``Scheduler(period=period)`` on the real clock with ``commands`` busy commands for
    ``ticks`` ticks; lateness is each tick's start behind the earliest tick's phase on the grid
    (as seen by a probe command's slice, so it includes the tick's own start-up)."""
    stamps: list[float] = []
    done = anyio.Event()
    counts = [0] * commands

    async def probe(ctx: Context) -> None:
        await ctx.tick()  # stamp ticks only (not this start segment)
        while len(stamps) < ticks + 1:
            stamps.append(time.monotonic())
            await ctx.tick()
        done.set()

    async with Scheduler(period=period) as sched:
        for i in range(commands):
            sched.schedule(Command(_counter_body(counts, i), name=f"busy{i}"))
        sched.schedule(Command(probe, name="probe"))
        await done.wait()
        overruns = sched.statistics().ticks.overruns
        sched.cancel_all()
    # Lateness: how far each tick starts behind the earliest one's phase on the period grid.
    t0 = stamps[0]
    offsets = [(t - t0) - round((t - t0) / period) * period for t in stamps]
    base = min(offsets)
    late = sorted(offset - base for offset in offsets)
    # The mean period is the least-squares slope of tick start against tick number: drift shows,
    # one late first or last tick does not.
    k_mean = (len(stamps) - 1) / 2
    t_mean = statistics.fmean(stamps)
    mean_period = sum((k - k_mean) * (t - t_mean) for k, t in enumerate(stamps)) / sum(
        (k - k_mean) ** 2 for k in range(len(stamps))
    )
    return PeriodicResult(
        ticks=len(stamps) - 1,
        mean_period_ms=mean_period * 1e3,
        period_error_pct=abs(mean_period - period) / period * 100.0,
        lateness_p50_ms=late[len(late) // 2] * 1e3,
        lateness_p99_ms=late[min(len(late) - 1, int(len(late) * 0.99))] * 1e3,
        overruns=overruns,
    )


# -- compositions ---------------------------------------------------------------------------------


async def composition_us(kind: str, n: int, ticks: int) -> tuple[float, int]:
    """``sequential`` of ``n`` instants: µs from ``schedule`` to done (and the ticks it took);
    ``parallel`` of ``n`` busy coroutine children: µs per tick (and 0)."""
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        if kind == "sequential":
            hits = [0]

            def hit() -> None:
                hits[0] += 1

            samples: list[float] = []
            most_ticks = 0
            for r in range(ticks + 1):
                group = ivy_async.sequential(*(ivy_async.instant(hit) for _ in range(n)))
                with gc_paused():
                    start = clock_ns()
                    run = sched.schedule(group)
                    await sched.settle()
                    took = 0
                    while not run.done:
                        await sched.tick()
                        took += 1
                    elapsed = clock_ns() - start
                most_ticks = max(most_ticks, took)
                if r:
                    samples.append(elapsed / 1000.0)
            if hits[0] != n * (ticks + 1):
                raise RuntimeError("sequential: not every instant ran")
            return statistics.median(samples), most_ticks
        counts = [0] * n
        children = [Command(_counter_body(counts, i), name=f"child{i}") for i in range(n)]
        sched.schedule(ivy_async.parallel(*children))
        us = await _timed(sched, ticks, counts, "parallel", warm=False)
        sched.cancel_all()
    return us, 0
