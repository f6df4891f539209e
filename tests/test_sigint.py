"""A real Ctrl+C (SIGINT) stops a robot program within a second, with every end hook called.

Each test starts a robot program in a subprocess (commands driving fake motors, one of them busy
with real work inside its slices, so the signal usually lands in command code), waits until it
runs, sends SIGINT, and checks that the process exits within 1 s and that every command's end hook
set its motor to zero. A program that hangs is killed by the time bound and fails the test.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(os.name != "posix", reason="sends POSIX signals")

TRIES = 3  # per program: the signal lands somewhere else in the loop each time

COMMANDS = """
import faulthandler
import signal
import sys

faulthandler.dump_traceback_later(10, exit=True)  # a hang prints where it is, then exits
# A child of a non-interactive shell may inherit SIGINT ignored (Python then installs no
# handler): Ctrl+C must mean here what it means on a robot.
signal.signal(signal.SIGINT, signal.default_int_handler)

from ivy_async import Command

motors = {"arm": 0.0, "drive": 0.0}


def stop(name):
    def end(condition):
        motors[name] = 0.0
        print(f"end {name} {condition.name}", flush=True)
    return end


async def arm_body(ctx):
    while True:
        motors["arm"] = 0.5
        total = 0
        for i in range(100_000):  # real work inside the slice
            total += i
        await ctx.tick()


async def drive_body(ctx):
    while True:
        motors["drive"] = 1.0
        await ctx.tick()


ARM = Command(arm_body, name="arm", requires="arm", on_end=stop("arm"))
DRIVE = Command(drive_body, name="drive", requires="drive", on_end=stop("drive"))
"""

SYNC_LOOP = """
import time
from ivy_async.sync import SyncScheduler

try:
    with SyncScheduler() as sched:
        sched.schedule(ARM)
        sched.schedule(DRIVE)
        print("ready", flush=True)
        while True:
            sched.tick()
            time.sleep(0.001)  # the rest of the robot loop
finally:
    print("motors", motors, flush=True)
"""

PERIODIC = """
import anyio
from ivy_async import Scheduler


async def main():
    async with Scheduler(period=0.02) as sched:
        sched.schedule(ARM)
        sched.schedule(DRIVE)
        await sched.settle()
        print("ready", flush=True)
        await anyio.sleep_forever()

try:
    anyio.run(main, backend=sys.argv[1])
finally:
    print("motors", motors, flush=True)
"""


# What a robot program may print before it is ready: here the warning a periodic scheduler logs
# (to stderr, merged into the output) when its first tick overruns, which it does when that tick
# runs a busy command's start segment and first slice back to back on a loaded machine.
EARLY_OUTPUT = """
import logging
import time

logging.getLogger("ivy_async").warning("tick 1 took 26.4 ms (period 20.0 ms)")
print("ready", flush=True)
try:
    while True:
        time.sleep(0.01)
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
"""


# trio: the signal arrives in ivy_async's bookkeeping, in TickGate.release after it counted a
# strand and before the tick adds that count to the busy count (the handler is called as Python
# would call it there). Raised there, it left the count one short and the shutdown waited for it
# forever, every end hook already called; it must be deferred to the host instead.
IN_BOOKKEEPING = """
import anyio
from ivy_async import Scheduler
from ivy_async._kernel import kernel_of


async def main():
    async with Scheduler(period=0.02) as sched:
        sched.schedule(ARM)
        sched.schedule(DRIVE)
        await sched.settle()
        gate = kernel_of(sched).gate
        reschedule = gate._wake_one

        def interrupted(task):
            gate._wake_one = reschedule
            signal.getsignal(signal.SIGINT)(signal.SIGINT, sys._getframe(1))
            reschedule(task)

        print("ready", flush=True)
        gate._wake_one = interrupted
        await anyio.sleep_forever()

try:
    anyio.run(main, backend="trio")
finally:
    print("motors", motors, flush=True)
"""


def interrupt(tmp_path: Path, program: str, *args: str, send: bool = True) -> tuple[float, str]:
    """Run ``program``, send SIGINT once it is ready; return (seconds to exit, output).

    With ``send=False`` the program interrupts itself: the time is from its "ready" line.
    """
    script = tmp_path / "robot.py"
    script.write_text(textwrap.dedent(COMMANDS) + textwrap.dedent(program))
    proc = subprocess.Popen(
        [sys.executable, "-u", str(script), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    before = ""  # what it printed up to "ready": part of its output, not a failed handshake
    try:
        # Not just the first line: a line may come before "ready" (stderr is merged, so the
        # overrun warning of a slow first tick, say). Taking the first line for the handshake
        # failed the test without ever sending the signal (and blocked reading the rest of a
        # program that runs until its faulthandler timeout).
        while True:
            line = proc.stdout.readline()
            assert line, before  # it exited before it was ready
            before += line
            if line.strip() == "ready":
                break
        if send:
            time.sleep(0.2)  # let it run some ticks: this is the robot doing its work, not a sync
        sent = time.monotonic()
        if send:
            proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=5)
        return time.monotonic() - sent, before + out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def check(elapsed: float, out: str) -> None:
    assert elapsed < 1.0, out
    ends = sorted(line.split()[1] for line in out.splitlines() if line.startswith("end "))
    assert ends == ["arm", "drive"], out  # every end hook, exactly once
    assert "motors {'arm': 0.0, 'drive': 0.0}" in out, out
    assert "KeyboardInterrupt" in out, out


@pytest.mark.parametrize("attempt", range(TRIES))
def test_ctrl_c_stops_a_sync_scheduler_robot_loop(tmp_path: Path, attempt: int) -> None:
    check(*interrupt(tmp_path, SYNC_LOOP))


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
@pytest.mark.parametrize("attempt", range(TRIES))
def test_ctrl_c_stops_a_periodic_scheduler(tmp_path: Path, backend: str, attempt: int) -> None:
    check(*interrupt(tmp_path, PERIODIC, backend))


def test_output_before_ready_is_kept_and_the_signal_still_sent(tmp_path: Path) -> None:
    elapsed, out = interrupt(tmp_path, EARLY_OUTPUT)
    assert elapsed < 1.0, out
    assert out.splitlines() == [
        "tick 1 took 26.4 ms (period 20.0 ms)",
        "ready",
        "KeyboardInterrupt",
    ]


def test_ctrl_c_in_the_schedulers_bookkeeping_is_deferred_on_trio(tmp_path: Path) -> None:
    check(*interrupt(tmp_path, IN_BOOKKEEPING, send=False))


# -- stuck bodies: a Ctrl+C that could not arrive is delivered into the stuck code --------------
#
# Two bodies that never give the event loop back once they are "ready": one spins in a
# `while` with no await (asyncio's runner only cancels its main task on the first SIGINT, which
# waits for a loop callback that never comes), one forgot the `await` of `ctx.tick()` (each
# turn drops a coroutine whose "never awaited" warning runs inside its finaliser, where a
# KeyboardInterrupt is swallowed). One SIGINT must stop either, with every end hook run.

STUCK_BODIES = {
    "busy": """
async def stuck_body(ctx):
    motors["arm"] = 0.5
    await ctx.tick()
    print("ready", flush=True)
    spins = 0
    while motors["arm"] > 0:
        spins += 1
""",
    "forgotten-await": """
async def stuck_body(ctx):
    motors["arm"] = 0.5
    await ctx.tick()
    print("ready", flush=True)
    while motors["arm"] > 0:
        ctx.tick()  # the await forgotten
""",
}

STUCK = """
STUCK = Command(stuck_body, name="arm", requires="arm", on_end=stop("arm"))
"""

STUCK_PERIODIC = """
import anyio
from ivy_async import Scheduler


async def main():
    async with Scheduler(period=0.02) as sched:
        sched.schedule(DRIVE)
        sched.schedule(STUCK)
        await anyio.sleep_forever()

try:
    anyio.run(main, backend=sys.argv[1])
finally:
    print("motors", motors, flush=True)
"""

STUCK_SYNC = """
import time
from ivy_async.sync import SyncScheduler

try:
    with SyncScheduler() as sched:
        sched.schedule(DRIVE)
        sched.schedule(STUCK)
        while True:
            sched.tick()
            time.sleep(0.001)
finally:
    print("motors", motors, flush=True)
"""

LOOPS = {"asyncio": STUCK_PERIODIC, "trio": STUCK_PERIODIC, "sync": STUCK_SYNC}

# The bound asserted on a loaded machine (seven test processes on two cores); the figures seen
# are far below it (about 0.2 s on asyncio, where the watchdog delivers the interrupt).
STUCK_EXIT_BOUND = 3.0


def stop_stuck(tmp_path: Path, loop: str, body: str) -> tuple[float, str]:
    args = () if loop == "sync" else (loop,)
    program = STUCK_BODIES[body] + STUCK + LOOPS[loop]
    return interrupt(tmp_path, program, *args)


def check_stuck(elapsed: float, out: str) -> None:
    assert elapsed < STUCK_EXIT_BOUND, out
    ends = sorted(line.split()[1] for line in out.splitlines() if line.startswith("end "))
    assert ends == ["arm", "drive"], out  # every end hook, exactly once
    assert "end arm ERROR" in out, out  # the interrupt was raised inside the stuck body
    assert "motors {'arm': 0.0, 'drive': 0.0}" in out, out
    assert "KeyboardInterrupt" in out, out


@pytest.mark.parametrize("body", list(STUCK_BODIES))
@pytest.mark.parametrize("loop", list(LOOPS))
def test_one_ctrl_c_stops_a_body_that_never_yields(tmp_path: Path, loop: str, body: str) -> None:
    check_stuck(*stop_stuck(tmp_path, loop, body))


STUCK_TRIES = 10


@pytest.mark.long
@pytest.mark.parametrize("body", list(STUCK_BODIES))
@pytest.mark.parametrize("loop", list(LOOPS))
def test_one_ctrl_c_stops_a_stuck_body_every_time(tmp_path: Path, loop: str, body: str) -> None:
    times = []
    for _ in range(STUCK_TRIES):
        elapsed, out = stop_stuck(tmp_path, loop, body)
        check_stuck(elapsed, out)
        times.append(elapsed)
    print(f"{loop} {body}: exit after SIGINT, s: " + " ".join(f"{t:.3f}" for t in times))


# -- in this process: the pieces that deliver a stuck interrupt -----------------------------------


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """Python's own SIGINT handler, whatever the test runner left installed."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


SWALLOWED = """
import sys
from ivy_async._sigint import interrupt_at, watch_interrupts

swallowed = []
sys.unraisablehook = swallowed.append  # Python's own would print it


class Dropped:
    def __del__(self):
        raise KeyboardInterrupt  # Python ignores it: "Exception ignored in ..."


lines = []
undo = watch_interrupts()
try:
    Dropped()  # dropped at once; its finaliser's interrupt is swallowed
    lines.append(1)  # the interrupt is raised again before this line runs
except KeyboardInterrupt:
    print("raised again", lines, interrupt_at() is not None, len(swallowed))
undo()
print("after", interrupt_at(), sys.gettrace())
"""


def test_an_interrupt_a_finaliser_swallowed_is_raised_at_the_next_line() -> None:
    # In a child with no tracer running: under coverage's (written in C, which never calls a
    # frame's own trace function) the watchdog delivers it instead. pytest-cov starts coverage
    # in a child through these variables.
    env = {k: v for k, v in os.environ.items() if not k.startswith("COV_CORE_")}
    done = subprocess.run(
        [sys.executable, "-c", SWALLOWED], capture_output=True, text=True, timeout=60, env=env
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["raised again [] True 1", "after None None"]


def test_an_interrupt_swallowed_in_ivy_asyncs_own_code_is_left_to_the_watchdog(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from ivy_async import _sigint

    swallowed: list[object] = []
    monkeypatch.setattr(sys, "unraisablehook", swallowed.append)
    undo = _sigint.watch_interrupts()
    try:
        frame = sys._getframe()
        trace, frame_trace = sys.gettrace(), frame.f_trace  # coverage's, when it runs
        monkeypatch.setattr(_sigint, "in_command_code", lambda f: False)
        _sigint._raise_again_in(frame)  # as if the code that dropped it were the scheduler's
        assert (sys.gettrace(), frame.f_trace) == (trace, frame_trace)  # nothing set to raise
    finally:
        undo()


@pytest.mark.usefixtures("python_sigint")
def test_the_asyncio_runners_handler_is_wrapped_while_a_scheduler_is_open() -> None:
    import asyncio

    from ivy_async import Scheduler
    from ivy_async._sigint import interrupt_at

    seen: list[object] = []

    async def main() -> None:
        async with Scheduler(period=None) as sched:
            handler = signal.getsignal(signal.SIGINT)
            assert callable(handler)
            assert getattr(handler, "__module__", "") == "ivy_async._sigint"
            handler(signal.SIGINT, sys._getframe())  # the runner cancels its main task
            seen.append(interrupt_at())
            await sched.settle()
            await asyncio.sleep(1)  # cancelled here
            seen.append("not cancelled")

    if sys.version_info < (3, 11):
        pytest.skip("asyncio.Runner (and its SIGINT handler) is Python 3.11's")
    else:
        with asyncio.Runner() as runner, pytest.raises(KeyboardInterrupt):
            runner.run(main())
    assert len(seen) == 1
    assert seen[0] is not None
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


@pytest.mark.parametrize("anyio_backend", ["asyncio", "trio"])
def test_the_watchdog_raises_a_pending_interrupt_inside_a_stuck_body(anyio_backend: str) -> None:
    import anyio

    from ivy_async import Command, Context, EndCondition, Scheduler
    from ivy_async._sigint import note_interrupt

    ends: list[tuple[str, EndCondition]] = []

    def recorded(name: str) -> Callable[[EndCondition], None]:
        return lambda condition: ends.append((name, condition))

    async def stuck(ctx: Context) -> None:
        await ctx.tick()
        note_interrupt()  # a Ctrl+C the event loop would deliver only once this slice ends
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            pass

    async def steady(ctx: Context) -> None:
        while True:
            await ctx.tick()

    async def main() -> float:
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            async with Scheduler(period=None, stall_threshold=0.05) as sched:
                sched.schedule(Command(steady, name="steady", on_end=recorded("steady")))
                sched.schedule(Command(stuck, name="stuck", on_end=recorded("stuck")))
                await sched.settle()
                await sched.tick()
        return time.monotonic() - started

    elapsed = anyio.run(main, backend=anyio_backend)
    assert elapsed < 5  # raised in, not waited out (the stuck body would hold the loop 10 s)
    assert sorted(ends) == [("steady", EndCondition.INTERRUPTED), ("stuck", EndCondition.ERROR)]


@pytest.mark.parametrize("anyio_backend", ["asyncio", "trio"])
def test_a_hold_that_began_after_the_interrupt_is_interrupted_later(anyio_backend: str) -> None:
    import anyio

    from ivy_async import Command, Context, EndCondition, Scheduler
    from ivy_async._sigint import note_interrupt
    from ivy_async._watchdog import INTERRUPT_LATE

    ends: list[EndCondition] = []
    held: list[float] = []

    async def stuck_later(ctx: Context) -> None:
        note_interrupt()  # delivered by the loop as it goes on: this slice ends normally
        await ctx.tick()
        began = time.monotonic()
        try:
            while time.monotonic() < began + 10:
                pass
        finally:
            held.append(time.monotonic() - began)

    async def main() -> None:
        with pytest.raises(KeyboardInterrupt):
            async with Scheduler(period=None, stall_threshold=0.05) as sched:
                sched.schedule(Command(stuck_later, name="later", on_end=ends.append))
                await sched.settle()
                await sched.tick()

    anyio.run(main, backend=anyio_backend)
    assert ends == [EndCondition.ERROR]
    # Not at the grace of a hold the interrupt landed in: end hooks begun after it may run.
    assert 0.9 * INTERRUPT_LATE <= held[0] < 5  # (the bound is from the hold's start, just before)
