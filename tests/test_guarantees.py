"""Guarantees a refactor of the core can break silently: one test (or a few) per guarantee.

Each guarantee below can be broken by a realistic one-line change that leaves every other test
green. The
tests go through the public API (``schedule``, ``cancel``, ``tick``, ``settle``, hooks and
``statistics()``), so they hold whatever shape the core takes; each runs on asyncio and trio,
and each is bounded so that a hang fails fast with a message instead of stalling the suite: by
``anyio.fail_after``, or, for item 11, by running in a process of its own (that bug breaks trio's
own run loop, where no cancel scope reaches).

1. A stale start does not start: a run ended, or suspended and granted again, after its start
   job was queued is not begun (nor resumed) by that job.
2. Suspension hooks of a composition run innermost frame first; resume hooks run the run's own
   first, then the frames outermost first.
3. A step-program child that finished naturally is not stopped again (``stop`` is for a child
   that is cut short).
4. Once a run's line of async hooks has finished, its next hooks are called at once, in the
   order they were decided, not behind the finished line.
5. A step program's timer that has fired is cleared: the program is not woken again for it.
6. A step program being resumed is not stepped before its resumption completes.
7. A body that awaits ``settle()`` owes its own slice again when it wakes: the tick returns
   only once that body has parked again.
8. A paused run's results are held while it is paused, including the window in which its state
   already says RUNNING but its resumption has not completed.
9. A suspended run's ``wait_until`` predicate is not polled, and does not wake it.
10. asyncio: after a parked run is cancelled, a strand that parks next waits on a fresh wake-up
    (no spurious wake-up of the newcomer).
11. trio: a parked strand whose own cancel scope is cancelled leaves the tick gate; the next
    tick neither wakes it twice nor waits for it.
12. A run granted again waits for its own pending suspension hook before it goes on.
13. A debounce counts scheduler time: a 0.1 s debounce ticked every 0.02 s fires at the tick
    0.1 s after the change (0.2 s to 0.3 s), although ``0.3 - 0.2`` in floats is a hair short.

How each was checked to fail when it breaks
------------------------------------------
Proved by mutation: the bug was put into the core by hand (a guard dropped, an order reversed,
a reset or an epsilon removed), this module run, the item's test failed, and the core was
restored. Items 1 (both halves of the guard, one test each), 2 (either order reversed), 3, 4,
8, 9 and 13 fail on both backends; 7 and 11 on trio, 10 on asyncio (the backends where the bug
shows: asyncio wakes a settling body before the host, which hides 7; the other two are each
one backend's own wake-up).

Item 3 is seen only through a step program of one's own: the library's step programs (built
commands, utilities, compositions) do nothing in ``stop`` once they have finished, so a second
``stop`` is invisible with them. ``Command._from_program`` (the package's constructor for
programs, outside the core) makes one: the narrowest observation there is.

Items 5, 6 and 12 are not observable from outside today (a mutant of each left these tests
green); the tests pin the behaviour around them, and here is why the bug itself cannot show:

- 5: a fired timer's deadline is read only when the program is resumed, where a deadline in the
  past and no deadline both mean "step at the next tick", and every step overwrites it. The test
  pins one step per deadline and no timer left behind (``statistics().sleeping``).
- 6: a resumption's hooks are owed work, and a tick steps programs only once the owed work is
  done; a suspended program is off the step list. So a program whose resumption has not
  completed is never offered a step. The test pins "no step until the async resume hook
  returned".
- 12: a run that is suspended releases its requirements as their draining holder, and a grant
  waits for every draining holder of what it claims, so a run granted again waits for its own
  suspension hook through its requirements even without the explicit wait for itself. The test
  pins the order for the hardest case: suspended and granted again inside its own slice.

Item 10 runs on both backends (the handover holds on both), and its check of the wake-up is
asyncio's own: ``Task._fut_waiter`` of the newcomer's task (taken with
``asyncio.current_task()`` in its body), the future it waits on, is the one place a spurious
wake-up shows before it happens.
"""

from __future__ import annotations

import asyncio
import subprocess
import sys
from collections.abc import Awaitable
from contextlib import AbstractContextManager
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    RunState,
    Scheduler,
)
from ivy_async.testing import VirtualClock

from .helpers import Log, built, ticking

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND
LIMIT = 10.0  # seconds: far above what any of these takes; a hang fails with this message


def bounded() -> AbstractContextManager[anyio.CancelScope]:
    """Fail fast, with a clear message, if the guarantee under test hangs the scheduler."""
    return anyio.fail_after(LIMIT)


async def spin(n: int = 10) -> None:
    """Let every ready task run a few rounds (foreign completions, hook tasks)."""
    for _ in range(n):
        await anyio.lowlevel.checkpoint()


# -- 1. a stale start does not start ---------------------------------------------------------------


async def test_a_run_cancelled_before_its_start_job_ran_never_starts(sched: Scheduler) -> None:
    log = Log()
    with bounded():
        run = sched.schedule(built(log, "drive", requires=("arm",)))
        sched.cancel(run)  # decided before the start job that the grant queued has run
        await sched.settle()
        await sched.tick()
    assert log.entries == []  # no start, and no end hook for a run that never began
    assert run.state is RunState.INTERRUPTED
    assert sched.statistics().running == 0


async def test_a_start_job_queued_before_a_suspension_and_regrant_does_not_resume(
    sched: Scheduler,
) -> None:
    """The resumption queued when the displacer stopped is stale once the run was suspended and
    granted again inside a later job: only the newer resumption runs, once."""
    log = Log()
    drive = ticking(log, "drive", requires=("arm",), interrupted=SUSPEND)
    blocker = built(log, "blocker", requires=("arm",), priority=1)
    flash = built(log, "flash", requires=("arm",), priority=2)

    def end_of_lights(condition: EndCondition) -> None:
        log.add("lights", f"end {condition.name}")
        sched.cancel(sched.schedule(flash))  # suspends drive again, then grants it again

    lights = Command.build().named("lights").requiring("leds").set_end(end_of_lights)
    with bounded():
        low = sched.schedule(drive)
        await sched.settle()
        sched.schedule(blocker)
        await sched.settle()
        sched.schedule(lights)
        await sched.settle()
        assert log.of("drive") == ["start", "end SUSPENDED"]
        sched.cancel(blocker)  # drive is granted again: its resumption waits for blocker's end
        sched.cancel(lights)  # whose end hook runs after that resumption was queued
        await sched.settle()
        await sched.tick()
    assert low.state is RunState.RUNNING
    assert log.of("drive") == ["start", "end SUSPENDED", "resume", "tick 1"]
    assert log.of("flash") == []


# -- 2. suspension hooks innermost first, resume hooks outermost first -----------------------------


def _frame(log: Log, name: str, inner: Command | None, **options: Any) -> Command:
    async def body(ctx: Context) -> None:
        if inner is None:
            while True:
                await ctx.tick()
        await ctx.run(inner)

    return Command(
        body,
        name=name,
        on_end=lambda condition: log.add("hooks", f"{name} end {condition.name}"),
        on_resume=lambda: log.add("hooks", f"{name} resume"),
        **options,
    )


async def test_suspension_hooks_run_innermost_frame_first(sched: Scheduler) -> None:
    log = Log()
    grandchild = _frame(log, "grandchild", None)
    child = _frame(log, "child", grandchild)
    parent = _frame(log, "parent", child, requires=("arm",), interrupted=SUSPEND)
    with bounded():
        sched.schedule(parent)
        await sched.settle()
        await sched.tick()
        high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
        await sched.settle()
        assert log.of("hooks") == [
            "grandchild end SUSPENDED",
            "child end SUSPENDED",
            "parent end SUSPENDED",
        ]
        sched.cancel(high)
        await sched.settle()
    assert log.of("hooks")[3:] == ["parent resume", "child resume", "grandchild resume"]


# -- 3. a step-program child that finished is not stopped again ------------------------------------


class _Countdown:
    """A step program of one's own that records every call the scheduler makes."""

    def __init__(self, log: Log, steps: int) -> None:
        self.log = log
        self.left = steps

    def start(self) -> bool:
        self.log.add("child", "start")
        return False

    def step(self) -> bool:
        self.left -= 1
        self.log.add("child", "step")
        return self.left <= 0

    def suspend(self) -> None:
        self.log.add("child", "suspend")

    def resume(self) -> None:
        self.log.add("child", "resume")

    def stop(self, condition: EndCondition) -> None:
        self.log.add("child", f"stop {condition.name}")


async def test_a_step_program_child_that_finished_is_not_stopped_again(sched: Scheduler) -> None:
    log = Log()
    countdown = Command._from_program(lambda run: _Countdown(log, 2), name="countdown")

    async def body(ctx: Context) -> None:
        await ctx.run(countdown)
        log.add("parent", "child done")
        while True:
            await ctx.tick()

    with bounded():
        run = sched.schedule(Command(body, name="parent"))
        await sched.settle()
        for _ in range(3):
            await sched.tick()
        assert log.of("parent") == ["child done"]
        sched.cancel(run)
        await sched.settle()
    assert log.of("child") == ["start", "step", "step"]  # finished by itself: no stop at all


async def test_a_step_program_child_cut_short_is_stopped_once(sched: Scheduler) -> None:
    """The counterpart: ``stop`` is what a child that did not finish gets, exactly once."""
    log = Log()
    countdown = Command._from_program(lambda run: _Countdown(log, 100), name="countdown")

    async def body(ctx: Context) -> None:
        await ctx.run(countdown)

    with bounded():
        run = sched.schedule(Command(body, name="parent"))
        await sched.settle()
        await sched.tick()
        sched.cancel(run)
        await sched.settle()
    assert log.of("child") == ["start", "step", "stop INTERRUPTED"]


# -- 4. a finished line of async hooks is not waited on -------------------------------------------


def _first_end_async(log: Log, name: str) -> Command:
    """A suspendable command whose first end hook is async and later ones are plain."""
    calls = [0]

    async def settle_motor() -> None:
        await anyio.lowlevel.checkpoint()

    def on_end(condition: EndCondition) -> Awaitable[None] | None:
        log.add("hooks", f"{name} end {condition.name}")
        calls[0] += 1
        return settle_motor() if calls[0] == 1 else None

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(
        body,
        name=name,
        requires=(name,),
        interrupted=SUSPEND,
        on_end=on_end,
        on_resume=lambda: log.add("hooks", f"{name} resume"),
    )


async def test_hooks_after_a_finished_async_hook_are_called_in_decision_order(
    sched: Scheduler,
) -> None:
    log = Log()
    arm = _first_end_async(log, "arm")  # its line of hooks had an async hook, long finished
    wrist = ticking(log, "wrist", requires=("wrist",), interrupted=SUSPEND)  # never had one
    with bounded():
        sched.schedule(arm)
        sched.schedule(wrist)
        await sched.settle()
        for _ in range(2):
            # Built displacers: their ends are jobs, in the order decided (a task's end is not).
            over_arm = sched.schedule(built(log, "x", requires=("arm",), priority=1))
            over_wrist = sched.schedule(built(log, "y", requires=("wrist",), priority=1))
            await sched.settle()
            sched.cancel(over_arm)
            sched.cancel(over_wrist)
            await sched.settle()
            await sched.tick()
    hooks = [entry for entry in log.entries if "end" in entry[1] or "resume" in entry[1]]
    arm_and_wrist = [e for e in hooks if e[0] in ("hooks", "wrist")]
    expected_cycle = [
        ("hooks", "arm end SUSPENDED"),
        ("wrist", "end SUSPENDED"),
        ("hooks", "arm resume"),
        ("wrist", "resume"),
    ]
    assert arm_and_wrist == expected_cycle * 2


# -- 5. a fired timer is cleared -------------------------------------------------------------------


async def test_a_step_program_is_woken_once_per_deadline(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log = Log()
    deadlines = iter([1.0, 3.0])

    class Waiter:
        def start(self) -> float:
            log.add("p", "start")
            return next(deadlines)

        def step(self) -> float | bool:
            log.add("p", f"step at {sched.time:g}")
            return next(deadlines, True)

        def suspend(self) -> None:
            pass

        def resume(self) -> None:
            pass

        def stop(self, condition: EndCondition) -> None:
            pass

    cmd = Command._from_program(lambda run: Waiter(), name="waiter")
    with bounded():
        run = sched.schedule(cmd)
        await sched.settle()
        for _ in range(4):
            clock.advance(0.5)
            await sched.tick()
        assert log.of("p") == ["start", "step at 1"]
        assert sched.statistics().sleeping == 1  # only the new deadline's timer is left
        for _ in range(4):
            clock.advance(0.5)
            await sched.tick()
    assert log.of("p") == ["start", "step at 1", "step at 3"]
    assert run.state is RunState.FINISHED
    assert sched.statistics().sleeping == 0


# -- 6. a program being resumed is not stepped before its resumption completes ---------------------


async def test_a_built_command_is_not_executed_before_its_async_resume_hook_returns(
    sched: Scheduler,
) -> None:
    log = Log()
    released = anyio.Event()

    async def reach_position() -> None:
        await released.wait()
        log.add("arm", "resume done")

    def on_resume() -> Awaitable[None]:
        log.add("arm", "resume")
        return reach_position()

    arm = (
        Command.build()
        .named("arm")
        .requiring("arm")
        .set_execute(lambda: log.add("arm", "execute"))
        .set_resume(on_resume)
        .set_interrupted_behavior(SUSPEND)
    )
    with bounded():
        sched.schedule(arm)
        await sched.settle()
        await sched.tick()
        high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
        await sched.settle()
        sched.cancel(high)
        async with anyio.create_task_group() as tg:
            tg.start_soon(sched.tick)  # waits for the resume hook: owed work
            await spin()
            assert log.of("arm") == ["execute", "resume"]
            released.set()
        await sched.tick()
    assert log.of("arm") == ["execute", "resume", "resume done", "execute", "execute"]


# -- 7. settle() in a body owes its slice again ----------------------------------------------------


async def test_tick_waits_for_the_rest_of_a_slice_that_awaited_settle(sched: Scheduler) -> None:
    """Repeated: when a broken ledger lets the tick return early, whether the body or the host
    wakes first is up to the event loop (trio shuffles them), so one round could pass by luck."""
    log = Log()
    rounds = 12

    async def body(ctx: Context) -> None:
        for n in range(rounds):
            await ctx.tick()
            # The helper's start segment is owed while this slice settles.
            ctx.scheduler.schedule(ticking(log, f"helper {n}", ticks=0))
            await ctx.scheduler.settle()
            log.add("main", f"after settle {n}")
        await ctx.tick()
        log.add("main", "done")

    with bounded():
        run = sched.schedule(Command(body, name="main"))
        await sched.settle()
        for n in range(rounds):
            await sched.tick()
            assert log.of(f"helper {n}") == ["start", "end NATURALLY"]
            # The rest of the slice ran within the tick, and nothing is owed after it.
            assert log.of("main")[-1] == f"after settle {n}"
            assert sched.statistics().owed == 0
        await sched.tick()
    assert log.of("main")[-1] == "done"
    assert run.state is RunState.FINISHED


# -- 8. a paused run's results are held until its resumption completes -----------------------------


async def test_a_foreign_result_waits_for_on_resume_while_the_displacer_ends(
    sched: Scheduler,
) -> None:
    log = Log()
    vision = anyio.Event()
    motor_stopped = anyio.Event()

    async def aim(ctx: Context) -> None:
        await vision.wait()  # a foreign await, completed while the run is paused
        log.add("aim", "target")
        await ctx.tick()
        log.add("aim", "tick")

    async def stop_motor(condition: EndCondition) -> None:
        await motor_stopped.wait()
        log.add("stow", f"end {condition.name}")

    async def hold_arm(ctx: Context) -> None:
        while True:
            await ctx.tick()

    stow = Command(
        hold_arm,
        name="stow",
        requires=("arm",),
        priority=1,
        on_end=stop_motor,
    )
    aiming = Command(
        aim,
        name="aim",
        requires=("arm",),
        interrupted=SUSPEND,
        on_resume=lambda: log.add("aim", "resume"),
    )
    with bounded():
        low = sched.schedule(aiming)
        await sched.settle()
        high = sched.schedule(stow)
        await sched.settle()
        sched.cancel(high)  # aim is granted again, but stow's end hook still runs
        assert low.state is RunState.RUNNING
        vision.set()
        await spin(20)
        assert log.of("aim") == []  # held: its resumption has not even begun
        motor_stopped.set()
        await sched.settle()
        assert log.of("aim") == ["resume"]
        await sched.tick()
        await sched.tick()
    assert log.of("aim") == ["resume", "target", "tick"]
    assert log.entries.index(("stow", "end INTERRUPTED")) < log.entries.index(("aim", "resume"))


# -- 9. a suspended run's predicate is not polled --------------------------------------------------


async def test_a_suspended_wait_until_is_not_polled_and_not_woken(sched: Scheduler) -> None:
    log = Log()
    polls: list[bool] = []
    seen = [False]

    def target_seen() -> bool:
        polls.append(seen[0])
        return seen[0]

    async def body(ctx: Context) -> None:
        await ctx.wait_until(target_seen)
        log.add("track", "passed")

    with bounded():
        low = sched.schedule(Command(body, name="track", requires=("arm",), interrupted=SUSPEND))
        await sched.settle()
        await sched.tick()
        high = sched.schedule(ticking(log, "high", requires=("arm",), priority=1))
        await sched.settle()
        before = len(polls)
        seen[0] = True  # true only while the run is suspended
        for _ in range(3):
            await sched.tick()
        assert len(polls) == before  # not polled while suspended
        seen[0] = False
        sched.cancel(high)
        await sched.settle()
        await sched.tick()
        await sched.tick()
    assert low.state is RunState.RUNNING
    assert log.of("track") == []  # never saw it true: it waits on
    assert polls[before:]  # polled again once resumed
    assert not any(polls[before:])


# -- 10. asyncio: no cancelled wake-up left for the next parked strand ----------------------------


async def test_a_newcomer_parks_on_a_fresh_wakeup_after_a_handover(
    sched: Scheduler, anyio_backend: str
) -> None:
    log = Log()
    tasks: list[Any] = []

    async def grab(ctx: Context) -> None:
        if anyio_backend == "asyncio":
            tasks.append(asyncio.current_task())
        log.add("high", "start")
        for n in range(1, 3):
            await ctx.tick()
            log.add("high", f"tick {n}")

    with bounded():
        sched.schedule(ticking(log, "low", requires=("arm",)))
        sched.schedule(ticking(log, "bystander", requires=("leg",)))
        await sched.settle()
        await sched.tick()
        # The victim is parked at the tick with the bystander: its end cancels what it waits on.
        sched.schedule(Command(grab, name="high", requires=("arm",), priority=1))
        await sched.settle()
        assert log.of("high") == ["start"]
        if anyio_backend == "asyncio":
            waiter = tasks[0]._fut_waiter  # what the newcomer's task waits on now
            assert waiter is not None
            assert not waiter.done(), "the newcomer parked on a wake-up that has already fired"
        await sched.tick()
        await sched.tick()
    assert log.of("high") == ["start", "tick 1", "tick 2"]
    assert log.of("bystander") == ["start", "tick 1", "tick 2", "tick 3"]
    assert log.of("low") == ["start", "tick 1", "end INTERRUPTED"]


# -- 11. trio: a strand cancelled at the gate leaves it -------------------------------------------


# In a process of its own: when the gate releases a strand trio has already woken for its
# cancellation, trio's own run loop fails an internal assertion and may then hang where no
# cancel scope reaches (past ``fail_after``, past the test runner's timeout).
OWN_TICK_CANCELLED = """
import faulthandler
import sys

import anyio

from ivy_async import Command, Context, RunState, Scheduler
from ivy_async.testing import VirtualClock


async def main() -> None:
    log: list[str] = []
    scopes: list[anyio.CancelScope] = []

    async def body(ctx: Context) -> None:
        with anyio.CancelScope() as scope:
            scopes.append(scope)
            await ctx.tick()
            log.append("not reached")
        log.append(f"cancelled: {scope.cancelled_caught}")
        await ctx.tick()
        log.append("tick")

    with anyio.fail_after(10):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            run = sched.schedule(Command(body, name="body"))
            await sched.settle()
            scopes[0].cancel()  # by the host, the body parked at the gate
            await sched.tick()  # at once: the cancelled strand must not be released
            await sched.settle()
            owed_after_first = sched.statistics().owed
            await sched.tick()
            print(log, owed_after_first, sched.statistics().owed, run.state.name)


faulthandler.dump_traceback_later(5, exit=True)  # a hang: the stacks, and out
anyio.run(main, backend=sys.argv[1])
"""


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
def test_a_body_cancelling_its_own_tick_goes_on_and_owes_nothing(backend: str) -> None:
    try:
        done = subprocess.run(
            [sys.executable, "-c", OWN_TICK_CANCELLED, backend],
            capture_output=True,
            text=True,
            timeout=60,
        )
    except subprocess.TimeoutExpired as exc:
        pytest.fail(f"a tick after a body cancelled its own tick hung: {exc.output!r}")
    assert done.returncode == 0, f"exited {done.returncode}: {done.stderr}"
    assert done.stdout.strip() == "['cancelled: True', 'tick'] 0 0 FINISHED"


# -- 12. a run granted again waits for its own pending suspension hook -----------------------------


async def test_a_run_suspended_and_regranted_in_its_own_slice_gets_both_hooks(
    sched: Scheduler,
) -> None:
    log = Log()
    pounce = built(log, "pounce", requires=("arm",), priority=1)

    async def body(ctx: Context) -> None:
        log.add("arm", "start")
        await ctx.tick()
        ctx.scheduler.cancel(ctx.scheduler.schedule(pounce))  # suspended, then granted again
        log.add("arm", "same slice")
        await ctx.tick()
        log.add("arm", "tick")

    arm = Command(
        body,
        name="arm",
        requires=("arm",),
        interrupted=SUSPEND,
        on_end=lambda condition: log.add("arm", f"end {condition.name}"),
        on_resume=lambda: log.add("arm", "resume"),
    )
    with bounded():
        run = sched.schedule(arm)
        await sched.settle()
        await sched.tick()
        await sched.settle()
        assert log.of("arm") == ["start", "same slice", "end SUSPENDED", "resume"]
        await sched.tick()
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("arm") == [
        "start",
        "same slice",
        "end SUSPENDED",
        "resume",
        "tick",
        "end NATURALLY",
    ]
    assert log.of("pounce") == []


# -- 13. debounce on scheduler time ---------------------------------------------------------------


async def test_debounce_fires_at_the_tick_its_time_has_passed_on_float_time(
    sched: Scheduler, clock: VirtualClock
) -> None:
    pressed = [False]
    debounced = sched.bind(lambda: pressed[0]).debounce(0.1)
    rose_at: list[float] = []
    with bounded():
        for k in range(1, 21):
            clock.advance(0.02)  # 50 Hz, by hand
            if k == 10:
                pressed[0] = True  # changes at the tick at 0.2 s; 0.3 - 0.2 < 0.1 in floats
            await sched.tick()
            if debounced() and not rose_at:
                rose_at.append(sched.time)
    assert rose_at == [pytest.approx(0.3)]
