"""A closed scheduler is freed: nothing of ivy_async keeps it (or what it wired) alive.

A robot's tests make a scheduler per test; whatever one keeps alive (subsystems, their motors and
HAL handles) would collide with the next test's. Each test here wires a scheduler the way a robot
does, closes it, drops its own references and checks with a ``weakref`` that it is gone after
``gc.collect()``.
"""

from __future__ import annotations

import gc
import logging
import weakref
from typing import Any

import anyio
import anyio.lowlevel
import pytest

from ivy_async import Command, Context, Scheduler, Subsystem, command
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock


class Arm(Subsystem):
    pass


def _holds(requirement: object, name: str) -> Command:
    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(body, name=name, requires=requirement)


def _collected(ref: weakref.ref[Any]) -> bool:
    gc.collect()
    return ref() is None


def _wire(sched: Scheduler | SyncScheduler, arm: Arm) -> None:
    pressed = {"a": False}
    arm.register(sched)
    arm.set_default(_holds(arm, "hold arm"))
    sched.bind(lambda: pressed["a"]).rise(_holds(arm, "raise arm"))
    sched.set_default("intake", _holds("intake", "idle intake"))


def test_a_closed_sync_scheduler_with_bindings_and_defaults_is_freed(
    caplog: pytest.LogCaptureFixture,
) -> None:
    arm = Arm(name="arm")
    with caplog.at_level(logging.INFO, logger="ivy_async"):
        sched = SyncScheduler(clock=VirtualClock())
        _wire(sched, arm)
        sched.tick()
        run = sched.schedule(_holds("shooter", "spin up"))
        sched.tick()
        sched.cancel(run)  # an interrupted run: an INFO record that caplog keeps
        sched.close()
    assert any("spin up" in record.getMessage() for record in caplog.records)
    ref = weakref.ref(sched)
    inner = weakref.ref(sched.scheduler)
    del sched, run
    assert _collected(ref)
    assert _collected(inner)


def test_fifty_closed_schedulers_leave_nothing_behind() -> None:
    refs = []
    arms = []
    for _ in range(50):
        arm = Arm(name="arm")
        with SyncScheduler(clock=VirtualClock()) as sched:
            _wire(sched, arm)
            sched.tick()
        refs.append(weakref.ref(sched))
        arms.append(weakref.ref(arm))
        del sched, arm
    gc.collect()
    assert [ref for ref in refs if ref() is not None] == []
    assert [ref for ref in arms if ref() is not None] == []


@pytest.mark.anyio
async def test_a_closed_async_scheduler_with_bindings_and_defaults_is_freed(
    caplog: pytest.LogCaptureFixture,
) -> None:
    arm = Arm(name="arm")

    @command
    async def spin_up(ctx: Context) -> None:
        await ctx.tick()

    with caplog.at_level(logging.INFO, logger="ivy_async"):
        async with Scheduler(period=None, clock=VirtualClock()) as sched:
            _wire(sched, arm)
            await sched.tick()
            run = sched.schedule(spin_up)
            await sched.settle()
            sched.cancel(run)
            await sched.settle()
    ref = weakref.ref(sched)
    del sched, run
    # anyio delivers the task group's last cancellation in a loop callback that holds a copy of
    # the block's context (where the scheduler was current): let the loop run it.
    for _ in range(3):
        await anyio.lowlevel.checkpoint()
    assert _collected(ref)


def test_a_scheduler_stays_alive_while_it_is_used() -> None:
    # The other side of the coin: the wiring is the scheduler's own, not a weak afterthought.
    sched = SyncScheduler(clock=VirtualClock())
    try:
        seen: list[int] = []

        def pressed() -> bool:
            seen.append(1)
            return False

        sched.bind(pressed)
        gc.collect()
        sched.tick()
        sched.tick()
        assert seen == [1, 1]
    finally:
        sched.close()
