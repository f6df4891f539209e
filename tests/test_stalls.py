"""The stall watchdog: code that holds the event loop is named while it holds it.

A slice or hook that does not return to the event loop (a ``while True:`` without an await, a
``time.sleep``, a busy wait) is reported once it has held the loop longer than the threshold,
while it still holds it, however the scheduler is ticked; with ``stall_action="fail"`` the
stalled command is failed in place and everyone else carries on.

Blocking the loop in real time is the scenario here, so these tests do (a busy loop with a
deadline, or ``time.sleep``), with a 50 ms threshold so that each stays well under a second.
A body that must be seen *while* it stalls holds the loop until the watchdog's report arrives
(or a deadline passes), then checks the report from inside the stall.
"""

from __future__ import annotations

import logging
import math
import random
import re
import subprocess
import sys
import threading
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path

import anyio
import pytest

import ivy_async
from ivy_async import (
    Command,
    Context,
    EndCondition,
    IvyTypeError,
    IvyValueError,
    Run,
    RunState,
    Scheduler,
    StallError,
)
from ivy_async._watchdog import Site, site_of
from ivy_async.events import Event, HookFailed, Stalled, Started, Tick
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock
from ivy_async.trace import COMMANDS_PID, SCHEDULER_PID, TraceRecorder

from .test_mirror import RecordingSink, mirror
from .test_trace import check_chrome_trace

pytestmark = pytest.mark.anyio

THRESHOLD = 0.05  # seconds
WATCHDOG = "ivy_async stall watchdog"


class StallLog(logging.Handler):
    """The watchdog's reports on the ``ivy_async`` logger (they come from its own thread)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith("stall:"):
            self.records.append(record)

    @property
    def messages(self) -> list[str]:
        return [record.getMessage() for record in self.records]


@pytest.fixture
def stalls() -> Iterator[StallLog]:
    handler = StallLog()
    logger = logging.getLogger("ivy_async")
    logger.addHandler(handler)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)


def hold_until_reported(stalls: StallLog, reports: int = 1, at_most: float = 1.0) -> None:
    """Hold the loop (no await) until the watchdog has made ``reports`` reports in all, or for
    ``at_most`` seconds."""
    deadline = time.perf_counter() + at_most
    while len(stalls.records) < reports and time.perf_counter() < deadline:
        pass


def hold_for(seconds: float) -> None:
    """Hold the loop for ``seconds`` with a busy wait (no await, no sleep)."""
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        pass


def line_of(fn: Callable[..., object], text: str) -> str:
    """``file:line`` of the first line of ``fn``'s source that contains ``text``."""
    import inspect

    lines, first = inspect.getsourcelines(fn)
    for offset, line in enumerate(lines):
        if text in line:
            return f"{inspect.getsourcefile(fn)}:{first + offset}"
    raise AssertionError(f"{text!r} is not in {fn.__name__}")


def held_in(fn: Callable[..., object]) -> str:
    """How a report names a stall in :func:`hold_until_reported` called from ``fn``."""
    inner = line_of(hold_until_reported, "while len(stalls.records)")
    outer = line_of(fn, "hold_until_reported(")
    return f"at {inner} in hold_until_reported() (from {fn.__name__}() at {outer})"


def manual(*, fail: bool = False) -> Scheduler:
    """A manually ticked scheduler with a 50 ms stall threshold (failing stalls, with ``fail``)."""
    return Scheduler(
        period=None,
        clock=VirtualClock(),
        stall_threshold=THRESHOLD,
        stall_action="fail" if fail else "report",
    )


def watchdog_threads() -> int:
    return sum(1 for t in threading.enumerate() if t.name == WATCHDOG and t.is_alive())


async def forever(ctx: Context) -> None:
    while True:
        await ctx.tick()


# -- reported while it stalls, however the scheduler is ticked -----------------------------------


async def test_body_that_blocks_during_a_tick_is_named_while_it_blocks(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    async def aim(ctx: Context) -> None:
        await ctx.tick()
        hold_until_reported(stalls)  # the line the report must name
        seen_inside.extend(stalls.messages)

    events: list[Event] = []
    async with manual() as sched:
        sched.events.subscribe(events.append, Stalled)
        run = sched.schedule(Command(aim, name="aim"))
        await sched.settle()
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert len(seen_inside) == 1  # reported before the body returned to the loop
    assert "command 'aim' (body) has held the event loop for " in seen_inside[0]
    assert held_in(aim) in seen_inside[0]
    [event] = events
    assert isinstance(event, Stalled)
    assert (event.run, event.what, event.function) == (run, "body", "hold_until_reported")
    assert event.where == line_of(hold_until_reported, "while len(stalls.records)")
    assert event.via == f"aim() at {line_of(aim, 'hold_until_reported(')}"
    assert THRESHOLD <= event.held < 1.0
    assert event.threshold == THRESHOLD
    assert not event.failed


async def test_start_segment_run_between_ticks_is_named_while_it_blocks(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    async def home(ctx: Context) -> None:
        hold_until_reported(stalls)  # before the first await: the start segment, in settle()
        seen_inside.extend(stalls.messages)
        await ctx.tick()

    async with manual() as sched:
        sched.schedule(Command(home, name="home"))
        await sched.settle()
        assert len(seen_inside) == 1
        assert "command 'home' (body)" in seen_inside[0]
        assert held_in(home) in seen_inside[0]
        sched.cancel_all()


async def test_start_segment_between_ticks_of_the_periodic_loop_is_reported_at_two_periods(
    stalls: StallLog,
) -> None:
    seen_inside: list[str] = []

    async def home(ctx: Context) -> None:
        hold_until_reported(stalls)
        seen_inside.extend(stalls.messages)

    async with Scheduler(period=0.02) as sched:
        assert sched.stall_threshold == pytest.approx(0.04)
        with anyio.fail_after(2):
            await sched.schedule(Command(home, name="home")).wait()
    assert len(seen_inside) == 1
    assert "command 'home' (body)" in seen_inside[0]
    assert "(threshold 40 ms)" in seen_inside[0]


async def end_arm_with(
    park_arm: Callable[[EndCondition], Awaitable[None] | None], seen: list[str]
) -> None:
    """Run an arm command whose end hook is ``park_arm``, cancel it, and check that the one
    stall report made while the hook held the loop names the run, its hook and where it held."""
    async with manual() as sched:
        sched.schedule(Command(forever, name="arm", requires="arm", on_end=park_arm))
        await sched.settle()
        sched.cancel_all()
        await sched.settle()
    assert len(seen) == 1
    assert "command 'arm' (end(INTERRUPTED))" in seen[0]
    assert held_in(park_arm) in seen[0]


async def test_sync_end_hook_that_blocks_is_named_with_its_hook(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    def park_arm(condition: EndCondition) -> None:
        hold_until_reported(stalls)
        seen_inside.extend(stalls.messages)

    await end_arm_with(park_arm, seen_inside)


async def test_async_hook_that_blocks_is_named_with_its_hook(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    async def park_arm(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        hold_until_reported(stalls)
        seen_inside.extend(stalls.messages)

    await end_arm_with(park_arm, seen_inside)


async def test_built_commands_execute_that_blocks_is_named_as_its_step(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    def spin_up() -> None:
        hold_until_reported(stalls)
        seen_inside.extend(stalls.messages)

    async with manual() as sched:
        sched.schedule(Command.build().named("shooter").set_execute(spin_up))
        await sched.settle()
        await sched.tick()
        assert len(seen_inside) == 1
        assert "command 'shooter' (step)" in seen_inside[0]
        assert held_in(spin_up) in seen_inside[0]
        sched.cancel_all()


async def test_binding_predicate_that_blocks_is_named_as_the_ticks_bindings(
    stalls: StallLog,
) -> None:
    seen_inside: list[str] = []

    def pressed() -> bool:
        if not seen_inside:
            hold_until_reported(stalls)
            seen_inside.extend(stalls.messages)
        return False

    async with manual() as sched:
        sched.bind(pressed).rise(Command(forever, name="never"))
        await sched.tick()
    assert len(seen_inside) == 1
    assert "the tick's bindings has held the event loop" in seen_inside[0]
    assert held_in(pressed) in seen_inside[0]


def test_sync_scheduler_body_that_blocks_is_named_while_it_blocks(stalls: StallLog) -> None:
    seen_inside: list[str] = []

    async def drive(ctx: Context) -> None:
        await ctx.tick()
        hold_until_reported(stalls)
        seen_inside.extend(stalls.messages)

    with SyncScheduler(clock=VirtualClock(), stall_threshold=THRESHOLD) as sched:
        assert sched.scheduler.stall_threshold == THRESHOLD
        run = sched.schedule(Command(drive, name="drive"))
        sched.tick()
        assert run.state is RunState.FINISHED
    assert len(seen_inside) == 1
    assert "command 'drive' (body)" in seen_inside[0]
    assert held_in(drive) in seen_inside[0]


def test_sync_scheduler_fails_a_stalled_command_in_place() -> None:
    async def spin(ctx: Context) -> None:
        await ctx.tick()
        while True:
            pass

    with SyncScheduler(clock=VirtualClock(), stall_threshold=THRESHOLD, stall_action="fail") as s:
        stuck = s.schedule(Command(spin, name="spin", requires="arm"))
        other = s.schedule(Command(forever, name="drive", requires="wheels"))
        s.tick()
        assert stuck.state is RunState.FAILED
        assert isinstance(stuck.exception, StallError)
        assert other.state is RunState.RUNNING
        s.tick()
        assert s.holder("arm") is None
        assert s.holder("wheels") is other


# -- failed in place ------------------------------------------------------------------------------


async def test_while_true_without_an_await_is_named_and_failed_in_place(stalls: StallLog) -> None:
    ends: list[EndCondition] = []
    ticks = [0]

    async def spin(ctx: Context) -> None:
        await ctx.tick()
        while True:
            pass

    async def count(ctx: Context) -> None:
        while True:
            await ctx.tick()
            ticks[0] += 1

    async with manual(fail=True) as sched:
        stuck = sched.schedule(Command(spin, name="spin", requires="arm", on_end=ends.append))
        other = sched.schedule(Command(count, name="count", requires="wheels"))
        await sched.settle()
        with anyio.fail_after(2):
            await sched.tick()
        assert stuck.state is RunState.FAILED
        assert ends == [EndCondition.ERROR]
        exc = stuck.exception
        assert isinstance(exc, StallError)
        where = line_of(spin, "while True:")
        assert (exc.command, exc.what, exc.where, exc.function) == ("spin", "body", where, "spin")
        assert exc.via == ""  # the body itself was spinning
        assert exc.held >= THRESHOLD
        assert str(exc).startswith("'spin' (body) held the event loop for ")
        assert f"at {where} in spin()" in str(exc)
        assert len(stalls.messages) == 1
        assert "command 'spin' (body)" in stalls.messages[0]
        assert stalls.messages[0].endswith("; failing it in place")
        # Everyone else carries on, and the failed command's requirement is free.
        assert other.state is RunState.RUNNING
        before = ticks[0]
        await sched.tick()
        await sched.tick()
        assert ticks[0] == before + 2
        again = sched.schedule(Command(forever, name="arm again", requires="arm"))
        assert again.state is RunState.RUNNING
        sched.cancel_all()


async def test_failed_stall_reports_the_failure_after_the_stall() -> None:
    async def spin(ctx: Context) -> None:
        while True:
            pass

    events: list[Event] = []
    async with manual(fail=True) as sched:
        sched.events.subscribe(events.append)
        run = sched.schedule(Command(spin, name="spin"))
        with anyio.fail_after(2):
            await sched.settle()
    kinds = [type(e).__name__ for e in events if e.run is run]
    assert kinds == ["Scheduled", "Started", "Stalled", "Failed", "Ended"]
    stalled = next(e for e in events if isinstance(e, Stalled))
    assert stalled.failed
    assert str(stalled).startswith("spin (body) stalled: held the event loop for ")
    assert str(stalled).endswith("in spin(); failed in place")


async def test_built_command_that_stalls_in_execute_is_failed_in_place() -> None:
    ends: list[EndCondition] = []

    def spin_up() -> None:
        while True:
            pass

    cmd = Command.build().named("shooter").set_execute(spin_up).set_end(ends.append)
    async with manual(fail=True) as sched:
        run = sched.schedule(cmd)
        await sched.settle()
        with anyio.fail_after(2):
            await sched.tick()
            await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, StallError)
    assert run.exception.what == "step"
    assert ends == [EndCondition.ERROR]


async def test_stalled_end_hook_is_cut_short_and_reported_and_the_handover_goes_on() -> None:
    failures: list[Event] = []

    def park_arm(condition: EndCondition) -> None:
        while True:
            pass

    async with manual(fail=True) as sched:
        sched.events.subscribe(failures.append, HookFailed)
        old = sched.schedule(Command(forever, name="old", requires="arm", on_end=park_arm))
        await sched.settle()
        with anyio.fail_after(2):
            new = sched.schedule(Command(forever, name="new", requires="arm", priority=1))
            await sched.settle()
        assert old.state is RunState.INTERRUPTED  # as decided: the hook's failure is reported
        assert new.state is RunState.RUNNING
        assert sched.holder("arm") is new
        [failure] = failures
        assert isinstance(failure, HookFailed)
        assert failure.what == "raised in end(INTERRUPTED)"
        assert isinstance(failure.exception, StallError)
        sched.cancel_all()


async def test_stall_error_is_raised_again_when_the_stalled_code_catches_it(
    stalls: StallLog,
) -> None:
    caught: list[StallError] = []

    async def stubborn(ctx: Context) -> None:
        while True:
            try:
                while True:
                    pass
            except StallError as exc:
                if caught:
                    raise
                caught.append(exc)

    async with manual(fail=True) as sched:
        run = sched.schedule(Command(stubborn, name="stubborn"))
        with anyio.fail_after(2):
            await sched.settle()
    assert len(caught) == 1
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, StallError)
    assert run.exception is not caught[0]
    assert len(stalls.records) == 1  # one stall, one report, however often it is raised


async def test_time_sleep_is_reported_during_the_sleep_and_failed_when_it_returns(
    stalls: StallLog,
) -> None:
    async def nap(ctx: Context) -> None:
        await ctx.tick()
        time.sleep(0.3)  # releases the GIL: the watchdog reports it meanwhile
        await ctx.tick()

    async with manual(fail=True) as sched:
        run = sched.schedule(Command(nap, name="nap"))
        await sched.settle()
        started, started_wall = time.perf_counter(), time.time()
        with anyio.fail_after(2):
            await sched.tick()
            await sched.settle()
        took = time.perf_counter() - started
    reported_after = stalls.records[0].created - started_wall
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, StallError)
    assert run.exception.where == line_of(nap, "time.sleep(0.3)")
    assert took >= 0.3  # the sleep is not interrupted: the exception arrives when it returns
    assert reported_after < 0.25  # but the report came during it


async def test_stalls_failed_in_place_amid_churn_leave_the_scheduler_whole() -> None:
    # Bodies, built commands and end hooks that hold the loop for 0-15 ms against a 3 ms
    # threshold, and every fifth command a `while True:` that only a StallError ends, scheduled,
    # bumped and cancelled on three shared requirements: StallErrors land at arbitrary moments.
    # Had one ever landed in the scheduler's own code, a run would end twice or never, a tick
    # would raise, or the tables would not empty.
    rng = random.Random(14)
    internal: list[logging.LogRecord] = []
    ends: dict[str, list[EndCondition]] = {}
    started: set[str] = set()
    runs: list[Run] = []
    spinners: list[str] = []

    class Internal(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if "internal error" in record.getMessage():
                internal.append(record)

    def busy(ms: float) -> None:
        hold_for(ms / 1e3)

    def make(i: int) -> Command:
        name = f"c{i}"
        ends[name] = []
        hold = rng.uniform(0, 15)

        def on_end(condition: EndCondition) -> None:
            ends[name].append(condition)
            busy(rng.uniform(0, 8))

        requires = rng.sample(["arm", "wrist", "shooter"], rng.randint(0, 2))
        priority = rng.randint(0, 2)
        if i % 5 == 0:
            spinners.append(name)

            def spin() -> None:
                while True:
                    pass

            if i % 10 == 0:
                return Command.build().named(name).set_execute(spin).set_end(on_end)

            async def spin_body(ctx: Context) -> None:
                await ctx.tick()
                spin()

            return Command(spin_body, name=name, on_end=on_end)
        if rng.random() < 0.5:

            async def body(ctx: Context) -> None:
                for _ in range(rng.randint(1, 4)):
                    busy(hold)
                    await ctx.tick()

            return Command(body, name=name, requires=requires, priority=priority, on_end=on_end)
        return (
            Command.build()
            .named(name)
            .set_execute(lambda: busy(hold))
            .set_done(lambda: rng.random() < 0.3)
            .set_end(on_end)
            .requiring(*requires)
            .set_priority(priority)
        )

    handler = Internal()
    logging.getLogger("ivy_async").addHandler(handler)
    try:
        with anyio.fail_after(20):
            async with Scheduler(
                period=None, clock=VirtualClock(), stall_threshold=0.003, stall_action="fail"
            ) as sched:
                sched.events.subscribe(lambda e: started.add(e.name), Started)
                for i in range(40):
                    runs.append(sched.schedule(make(i)))
                    if rng.random() < 0.2:
                        sched.cancel(rng.choice(runs))
                    await sched.tick()
                probe = sched.schedule(Command(forever, name="probe", requires="arm", priority=9))
                await sched.tick()
                assert probe.state is RunState.RUNNING
    finally:
        logging.getLogger("ivy_async").removeHandler(handler)
    assert internal == []
    failed = {r.command.name for r in runs if r.state is RunState.FAILED}
    assert (
        set(spinners) - {r.command.name for r in runs if r.state is RunState.INTERRUPTED} <= failed
    )
    assert failed & set(spinners), "no stall was failed in place: the scenario tested nothing"
    assert all(isinstance(r.exception, StallError) for r in runs if r.exception is not None)
    for name in started:
        if name != "probe":
            terminal = [c for c in ends[name] if c is not EndCondition.SUSPENDED]
            assert len(terminal) == 1, f"{name} got {ends[name]}"
    assert sched.snapshot().runs == ()


TRACED_ROBOT = """
import sys, threading
import anyio
from ivy_async import Command, RunState, Scheduler, StallError

def tracer(frame, event, arg):
    return tracer

async def spin(ctx):
    await ctx.tick()
    while True:
        pass

async def drive(ctx):
    while True:
        await ctx.tick()

async def main():
    async with Scheduler(period=None, stall_threshold=0.02, stall_action="fail") as sched:
        stuck = sched.schedule(Command(spin, name="spin"))
        other = sched.schedule(Command(drive, name="drive"))
        await sched.settle()
        for _ in range(20):
            await sched.tick()
        assert stuck.state is RunState.FAILED and isinstance(stuck.exception, StallError)
        assert other.state is RunState.RUNNING
    print("done")

threading.settrace(tracer)
sys.settrace(tracer)
anyio.run(main, backend=sys.argv[1])
"""


def test_failing_a_stall_in_place_under_a_tracer_leaves_the_process_running(
    anyio_backend: str, tmp_path: Path
) -> None:
    # Taking back a raised exception (PyThreadState_SetAsyncExc with NULL) leaves CPython's
    # "asynchronous exception pending" flag up: under a tracer (coverage, a debugger) every
    # thread then spins at its next instruction. The watchdog used to do that when a slow
    # (traced) look let the stalled command fail before the look was over; it now never takes a
    # raise back. A Python-level tracer makes every look slow.
    script = tmp_path / "traced_robot.py"
    script.write_text(TRACED_ROBOT)
    done = subprocess.run(
        [sys.executable, str(script), anyio_backend],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "done"


# -- once per stall, and only stalls --------------------------------------------------------------


async def test_a_long_stall_is_reported_exactly_once(stalls: StallLog) -> None:
    async def crawl(ctx: Context) -> None:
        await ctx.tick()
        hold_until_reported(stalls)
        hold_for(5 * THRESHOLD)  # still the same stall: the watchdog looks 20 times more

    events: list[Event] = []
    async with manual() as sched:
        sched.events.subscribe(events.append, Stalled)
        sched.schedule(Command(crawl, name="crawl"))
        await sched.settle()
        await sched.tick()
    assert len(stalls.records) == 1
    assert len(events) == 1


async def test_two_stalls_are_two_reports(stalls: StallLog) -> None:
    async def crawl(ctx: Context) -> None:
        for reports in (1, 2):
            await ctx.tick()
            hold_until_reported(stalls, reports)

    async with manual() as sched:
        sched.schedule(Command(crawl, name="crawl"))
        await sched.settle()
        await sched.tick()
        await sched.tick()
    assert len(stalls.records) == 2


class HeldStallLog(StallLog):
    """A StallLog that keeps the watchdog's thread inside its first report until released.

    The body below ends its slice as soon as it sees the report; holding the watchdog's thread
    in the middle of reporting makes the one ordering that matters happen every time: the
    slice ends while the report is still being logged.
    """

    def __init__(self) -> None:
        super().__init__()
        self.go_on = threading.Event()

    def handle(self, record: logging.LogRecord) -> bool:
        handled = super().handle(record)  # records it, under the handler's lock
        # Held outside that lock, and only in the watchdog's thread, so that the loop thread
        # can still log.
        if self.records and threading.current_thread() is not threading.main_thread():
            self.go_on.wait(timeout=5.0)
        return bool(handled)


async def test_stalled_event_reaches_a_stream_once_the_loop_runs_again() -> None:
    # The report is pending before it is logged: a slice that ends once the log line is out
    # finds it and emits the Stalled event then (it used to miss it while the watchdog's
    # thread was between the two, and the stream was empty after settle(): anyio.WouldBlock).
    held = HeldStallLog()
    logger = logging.getLogger("ivy_async")
    logger.addHandler(held)

    async def crawl(ctx: Context) -> None:
        hold_until_reported(held)

    try:
        with anyio.fail_after(10):
            async with manual() as sched, sched.events.stream(Stalled) as stream:
                run = sched.schedule(Command(crawl, name="crawl"))
                try:
                    await sched.settle()
                    event = stream.receive_nowait()
                finally:
                    held.go_on.set()  # before the scheduler stops its watchdog
    finally:
        logger.removeHandler(held)
    assert isinstance(event, Stalled)
    assert event.run is run


async def test_an_idle_loop_between_manual_ticks_is_no_stall(stalls: StallLog) -> None:
    async with manual() as sched:
        sched.schedule(Command(forever, name="idle"))
        await sched.settle()
        await anyio.sleep(3 * THRESHOLD)  # the scenario: nothing runs between two ticks
        await sched.tick()
        sched.cancel_all()
    assert stalls.records == []


async def test_short_slices_are_no_stall(stalls: StallLog) -> None:
    async def quick(ctx: Context) -> None:
        for _ in range(3):
            hold_for(THRESHOLD / 25)
            await ctx.tick()

    async with manual() as sched:
        run = sched.schedule(Command(quick, name="quick"))
        await sched.settle()
        for _ in range(3):
            await sched.tick()
        assert run.state is RunState.FINISHED
    assert stalls.records == []


async def test_a_stall_is_an_instant_in_the_trace_on_its_commands_track(stalls: StallLog) -> None:
    async def crawl(ctx: Context) -> None:
        hold_until_reported(stalls)

    def pressed() -> bool:
        hold_until_reported(stalls, 2)
        return False

    async with manual() as sched:
        recorder = TraceRecorder(sched)
        sched.schedule(Command(crawl, name="crawl"))
        await sched.settle()
        sched.bind(pressed)
        await sched.tick()
    data = recorder.to_dict()
    check_chrome_trace(data)
    body, binding = [e for e in data["traceEvents"] if e.get("cat") == "stall"]
    assert body["pid"] == COMMANDS_PID
    assert body["args"]["command"] == "crawl"
    assert body["args"]["via"] == f"crawl() at {line_of(crawl, 'hold_until_reported(')}"
    assert body["args"]["held_ms"] >= THRESHOLD * 1e3
    assert binding["pid"] == SCHEDULER_PID
    assert binding["args"]["what"] == "bindings"


async def test_a_stall_is_one_line_of_a_mirror(stalls: StallLog) -> None:
    async def crawl(ctx: Context) -> None:
        hold_until_reported(stalls)

    sink = RecordingSink()
    async with manual() as sched:
        mirror(sched, sink)
        sched.schedule(Command(crawl, name="crawl"))
        await sched.settle()
    [line] = [text for text in sink.events if "stalled" in text]
    assert line.startswith("crawl (body) stalled: held the event loop for ")
    assert line.endswith(f"(from crawl() at {line_of(crawl, 'hold_until_reported(')})")


# -- configuration --------------------------------------------------------------------------------


async def test_stall_threshold_none_turns_the_watchdog_off(stalls: StallLog) -> None:
    async def crawl(ctx: Context) -> None:
        hold_for(3 * THRESHOLD)

    before = watchdog_threads()
    async with Scheduler(period=None, clock=VirtualClock(), stall_threshold=None) as sched:
        assert sched.stall_threshold is None
        assert watchdog_threads() == before
        sched.schedule(Command(crawl, name="crawl"))
        await sched.settle()
    assert stalls.records == []


async def test_watchdog_thread_runs_only_while_the_scheduler_is_open() -> None:
    before = watchdog_threads()
    sched = manual()
    assert watchdog_threads() == before
    async with sched:
        assert watchdog_threads() == before + 1
    assert watchdog_threads() == before


def test_default_threshold_is_two_periods_or_a_tenth_of_a_second_when_ticked_by_hand() -> None:
    assert Scheduler(period=0.02).stall_threshold == pytest.approx(0.04)
    assert Scheduler(period=None).stall_threshold == pytest.approx(0.1)
    assert Scheduler(period=0.005, stall_threshold=0.25).stall_threshold == 0.25
    with SyncScheduler() as sched:
        assert sched.scheduler.stall_threshold == pytest.approx(0.1)


POSITIVE = "stall_threshold must be positive and finite, got "
SECONDS = 'stall_threshold must be a number of seconds, "auto" or None (off), got '
ACTION = 'stall_action must be "report" or "fail", got '
BAD_OPTIONS = [
    ({"stall_threshold": 0}, IvyValueError, POSITIVE + "0"),
    ({"stall_threshold": -0.1}, IvyValueError, POSITIVE + "-0.1"),
    ({"stall_threshold": math.nan}, IvyValueError, POSITIVE + "nan"),
    ({"stall_threshold": math.inf}, IvyValueError, POSITIVE + "inf"),
    ({"stall_threshold": True}, IvyTypeError, SECONDS + "True"),
    ({"stall_threshold": "fast"}, IvyTypeError, SECONDS + "'fast'"),
    ({"stall_threshold": [0.1]}, IvyTypeError, SECONDS + "[0.1]"),
    ({"stall_action": "kill"}, IvyValueError, ACTION + "'kill'"),
    ({"stall_action": 1}, IvyTypeError, ACTION + "1"),
    (
        {"stall_threshold": None, "stall_action": "fail"},
        IvyValueError,
        'stall_action="fail" needs the stall watchdog, and stall_threshold=None turns it off',
    ),
]


@pytest.mark.parametrize(("options", "error", "message"), BAD_OPTIONS)
def test_bad_stall_options_are_rejected(
    options: dict[str, object], error: type[Exception], message: str
) -> None:
    expected = "^" + re.escape(f"Scheduler: {message}") + "$"
    with pytest.raises(error, match=expected):
        Scheduler(period=None, **options)  # type: ignore[arg-type]
    with pytest.raises(error, match=expected):
        SyncScheduler(**options)  # type: ignore[arg-type]


# -- where it may raise ---------------------------------------------------------------------------


def test_the_watchdog_names_user_code_and_may_raise_there() -> None:
    site = site_of(sys._getframe())
    assert site.where == f"{__file__}:{sys._getframe().f_lineno - 1}"
    assert site.function == "test_the_watchdog_names_user_code_and_may_raise_there"
    assert site.raisable


async def test_the_watchdog_never_raises_into_ivy_asyncs_own_code() -> None:
    callers: list[str] = []
    sites: list[Site] = []

    def on_end(condition: EndCondition) -> None:
        caller = sys._getframe().f_back  # the scheduler's code that calls hooks
        assert caller is not None
        callers.append(caller.f_code.co_filename)
        sites.append(site_of(caller))  # what the watchdog would see, had the hook just returned

    async with manual() as sched:
        sched.schedule(Command(forever, name="arm", on_end=on_end))
        await sched.settle()
        sched.cancel_all()
        await sched.settle()
    assert Path(ivy_async.__file__).parent in Path(callers[0]).parents  # ivy_async's own code
    [site] = sites
    assert not site.raisable
    assert site.where == "<no user code>"  # ivy_async's task ran the hook: no user code below


# -- regressions: a stall between periodic ticks ---------------------------------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_time_sleep_in_a_start_segment_between_periodic_ticks_is_reported_while_it_sleeps(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # A start segment scheduled between two ticks of a 20 ms loop slept 0.1 s: the loop missed
    # five ticks and nothing said so (the overrun report only covers a tick's own slices).
    # Now the stall watchdog names it, while it sleeps, at two periods.
    def stall_reports() -> list[str]:
        return [r.getMessage() for r in caplog.records if r.getMessage().startswith("stall:")]

    seen_during: list[str] = []

    async def read_camera(ctx: Context) -> None:
        time.sleep(0.1)
        deadline = time.perf_counter() + 1.0
        while not stall_reports() and time.perf_counter() < deadline:
            time.sleep(0.01)  # a loaded machine may take longer: still the same stall
        seen_during.extend(stall_reports())

    caplog.set_level(logging.WARNING, logger="ivy_async")
    async with Scheduler(period=0.02) as sched:
        with anyio.fail_after(3):
            async with sched.events.stream(Tick) as ticks:
                await ticks.__anext__()  # a tick is over: the next one is 20 ms away
            await sched.schedule(Command(read_camera, name="read camera")).wait()
    [report] = seen_during
    assert "command 'read camera' (body) has held the event loop for " in report
    assert "(threshold 40 ms)" in report
    assert "in read_camera()" in report


# -- the parts a report names are the parts the docs list -----------------------------------------


def documented_parts() -> set[str]:
    """The values of ``Stalled.what`` that docs/reliability.md lists (its backticked words)."""
    text = (Path(__file__).resolve().parent.parent / "docs" / "reliability.md").read_text()
    text = " ".join(text.split())  # one line: the paragraph wraps anywhere
    start = text.index("The part is what `Stalled.what` holds:")
    sentence = text[start : text.index(" This holds for every way of", start)]
    return set(re.findall(r"`([^`]+)`", sentence)) - {"Stalled.what", "lazy"}


async def test_a_start_segment_is_reported_as_a_part_the_docs_list(stalls: StallLog) -> None:
    reported: list[str] = []

    async def home(ctx: Context) -> None:
        hold_until_reported(stalls)  # before its first await: the start segment
        await ctx.tick()

    def start_arm() -> None:
        hold_until_reported(stalls, reports=2)  # a built command's start

    built = Command.build().named("arm").set_start(start_arm).set_done(lambda: True)
    async with manual() as sched:
        sched.events.subscribe(lambda e: reported.append(e.what), Stalled)  # type: ignore[attr-defined]
        with anyio.fail_after(5):
            sched.schedule(Command(home, name="home"))
            await sched.settle()
            sched.schedule(built)
            await sched.settle()
        sched.cancel_all()
    # A coroutine body is one part from its first line on: its start segment is its `body`.
    assert reported == ["body", "start"]
    parts = documented_parts()
    assert set(reported) <= parts
    assert {"step", "end(INTERRUPTED)", "resume", "bindings", "wait_until predicates"} <= parts
    assert "start segment" not in parts
