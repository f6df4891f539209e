"""Compositions: sequential, parallel, race, deadline, repeat and loop, on both implementations.

The rules these tests check: docs/compositions.md.
"""

from __future__ import annotations

import logging

import anyio
import pytest

from ivy_async import (
    NOOP,
    Command,
    CommandTypeError,
    CompositionError,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyTypeError,
    IvyValueError,
    RequirementError,
    RunState,
    Scheduler,
    deadline,
    infinite,
    instant,
    lazy,
    loop,
    parallel,
    race,
    repeat,
    sequential,
    wait,
    wait_until,
)
from ivy_async.testing import VirtualClock

from .compose_helpers import KINDS, Boom, end_logger, ends, worker
from .helpers import Log

pytestmark = pytest.mark.anyio
SUSPEND = InterruptedBehavior.SUSPEND


def is_step_program(cmd: Command) -> bool:
    """The composition runs inline in the tick, with no task (the fast path)."""
    return cmd._body is None and cmd._program_factory is not None


# -- construction ---------------------------------------------------------------------------------


def test_requirements_are_the_union_and_priority_the_maximum() -> None:
    log = Log()
    a = worker("step", log, "a", requires=("arm",), priority=1)
    b = worker("coroutine", log, "b", requires=("claw",), priority=3)
    for cmd in (sequential(a, b), parallel(a, b), race(a, b), deadline(a, b)):
        assert cmd.requires == {"arm", "claw"}
        assert cmd.priority == 3
    assert repeat(a, 2).requires == {"arm"}
    assert loop(b).priority == 3


def test_requiring_adds_to_the_children_requirements() -> None:
    a = instant(lambda: None).requiring("arm")
    assert sequential(a).requiring("lift").requires == {"arm", "lift"}
    assert parallel(a).requiring("arm").requires == {"arm"}


def test_composition_behaviours_are_its_own() -> None:
    a = instant(lambda: None).set_interrupted_behavior(SUSPEND)
    assert sequential(a).interrupted is InterruptedBehavior.END


@pytest.mark.parametrize("compose", [parallel, race, deadline])
def test_children_sharing_a_requirement_are_refused(compose: object) -> None:
    intake = instant(lambda: None).named("intake").requiring("arm", "roller")
    shooter = instant(lambda: None).named("shooter").requiring("arm")
    kind = compose.__name__  # type: ignore[attr-defined]
    with pytest.raises(CompositionError, match=rf"^{kind}\(intake, shooter\): both require 'arm';"):
        compose(intake, instant(lambda: None), shooter)  # type: ignore[operator]


def test_composition_error_is_a_value_error() -> None:
    a = instant(lambda: None).requiring("arm")
    with pytest.raises(ValueError, match="both require 'arm'"):
        parallel(a, a)


@pytest.mark.parametrize("compose", [sequential, parallel, race, deadline, loop])
def test_a_non_command_child_is_a_type_error_naming_it(compose: object) -> None:
    with pytest.raises(CommandTypeError, match=r"got 42 \(int\)"):
        compose(42)  # type: ignore[operator]


def test_automatic_names_read_like_the_composition() -> None:
    a, b, c = (instant(lambda: None).named(n) for n in "abc")
    assert sequential(a, b, c).name == "a -> b -> c"
    assert parallel(a, b).name == "(a & b)"
    assert race(a, b).name == "(a | b)"
    assert deadline(a, b, c).name == "deadline(a, b, c)"
    assert deadline(a).name == "deadline(a)"
    assert parallel(sequential(a, b), c).name == "((a -> b) & c)"
    assert sequential(parallel(a, b), c).name == "(a & b) -> c"
    assert repeat(a, 3).name == "repeat(a, 3)"
    assert loop(a).name == "loop(a)"
    assert sequential(a, b).named("auto").name == "auto"
    assert a.then(b).name == "a -> b"
    assert a.along_with(b).name == "(a & b)"
    assert a.race_with(b).name == "(a | b)"


def test_step_children_make_a_step_program_and_a_coroutine_child_a_body() -> None:
    log = Log()
    step, coro = worker("step", log, "s"), worker("coroutine", log, "c")
    for compose in (sequential, parallel, race, deadline):
        assert is_step_program(compose(step, wait(1), instant(lambda: None)))
        assert not is_step_program(compose(step, coro))
    assert is_step_program(repeat(step, 2))
    assert is_step_program(loop(sequential(step, wait(1))))
    assert not is_step_program(loop(coro))


def test_a_step_child_with_an_async_hook_makes_a_body() -> None:
    async def stop(condition: EndCondition) -> None:
        pass

    assert not is_step_program(sequential(instant(lambda: None).set_end(stop)))


# -- sequential -----------------------------------------------------------------------------------


async def test_three_instants_in_sequence_complete_in_one_start_segment(sched: Scheduler) -> None:
    seen: list[str] = []
    seq = sequential(*(instant(lambda x=x: seen.append(x)) for x in "fgh"))  # type: ignore[misc]
    run = sched.schedule(seq)
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert seen == ["f", "g", "h"]
    assert sched.statistics().ticks.count == 0


@pytest.mark.parametrize("kind", KINDS)
async def test_sequential_hands_off_in_the_same_tick(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(sequential(worker(kind, log, "a", ticks=1), worker(kind, log, "b")))
    await sched.settle()
    assert log.entries == [("a", "start")]
    await sched.tick()
    assert log.entries == [("a", "start"), ("a", "tick 1"), ("a", "end NATURALLY"), ("b", "start")]
    assert run.state is RunState.RUNNING


@pytest.mark.parametrize("kind", KINDS)
async def test_coroutine_returning_without_awaiting_ends_in_the_start_segment(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    for cmd in (
        worker("coroutine", log, "alone", ticks=0),
        sequential(worker("coroutine", log, "a", ticks=0), worker(kind, log, "b", ticks=0)),
        parallel(worker("coroutine", log, "c", ticks=0), worker(kind, log, "d", ticks=0)),
        race(worker(kind, log, "e", ticks=0), worker("coroutine", log, "f", ticks=0)),
    ):
        run = sched.schedule(cmd)
        await sched.settle()
        assert run.state is RunState.FINISHED, cmd.name
    assert sched.statistics().ticks.count == 0
    assert ends(log, "alone") == ends(log, "a") == ends(log, "d") == ["end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_sequential_fails_with_the_child_exception_unwrapped(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    seq = sequential(worker(kind, log, "a", ticks=3, fail_at=1), worker(kind, log, "b"))
    run = sched.schedule(seq)
    await sched.tick()
    assert run.state is RunState.FAILED
    assert type(run.exception) is Boom
    assert ends(log, "a") == ["end ERROR"]
    assert log.of("b") == []


@pytest.mark.parametrize("kind", KINDS)
async def test_cancel_sequential_during_first_child_ends_only_it(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    run = sched.schedule(
        sequential(worker(kind, log, "a"), repeat(worker(kind, log, "b", ticks=1), 2))
    )
    await sched.tick()
    run.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert ends(log, "a") == ["end INTERRUPTED"]
    assert log.of("b") == []


@pytest.mark.parametrize("kind", KINDS)
async def test_same_command_twice_in_a_sequence_runs_afresh(sched: Scheduler, kind: str) -> None:
    log = Log()
    a = worker(kind, log, "a", ticks=1)
    run = sched.schedule(sequential(a, a))
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("a") == ["start", "tick 1", "end NATURALLY"] * 2


async def test_empty_sequential_finishes_at_once(sched: Scheduler) -> None:
    run = sched.schedule(sequential())
    await sched.settle()
    assert run.state is RunState.FINISHED


async def test_empty_sequential_suspended_before_it_began_finishes_once(sched: Scheduler) -> None:
    log = Log()
    empty = sequential().requiring("arm").set_interrupted_behavior(SUSPEND)
    empty = empty.set_end(lambda c: log.add("empty", f"end {c.name}"))
    run = sched.schedule(empty)
    high = sched.schedule(worker("step", log, "high", ticks=1, requires=("arm",), priority=1))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    await sched.tick()
    await sched.settle()
    assert high.state is RunState.FINISHED
    assert run.state is RunState.FINISHED
    assert log.of("empty") == ["end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_suspending_a_sequential_suspends_its_active_child(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    seq = sequential(worker(kind, log, "a", ticks=2), worker(kind, log, "b", ticks=1))
    run = sched.schedule(seq.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.tick()
    high = sched.schedule(worker(kind, log, "high", ticks=1, requires=("arm",), priority=1))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("a") == ["start", "tick 1", "end SUSPENDED"]
    await sched.tick()  # high finishes; the sequence resumes
    assert high.state is RunState.FINISHED
    await sched.settle()
    assert log.of("a")[-1] == "resume"
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("a") == ["start", "tick 1", "end SUSPENDED", "resume", "tick 2", "end NATURALLY"]
    assert log.of("b") == ["start", "tick 1", "end NATURALLY"]


async def test_suspended_sequential_whose_nested_sequential_just_finished(
    sched: Scheduler,
) -> None:
    # The last child of the nested sequence schedules the command that suspends the outer one,
    # and finishes in the same step: the nested sequence is over (no end(SUSPENDED) for it) and
    # the next child starts only at the first tick after the resumption.
    log = Log()
    high = worker("step", log, "high", ticks=1, requires=("arm",), priority=1)
    count = [0]

    def execute() -> None:
        count[0] += 1
        sched.schedule(high)

    a = Command.build().named("a").set_execute(execute).set_done(lambda: count[0] >= 1)
    a = a.set_end(lambda c: log.add("a", f"end {c.name}"))
    inner = sequential(a).set_end(lambda c: log.add("inner", f"end {c.name}"))
    outer = sequential(inner, worker("step", log, "b", ticks=1))
    outer = outer.requiring("arm").set_interrupted_behavior(SUSPEND)
    run = sched.schedule(outer.set_end(lambda c: log.add("outer", f"end {c.name}")))
    await sched.tick()
    assert run.state is RunState.SUSPENDED
    assert log.of("a") == ["end NATURALLY"]
    assert log.of("inner") == ["end NATURALLY"]
    assert log.of("outer") == ["end SUSPENDED"]
    assert log.of("b") == []
    await sched.tick()  # high finishes, outer resumes
    await sched.tick()  # b starts at the first tick after the resumption
    assert log.of("b") == ["start"]
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("b") == ["start", "tick 1", "end NATURALLY"]
    assert log.of("outer") == ["end SUSPENDED", "end NATURALLY"]


async def test_suspended_coroutine_sequential_whose_nested_sequential_just_finished(
    sched: Scheduler,
) -> None:
    log = Log()
    high = worker("coroutine", log, "high", ticks=1, requires=("arm",), priority=1)

    async def a_body(ctx: Context) -> None:
        await ctx.tick()
        ctx.scheduler.schedule(high)  # suspends the outer sequence, then returns at once

    a = Command(a_body, name="a", on_end=lambda c: log.add("a", f"end {c.name}"))
    inner = sequential(a).set_end(lambda c: log.add("inner", f"end {c.name}"))
    outer = sequential(inner, worker("coroutine", log, "b", ticks=1))
    outer = outer.requiring("arm").set_interrupted_behavior(SUSPEND)
    run = sched.schedule(outer.set_end(lambda c: log.add("outer", f"end {c.name}")))
    await sched.tick()
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("a") == ["end NATURALLY"]
    assert log.of("inner") == ["end NATURALLY"]
    assert log.of("outer") == ["end SUSPENDED"]
    assert log.of("b") == []
    await sched.tick()  # high finishes, outer resumes
    await sched.tick()
    assert log.of("b") == ["start"]
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("outer") == ["end SUSPENDED", "end NATURALLY"]


async def test_a_waiting_step_sequence_costs_nothing_per_tick(
    sched: Scheduler, clock: VirtualClock
) -> None:
    seen: list[float] = []
    run = sched.schedule(sequential(wait(1.0), instant(lambda: seen.append(clock.now()))))
    await sched.settle()
    assert sched.statistics().stepped == 0  # parked on the timer heap, not stepped every tick
    for _ in range(4):
        clock.advance(0.5)
        await sched.tick()
    assert seen == [1.0]
    assert run.state is RunState.FINISHED


# -- parallel -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_parallel_finishes_when_every_child_has(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(parallel(worker(kind, log, "a", ticks=1), worker(kind, log, "b", ticks=3)))
    for _ in range(2):
        await sched.tick()
        assert run.state is RunState.RUNNING
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ends(log, "b") == ["end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_parallel_of_one_command_twice_runs_it_twice(sched: Scheduler, kind: str) -> None:
    log = Log()
    a = worker(kind, log, "a", ticks=1)
    run = sched.schedule(parallel(a, a))
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert sorted(log.of("a")) == sorted(["start", "tick 1", "end NATURALLY"] * 2)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("compose", [parallel, race, deadline])
async def test_children_start_in_argument_order(
    sched: Scheduler, kind: str, compose: object
) -> None:
    for _ in range(5):  # trio's scheduler shuffles wake-ups: give it chances to misorder
        log = Log()
        names = ["a", "b", "c", "d"]
        kinds = [kind, "coroutine", kind, "coroutine"]
        children = [worker(k, log, n) for k, n in zip(kinds, names, strict=True)]
        run = sched.schedule(compose(*children))  # type: ignore[operator]
        await sched.settle()
        assert [who for who, what in log.entries if what == "start"] == names
        run.cancel()
        await sched.settle()


async def test_nested_groups_start_depth_first(sched: Scheduler) -> None:
    for _ in range(5):
        log = Log()
        w = [worker("coroutine", log, n) for n in "abcde"]
        run = sched.schedule(race(parallel(w[0], sequential(w[1])), w[2], parallel(w[3], w[4])))
        await sched.settle()
        assert [who for who, _ in log.entries] == list("abcde")
        run.cancel()
        await sched.settle()


@pytest.mark.parametrize("kind", KINDS)
async def test_parallel_failure_interrupts_siblings_and_fails_unwrapped(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    group = parallel(
        worker(kind, log, "a"), worker(kind, log, "b", fail_at=2), worker("coroutine", log, "c")
    )
    run = sched.schedule(group)
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FAILED
    assert type(run.exception) is Boom
    assert str(run.exception) == "b"
    assert ends(log, "b") == ["end ERROR"]
    assert ends(log, "a") == ends(log, "c") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_a_child_failing_in_its_start_stops_the_later_ones_from_starting(
    sched: Scheduler, kind: str
) -> None:
    log = Log()

    def explode() -> None:
        raise Boom("start")

    run = sched.schedule(
        parallel(worker(kind, log, "a"), instant(explode), worker("coroutine", log, "c"))
    )
    await sched.settle()
    assert run.state is RunState.FAILED
    assert str(run.exception) == "start"
    assert ends(log, "a") == ["end INTERRUPTED"]
    assert log.of("c") == []


@pytest.mark.parametrize("kind", KINDS)
async def test_built_command_in_a_group_behaves_exactly_as_alone(
    sched: Scheduler, kind: str
) -> None:
    # Ivy's groups check done() before execute(); here a child sees start, then at each tick
    # execute() and then done(), exactly as when it is scheduled alone.
    def lifecycle(log: Log) -> Command:
        def done() -> bool:
            log.add("b", "done")
            return True

        return (
            Command.build()
            .named("b")
            .set_start(lambda: log.add("b", "start"))
            .set_execute(lambda: log.add("b", "execute"))
            .set_done(done)
            .set_end(lambda c: log.add("b", f"end {c.name}"))
        )

    alone, grouped = Log(), Log()
    sched.schedule(lifecycle(alone))
    sched.schedule(parallel(lifecycle(grouped), worker(kind, grouped, "other", ticks=2)))
    await sched.settle()
    assert alone.of("b") == grouped.of("b") == ["start"]
    await sched.tick()
    assert alone.of("b") == grouped.of("b") == ["start", "execute", "done", "end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_suspending_a_group_suspends_every_active_child(sched: Scheduler, kind: str) -> None:
    log = Log()
    group = parallel(
        worker(kind, log, "a", ticks=1), worker(kind, log, "b", ticks=3), worker(kind, log, "c")
    )
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.tick()  # a finishes
    sched.schedule(worker(kind, log, "high", ticks=1, requires=("arm",), priority=1))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("a") == ["start", "tick 1", "end NATURALLY"]
    assert log.of("b")[-1] == log.of("c")[-1] == "end SUSPENDED"
    await sched.tick()  # high finishes; the group resumes
    await sched.settle()
    assert log.of("b")[-1] == log.of("c")[-1] == "resume"
    assert log.of("a") == ["start", "tick 1", "end NATURALLY"]
    await sched.tick()
    await sched.tick()
    assert log.of("b")[-2:] == ["tick 3", "end NATURALLY"]
    assert run.state is RunState.RUNNING  # c runs forever
    run.cancel()
    await sched.settle()
    assert ends(log, "c") == ["end INTERRUPTED"]


# -- race and deadline ----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_race_ends_the_others_when_the_first_finishes(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(
        race(worker(kind, log, "a"), worker(kind, log, "b", ticks=2), worker("coroutine", log, "c"))
    )
    await sched.tick()
    assert run.state is RunState.RUNNING
    await sched.tick()
    assert run.state is RunState.FINISHED  # in the tick its deciding child finished
    assert ends(log, "b") == ["end NATURALLY"]
    assert ends(log, "a") == ends(log, "c") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_race_with_simultaneous_finishers_ends_nobody_twice(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    race_ = race(
        worker(kind, log, "a", ticks=1),
        worker("coroutine", log, "b", ticks=1),
        worker(kind, log, "c"),
    )
    run = sched.schedule(race_)
    await sched.tick()
    assert run.state is RunState.FINISHED
    # every child released in the tick ran its slice before the outcome was decided
    assert ends(log, "a") == ends(log, "b") == ["end NATURALLY"]
    assert ends(log, "c") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_race_decided_in_its_start_segment_starts_no_more_children(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    run = sched.schedule(
        race(worker(kind, log, "a"), worker(kind, log, "b", ticks=0), worker(kind, log, "c"))
    )
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ["end INTERRUPTED"]
    assert log.of("b") == ["start", "end NATURALLY"]
    assert log.of("c") == []


async def test_race_sees_a_nested_group_finishing_in_the_same_tick_as_finished(
    sched: Scheduler,
) -> None:
    for _ in range(5):  # whatever order the backend wakes them in
        log = Log()
        nested = parallel(
            worker("coroutine", log, "x", ticks=1), worker("coroutine", log, "y", ticks=1)
        )
        nested = nested.set_end(end_logger(log, "nested"))
        run = sched.schedule(race(nested, worker("coroutine", log, "z", ticks=1)))
        await sched.tick()
        assert run.state is RunState.FINISHED
        assert log.of("nested") == ["end NATURALLY"]
        assert ends(log, "z") == ["end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_deadline_ends_the_others_still_running_exactly_once(
    sched: Scheduler, clock: VirtualClock, kind: str
) -> None:
    log = Log()
    dl = wait(0.05).set_end(lambda c: log.add("dl", f"end {c.name}"))
    run = sched.schedule(
        deadline(
            dl,
            worker(kind, log, "a", ticks=1),
            worker(kind, log, "b"),
            worker("coroutine", log, "c"),
        )
    )
    await sched.settle()
    for _ in range(3):
        clock.advance(0.02)
        await sched.tick()
    assert run.state is RunState.FINISHED
    await sched.tick()
    assert log.of("dl") == ["end NATURALLY"]
    assert ends(log, "a") == ["end NATURALLY"]
    assert ends(log, "b") == ends(log, "c") == ["end INTERRUPTED"]
    assert log.of("b") == ["start", "tick 1", "tick 2", "tick 3", "end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_deadline_runs_on_while_others_finish(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(
        deadline(worker(kind, log, "dl", ticks=3), worker("coroutine", log, "a", ticks=1))
    )
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.RUNNING
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ends(log, "dl") == ["end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_cancelled_group_ends_each_started_child_once(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(
        race(worker(kind, log, "a"), sequential(worker(kind, log, "b"), worker(kind, log, "never")))
    )
    await sched.tick()
    run.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert ends(log, "a") == ends(log, "b") == ["end INTERRUPTED"]
    assert log.of("never") == []


# -- repeat and loop ------------------------------------------------------------------------------


async def test_repeat_runs_instants_without_a_tick_between(sched: Scheduler) -> None:
    seen: list[int] = []
    run = sched.schedule(repeat(instant(lambda: seen.append(1)), 3))
    await sched.settle()
    assert run.state is RunState.FINISHED
    assert seen == [1, 1, 1]


@pytest.mark.parametrize("kind", KINDS)
async def test_repeat_runs_its_command_n_times_in_sequence(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(repeat(worker(kind, log, "x", ticks=1), 3))
    for _ in range(3):
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("x") == ["start", "tick 1", "end NATURALLY"] * 3


@pytest.mark.parametrize("kind", KINDS)
async def test_cancelled_repeat_ends_its_current_child_once(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(repeat(worker(kind, log, "x", ticks=2), 4))
    for _ in range(3):
        await sched.tick()
    run.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert ends(log, "x") == ["end NATURALLY", "end INTERRUPTED"]
    assert log.of("x").count("start") == 2


async def test_repeat_count_function_is_evaluated_at_each_start(sched: Scheduler) -> None:
    seen: list[str] = []
    remaining = [2]
    cmd = repeat(instant(lambda: seen.append("shot")), lambda: remaining[0])
    assert cmd.name == "repeat(instant, count)"
    sched.schedule(cmd)
    await sched.settle()
    remaining[0] = 3
    sched.schedule(cmd)
    await sched.settle()
    assert len(seen) == 5


async def test_repeat_count_function_returning_a_negative_number_fails_the_run(
    sched: Scheduler,
) -> None:
    def pieces_left() -> int:
        return -1

    run = sched.schedule(repeat(instant(lambda: None), pieces_left))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, IvyValueError)
    assert "pieces_left" in str(run.exception)
    assert "-1" in str(run.exception)


async def test_repeat_zero_times_finishes_at_once(sched: Scheduler) -> None:
    run = sched.schedule(repeat(instant(lambda: pytest.fail("ran")), 0))
    await sched.settle()
    assert run.state is RunState.FINISHED


def test_repeat_refuses_a_bad_count() -> None:
    a = instant(lambda: None)
    with pytest.raises(IvyValueError, match="must be >= 0, got -2"):
        repeat(a, -2)
    with pytest.raises(IvyTypeError, match="got True"):
        repeat(a, True)
    with pytest.raises(IvyTypeError, match="got 1.5"):
        repeat(a, 1.5)  # type: ignore[arg-type]
    with pytest.raises(CommandTypeError):
        repeat("a", 1)  # type: ignore[arg-type]


async def test_loop_of_an_instant_runs_it_once_per_tick(sched: Scheduler) -> None:
    seen: list[int] = []
    run = sched.schedule(loop(instant(lambda: seen.append(sched.statistics().ticks.count))))
    await sched.settle()
    for _ in range(3):
        await sched.tick()
    assert seen == [0, 0, 1, 2]  # the start segment, then once in each tick (counted after it)
    assert run.state is RunState.RUNNING


@pytest.mark.parametrize("kind", KINDS)
async def test_loop_restarts_its_command_at_the_next_tick(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(loop(worker(kind, log, "x", ticks=1)))
    for _ in range(3):
        await sched.tick()
    assert log.of("x") == ["start", "tick 1", "end NATURALLY", "start", "tick 1", "end NATURALLY"]
    run.cancel()
    await sched.settle()
    assert ends(log, "x") == ["end NATURALLY", "end NATURALLY"]


@pytest.mark.parametrize("kind", KINDS)
async def test_cancelled_loop_ends_its_child_once(sched: Scheduler, kind: str) -> None:
    log = Log()
    run = sched.schedule(loop(worker(kind, log, "x", ticks=3)))
    await sched.tick()
    run.cancel()
    await sched.settle()
    assert ends(log, "x") == ["end INTERRUPTED"]


# -- independence, nesting, inline use, shutdown --------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
async def test_a_command_may_run_alone_and_in_a_composition_at_once(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    a = worker(kind, log, "a", ticks=2)
    alone = sched.schedule(a)
    group = sched.schedule(sequential(a, a))
    for _ in range(4):
        await sched.tick()
    assert alone.state is RunState.FINISHED
    assert group.state is RunState.FINISHED
    assert log.of("a").count("end NATURALLY") == 3


@pytest.mark.parametrize("kind", KINDS)
async def test_deeply_nested_compositions_end_every_child_once(sched: Scheduler, kind: str) -> None:
    log = Log()
    tree = sequential(
        parallel(worker(kind, log, "a", ticks=1), race(worker(kind, log, "b"), wait(0))),
        deadline(worker(kind, log, "c", ticks=1), loop(worker("coroutine", log, "d", ticks=2))),
        repeat(sequential(worker(kind, log, "e", ticks=0)), 2),
    )
    run = sched.schedule(tree)
    for _ in range(4):
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "a") == ["end NATURALLY"]
    assert ends(log, "b") == ["end INTERRUPTED"]
    assert ends(log, "c") == ["end NATURALLY"]
    assert ends(log, "d") == ["end INTERRUPTED"]
    assert ends(log, "e") == ["end NATURALLY"] * 2


@pytest.mark.parametrize("kind", KINDS)
async def test_a_composition_runs_inline_with_ctx_run(sched: Scheduler, kind: str) -> None:
    log = Log()
    group = parallel(worker(kind, log, "a", ticks=1), worker("coroutine", log, "b", ticks=2))

    async def body(ctx: Context) -> None:
        log.add("body", f"returned {(await ctx.run(group)).name}")

    run = sched.schedule(Command(body))
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("body") == ["returned FINISHED"]


async def test_ctx_run_of_a_child_needing_a_requirement_the_parent_lacks_fails(
    sched: Scheduler,
) -> None:
    log = Log()
    child = parallel(worker("coroutine", log, "grab", requires=("claw",)), wait(1))

    async def body(ctx: Context) -> None:
        await ctx.run(child)

    run = sched.schedule(Command(body, name="score", requires=("arm",)))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, RequirementError)
    assert isinstance(run.exception, ValueError)
    assert "'claw'" in str(run.exception)
    assert log.of("grab") == []


async def test_shutdown_ends_every_started_child_once(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock) as sched:
        sched.schedule(
            parallel(
                worker("coroutine", log, "a"),
                sequential(worker("step", log, "b"), worker("step", log, "never")),
                infinite(lambda: None),
            )
        )
        await sched.tick()
    assert ends(log, "a") == ends(log, "b") == ["end INTERRUPTED"]
    assert log.of("never") == []


# -- suspension, failures and hooks at awkward moments --------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("compose", [parallel, race])
async def test_group_suspended_in_its_start_chain_starts_the_rest_after_resuming(
    sched: Scheduler, kind: str, compose: object
) -> None:
    log = Log()
    high = worker(kind, log, "high", ticks=1, requires=("arm",), priority=1)

    async def first_body(ctx: Context) -> None:
        log.add("first", "start")
        ctx.scheduler.schedule(high)  # suspends the group in the middle of its start chain
        while True:
            await ctx.tick()

    first = Command(first_body, name="first", on_end=end_logger(log, "first"))
    group = compose(first, worker(kind, log, "b", ticks=1), worker("coroutine", log, "c"))  # type: ignore[operator]
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("first") == ["start", "end SUSPENDED"]
    assert log.of("b") == log.of("c") == []  # no child starts while suspended
    await sched.tick()  # high finishes; the group resumes
    await sched.settle()
    assert log.of("b") == []
    await sched.tick()  # the first tick after the resumption: b and c start
    assert log.of("b") == ["start"]
    assert log.of("c") == ["start"]
    run.cancel()
    await sched.settle()
    assert ends(log, "b") == ends(log, "c") == ends(log, "first") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_step_group_suspended_by_a_child_steps_the_rest_after_resuming(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    high = worker(kind, log, "high", ticks=1, requires=("arm",), priority=1)
    calls = [0]

    def execute() -> None:
        calls[0] += 1
        if calls[0] == 1:
            sched.schedule(high)

    a = Command.build().named("a").set_execute(execute)
    group = parallel(a, worker("step", log, "b", ticks=2))
    assert is_step_program(group)
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.tick()
    assert run.state is RunState.SUSPENDED
    assert log.of("b") == ["start", "end SUSPENDED"]  # not stepped after the suspension
    await sched.tick()
    await sched.tick()
    assert log.of("b") == ["start", "end SUSPENDED", "resume", "tick 1"]
    await sched.tick()
    assert log.of("b")[-2:] == ["tick 2", "end NATURALLY"]
    run.cancel()
    await sched.settle()


@pytest.mark.parametrize("kind", KINDS)
async def test_cancelling_a_suspended_group_ends_each_child_once(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    group = race(worker(kind, log, "a"), sequential(worker(kind, log, "b"), worker(kind, log, "c")))
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.tick()
    sched.schedule(worker(kind, log, "high", requires=("arm",), priority=1))
    await sched.settle()
    run.cancel()
    await sched.settle()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert log.of("a") == log.of("b") == ["start", "tick 1", "end SUSPENDED", "end INTERRUPTED"]
    assert log.of("c") == []


async def test_shutdown_ends_a_suspended_group_once(clock: VirtualClock) -> None:
    log = Log()
    async with Scheduler(period=None, clock=clock) as sched:
        group = parallel(worker("coroutine", log, "a"), worker("step", log, "b"))
        sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
        await sched.tick()
        sched.schedule(worker("coroutine", log, "high", requires=("arm",), priority=1))
        await sched.settle()
    assert ends(log, "a") == ends(log, "b") == ends(log, "high") == ["end INTERRUPTED"]


async def test_race_decided_in_the_slice_that_suspends_it_ends_each_child_once(
    sched: Scheduler,
) -> None:
    log = Log()
    high = worker("coroutine", log, "high", ticks=1, requires=("arm",), priority=1)

    async def winner_body(ctx: Context) -> None:
        await ctx.tick()
        ctx.scheduler.schedule(high)  # suspends the race, then wins it in the same slice

    winner = Command(winner_body, name="winner", on_end=end_logger(log, "winner"))
    group = race(winner, worker("coroutine", log, "loser"))
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    for _ in range(4):
        await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("winner") == ["end NATURALLY"]
    assert ends(log, "loser") == ["end INTERRUPTED"]


async def test_a_child_that_cannot_be_activated_fails_the_group(sched: Scheduler) -> None:
    class Unclonable(Command):
        async def run(self, ctx: Context) -> None:
            await ctx.tick()

        def __copy__(self) -> Unclonable:
            raise Boom("copy")

    log = Log()
    run = sched.schedule(parallel(worker("coroutine", log, "a"), Unclonable()))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert str(run.exception) == "copy"
    assert ends(log, "a") == ["end INTERRUPTED"]


async def test_a_loser_raising_while_it_is_ended_is_reported_not_fatal(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    log = Log()

    async def stubborn(ctx: Context) -> None:
        try:
            while True:
                await ctx.tick()
        finally:
            raise Boom("in finally")

    loser = Command(stubborn, name="stubborn", on_end=end_logger(log, "stubborn"))
    run = sched.schedule(race(worker("coroutine", log, "a", ticks=1), loser))
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("stubborn") == ["end ERROR"]
    assert "raised while ending" in caplog.text


async def test_a_class_api_coroutine_child_makes_a_body(sched: Scheduler) -> None:
    class Spin(Command):
        async def run(self, ctx: Context) -> None:
            await ctx.tick()

    group = sequential(Spin(), instant(lambda: None))
    assert not is_step_program(group)
    run = sched.schedule(group)
    await sched.tick()
    assert run.state is RunState.FINISHED


async def test_a_failing_first_start_fails_a_step_sequence(sched: Scheduler) -> None:
    def explode() -> None:
        raise Boom("start")

    log = Log()
    run = sched.schedule(sequential(instant(explode).set_end(end_logger(log, "x")), NOOP))
    await sched.settle()
    assert run.state is RunState.FAILED
    assert log.of("x") == ["end ERROR"]


async def test_a_plain_hook_returning_an_awaitable_is_awaited(sched: Scheduler) -> None:
    log = Log()

    async def park_arm(condition: EndCondition) -> None:
        log.add("arm", f"parked {condition.name}")

    # a lambda is a plain function: the composition stays a step program and awaits what it returns
    a = worker("step", log, "a", ticks=1).set_end(lambda c: park_arm(c))
    b = worker("step", log, "b").set_end(lambda c: park_arm(c))
    group = sequential(a, b)
    assert is_step_program(group)
    run = sched.schedule(group)
    await sched.tick()
    await sched.settle()
    assert log.of("arm") == ["parked NATURALLY"]
    run.cancel()
    await sched.settle()
    assert log.of("arm") == ["parked NATURALLY", "parked INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_an_async_end_hook_is_awaited_before_the_next_child_starts(
    sched: Scheduler, kind: str
) -> None:
    log = Log()

    async def stop(condition: EndCondition) -> None:
        log.add("a", "stopping")
        await anyio.sleep(0)
        log.add("a", "stopped")

    run = sched.schedule(
        sequential(worker(kind, log, "a", ticks=1).set_end(stop), worker(kind, log, "b"))
    )
    await sched.tick()
    await sched.settle()
    assert log.entries[-3:] == [("a", "stopping"), ("a", "stopped"), ("b", "start")]
    run.cancel()
    await sched.settle()


async def test_a_step_deadline_finishes_with_its_first_child(sched: Scheduler) -> None:
    log = Log()
    group = deadline(worker("step", log, "dl", ticks=2), worker("step", log, "other"))
    assert is_step_program(group)
    run = sched.schedule(group)
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert ends(log, "other") == ["end INTERRUPTED"]


async def test_a_step_group_of_waits_sleeps_until_the_earliest_deadline(
    sched: Scheduler, clock: VirtualClock
) -> None:
    run = sched.schedule(parallel(wait(2.0), wait(1.0)))
    await sched.settle()
    assert sched.statistics().stepped == 0
    assert run._rec.wake_at == 1.0
    clock.advance(1.0)
    await sched.tick()
    assert run._rec.wake_at == 2.0
    clock.advance(1.0)
    await sched.tick()
    assert run.state is RunState.FINISHED


async def test_repeat_count_function_returning_a_non_int_fails_the_run(sched: Scheduler) -> None:
    run = sched.schedule(repeat(NOOP, lambda: "3"))  # type: ignore[arg-type,return-value]
    await sched.settle()
    assert run.state is RunState.FAILED
    assert isinstance(run.exception, IvyTypeError)
    assert "'3'" in str(run.exception)


@pytest.mark.parametrize("compose", [parallel, race])
async def test_step_group_suspended_in_its_start_chain_starts_the_rest_after_resuming(
    sched: Scheduler, compose: object
) -> None:
    log = Log()
    high = worker("step", log, "high", ticks=1, requires=("arm",), priority=1)
    first = Command.build().named("first").set_start(lambda: sched.schedule(high))
    group = compose(first, worker("step", log, "b"))  # type: ignore[operator]
    assert is_step_program(group)
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("b") == []
    await sched.tick()  # high finishes; the group resumes
    await sched.tick()  # the first tick after the resumption
    assert log.of("b") == ["start"]
    run.cancel()
    await sched.settle()
    assert ends(log, "b") == ["end INTERRUPTED"]


@pytest.mark.parametrize("kind", KINDS)
async def test_group_cancelled_while_suspended_in_its_start_chain_starts_no_more(
    sched: Scheduler, kind: str
) -> None:
    log = Log()
    high = worker(kind, log, "high", requires=("arm",), priority=1)

    async def first_body(ctx: Context) -> None:
        ctx.scheduler.schedule(high)
        while True:
            await ctx.tick()

    first = Command(first_body, name="first", on_end=end_logger(log, "first"))
    group = parallel(first, worker(kind, log, "b"))
    run = sched.schedule(group.requiring("arm").set_interrupted_behavior(SUSPEND))
    await sched.settle()
    await sched.tick()
    run.cancel()
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert log.of("first") == ["end SUSPENDED", "end INTERRUPTED"]
    assert log.of("b") == []


def _explode() -> None:
    raise Boom("start")


async def test_step_group_child_failing_in_its_start_stops_the_later_ones(
    sched: Scheduler,
) -> None:
    log = Log()
    group = race(worker("step", log, "a"), instant(_explode), worker("step", log, "c"))
    assert is_step_program(group)
    run = sched.schedule(group)
    await sched.settle()
    assert run.state is RunState.FAILED
    assert str(run.exception) == "start"
    assert ends(log, "a") == ["end INTERRUPTED"]
    assert log.of("c") == []


async def test_step_group_child_that_cannot_be_activated_fails_the_group(
    sched: Scheduler,
) -> None:
    class Unclonable(Command):
        def execute(self) -> None:
            pass

        def __copy__(self) -> Unclonable:
            raise Boom("copy")

    log = Log()
    group = parallel(worker("step", log, "a"), Unclonable())
    assert is_step_program(group)
    run = sched.schedule(group)
    await sched.settle()
    assert run.state is RunState.FAILED
    assert ends(log, "a") == ["end INTERRUPTED"]


# -- core regressions found while building compositions -------------------------------------------


async def test_regression_run_suspended_before_it_began_runs_normally_once_it_begins(
    sched: Scheduler,
) -> None:
    # A run suspended before its start segment kept `_paused` set when it later began, so the
    # driver held its first wake-up forever (and a step program saw itself suspended).
    log = Log()
    low = sched.schedule(
        worker("coroutine", log, "low", ticks=2, requires=("arm",), interrupted=SUSPEND)
    )
    high = sched.schedule(worker("coroutine", log, "high", ticks=1, requires=("arm",), priority=1))
    await sched.settle()
    assert low.state is RunState.SUSPENDED
    assert log.of("low") == []  # it never began: no hooks at all
    await sched.tick()  # high finishes; low begins
    assert high.state is RunState.FINISHED
    await sched.settle()
    assert log.of("low") == ["start"]
    await sched.tick()
    await sched.tick()
    assert low.state is RunState.FINISHED
    assert log.of("low") == ["start", "tick 1", "tick 2", "end NATURALLY"]


async def test_regression_step_program_woken_by_its_deadline_can_ask_for_every_tick(
    sched: Scheduler, clock: VirtualClock
) -> None:
    # A step program woken from the timer heap that then returned False ("every tick") was
    # dropped: it was neither on the timer heap nor among the programs stepped at each tick.
    ready = [False]
    run = sched.schedule(sequential(wait(1.0), wait_until(lambda: ready[0])))
    await sched.settle()
    clock.advance(1.0)
    await sched.tick()  # the wait ends; wait_until starts and asks for every tick
    assert run.state is RunState.RUNNING
    ready[0] = True
    await sched.tick()
    assert run.state is RunState.FINISHED


async def test_regression_body_suspended_before_its_task_ran_does_not_start_until_resumed(
    sched: Scheduler,
) -> None:
    # A coroutine run suspended after its task was spawned but before that task first ran
    # executed its start segment anyway, while SUSPENDED and alongside the run holding its
    # requirement.
    log = Log()
    high = worker("coroutine", log, "high", ticks=1, requires=("arm",), priority=1)
    low = worker("coroutine", log, "low", ticks=1, requires=("arm",), interrupted=SUSPEND)

    def displace(condition: EndCondition) -> None:
        sched.schedule(high)

    x = Command.build().named("x").set_end(displace)
    sched.schedule(x)
    await sched.settle()
    run = sched.schedule(low)  # low's start is queued first...
    sched.cancel(x)  # ...then x's end hook, which displaces low before its task runs
    await sched.settle()
    assert run.state is RunState.SUSPENDED
    assert log.of("low") == []  # it never began: no code, no hooks
    await sched.tick()  # high finishes; low begins
    await sched.settle()
    assert log.of("high") == ["start", "tick 1", "end NATURALLY"]
    assert log.of("low") == ["start"]
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("low") == ["start", "tick 1", "end NATURALLY"]


# -- regressions: children, hand-offs and ends of compositions -------------------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_tick_waits_for_a_childs_async_end_hook_and_the_hand_off_after_it(
    sched: Scheduler,
) -> None:
    # sequential(a, b): a ends at the first tick and its async end hook awaits. The tick used
    # to return while that hook was still running (it looked like a foreign await of the
    # composition's body), so b did not start in the tick in which a ended.
    log: list[str] = []

    async def a_body(ctx: Context) -> None:
        await ctx.tick()

    async def a_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        log.append("a end returned")

    async def b_body(ctx: Context) -> None:
        log.append("b start")
        await ctx.tick()

    a = Command(a_body, name="a", on_end=a_end)
    b = Command(b_body, name="b")
    sched.schedule(sequential(a, b))
    await sched.settle()
    await sched.tick()
    assert log == ["a end returned", "b start"]


async def test_child_failure_is_reported_when_its_group_is_cancelled_before_deciding(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    # A child of a parallel fails; its end hook cancels the group before the group decides.
    # The group ends INTERRUPTED (the cancel came first), and the child's exception used to
    # vanish: not raised, not reported.
    holder: dict[str, Command] = {}

    def boom() -> None:
        raise RuntimeError("intake jammed")

    async def quick(ctx: Context) -> None:
        return None

    faulty = (
        Command.build()
        .named("faulty")
        .set_start(boom)
        .set_end(lambda condition: sched.cancel(holder["group"]))
    )
    group = holder["group"] = parallel(Command(quick, name="quick"), faulty)
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        run = sched.schedule(group)
        assert await run.wait() is RunState.INTERRUPTED
    assert any("intake jammed" in record.getMessage() for record in caplog.records)


async def test_children_of_an_ended_group_run_no_slice_before_its_root_ends_them(
    clock: VirtualClock, anyio_backend: str
) -> None:
    # A suspended parallel of coroutine children is cancelled: the end wakes every held strand.
    # A child whose task ran before the group's root (trio picks the order at random) used to
    # run one more slice, INTERRUPTED. Repeated so that trio tries both orders.
    seen: list[str] = []

    def child(name: str, requirement: str) -> Command:
        async def body(ctx: Context) -> None:
            while True:
                await ctx.tick()
                seen.append(f"{name} {ctx.run_handle.state.name}")

        return Command(body, name=name, requires=requirement)

    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    for _ in range(12):
        async with Scheduler(period=None, clock=clock) as sched:
            group = parallel(child("a", "arm"), child("b", "claw"))
            run = sched.schedule(group.set_interrupted_behavior(InterruptedBehavior.SUSPEND))
            await sched.settle()
            await sched.tick()
            sched.schedule(Command(hold, name="bump", requires="arm", priority=1))
            await sched.settle()
            await sched.tick()  # the children are woken, and held
            seen.clear()
            run.cancel()
            assert await run.wait() is RunState.INTERRUPTED
        assert seen == []


@pytest.mark.parametrize("hooks", ["plain", "async"])
async def test_a_group_cancelled_by_its_childs_suspension_hook_gets_no_end_suspended_after_it(
    sched: Scheduler, hooks: str
) -> None:
    # Suspending a sequence calls its child's end(SUSPENDED), then its own. The child's hook
    # cancelled the sequence; the sequence's end(SUSPENDED) used to be called (or, async, awaited)
    # all the same, after the run had ended, and then its terminal end.
    log: list[tuple[str, EndCondition]] = []

    async def quick(ctx: Context) -> None:
        pass

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    def child_end(condition: EndCondition) -> None:
        log.append(("child", condition))
        if condition is EndCondition.SUSPENDED:
            sched.cancel(group)

    def group_end(condition: EndCondition) -> None:
        log.append(("group", condition))

    async def async_child_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        child_end(condition)

    async def async_group_end(condition: EndCondition) -> None:
        await anyio.lowlevel.checkpoint()
        group_end(condition)

    plain = hooks == "plain"
    group = (
        sequential(
            Command(quick, name="quick", requires="arm"),
            Command(forever, name="forever").set_end(child_end if plain else async_child_end),
        )
        .named("group")
        .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
        .set_end(group_end if plain else async_group_end)
    )
    run = sched.schedule(group)
    await sched.settle()
    taker = Command(forever, name="taker", requires="arm")
    sched.schedule(taker.set_conflict_behavior(ConflictBehavior.OVERRIDE))
    await sched.settle()
    assert run.state is RunState.INTERRUPTED
    assert log == [
        ("child", EndCondition.SUSPENDED),
        ("child", EndCondition.INTERRUPTED),
        ("group", EndCondition.INTERRUPTED),
    ]


async def test_step_sequence_starts_no_next_child_after_a_childs_end_hook_cancelled_it(
    sched: Scheduler,
) -> None:
    # A sequence of built commands runs inline in the tick. The first child finished and its end
    # hook cancelled the sequence; the sequence used to start the second child all the same,
    # after the run had ended.
    calls: list[str] = []

    def first_end(condition: EndCondition) -> None:
        calls.append(f"first end({condition.name})")
        sched.cancel(seq)

    first = (
        Command.build()
        .named("first")
        .set_execute(lambda: calls.append("first execute"))
        .set_done(lambda: True)
        .set_end(first_end)
    )
    second = (
        Command.build()
        .named("second")
        .set_start(lambda: calls.append("second start"))
        .set_execute(lambda: calls.append("second execute"))
    )
    seq = sequential(first, second).named("seq")
    run = sched.schedule(seq)
    await sched.settle()
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert calls == ["first execute", "first end(NATURALLY)"]


async def test_step_group_steps_no_other_child_after_a_childs_end_hook_cancelled_it(
    sched: Scheduler,
) -> None:
    # A parallel of built commands steps its children in order within the tick. The first child
    # finished and its end hook cancelled the group; the second child used to be stepped once
    # more in the same step, after the run had ended.
    calls: list[str] = []
    finish = [False]

    def first_end(condition: EndCondition) -> None:
        calls.append(f"first end({condition.name})")
        if condition is EndCondition.NATURALLY:
            sched.cancel(group)

    first = (
        Command.build()
        .named("first")
        .set_execute(lambda: calls.append("first execute"))
        .set_done(lambda: finish[0])
        .set_end(first_end)
    )
    second = (
        Command.build()
        .named("second")
        .set_execute(lambda: calls.append("second execute"))
        .set_end(lambda condition: calls.append(f"second end({condition.name})"))
    )
    group = parallel(first, second).named("group")
    run = sched.schedule(group)
    await sched.settle()
    await sched.tick()
    calls.clear()
    finish[0] = True
    await sched.tick()
    assert run.state is RunState.INTERRUPTED
    assert calls == ["first execute", "first end(NATURALLY)", "second end(INTERRUPTED)"]


# -- regressions: ctx.run starts no child it should not, and bounds nesting ------------------------
# Each test below is the smallest reproduction of a bug the stateful suite or the soak
# found, named for the bug (the comment in it says what used to happen).


async def test_ctx_run_starts_no_child_after_its_run_was_ended_in_the_same_slice(
    sched: Scheduler,
) -> None:
    log: list[str] = []

    async def child_body(ctx: Context) -> None:
        log.append("child start")

    child = Command(child_body, name="child")

    async def parent_body(ctx: Context) -> None:
        ctx.run_handle.cancel()  # ended in this slice...
        await ctx.run(child)  # ...so the child must not start

    run = sched.schedule(Command(parent_body, name="parent"))
    assert await run.wait() is RunState.INTERRUPTED
    assert log == []


async def test_ctx_run_starts_no_child_while_its_run_is_suspended(sched: Scheduler) -> None:
    log: list[str] = []

    async def child_body(ctx: Context) -> None:
        log.append(f"child start, parent {ctx.run_handle.state.name}")

    async def taker_body(ctx: Context) -> None:
        log.append("taker start")

    child = Command(child_body, name="child", requires="arm")
    taker = Command(taker_body, name="taker", requires="arm", priority=1)

    async def parent_body(ctx: Context) -> None:
        ctx.scheduler.schedule(taker)  # suspends this run, in this slice
        await ctx.run(child)

    parent = Command(
        parent_body, name="parent", requires="arm", interrupted=InterruptedBehavior.SUSPEND
    )
    run = sched.schedule(parent)
    await sched.settle()
    assert log == ["taker start"]  # taker finished at once; parent resumes at the next tick
    await sched.tick()
    assert log == ["taker start", "child start, parent RUNNING"]
    assert await run.wait() is RunState.FINISHED


async def test_lazy_that_returns_itself_fails_with_a_composition_error_not_a_recursion_error(
    sched: Scheduler,
) -> None:
    # The run used to fail with a RecursionError raised deep in the stack (again while it was
    # being handled). ctx.run now stops at a nesting depth no real routine reaches.
    box: dict[str, Command] = {}
    box["self"] = lazy(lambda: box["self"], requires="arm")
    run = sched.schedule(box["self"])
    assert await run.wait() is RunState.FAILED
    assert isinstance(run.exception, CompositionError)


async def test_a_wide_parallel_is_not_mistaken_for_deep_nesting(sched: Scheduler) -> None:
    async def child(ctx: Context) -> None:
        await ctx.run(Command(quick, name="leaf"))
        await ctx.tick()

    async def quick(ctx: Context) -> None:
        return None

    run = sched.schedule(parallel(*(Command(child, name=f"c{i}") for i in range(100))))
    await sched.settle()
    await sched.tick()
    assert await run.wait() is RunState.FINISHED
