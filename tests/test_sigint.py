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
