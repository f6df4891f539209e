"""Errors that point the right way: at the function, the call that was forgotten, the option,
and the child whose hook raised."""

from __future__ import annotations

import logging

import pytest

from ivy_async import (
    Command,
    CommandTypeError,
    Context,
    EndCondition,
    IvyTypeError,
    IvyValueError,
    Scheduler,
    command,
    deadline,
    parallel,
    race,
    sequential,
    wait,
)
from ivy_async.events import HookFailed

pytestmark = pytest.mark.anyio


class Robot:
    def arm_to(self, height: float = 1.0) -> Command:
        return wait(height).named("arm_to")


robot = Robot()


def test_an_async_def_without_ctx_fails_at_decoration_naming_the_function() -> None:
    with pytest.raises(
        IvyTypeError,
        match=r"^Command\(intake\): async def intake\(\) must take the context as its one "
        r"argument: write `async def intake\(ctx: Context\)`",
    ):

        @command  # type: ignore[arg-type]
        async def intake() -> None:
            pass


def test_an_async_def_with_options_but_without_ctx_fails_at_decoration() -> None:
    with pytest.raises(TypeError, match=r"async def shoot\(power\, speed\) must take"):

        @command(requires="shooter")  # type: ignore[arg-type]
        async def shoot(power: float, speed: float) -> None:
            pass


def test_bodies_that_take_ctx_are_accepted_however_spelled() -> None:
    async def with_default(ctx: Context, target: float = 1.0) -> None:
        pass

    async def variadic(*args: object) -> None:
        pass

    assert Command(with_default).name == "with_default"
    assert Command(variadic).name == "variadic"


async def test_an_uncalled_factory_gets_a_did_you_mean_the_call(sched: Scheduler) -> None:
    with pytest.raises(CommandTypeError, match=r"; did you mean `robot\.arm_to\(\)`\? Otherwise "):
        sched.schedule(robot.arm_to)  # type: ignore[arg-type]


async def test_an_uncalled_command_class_gets_a_did_you_mean_the_call(sched: Scheduler) -> None:
    class Climb(Command):
        def execute(self) -> None:
            pass

    with pytest.raises(CommandTypeError, match=r"did you mean `Climb\(\)`\?") as info:
        sched.schedule(Climb)  # type: ignore[arg-type]
    assert info.value.call_hint == "Climb()"


def test_the_hint_falls_back_to_the_function_name_off_the_line() -> None:
    factory = robot.arm_to
    with pytest.raises(CommandTypeError, match=r"did you mean `arm_to\(\)`\?"):
        sequential(
            wait(1),
            factory,  # type: ignore[arg-type]
        )


def test_no_call_hint_for_values_that_are_not_plain_functions() -> None:
    async def body(ctx: Context) -> None:
        pass

    for value in (42, "arm", body, Robot):
        with pytest.raises(CommandTypeError) as info:
            sequential(wait(1), value)  # type: ignore[arg-type]
        assert info.value.call_hint == ""
        assert "did you mean" not in str(info.value)


def test_with_timeout_names_itself_in_a_bad_duration() -> None:
    drive = wait(5).named("drive")
    with pytest.raises(
        IvyValueError, match=r"^drive\.with_timeout\(\): seconds must be >= 0, got -1$"
    ):
        drive.with_timeout(-1)


async def _tick(ctx: Context) -> None:
    await ctx.tick()


def _broken(condition: EndCondition) -> None:
    raise RuntimeError("claw jammed")


@pytest.mark.parametrize("kind", ["body", "step"])
@pytest.mark.parametrize(
    "compose",
    [
        lambda claw: sequential(claw, wait(10)),
        lambda claw: parallel(claw, wait(10)),
        lambda claw: race(claw, wait(10)),
        lambda claw: deadline(wait(10), claw),
    ],
    ids=["sequential", "parallel", "race", "deadline"],
)
async def test_an_end_hook_raising_in_a_composition_is_reported_as_the_childs(
    sched: Scheduler, kind: str, compose: object, caplog: pytest.LogCaptureFixture
) -> None:
    claw = (
        Command(_tick, name="claw")
        if kind == "body"
        else Command.build().named("claw").set_done(lambda: True)
    ).set_end(_broken)
    failures: list[HookFailed] = []
    sched.events.subscribe(lambda e: failures.append(e) if isinstance(e, HookFailed) else None)
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        sched.schedule(compose(claw))  # type: ignore[operator]
        for _ in range(3):
            await sched.tick()
    [failure] = failures
    assert failure.what == "raised in end(NATURALLY) of 'claw'"
    assert "raised in end(NATURALLY) of 'claw': RuntimeError: claw jammed" in caplog.text
