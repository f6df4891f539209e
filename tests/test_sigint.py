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


def interrupt(tmp_path: Path, program: str, *args: str) -> tuple[float, str]:
    """Run ``program``, send SIGINT once it is ready; return (seconds to exit, output)."""
    script = tmp_path / "robot.py"
    script.write_text(textwrap.dedent(COMMANDS) + textwrap.dedent(program))
    proc = subprocess.Popen(
        [sys.executable, "-u", str(script), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    try:
        first = proc.stdout.readline()
        assert first.strip() == "ready", first + proc.stdout.read()
        time.sleep(0.2)  # let it run some ticks: this is the robot doing its work, not a sync
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=5)
        return time.monotonic() - sent, out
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
