"""ivy_async.Subsystem: a name, periodic() once per tick before the bindings, a default slot."""

from __future__ import annotations

import logging

import pytest

from ivy_async import (
    Command,
    Context,
    IvyTypeError,
    IvyValueError,
    RequirementError,
    RunState,
    Scheduler,
    Subsystem,
    command,
)
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio


class Arm(Subsystem):
    """Reads a fake encoder in periodic(), as a real subsystem reads its sensors."""

    def __init__(self, name: str | None = None) -> None:
        super().__init__(name=name)
        self.encoder = 0.0
        self.angle = 0.0
        self.periodics = 0

    def periodic(self) -> None:
        self.periodics += 1
        self.angle = self.encoder


def holds(arm: Arm, name: str = "hold") -> Command:
    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(body, name=name, requires=arm)


async def test_periodic_runs_once_per_tick_before_the_bindings(sched: Scheduler) -> None:
    arm = Arm().register(sched)
    seen: list[float] = []
    sched.bind(lambda: seen.append(arm.angle))
    for value in (10.0, 20.0):
        arm.encoder = value
        await sched.tick()
    assert seen == [10.0, 20.0]  # the binding saw this tick's reading
    assert arm.periodics == 2


async def test_periodic_runs_in_registration_order(sched: Scheduler) -> None:
    order: list[str] = []

    class Logged(Subsystem):
        def periodic(self) -> None:
            order.append(self.name)

    Logged(name="first").register(sched)
    Logged(name="second").register(sched)
    await sched.tick()
    assert order == ["first", "second"]


async def test_the_name_defaults_to_the_class_and_labels_the_requirement(
    sched: Scheduler,
) -> None:
    assert Arm().name == "Arm"
    arm = Arm(name="left arm")
    assert repr(arm) == "<Arm 'left arm'>"
    sched.schedule(holds(arm))
    await sched.settle()
    assert [r.label for r in sched.snapshot().requirements] == ["left arm"]


async def test_a_default_set_before_registering_is_applied_on_register(sched: Scheduler) -> None:
    arm = Arm()
    hold = holds(arm)
    arm.set_default(hold)
    arm.register(sched)
    await sched.tick()
    assert sched.holder(arm) is not None
    assert sched.holder(arm).command is hold  # type: ignore[union-attr]
    assert arm.default_command is hold


async def test_a_default_set_after_registering_applies_at_the_next_idle_tick(
    sched: Scheduler,
) -> None:
    arm = Arm().register(sched)
    await sched.tick()
    assert sched.holder(arm) is None
    arm.set_default(holds(arm))
    await sched.tick()
    assert sched.holder(arm) is not None
    arm.set_default(None)
    sched.cancel(sched.holder(arm))  # type: ignore[arg-type]
    await sched.tick()
    assert sched.holder(arm) is None


async def test_a_default_that_does_not_require_the_subsystem_is_refused() -> None:
    arm = Arm(name="arm")
    with pytest.raises(RequirementError, match=r"^arm\.set_default\('other'\): 'other' does not"):
        arm.set_default(holds(Arm(), name="other"))


async def test_a_raising_periodic_is_reported_once_and_the_tick_carries_on(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    class Broken(Subsystem):
        def __init__(self) -> None:
            super().__init__(name="broken")
            self.fail = True

        def periodic(self) -> None:
            if self.fail:
                raise RuntimeError("CAN timeout")

    broken = Broken().register(sched)
    arm = Arm().register(sched)

    @command
    async def after(ctx: Context) -> None:
        await ctx.tick()

    run = sched.schedule(after)
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        for _ in range(3):
            await sched.tick()
        broken.fail = False
        await sched.tick()
        broken.fail = True
        await sched.tick()
    reports = [r for r in caplog.records if "broken.periodic() raised RuntimeError" in r.message]
    assert len(reports) == 2  # one per streak of failures
    assert arm.periodics == 5
    assert run.state is RunState.FINISHED


async def test_registering_twice_with_one_scheduler_is_refused(sched: Scheduler) -> None:
    arm = Arm(name="arm").register(sched)
    with pytest.raises(IvyValueError, match=r"^arm\.register: already registered with"):
        arm.register(sched)


async def test_registering_with_something_else_is_refused() -> None:
    with pytest.raises(IvyTypeError, match=r"^arm\.register: expected a Scheduler or a Sync"):
        Arm(name="arm").register("robot")  # type: ignore[arg-type]


async def test_a_bad_name_is_refused() -> None:
    with pytest.raises(IvyTypeError, match=r"^Subsystem: name must be a non-empty str, got ''$"):
        Subsystem(name="")


def test_a_subsystem_works_with_the_sync_bridge() -> None:
    with SyncScheduler(clock=VirtualClock()) as sync:
        arm = Arm().register(sync)
        arm.set_default(holds(arm))
        arm.encoder = 5.0
        sync.tick()
        assert arm.angle == 5.0
        assert sync.holder(arm) is not None


async def test_a_subsystem_made_while_a_scheduler_runs_registers_itself(
    sched: Scheduler,
) -> None:
    made: list[Arm] = []

    @command
    async def build(ctx: Context) -> None:
        made.append(Arm(name="made in a command"))

    sched.schedule(build)
    await sched.settle()
    await sched.tick()
    assert made[0].periodics == 1  # registered with the scheduler of the command
    made[0].set_default(holds(made[0]))
    await sched.tick()
    assert sched.holder(made[0]) is not None


async def test_registering_with_the_scheduler_it_chose_is_a_no_op(sched: Scheduler) -> None:
    @command
    async def build(ctx: Context) -> None:
        arm = Arm(name="arm").register(ctx.scheduler)  # code written for explicit registration
        with pytest.raises(IvyValueError, match=r"^arm\.register: already registered"):
            arm.register(ctx.scheduler)
        built.append(arm)

    built: list[Arm] = []
    sched.schedule(build)
    await sched.settle()
    await sched.tick()
    assert built[0].periodics == 1  # once per tick, not twice


def test_a_subsystem_made_in_a_thread_with_an_open_sync_scheduler_registers_itself() -> None:
    with SyncScheduler(clock=VirtualClock()) as sync:
        arm = Arm()
        sync.tick()
        assert arm.periodics == 1
    outside = Arm()  # no scheduler open here: register() it yourself
    with SyncScheduler(clock=VirtualClock()) as sync:
        sync.tick()
        assert outside.periodics == 0
        outside.register(sync)
        sync.tick()
        assert outside.periodics == 1
