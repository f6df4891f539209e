"""Utilities (docs/utilities.md): utilities and decorator methods."""

from __future__ import annotations

import math
from typing import Any

import pytest

from ivy_async import (
    NOOP,
    BlockedBehavior,
    Command,
    CommandTypeError,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyTypeError,
    IvyValueError,
    RequirementError,
    RunState,
    Scheduler,
    branch,
    conditional,
    infinite,
    instant,
    lazy,
    match,
    on_interrupt,
    parallel,
    race,
    sequential,
    wait,
    wait_ms,
    wait_until,
)
from ivy_async.testing import VirtualClock

from .compose_helpers import KINDS, Boom, end_logger, ends, worker
from .helpers import Log

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND


def is_step_program(cmd: Command) -> bool:
    """The command runs inline in the tick, with no task (the fast path)."""
    return cmd._body is None and cmd._program_factory is not None


async def _nothing_async() -> None:
    pass


# -- instant, infinite, NOOP ----------------------------------------------------------------------


async def test_instant_calls_its_function_in_the_start_segment_and_finishes(
    sched: Scheduler,
) -> None:
    seen: list[str] = []
    run = sched.schedule(instant(lambda: seen.append("x")))
    await sched.settle()
    assert seen == ["x"]
    assert run.state is RunState.FINISHED
    assert sched.statistics().ticks.count == 0


async def test_infinite_calls_its_function_at_every_tick_not_in_its_start(
    sched: Scheduler,
) -> None:
    seen: list[int] = []
    run = sched.schedule(infinite(lambda: seen.append(1)))
    await sched.settle()
    assert seen == []
    for _ in range(3):
        await sched.tick()
    assert seen == [1, 1, 1]
    assert run.state is RunState.RUNNING


async def test_noop_finishes_immediately(sched: Scheduler) -> None:
    run = sched.schedule(NOOP)
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert NOOP.name == "NOOP"
    assert NOOP.requires == frozenset()


def test_synchronous_utilities_are_step_programs() -> None:
    def f() -> None:
        pass

    for cmd in (instant(f), infinite(f), wait(1), wait_ms(5), wait_until(bool), on_interrupt(f)):
        assert is_step_program(cmd), cmd.name
    assert is_step_program(NOOP)
    assert is_step_program(conditional(bool, instant(f), wait(1)))
    assert is_step_program(branch([(bool, instant(f))]))
    assert is_step_program(match(lambda: 1, {1: instant(f)}))


def test_utility_names() -> None:
    def raise_arm() -> None:
        pass

    def arm_up() -> bool:
        return True

    assert instant(raise_arm).name == "instant(raise_arm)"
    assert instant(lambda: None).name == "instant"
    assert infinite(raise_arm).name == "infinite(raise_arm)"
    assert wait(1.5).name == "wait(1.5)"
    assert wait_ms(250).name == "wait_ms(250)"
    assert wait_until(arm_up).name == "wait_until(arm_up)"
    assert on_interrupt(raise_arm).name == "on_interrupt(raise_arm)"
    a, b = instant(raise_arm).named("a"), instant(raise_arm).named("b")
    assert conditional(arm_up, a, b).name == "conditional(arm_up, a, b)"
    assert branch([(arm_up, a), (arm_up, b)]).name == "branch(a, b)"
    assert match(arm_up, {True: a, False: b}).name == "match(arm_up, a, b)"
    assert lazy(lambda: a).name == "lazy"
    assert a.proxy().name == "proxy(a)"
    assert a.until(arm_up).name == "(a | wait_until(arm_up))"
    assert a.with_timeout(2).name == "(a | wait(2))"
    assert a.unless(arm_up).name == "conditional(arm_up, NOOP, a)"


@pytest.mark.parametrize("make", [instant, infinite, wait_until, on_interrupt])
def test_a_function_must_be_a_plain_callable(make: Any) -> None:
    with pytest.raises(IvyTypeError, match=r"must be callable, got 3"):
        make(3)
    with pytest.raises(IvyTypeError, match="is an async function"):
        make(_nothing_async)


# -- wait, wait_ms, wait_until --------------------------------------------------------------------


async def test_wait_finishes_at_the_first_tick_the_time_has_elapsed(
    sched: Scheduler, clock: VirtualClock
) -> None:
    run = sched.schedule(wait(1.0))
    await sched.settle()
    for expected in (RunState.RUNNING, RunState.FINISHED):
        clock.advance(0.5)
        await sched.tick()
        assert run.state is expected


async def test_wait_zero_finishes_at_the_next_tick(sched: Scheduler) -> None:
    run = sched.schedule(wait(0))
    await sched.settle()
    assert run.state is RunState.RUNNING
    await sched.tick()
    assert run.state is RunState.FINISHED


async def test_wait_ms_counts_milliseconds(sched: Scheduler, clock: VirtualClock) -> None:
    run = sched.schedule(wait_ms(250))
    await sched.settle()
    clock.advance(0.2)
    await sched.tick()
    assert run.state is RunState.RUNNING
    clock.advance(0.05)
    await sched.tick()
    assert run.state is RunState.FINISHED


async def test_a_waiting_wait_costs_nothing_per_tick(sched: Scheduler) -> None:
    run = sched.schedule(wait(10))
    await sched.settle()
    assert sched.statistics().stepped == 0  # on the timer heap: no step at each tick
    assert run._rec.wake_at == 10


async def test_wait_keeps_scheduler_time_across_a_suspension(
    sched: Scheduler, clock: VirtualClock
) -> None:
    run = sched.schedule(wait(1.0).requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.settle()
    high = sched.schedule(infinite(lambda: None).requiring("arm").set_priority(1))
    await sched.settle()
    clock.advance(2.0)  # the deadline passes while it is suspended
    await sched.tick()
    assert run.state is RunState.SUSPENDED
    high.cancel()
    await sched.settle()
    assert run.state is RunState.RUNNING
    await sched.tick()  # the first tick after the resumption
    assert run.state is RunState.FINISHED


@pytest.mark.parametrize("make", [wait, wait_ms])
def test_a_wait_must_be_a_non_negative_number(make: Any) -> None:
    with pytest.raises(IvyValueError, match="must be >= 0, got -1"):
        make(-1)
    with pytest.raises(IvyTypeError, match="must be a number, got 'soon'"):
        make("soon")
    with pytest.raises(IvyValueError, match="nan"):
        make(math.nan)


async def test_wait_until_true_at_start_finishes_in_the_start_segment(sched: Scheduler) -> None:
    run = sched.schedule(wait_until(lambda: True))
    await sched.settle()
    assert run.state is RunState.FINISHED


async def test_wait_until_checks_its_predicate_at_every_tick(sched: Scheduler) -> None:
    calls = [0]

    def ready() -> bool:
        calls[0] += 1
        return calls[0] >= 3

    run = sched.schedule(wait_until(ready))
    await sched.settle()
    assert calls[0] == 1
    await sched.tick()
    assert run.state is RunState.RUNNING
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert calls[0] == 3


async def test_wait_until_predicate_that_raises_fails_the_run(sched: Scheduler) -> None:
    def broken() -> bool:
        raise Boom("sensor")

    run = sched.schedule(wait_until(broken))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert str(run.exception) == "sensor"


# -- on_interrupt ---------------------------------------------------------------------------------


async def test_on_interrupt_fires_when_interrupted(sched: Scheduler) -> None:
    seen: list[str] = []
    run = sched.schedule(on_interrupt(lambda: seen.append("stop motors")))
    await sched.tick()
    assert seen == []
    assert sched.statistics().stepped == 0  # runs forever at no cost per tick
    run.cancel()
    await sched.settle()
    assert seen == ["stop motors"]


@pytest.mark.parametrize("kind", KINDS)
async def test_on_interrupt_in_a_group_fires_when_the_group_is_cut_short(
    sched: Scheduler, kind: str
) -> None:
    seen: list[str] = []
    log = Log()
    group = parallel(worker(kind, log, "drive"), on_interrupt(lambda: seen.append("stop")))
    run = sched.schedule(group)
    await sched.tick()
    run.cancel()
    await sched.settle()
    assert seen == ["stop"]


async def test_on_interrupt_fires_on_a_sibling_failure(sched: Scheduler) -> None:
    seen: list[str] = []
    log = Log()
    run = sched.schedule(
        parallel(worker("step", log, "a", fail_at=1), on_interrupt(lambda: seen.append("stop")))
    )
    await sched.tick()
    assert run.state is RunState.FAILED
    assert seen == ["stop"]


@pytest.mark.parametrize("kind", KINDS)
async def test_on_interrupt_does_not_fire_on_a_suspension(sched: Scheduler, kind: str) -> None:
    seen: list[str] = []
    log = Log()
    group = parallel(worker(kind, log, "a"), on_interrupt(lambda: seen.append("stop")))
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.tick()
    high = sched.schedule(worker(kind, log, "high", ticks=1, requires=("arm",), priority=1))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    await sched.tick()
    await sched.settle()
    assert high.state is RunState.FINISHED
    assert run.state is RunState.RUNNING
    assert seen == []


def test_on_interrupt_fires_on_error_but_not_on_a_natural_end() -> None:
    # Compositions end the siblings of a failing child INTERRUPTED, so ERROR only reaches it
    # from a step program of one's own that runs it as a child: check the program directly.
    seen: list[str] = []
    cmd = on_interrupt(lambda: seen.append("fired"))
    for condition in EndCondition:
        program = cmd._activate(None).program  # type: ignore[arg-type]
        assert program is not None
        program.stop(condition)
    assert seen == ["fired", "fired"]  # INTERRUPTED and ERROR


# -- conditional, branch, match -------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_conditional_runs_one_option_chosen_in_the_start_segment(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    flag = [True]
    calls = [0]

    def pred() -> bool:
        calls[0] += 1
        return flag[0]

    cmd = conditional(pred, worker(kind, log, "yes", ticks=1), worker(kind, log, "no", ticks=1))
    run = sched.schedule(cmd)
    await sched.settle()
    flag[0] = False  # decided already
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert calls[0] == 1
    assert log.of("yes") == ["start", "tick 1", "end NATURALLY"]
    assert log.of("no") == []
    sched.schedule(cmd)
    await sched.settle()
    assert log.of("no") == ["start"]


def test_conditional_requires_the_union_of_its_options() -> None:
    a = instant(lambda: None).requiring("arm").set_priority(2)
    b = instant(lambda: None).requiring("claw")
    cmd = conditional(lambda: True, a, b)
    assert cmd.requires == {"arm", "claw"}
    assert cmd.priority == 2
    assert branch([(bool, a), (bool, b)]).requires == {"arm", "claw"}
    assert match(lambda: 1, {1: a, 2: b}).requires == {"arm", "claw"}


@pytest.mark.parametrize("kind", KINDS)
async def test_branch_runs_the_first_case_whose_predicate_is_true(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    cmd = branch(
        [
            (lambda: False, worker(kind, log, "a", ticks=0)),
            (lambda: True, worker(kind, log, "b", ticks=0)),
            (lambda: True, worker(kind, log, "c", ticks=0)),
        ]
    )
    run = sched.schedule(cmd)
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert [who for who, _ in log.entries] == ["b", "b"]


async def test_branch_with_no_true_case_finishes_at_once(sched: Scheduler) -> None:
    run = sched.schedule(branch([(lambda: False, infinite(lambda: None))]))
    await sched.settle()
    assert run.state is RunState.FINISHED


def test_branch_refuses_bad_cases() -> None:
    a = instant(lambda: None)
    with pytest.raises(IvyTypeError, match="cases must be a list of"):
        branch(a)  # type: ignore[arg-type]
    with pytest.raises(IvyTypeError, match=r"case 1 must be a \(pred, command\) pair, got 3"):
        branch([3])  # type: ignore[list-item]
    with pytest.raises(IvyTypeError, match="pred must be callable, got 'yes'"):
        branch([("yes", a)])  # type: ignore[list-item]
    with pytest.raises(CommandTypeError, match="case 2"):
        branch([(bool, a), (bool, "arm")])  # type: ignore[list-item]


@pytest.mark.parametrize("kind", KINDS)
async def test_match_runs_the_command_for_the_supplied_value(sched: Scheduler, kind: str) -> None:
    log = Log()
    target = ["high"]
    cmd = match(
        lambda: target[0],
        {"low": worker(kind, log, "low", ticks=0), "high": worker(kind, log, "high", ticks=0)},
    )
    sched.schedule(cmd)
    await sched.settle()
    target[0] = "none"
    run = sched.schedule(cmd)
    await sched.settle()
    assert run.state is RunState.FINISHED  # no such key: finishes at once
    assert log.of("high") == ["start", "end NATURALLY"]
    assert log.of("low") == []


def test_match_refuses_bad_input() -> None:
    with pytest.raises(IvyTypeError, match="cases must be a mapping"):
        match(lambda: 1, [instant(lambda: None)])  # type: ignore[arg-type]
    with pytest.raises(CommandTypeError, match="case 'low'"):
        match(lambda: 1, {"low": 5})  # type: ignore[dict-item]
    with pytest.raises(IvyTypeError, match="supplier must be callable"):
        match(1, {})  # type: ignore[arg-type]


def test_conditional_refuses_bad_input() -> None:
    a = instant(lambda: None)
    with pytest.raises(IvyTypeError, match="pred must be callable, got True"):
        conditional(True, a, a)  # type: ignore[arg-type]
    with pytest.raises(CommandTypeError, match="on_false"):
        conditional(bool, a, None)  # type: ignore[arg-type]


# -- lazy -----------------------------------------------------------------------------------------


async def test_lazy_builds_its_command_when_it_starts(sched: Scheduler) -> None:
    built: list[str] = []
    seen: list[str] = []

    def factory() -> Command:
        built.append("built")
        return instant(lambda: seen.append("ran")).requiring("arm")

    cmd = lazy(factory, requires=("arm",), priority=2)
    assert built == []
    assert cmd.requires == {"arm"}
    assert cmd.priority == 2
    run = sched.schedule(cmd)
    await sched.settle()
    assert built == ["built"]
    assert seen == ["ran"]
    assert run.state is RunState.FINISHED


async def test_lazy_claims_its_declared_requirements_up_front(sched: Scheduler) -> None:
    log = Log()
    holder = sched.schedule(worker("step", log, "holder", requires=("arm",)))
    await sched.settle()
    run = sched.schedule(lazy(lambda: instant(lambda: None), requires=("arm",), priority=1))
    await sched.settle()
    assert holder.state is RunState.INTERRUPTED
    assert run.state is RunState.FINISHED


async def test_lazy_blocked_by_a_higher_priority_holder_never_builds(sched: Scheduler) -> None:
    log = Log()
    built: list[str] = []

    def factory() -> Command:
        built.append("built")
        return NOOP

    sched.schedule(worker("step", log, "holder", requires=("arm",), priority=5))
    await sched.settle()
    rejected = sched.schedule(lazy(factory, requires=("arm",)))
    queued = sched.schedule(
        lazy(factory, requires=("arm",)).set_blocked_behavior(BlockedBehavior.QUEUE)
    )
    await sched.settle()
    assert rejected.state is RunState.REJECTED
    assert queued.state is RunState.QUEUED
    assert built == []


async def test_lazy_command_needing_an_undeclared_requirement_fails(sched: Scheduler) -> None:
    run = sched.schedule(lazy(lambda: NOOP.requiring("claw"), requires=("arm",)))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, RequirementError)
    assert isinstance(run.exception, ValueError)
    assert "'claw'" in str(run.exception)


async def test_lazy_factory_returning_a_non_command_fails(sched: Scheduler) -> None:
    run = sched.schedule(lazy(lambda: "arm up"))  # type: ignore[arg-type,return-value]
    await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, CommandTypeError)
    assert "'arm up'" in str(run.exception)


async def test_lazy_runs_a_coroutine_command(sched: Scheduler) -> None:
    log = Log()
    run = sched.schedule(lazy(lambda: worker("coroutine", log, "x", ticks=1)))
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("x") == ["start", "tick 1", "end NATURALLY"]


def test_lazy_refuses_bad_input() -> None:
    with pytest.raises(IvyTypeError, match="factory must be callable"):
        lazy(NOOP)  # type: ignore[arg-type]
    with pytest.raises(IvyTypeError, match="priority must be an int"):
        lazy(lambda: NOOP, priority="high")  # type: ignore[arg-type]
    with pytest.raises(RequirementError, match="not hashable"):
        lazy(lambda: NOOP, requires=[["arm"]])  # type: ignore[list-item]


# -- decorators -----------------------------------------------------------------------------------


async def test_then_is_sequential(sched: Scheduler) -> None:
    seen: list[str] = []
    cmd = instant(lambda: seen.append("a")).then(
        instant(lambda: seen.append("b")), instant(lambda: seen.append("c"))
    )
    await sched.settle()
    run = sched.schedule(cmd)
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert seen == ["a", "b", "c"]


@pytest.mark.parametrize("kind", KINDS)
async def test_along_with_and_race_with_are_parallel_and_race(sched: Scheduler, kind: str) -> None:
    log = Log()
    a, b = worker(kind, log, "a", ticks=1), worker(kind, log, "b", ticks=2)
    both = sched.schedule(a.along_with(b))
    first = sched.schedule(worker(kind, log, "c", ticks=1).race_with(worker(kind, log, "d")))
    await sched.tick()
    assert first.state is RunState.FINISHED
    assert both.state is RunState.RUNNING
    await sched.tick()
    assert both.state is RunState.FINISHED
    assert ends(log, "d") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_until_ends_the_command_when_the_predicate_is_true(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    flag = [False]
    run = sched.schedule(worker(kind, log, "a").until(lambda: flag[0]))
    await sched.tick()
    assert run.state is RunState.RUNNING
    flag[0] = True
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_unless_true_finishes_immediately_and_unless_false_runs(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    skipped = sched.schedule(worker(kind, log, "a").unless(lambda: True))
    await sched.settle()
    assert skipped.state is RunState.FINISHED
    assert log.of("a") == []
    ran = sched.schedule(worker(kind, log, "b", ticks=1).unless(lambda: False))
    await sched.tick()
    assert ran.state is RunState.FINISHED
    assert log.of("b") == ["start", "tick 1", "end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_with_timeout_interrupts_after_scheduler_seconds(
    sched: Scheduler, clock: VirtualClock, kind: str
) -> None:
    log = Log()
    run = sched.schedule(worker(kind, log, "a").with_timeout(1.0))
    await sched.settle()
    clock.advance(0.6)
    await sched.tick()
    assert run.state is RunState.RUNNING
    clock.advance(0.6)
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ["end INTERRUPTED"]
    assert log.of("a") == ["start", "tick 1", "tick 2", "end INTERRUPTED"]


def test_decorators_refuse_bad_input() -> None:
    a = instant(lambda: None)
    with pytest.raises(IvyValueError, match="must be >= 0"):
        a.with_timeout(-1)
    with pytest.raises(IvyTypeError, match="pred must be callable"):
        a.until(5)  # type: ignore[arg-type]
    with pytest.raises(IvyTypeError, match="pred must be callable"):
        a.unless(None)  # type: ignore[arg-type]
    with pytest.raises(CommandTypeError, match="got 'b'"):
        a.then("b")  # type: ignore[arg-type]


# -- proxy ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_proxy_finishes_in_the_tick_its_inner_run_ends(sched: Scheduler, kind: str) -> None:
    log = Log()
    inner = worker(kind, log, "inner", ticks=2, requires=("arm",))
    proxied = inner.proxy()
    assert proxied.requires == frozenset()
    run = sched.schedule(proxied)
    await sched.settle()
    assert sched.is_scheduled(inner)
    await sched.tick()
    assert run.state is RunState.RUNNING
    await sched.tick()
    assert sched.run_of(inner) is None
    assert run.state is RunState.FINISHED
    assert ends(log, "inner") == ["end NATURALLY"]


async def test_proxy_of_a_rejected_command_finishes_at_once(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(worker("step", log, "holder", requires=("arm",), priority=5))
    inner = worker("coroutine", log, "inner", requires=("arm",))
    run = sched.schedule(inner.proxy())
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert log.of("inner") == []
    assert not sched.is_scheduled(inner)


@pytest.mark.parametrize("kind", KINDS)
async def test_interrupted_proxy_cancels_the_run_it_started(sched: Scheduler, kind: str) -> None:
    log = Log()
    inner = worker(kind, log, "inner", requires=("arm",))
    run = sched.schedule(inner.proxy())
    await sched.tick()
    run.cancel()
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert ends(log, "inner") == ["end INTERRUPTED"]
    assert not sched.is_scheduled(inner)


async def test_interrupted_proxy_leaves_a_run_it_did_not_start_alone(sched: Scheduler) -> None:
    log = Log()
    inner = worker("coroutine", log, "inner", requires=("arm",))
    already = sched.schedule(inner)
    run = sched.schedule(inner.proxy())
    await sched.tick()
    run.cancel()
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert already.state is RunState.RUNNING
    assert ends(log, "inner") == []


async def test_proxy_in_a_sequence_hands_off_when_its_inner_run_ends(sched: Scheduler) -> None:
    # The proxy holds nothing, so a composition can start a command that needs the drivetrain
    # without holding the drivetrain itself.
    log = Log()
    inner = worker("coroutine", log, "drive", ticks=1, requires=("drivetrain",))
    run = sched.schedule(sequential(inner.proxy(), worker("step", log, "next", ticks=0)))
    await sched.tick()
    assert log.of("next") == ["start", "end NATURALLY"]
    assert run.state is RunState.FINISHED


async def test_proxies_of_one_command_wait_for_the_same_run(sched: Scheduler) -> None:
    log = Log()
    inner = worker("coroutine", log, "inner", ticks=1)
    first, second = sched.schedule(inner.proxy()), sched.schedule(inner.proxy())
    await sched.tick()
    assert first.state is RunState.FINISHED
    assert second.state is RunState.FINISHED
    assert log.of("inner").count("start") == 1


# -- utilities inside compositions ----------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_utilities_compose_with_coroutine_and_step_commands(
    sched: Scheduler, clock: VirtualClock, kind: str
) -> None:
    log = Log()
    shots = [0]
    shoot = instant(lambda: shots.__setitem__(0, shots[0] + 1))
    auto = sequential(
        parallel(worker(kind, log, "intake", ticks=1), worker("coroutine", log, "spin", ticks=1)),
        race(worker(kind, log, "follow"), wait(0.1)),
        shoot.then(wait_ms(50)).then(shoot),
    )
    run = sched.schedule(auto.set_end(end_logger(log, "auto")))
    await sched.settle()
    for _ in range(10):
        clock.advance(0.05)
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert shots == [2]
    assert ends(log, "follow") == ["end INTERRUPTED"]
    assert log.of("auto") == ["end NATURALLY"]


async def test_a_coroutine_in_a_conditional_makes_it_a_body(sched: Scheduler) -> None:
    log = Log()
    cmd = conditional(lambda: True, worker("coroutine", log, "a", ticks=1), NOOP)
    assert not is_step_program(cmd)

    async def body(ctx: Context) -> None:
        await ctx.run(cmd)

    run = sched.schedule(Command(body))
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("a") == ["start", "tick 1", "end NATURALLY"]
