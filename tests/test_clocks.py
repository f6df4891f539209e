"""Clocks: where scheduler time starts, and a clock that fails.

On the real clock, scheduler time counts from the scheduler's entry (as the robot's FPGA
timestamp counts from the robot's start); a clock passed in keeps its own start.

A clock that fails: its ``now()`` raises, or reads NaN or an infinity.

It is a fault of the clock, not of a command. The scheduler's time holds at the clock's last good
reading while it fails (logged once, naming the clock), so no decision is left half made; a
manual ``tick()`` that cannot read the clock raises ``ClockError`` and does not happen (the next
one reads it again); the periodic loop stops the scheduler (every run ends with its hooks) and the
``async with`` block raises ``ClockError``: never a spin, never a skipped end hook.

The periodic cases once hung in the shielded shutdown (asyncio) or skipped an end hook (trio):
they run in a subprocess under a timeout, on each backend.
"""

from __future__ import annotations

import logging
import math
import subprocess
import sys
import time
from pathlib import Path

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyError,
    MonotonicClock,
    RunState,
    Scheduler,
)
from ivy_async._errors import ClockError
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

LIMIT = 10.0


class FlakyClock:
    """A virtual clock that can be told to raise, or to read a bad value, from now on."""

    def __init__(self) -> None:
        self.t = 0.0
        self.fault: BaseException | float | None = None

    def now(self) -> float:
        if isinstance(self.fault, BaseException):
            raise self.fault
        if self.fault is not None:
            return self.fault
        return self.t

    async def sleep_until(self, deadline: float) -> None:
        self.t = max(self.t, deadline)
        await anyio.lowlevel.checkpoint()

    def __repr__(self) -> str:
        return "FlakyClock()"


# -- where time starts -------------------------------------------------------------------------


@pytest.mark.anyio
async def test_on_the_real_clock_scheduler_time_counts_from_the_entry() -> None:
    sched = Scheduler(period=None)
    before_entry = time.monotonic()
    async with sched:
        started = sched.time
        now = time.monotonic()
    assert isinstance(sched.clock, MonotonicClock)
    assert 0.0 <= started <= now - before_entry  # not the machine's uptime, nor the making


@pytest.mark.anyio
async def test_a_monotonic_clock_passed_in_keeps_its_own_start() -> None:
    made = time.monotonic()
    clock = MonotonicClock()
    first = clock.now()
    assert 0.0 <= first <= time.monotonic() - made
    async with Scheduler(period=None, clock=clock) as sched:
        assert sched.time >= first  # not started again by the scheduler
        assert sched.clock is clock


@pytest.mark.anyio
async def test_a_virtual_clock_keeps_its_start() -> None:
    async with Scheduler(period=None, clock=VirtualClock(start=100.0)) as sched:
        assert sched.time == 100.0


# -- in a subprocess: the periodic loop, and the shutdown, with a failing clock -------------------

ROBOT = """
import math, sys
import anyio, anyio.lowlevel
from ivy_async import Command, InterruptedBehavior, Scheduler, wait
from ivy_async._errors import ClockError
from ivy_async.testing import VirtualClock

backend, mode = sys.argv[1], sys.argv[2]
FAULTS = {
    "raise": OSError("encoder clock unplugged"),
    "nan": math.nan,
    "inf": math.inf,
    "sleep": "sleep",
}


class FlakyClock:
    def __init__(self):
        self.t = 0.0
        self.fault = None

    def now(self):
        if isinstance(self.fault, BaseException):
            raise self.fault
        return self.t if self.fault in (None, "sleep") else self.fault

    async def sleep_until(self, deadline):
        if self.fault == "sleep":
            raise OSError("timer gone")
        self.t = max(self.t, self.t if self.fault is not None else deadline)
        await anyio.lowlevel.checkpoint()

    def __repr__(self):
        return "FlakyClock()"


clock = FlakyClock()
ends = []
steps = []


def ending(name):
    return lambda condition: ends.append(f"{name} {condition.name}")


async def drive(ctx):
    for n in range(1000):
        await ctx.tick()
        if n == 5 and mode in FAULTS:
            clock.fault = FAULTS[mode]


async def hold(ctx):
    while True:
        await ctx.tick()


async def main():
    global steps
    sched = Scheduler(period=0.02, clock=clock)
    sched.events.subscribe(lambda event: isinstance(event, ClockStep) and steps.append(event))
    ticks_at_fault = 0
    try:
        async with sched:
            sched.schedule(Command(hold, name="arm", requires=("arm",), on_end=ending("arm"),
                                   interrupted=InterruptedBehavior.SUSPEND))
            await sched.settle()
            sched.schedule(Command(hold, name="score", requires=("arm",), priority=1,
                                   on_end=ending("score")))
            sched.schedule(Command(drive, name="drive", on_end=ending("drive")))
            while clock.fault is None:
                await anyio.lowlevel.checkpoint()
            ticks_at_fault = sched.statistics().ticks.count
            await anyio.sleep(5)
        print("left without an error")
    except ClockError as error:
        print("ClockError:", error)
        print("cause:", type(error.__cause__).__name__)
    print("ticks after the fault:", sched.statistics().ticks.count - ticks_at_fault)
    print("ends:", sorted(ends))
    print("clock steps reported:", steps)


anyio.run(main, backend=backend)
"""


def run_robot(tmp_path: Path, backend: str, mode: str) -> list[str]:
    script = tmp_path / "flaky_robot.py"
    script.write_text(ROBOT)
    done = subprocess.run(
        [sys.executable, str(script), backend, mode],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.splitlines()


@pytest.mark.parametrize("mode", ["raise", "nan", "inf", "sleep"])
def test_a_failing_clock_stops_the_periodic_loop_with_every_end_hook_run(
    anyio_backend: str, tmp_path: Path, mode: str
) -> None:
    out = run_robot(tmp_path, anyio_backend, mode)
    said = {
        "raise": "raised OSError: encoder clock unplugged",
        "nan": "read nan, not a finite time",
        "inf": "read inf, not a finite time",
        "sleep": "raised OSError in sleep_until: timer gone",
    }
    assert out[0].startswith("ClockError: the periodic loop: the clock FlakyClock() ")
    assert said[mode] in out[0]
    assert out[0].endswith("the scheduler stops (every run ends with its hooks)")
    assert out[1] == ("cause: NoneType" if mode in ("nan", "inf") else "cause: OSError")
    assert out[2] in ("ticks after the fault: 0", "ticks after the fault: 1")  # never a spin
    # Every started run ends once with its hooks: the suspended one, the running ones.
    assert out[3] == "ends: ['arm INTERRUPTED', 'arm SUSPENDED', 'drive INTERRUPTED', " + (
        "'score INTERRUPTED']"
    )
    assert out[4] == "clock steps reported: []"  # nor a bogus step


# -- manual ticking --------------------------------------------------------------------------------


@pytest.mark.anyio
@pytest.mark.parametrize("fault", [ValueError("no time"), math.nan, -math.inf])
async def test_a_tick_that_cannot_read_the_clock_does_not_happen_and_the_next_one_does(
    fault: BaseException | float,
) -> None:
    clock = FlakyClock()
    log = Log()
    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=clock) as sched:
            sched.schedule(ticking(log, "arm"))
            await sched.tick()
            clock.fault = fault
            for _ in range(3):  # every tick while it fails is refused for the clock, not nested
                with pytest.raises(ClockError, match=r"^Scheduler\.tick: the clock FlakyClock\(\)"):
                    await sched.tick()
            assert sched.statistics().ticks.count == 1
            clock.fault = None
            clock.t = 0.5
            await sched.tick()
            await sched.tick()
            assert log.of("arm") == ["start", "tick 1", "tick 2", "tick 3"]
            assert sched.statistics().ticks.count == 3


@pytest.mark.anyio
async def test_the_error_of_a_refused_tick_says_what_happened() -> None:
    clock = FlakyClock()
    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=clock) as sched:
            clock.fault = OSError("bus error")
            with pytest.raises(ClockError) as caught:
                await sched.tick()
    error = caught.value
    assert isinstance(error, IvyError)
    assert isinstance(error, RuntimeError)
    assert error.clock is clock
    assert isinstance(error.__cause__, OSError)
    assert str(error) == (
        "Scheduler.tick: the clock FlakyClock() raised OSError: bus error; no tick happened "
        "(nothing was polled, released or stepped); the next tick reads it again"
    )


@pytest.mark.anyio
async def test_while_the_clock_fails_time_holds_and_the_fault_is_logged_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = FlakyClock()
    clock.t = 2.0
    with anyio.fail_after(LIMIT), caplog.at_level(logging.WARNING, logger="ivy_async"):
        async with Scheduler(period=None, clock=clock) as sched:
            assert sched.time == 2.0
            clock.fault = math.nan
            assert [sched.time, sched.time, sched.time] == [2.0, 2.0, 2.0]
            clock.fault = None
            clock.t = 3.0
            assert sched.time == 3.0
    said = [r.getMessage() for r in caplog.records]
    assert said == [
        "the clock FlakyClock() read nan, not a finite time; the scheduler's time holds at "
        "2.000 s until it reads again",
        "the clock FlakyClock() reads again (3.000 s)",
    ]


@pytest.mark.anyio
async def test_decisions_and_the_shutdown_with_a_failing_clock_end_every_run_once() -> None:
    clock = FlakyClock()
    ends: list[str] = []

    def ending(name: str) -> Command:
        async def body(ctx: Context) -> None:
            while True:
                await ctx.tick()

        return Command(
            body,
            name=name,
            requires=("arm",),
            interrupted=InterruptedBehavior.SUSPEND,
            on_end=lambda condition: ends.append(f"{name} {condition.name}"),
        )

    async def nap(ctx: Context) -> None:
        await ctx.sleep(1.0)

    with anyio.fail_after(LIMIT):
        async with Scheduler(period=None, clock=clock) as sched:
            low = sched.schedule(ending("low"))
            await sched.settle()
            clock.fault = RuntimeError("clock gone")
            high = sched.schedule(ending("high").set_priority(1))  # decided on the held time
            await sched.settle()
            assert (low.state, high.state) == (RunState.SUSPENDED, RunState.RUNNING)
            sleeper = sched.schedule(Command(nap, name="nap"))
            await sched.settle()
            sleeper.cancel()
            await sched.settle()
            assert sched.statistics().owed == 0
    assert sorted(ends) == ["high INTERRUPTED", "low INTERRUPTED", "low SUSPENDED"]
    assert low.state is high.state is RunState.INTERRUPTED


@pytest.mark.anyio
async def test_a_clock_that_fails_while_the_loop_sleeps_stops_the_loop_before_a_tick() -> None:
    clock = FlakyClock()
    sleeps = [0]
    ticks: list[int] = []

    async def sleep_until(deadline: float) -> None:
        sleeps[0] += 1
        clock.t = deadline
        if sleeps[0] == 3:
            clock.fault = OSError("gone while asleep")  # read first by the next tick
        await anyio.lowlevel.checkpoint()

    clock.sleep_until = sleep_until  # type: ignore[method-assign]

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()
            ticks.append(1)

    with anyio.fail_after(LIMIT):
        with pytest.raises(
            ClockError, match=r"^the periodic loop: the clock FlakyClock\(\) raised"
        ):
            async with Scheduler(period=0.02, clock=clock) as sched:
                sched.schedule(Command(body, name="drive"))
                await anyio.sleep_forever()  # the stop interrupts it
    assert sched.statistics().ticks.count == 3  # and no tick after the fault
    assert len(ticks) == 3


@pytest.mark.anyio
async def test_a_periodic_block_raises_the_clock_error_after_every_run_ended() -> None:
    clock = FlakyClock()
    seen: list[EndCondition] = []

    async def body(ctx: Context) -> None:
        await ctx.tick()
        clock.fault = math.nan
        while True:
            await ctx.tick()

    with anyio.fail_after(LIMIT):
        with pytest.raises(
            ClockError, match=r"^the periodic loop: the clock FlakyClock\(\) read nan"
        ):
            async with Scheduler(period=0.02, clock=clock) as sched:
                sched.schedule(Command(body, name="drive", on_end=seen.append))
                await anyio.sleep_forever()  # the stop interrupts it
    assert seen == [EndCondition.INTERRUPTED]
    assert sched.statistics().closed
