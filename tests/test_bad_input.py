# mypy: disable-error-code="arg-type, dict-item, list-item"
"""Bad input fails at once, with the right error type and a message naming the value.

One table of synchronous misuses (constructors, builders, compositions, utilities, the scheduler's
own options), then the misuses that need a running (or stopped) scheduler or a body. Every case
pins the exception class and a ``match=`` on the offending value itself. (The mypy line above:
every call here is wrong on purpose.)
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    CommandTypeError,
    CompositionError,
    ConflictBehavior,
    Context,
    InterruptedBehavior,
    IvyError,
    IvyTypeError,
    IvyValueError,
    RequirementError,
    RunState,
    Scheduler,
    SchedulerNotRunningError,
    deadline,
    instant,
    lazy,
    loop,
    match,
    parallel,
    race,
    repeat,
    sequential,
    wait,
    wait_ms,
    wait_until,
)
from ivy_async.testing import VirtualClock

pytestmark = pytest.mark.anyio


async def body(ctx: Context) -> None:
    return None


def plain_body(ctx: Context) -> None:
    return None


ARM = Command(body, name="arm up", requires="arm")
ARM_TOO = Command(body, name="arm down", requires="arm")
BUILT = Command.build().named("spin")


def named(value: object) -> str:
    """A regex matching the value's repr inside the message."""
    return re.escape(repr(value))


CASES: list[Any] = [
    # -- what is a command ----------------------------------------------------------------------
    pytest.param(lambda: sequential(ARM, 42), CommandTypeError, named(42), id="sequential-int"),
    pytest.param(lambda: parallel(ARM, "claw"), CommandTypeError, named("claw"), id="parallel-str"),
    pytest.param(lambda: race(None, ARM), CommandTypeError, named(None), id="race-none"),
    pytest.param(lambda: loop(body), CommandTypeError, "function body", id="loop-raw-function"),
    pytest.param(
        lambda: match(lambda: 1, {1: 3.5}), CommandTypeError, named(3.5), id="match-case-float"
    ),
    pytest.param(
        lambda: Command(plain_body),
        IvyTypeError,
        "plain_body.*not an async function",
        id="body-not-async",
    ),
    pytest.param(lambda: Command(42), IvyTypeError, named(42), id="body-int"),
    pytest.param(lambda: Command(), IvyTypeError, "needs a body", id="body-missing"),
    # -- requirements ---------------------------------------------------------------------------
    pytest.param(
        lambda: Command(body, requires=[["arm"]]),
        RequirementError,
        named(["arm"]),
        id="requirement-list",
    ),
    pytest.param(
        lambda: Command(body, requires=({"arm": 1},)),
        RequirementError,
        named({"arm": 1}),
        id="requirement-dict",
    ),
    pytest.param(
        lambda: ARM.requiring({"claw"}), RequirementError, named({"claw"}), id="requiring-set"
    ),
    pytest.param(
        lambda: parallel(ARM, ARM_TOO),
        CompositionError,
        r"arm up.*arm down.*'arm'",
        id="parallel-shared-requirement",
    ),
    pytest.param(lambda: deadline(ARM, ARM_TOO), CompositionError, r"'arm'", id="deadline-shared"),
    # -- priorities and behaviours --------------------------------------------------------------
    pytest.param(
        lambda: Command(body, priority=True), IvyTypeError, named(True), id="priority-bool"
    ),
    pytest.param(
        lambda: Command(body, priority=1.5), IvyTypeError, named(1.5), id="priority-float"
    ),
    pytest.param(lambda: ARM.set_priority("high"), IvyTypeError, named("high"), id="priority-str"),
    pytest.param(
        lambda: Command(body, interrupted=BlockedBehavior.QUEUE),
        IvyTypeError,
        "InterruptedBehavior.*BlockedBehavior.QUEUE",
        id="interrupted-wrong-enum",
    ),
    pytest.param(
        lambda: Command(body, blocked="queue"), IvyTypeError, named("queue"), id="blocked-str"
    ),
    pytest.param(
        lambda: ARM.set_conflict_behavior(InterruptedBehavior.END),
        IvyTypeError,
        "ConflictBehavior.*InterruptedBehavior.END",
        id="conflict-wrong-enum",
    ),
    pytest.param(
        lambda: ARM.set_interrupted_behavior(ConflictBehavior.CANCEL),
        IvyTypeError,
        "ConflictBehavior.CANCEL",
        id="set-interrupted-wrong-enum",
    ),
    # -- names, hooks, lifecycle functions ------------------------------------------------------
    pytest.param(lambda: ARM.named(""), IvyTypeError, named(""), id="name-empty"),
    pytest.param(lambda: ARM.named(7), IvyTypeError, named(7), id="name-int"),
    pytest.param(lambda: ARM.set_end(42), IvyTypeError, named(42), id="end-hook-int"),
    pytest.param(
        lambda: Command(body, on_resume="resume"),
        IvyTypeError,
        named("resume"),
        id="resume-hook-str",
    ),
    pytest.param(
        lambda: BUILT.set_execute(body),
        IvyTypeError,
        "execute.*function body.*async",
        id="execute-async",
    ),
    pytest.param(
        lambda: ARM.set_start(lambda: None),
        IvyTypeError,
        "built commands.*'arm up'",
        id="set-start-on-coroutine-command",
    ),
    pytest.param(lambda: instant(body), IvyTypeError, "function body.*async", id="instant-async"),
    pytest.param(lambda: wait_until(42), IvyTypeError, named(42), id="wait-until-int"),
    pytest.param(lambda: lazy("factory"), IvyTypeError, named("factory"), id="lazy-str"),
    pytest.param(lambda: ARM.until(None), IvyTypeError, named(None), id="until-none"),
    # -- times and counts -----------------------------------------------------------------------
    pytest.param(lambda: wait(-1), IvyValueError, named(-1), id="wait-negative"),
    pytest.param(lambda: wait(math.nan), IvyValueError, "nan", id="wait-nan"),
    pytest.param(lambda: wait("2"), IvyTypeError, named("2"), id="wait-str"),
    pytest.param(lambda: wait_ms(-20), IvyValueError, named(-20), id="wait-ms-negative"),
    pytest.param(lambda: ARM.with_timeout(-0.5), IvyValueError, named(-0.5), id="timeout-negative"),
    pytest.param(lambda: repeat(ARM, -1), IvyValueError, named(-1), id="repeat-negative"),
    pytest.param(lambda: repeat(ARM, 2.0), IvyTypeError, named(2.0), id="repeat-float"),
    pytest.param(lambda: repeat(ARM, True), IvyTypeError, named(True), id="repeat-bool"),
    # -- the scheduler's options ----------------------------------------------------------------
    pytest.param(lambda: Scheduler(period=0), IvyValueError, named(0), id="period-zero"),
    pytest.param(
        lambda: Scheduler(period=-0.02), IvyValueError, named(-0.02), id="period-negative"
    ),
    pytest.param(lambda: Scheduler(period=math.inf), IvyValueError, "inf", id="period-inf"),
    pytest.param(lambda: Scheduler(period=math.nan), IvyValueError, "nan", id="period-nan"),
    pytest.param(lambda: Scheduler(period="fast"), IvyTypeError, named("fast"), id="period-str"),
    pytest.param(lambda: Scheduler(period=True), IvyTypeError, named(True), id="period-bool"),
    pytest.param(
        lambda: Scheduler(hook_timeout=-1), IvyValueError, named(-1), id="hook-timeout-negative"
    ),
    pytest.param(
        lambda: Scheduler(clock=object()), IvyTypeError, "clock.*object object", id="clock-object"
    ),
]


@pytest.mark.parametrize(("action", "error", "message"), CASES)
def test_bad_input_fails_at_once_naming_the_value(
    action: Callable[[], object], error: type[Exception], message: str
) -> None:
    with pytest.raises(error, match=message):
        action()


def test_every_bad_input_error_is_an_ivy_error_and_the_stdlib_error_it_means() -> None:
    for case in CASES:
        action, error, _ = case.values
        with pytest.raises(IvyError) as info:
            action()
        assert isinstance(info.value, (TypeError, ValueError)), case.id
        assert isinstance(info.value, error), case.id


# -- misuses that need a scheduler or a body ------------------------------------------------------


async def test_schedule_on_a_scheduler_that_has_not_started() -> None:
    sched = Scheduler(period=None, clock=VirtualClock())
    with pytest.raises(SchedulerNotRunningError, match=r"Scheduler\.schedule.*has not started"):
        sched.schedule(ARM)


async def test_schedule_on_a_closed_scheduler() -> None:
    async with Scheduler(period=None, clock=VirtualClock()) as sched:
        pass
    with pytest.raises(SchedulerNotRunningError, match=r"Scheduler\.schedule.*has stopped"):
        sched.schedule(ARM)
    with pytest.raises(SchedulerNotRunningError, match=r"Scheduler\.tick.*has stopped"):
        await sched.tick()


async def test_schedule_a_non_command(sched: Scheduler) -> None:
    with pytest.raises(CommandTypeError, match=r"Scheduler\.schedule.*got 'arm' \(str\)"):
        sched.schedule("arm")


async def test_cancel_a_non_command(sched: Scheduler) -> None:
    with pytest.raises(IvyTypeError, match=r"Scheduler\.cancel.*got 42 \(int\)"):
        sched.cancel(42)


async def test_default_that_does_not_require_its_requirement(sched: Scheduler) -> None:
    with pytest.raises(RequirementError, match=r"'idle'.*does not require 'arm'"):
        sched.set_default("arm", Command(body, name="idle"))


async def test_bind_a_non_callable(sched: Scheduler) -> None:
    with pytest.raises(IvyTypeError, match=named(42)):
        sched.bind(42)


async def test_tick_by_hand_on_a_periodic_scheduler() -> None:
    async with Scheduler(period=0.02, clock=VirtualClock()) as sched:
        with pytest.raises(IvyError, match=r"every 0\.02 s.*period=None"):
            await sched.tick()


async def test_ctx_used_outside_its_run(sched: Scheduler) -> None:
    kept: list[Context] = []

    async def keep(ctx: Context) -> None:
        kept.append(ctx)

    run = sched.schedule(Command(keep, name="leaky"))
    assert await run.wait() is RunState.FINISHED
    with pytest.raises(IvyError, match=r"ctx\.tick\(\) of 'leaky' used outside its run"):
        await kept[0].tick()
    with pytest.raises(IvyError, match=r"ctx\.run\(\) of 'leaky' used outside its run"):
        await kept[0].run(ARM)


async def test_bad_arguments_inside_a_body_fail_that_body(sched: Scheduler) -> None:
    errors: list[Exception] = []

    async def clumsy(ctx: Context) -> None:
        for attempt in (
            lambda: ctx.sleep(-2),
            lambda: ctx.wait_until(42),
            lambda: ctx.run(42),
            lambda: ctx.run(Command(body, name="grab claw", requires="claw")),
        ):
            try:
                await attempt()
            except Exception as exc:
                errors.append(exc)

    run = sched.schedule(Command(clumsy, name="clumsy", requires="arm"))
    assert await run.wait() is RunState.FINISHED
    expected = [
        (IvyValueError, r"ctx\.sleep in 'clumsy'.*-2"),
        (IvyTypeError, r"ctx\.wait_until in 'clumsy'.*42"),
        (CommandTypeError, r"ctx\.run in 'clumsy'.*42 \(int\)"),
        (RequirementError, r"'grab claw'.*requires 'claw'.*'clumsy' does not hold"),
    ]
    assert len(errors) == len(expected)
    for exc, (kind, pattern) in zip(errors, expected, strict=True):
        assert isinstance(exc, kind)
        assert re.search(pattern, str(exc)), str(exc)


async def test_a_composition_that_contains_itself_fails_clearly(sched: Scheduler) -> None:
    box: dict[str, Command] = {}
    box["self"] = lazy(lambda: box["self"], requires="arm")
    run = sched.schedule(box["self"].named("ouroboros"))
    assert await run.wait() is RunState.FAILED
    assert isinstance(run.exception, CompositionError)
    assert re.search(r"'lazy.*' seems to contain itself", str(run.exception))
    after = sched.schedule(Command(body, name="after", requires="arm"))
    assert await after.wait() is RunState.FINISHED


async def test_entering_a_scheduler_twice() -> None:
    sched = Scheduler(period=None, clock=VirtualClock())
    async with sched:
        pass
    with pytest.raises(SchedulerNotRunningError, match="entered only once"):
        async with sched:
            pass


# -- hints for the usual mistakes: what to write instead ------------------------------------------


def arm_stop() -> None:
    """An action, not a command (annotated to return nothing)."""


def arm_hold():  # type: ignore[no-untyped-def]  # unannotated: an action or a factory
    return None


HINTS: list[Any] = [
    pytest.param(
        lambda: sequential(ARM, arm_stop),
        r"^sequential\(\): argument 2: expected a Command, got <function arm_stop at 0x\w+> "
        r"\(function\); to run a plain function as a command, wrap it: `instant\(arm_stop\)` "
        r"\(commands2's `runOnce`\)$",
        id="action-function",
    ),
    pytest.param(
        lambda: sequential(ARM, arm_hold),
        r"; if `arm_hold` makes a command, call it: `arm_hold\(\)`; if it is an action, wrap it: "
        r"`instant\(arm_hold\)` \(commands2's `runOnce`\)$",
        id="unannotated-function",
    ),
    pytest.param(
        lambda: sequential(ARM, lambda: arm_stop()),
        r"\(function\); to run a lambda as a command, wrap it: `instant\(lambda: \.\.\.\)` "
        r"\(commands2's `runOnce`\)$",
        id="lambda",
    ),
    pytest.param(
        lambda: race(ARM, 2.0),
        r"^race\(\): argument 2: expected a Command, got 2\.0 \(float\); a number is not a "
        r"command: to wait 2\.0 s, use `wait\(2\.0\)`; to end a command after 2\.0 s, "
        r"`cmd\.with_timeout\(2\.0\)`$",
        id="race-with-a-number",
    ),
    pytest.param(
        lambda: Command(lambda ctx: None),  # type: ignore[return-value]
        r"^Command\(\): the body is a lambda, which is not an async function \(a lambda cannot "
        r"be one\); write `async def body\(ctx: Context\)` and use `await ctx\.tick\(\)` in it$",
        id="sync-lambda-body",
    ),
    pytest.param(
        lambda: Command(lambda: None),  # type: ignore[misc]
        r"^Command\(\): the body is a lambda, which is not an async function \(a body is an "
        r"`async def` that takes the context\); to run a lambda once as a command, use "
        r"`instant\(lambda: \.\.\.\)` ",
        id="bare-lambda-body",
    ),
    pytest.param(
        lambda: Command(arm_stop),
        r"^Command\(arm_stop\): body arm_stop\(\) is not an async function; to run it once as a "
        r"command, use `instant\(arm_stop\)` \(commands2's `runOnce`\), or make it a body: "
        r"`async def arm_stop\(ctx: Context\)` and use `await ctx\.tick\(\)` in it$",
        id="action-as-body",
    ),
    pytest.param(
        lambda: Command(plain_body, name="drive"),
        r"^Command\(drive\): body plain_body\(\) is not an async function; write `async def "
        r"plain_body\(ctx: Context\)` and use `await ctx\.tick\(\)` in it$",
        id="sync-body-with-ctx",
    ),
]


@pytest.mark.parametrize(("call", "pattern"), HINTS)
def test_a_mistake_is_told_what_to_write_instead(call: Callable[[], object], pattern: str) -> None:
    with pytest.raises(IvyTypeError, match=pattern):
        call()


async def test_a_plain_function_given_to_the_scheduler_or_a_binding_points_at_instant(
    sched: Scheduler,
) -> None:
    with pytest.raises(CommandTypeError, match=r"wrap it: `instant\(arm_stop\)`"):
        sched.schedule(arm_stop)
    with pytest.raises(CommandTypeError, match=r"^Binding\.rise: .*`instant\(lambda: \.\.\.\)`"):
        sched.bind(lambda: True).rise(lambda: arm_stop())
