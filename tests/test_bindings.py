"""Bindings, polled at step 1 of the tick: edges, actions, combinators, debounce, removal, scope.

The rules these tests check: docs/bindings.md.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import pytest

from ivy_async import (
    CommandTypeError,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyError,
    RunState,
    Scheduler,
    command,
)
from ivy_async._bindings import wiring
from ivy_async.testing import VirtualClock

from .helpers import Log, built, ticking

pytestmark = pytest.mark.anyio


class Button:
    """A button the test presses: a predicate that counts how often it was read."""

    def __init__(self, pressed: bool = False) -> None:
        self.pressed = pressed
        self.reads = 0

    def __call__(self) -> bool:
        self.reads += 1
        return self.pressed


# -- edges and actions ----------------------------------------------------------------------------


async def test_rise_schedules_on_the_rising_edge_only(sched: Scheduler) -> None:
    log, button = Log(), Button()
    cmd = ticking(log, "shoot", ticks=0)
    sched.bind(button).rise(cmd)
    await sched.tick()
    assert log.of("shoot") == []
    button.pressed = True
    await sched.tick()
    assert log.of("shoot") == ["start", "end NATURALLY"]
    await sched.tick()  # still held: no new edge
    assert log.of("shoot") == ["start", "end NATURALLY"]


async def test_a_predicate_true_at_the_first_poll_is_a_rising_edge(sched: Scheduler) -> None:
    log = Log()
    sched.bind(lambda: True).rise(ticking(log, "auto", ticks=0))
    await sched.tick()
    assert log.of("auto") == ["start", "end NATURALLY"]


async def test_a_bound_command_runs_its_first_slice_in_the_tick_that_read_the_button(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button(pressed=True)
    sched.bind(button).rise(ticking(log, "arm"))
    await sched.tick()
    assert log.of("arm") == ["start", "tick 1"]


async def test_fall_schedules_on_the_falling_edge_only(sched: Scheduler) -> None:
    log, button = Log(), Button(pressed=True)
    sched.bind(button).fall(ticking(log, "release", ticks=0))
    await sched.tick()
    await sched.tick()
    assert log.of("release") == []
    button.pressed = False
    await sched.tick()
    assert log.of("release") == ["start", "end NATURALLY"]
    await sched.tick()
    assert log.of("release") == ["start", "end NATURALLY"]


async def test_rise_to_fall_runs_while_held(sched: Scheduler) -> None:
    log, button = Log(), Button()
    intake = ticking(log, "intake")
    sched.bind(button).rise_to_fall(intake)
    button.pressed = True
    await sched.tick()
    await sched.tick()
    assert sched.is_scheduled(intake)
    button.pressed = False
    await sched.tick()
    assert not sched.is_scheduled(intake)
    assert log.of("intake") == ["start", "tick 1", "tick 2", "end INTERRUPTED"]


async def test_fall_to_rise_runs_while_released(sched: Scheduler) -> None:
    log, button = Log(), Button(pressed=True)
    idle = ticking(log, "idle")
    sched.bind(button).fall_to_rise(idle)
    await sched.tick()
    assert log.of("idle") == []
    button.pressed = False
    await sched.tick()
    assert sched.is_scheduled(idle)
    button.pressed = True
    await sched.tick()
    assert not sched.is_scheduled(idle)
    assert log.of("idle") == ["start", "tick 1", "end INTERRUPTED"]


@pytest.mark.parametrize("edge", ["rise", "fall"])
async def test_toggle_schedules_then_cancels_on_successive_edges(
    sched: Scheduler, edge: str
) -> None:
    log, button = Log(), Button()
    flywheel = ticking(log, "flywheel")
    binding = sched.bind(button)
    (binding.toggle_rise if edge == "rise" else binding.toggle_fall)(flywheel)

    async def press_and_release() -> None:
        button.pressed = True
        await sched.tick()
        button.pressed = False
        await sched.tick()

    await press_and_release()
    assert sched.is_scheduled(flywheel)
    await press_and_release()
    assert not sched.is_scheduled(flywheel)
    await press_and_release()
    assert sched.is_scheduled(flywheel)
    assert log.of("flywheel").count("start") == 2
    assert log.of("flywheel").count("end INTERRUPTED") == 1


async def test_toggle_cancels_a_run_scheduled_elsewhere(sched: Scheduler) -> None:
    log, button = Log(), Button()
    flywheel = ticking(log, "flywheel")
    sched.bind(button).toggle_rise(flywheel)
    run = sched.schedule(flywheel)
    button.pressed = True
    await sched.tick()
    assert run.state is RunState.INTERRUPTED


async def test_rise_to_fall_does_not_cancel_a_later_run_it_did_not_start(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button()
    spin = ticking(log, "spin", ticks=1)
    sched.bind(button).rise_to_fall(spin)
    button.pressed = True
    await sched.tick()
    await sched.tick()  # the bound run finishes on its own while the button is held
    assert not sched.is_scheduled(spin)
    other = sched.schedule(spin)  # someone else runs the same command
    button.pressed = False
    await sched.tick()  # the fall is polled, then the other run finishes its one tick
    assert other.state is RunState.FINISHED
    assert "end INTERRUPTED" not in log.of("spin")


async def test_several_commands_on_one_edge_are_scheduled_in_bind_order(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button(pressed=True)
    first = built(log, "first", done_after=1)
    second = built(log, "second", done_after=1)
    third = built(log, "third", done_after=1)
    sched.bind(button).rise(first).rise(second).rise(third)
    await sched.tick()
    starts = [who for who, what in log.entries if what == "start"]
    assert starts == ["first", "second", "third"]


async def test_bind_order_decides_between_commands_that_want_one_requirement(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button(pressed=True)
    older = ticking(log, "older", requires=("arm",))
    newer = ticking(log, "newer", requires=("arm",), conflict=ConflictBehavior.OVERRIDE)
    sched.bind(button).rise(older)
    sched.bind(button).rise(newer)
    await sched.tick()
    assert sched.holder("arm") is sched.run_of(newer)
    assert log.of("older") == []  # displaced before its body ever began: no hooks at all


async def test_bindings_are_polled_in_registration_order(sched: Scheduler) -> None:
    order: list[str] = []

    def reader(name: str) -> Callable[[], bool]:
        def read() -> bool:
            order.append(name)
            return False

        return read

    for name in ("first", "second", "third"):
        sched.bind(reader(name))
    await sched.tick()
    assert order == ["first", "second", "third"]


async def test_a_binding_reads_as_its_value_at_the_last_poll(sched: Scheduler) -> None:
    button = Button()
    binding = sched.bind(button)
    button.pressed = True
    assert binding() is False  # not polled yet
    await sched.tick()
    assert binding() is True
    assert binding.value is True


# -- combinators ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("op", "table"),
    [
        ("&", [False, False, False, True]),
        ("|", [False, True, True, True]),
        ("^", [False, True, True, False]),
    ],
)
async def test_binary_combinators_follow_their_truth_table(
    sched: Scheduler, op: str, table: list[bool]
) -> None:
    left, right = Button(), Button()
    a, b = sched.bind(left), sched.bind(right)
    combined = {"&": a & b, "|": a | b, "^": a ^ b}[op]
    seen = []
    for left.pressed, right.pressed in [(False, False), (False, True), (True, False), (True, True)]:
        await sched.tick()
        seen.append(combined())
    assert seen == table


async def test_not_is_true_while_the_binding_is_false(sched: Scheduler) -> None:
    log, button = Log(), Button()
    released = ~sched.bind(button)
    released.rise(ticking(log, "idle", ticks=0))
    await sched.tick()  # ~False is True at the first poll: a rising edge
    assert log.of("idle") == ["start", "end NATURALLY"]
    button.pressed = True
    await sched.tick()
    assert released() is False


async def test_a_combination_acts_on_its_own_edges(sched: Scheduler) -> None:
    log, shift, a = Log(), Button(), Button()
    climb = ticking(log, "climb", ticks=0)
    (sched.bind(shift) & sched.bind(a)).rise(climb)
    a.pressed = True
    await sched.tick()
    assert log.of("climb") == []
    shift.pressed = True
    await sched.tick()
    assert log.of("climb") == ["start", "end NATURALLY"]


async def test_a_binding_combines_with_a_plain_predicate_on_either_side(
    sched: Scheduler,
) -> None:
    button, enabled = Button(pressed=True), [False]
    left = sched.bind(button) & (lambda: enabled[0])
    right = (lambda: enabled[0]) | sched.bind(button)
    await sched.tick()
    assert (left(), right()) == (False, True)
    enabled[0] = True
    await sched.tick()
    assert (left(), right()) == (True, True)


async def test_a_predicate_is_read_once_per_tick_however_many_bindings_use_it(
    sched: Scheduler,
) -> None:
    button, other = Button(), Button()
    a = sched.bind(button)
    b = sched.bind(other)
    _ = (a & b) | ~a
    _ = (a ^ b).debounce(0.1)
    await sched.tick()
    await sched.tick()
    assert (button.reads, other.reads) == (2, 2)


async def test_combining_bindings_of_two_schedulers_is_a_value_error(
    sched: Scheduler, clock: VirtualClock
) -> None:
    async with Scheduler(period=None, clock=clock) as other:
        with pytest.raises(ValueError, match="different schedulers"):
            _ = sched.bind(Button()) & other.bind(Button())


async def test_combining_with_a_non_predicate_is_a_type_error(sched: Scheduler) -> None:
    with pytest.raises(TypeError, match=r"expected a Binding or a predicate.*got 3"):
        _ = sched.bind(Button()) & 3  # type: ignore[operator]


# -- debounce -------------------------------------------------------------------------------------


async def _tick_for(sched: Scheduler, clock: VirtualClock, seconds: float) -> None:
    for _ in range(round(seconds / 0.02)):
        clock.advance(0.02)
        await sched.tick()


async def test_debounce_waits_until_the_value_has_lasted(
    sched: Scheduler, clock: VirtualClock
) -> None:
    log, button = Log(), Button()
    sched.bind(button).debounce(0.1).rise(ticking(log, "stop", ticks=0))
    button.pressed = True
    await sched.tick()  # t = 0: the press is first seen
    await _tick_for(sched, clock, 0.08)
    assert log.of("stop") == []
    await _tick_for(sched, clock, 0.02)  # t = 0.1
    assert log.of("stop") == ["start", "end NATURALLY"]


async def test_debounce_ignores_a_blip_shorter_than_its_time(
    sched: Scheduler, clock: VirtualClock
) -> None:
    button = Button()
    debounced = sched.bind(button).debounce(0.1)
    button.pressed = True
    await _tick_for(sched, clock, 0.06)
    button.pressed = False
    await _tick_for(sched, clock, 0.2)
    button.pressed = True
    await _tick_for(sched, clock, 0.06)
    assert debounced() is False


async def test_debounce_delays_the_release_too_by_default(
    sched: Scheduler, clock: VirtualClock
) -> None:
    button = Button(pressed=True)
    debounced = sched.bind(button).debounce(0.1)
    await _tick_for(sched, clock, 0.2)
    assert debounced() is True
    button.pressed = False
    await _tick_for(sched, clock, 0.06)
    assert debounced() is True
    await _tick_for(sched, clock, 0.06)
    assert debounced() is False


async def test_debounce_on_rise_only_releases_at_once(
    sched: Scheduler, clock: VirtualClock
) -> None:
    button = Button(pressed=True)
    debounced = sched.bind(button).debounce(0.1, edge="rise")
    await _tick_for(sched, clock, 0.2)
    button.pressed = False
    await _tick_for(sched, clock, 0.02)
    assert debounced() is False


async def test_debounce_on_fall_only_presses_at_once(sched: Scheduler, clock: VirtualClock) -> None:
    button = Button(pressed=True)
    debounced = sched.bind(button).debounce(0.1, edge="fall")
    await sched.tick()
    assert debounced() is True
    button.pressed = False
    await _tick_for(sched, clock, 0.04)
    assert debounced() is True


async def test_debounce_rejects_a_negative_time_and_an_unknown_edge(sched: Scheduler) -> None:
    binding = sched.bind(Button())
    with pytest.raises(ValueError, match=r"must be >= 0, got -1"):
        binding.debounce(-1)
    with pytest.raises(ValueError, match=r"edge must be 'both', 'rise' or 'fall', got 'up'"):
        binding.debounce(0.1, edge="up")  # type: ignore[arg-type]


# -- removal --------------------------------------------------------------------------------------


async def test_a_removed_binding_acts_no_more(sched: Scheduler) -> None:
    log, button = Log(), Button()
    binding = sched.bind(button).rise(ticking(log, "shoot", ticks=0))
    binding.remove()
    button.pressed = True
    await sched.tick()
    assert log.of("shoot") == []
    assert binding.removed
    assert binding not in wiring(sched).bindings
    binding.remove()  # idempotent


async def test_removing_a_binding_cancels_the_while_held_run_it_started(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button(pressed=True)
    intake, shooter = ticking(log, "intake"), ticking(log, "shooter")
    binding = sched.bind(button).rise_to_fall(intake).rise(shooter)
    await sched.tick()
    binding.remove()
    await sched.settle()
    assert log.of("intake")[-1] == "end INTERRUPTED"
    assert sched.is_scheduled(shooter)  # a plain rise is fire-and-forget


async def test_actions_cannot_be_added_to_a_removed_binding(sched: Scheduler) -> None:
    binding = sched.bind(Button())
    binding.remove()
    with pytest.raises(IvyError, match="was removed"):
        binding.rise(ticking(Log(), "late"))


async def test_a_combination_keeps_reading_a_removed_part(sched: Scheduler) -> None:
    left, right = Button(pressed=True), Button(pressed=True)
    a = sched.bind(left)
    both = a & sched.bind(right)
    a.remove()
    await sched.tick()
    assert both() is True


# -- bindings scoped to a command -----------------------------------------------------------------


async def test_a_command_scoped_binding_acts_while_its_run_runs_and_goes_with_it(
    sched: Scheduler,
) -> None:
    log, button, done = Log(), Button(), [False]
    spin = ticking(log, "spin")

    @command
    async def intake_mode(ctx: Context) -> None:
        ctx.bind(button).rise_to_fall(spin)
        await ctx.wait_until(lambda: done[0])

    mode = sched.schedule(intake_mode)
    await sched.tick()
    button.pressed = True
    await sched.tick()
    assert sched.is_scheduled(spin)
    done[0] = True
    await sched.tick()  # the mode ends in this tick
    assert mode.state is RunState.FINISHED
    await sched.tick()  # first poll after the end: the binding goes, and its run with it
    assert not sched.is_scheduled(spin)
    assert log.of("spin")[-1] == "end INTERRUPTED"
    assert wiring(sched).bindings == []


async def test_a_scoped_binding_is_not_polled_while_its_run_is_suspended(
    sched: Scheduler,
) -> None:
    log, button = Log(), Button()
    reads_while_suspended = []
    shoot = ticking(log, "shoot", ticks=0)

    @command(requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    async def aim(ctx: Context) -> None:
        ctx.bind(button).rise(shoot)
        while True:
            await ctx.tick()

    sched.schedule(aim)
    await sched.tick()
    takeover = sched.schedule(ticking(log, "climb", requires=("arm",), priority=5))
    await sched.settle()
    button.pressed = True
    before = button.reads
    await sched.tick()
    reads_while_suspended.append(button.reads - before)
    assert log.of("shoot") == []
    takeover.cancel()  # aim resumes
    await sched.settle()
    await sched.tick()
    assert reads_while_suspended == [0]
    assert log.of("shoot") == ["start", "end NATURALLY"]  # the press is seen on resumption


async def test_a_combination_with_a_scoped_part_is_scoped_too(sched: Scheduler) -> None:
    outer, inner = Button(pressed=True), Button(pressed=True)
    made = []

    @command
    async def mode(ctx: Context) -> None:
        made.append(sched.bind(outer) & ctx.bind(inner))

    await sched.settle()
    sched.schedule(mode)
    await sched.settle()
    await sched.tick()
    assert made[0].removed
    assert made[0] not in wiring(sched).bindings


async def test_ctx_bind_of_an_existing_binding_scopes_its_condition(sched: Scheduler) -> None:
    log, button = Log(), Button()
    shared = sched.bind(button)
    shoot = ticking(log, "shoot", ticks=0)
    finish = [False]

    @command
    async def mode(ctx: Context) -> None:
        ctx.bind(shared).rise(shoot)
        await ctx.wait_until(lambda: finish[0])

    sched.schedule(mode)
    await sched.tick()
    button.pressed = True
    await sched.tick()
    assert log.of("shoot") == ["start", "end NATURALLY"]
    assert not shared.removed


# -- predicates that fail -------------------------------------------------------------------------


async def test_a_raising_predicate_reads_false_is_reported_once_and_the_loop_goes_on(
    sched: Scheduler, caplog: pytest.LogCaptureFixture
) -> None:
    log, healthy = Log(), Button(pressed=True)
    broken = [True]

    def flaky() -> bool:
        if broken[0]:
            raise OSError("sensor unplugged")
        return True

    flaky_binding = sched.bind(flaky).rise(ticking(log, "on_flaky", ticks=0))
    sched.bind(healthy).rise(ticking(log, "on_healthy", ticks=0))
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        await sched.tick()
        await sched.tick()
    errors = [r for r in caplog.records if "sensor unplugged" in r.getMessage()]
    assert len(errors) == 1
    assert "flaky" in errors[0].getMessage()
    assert flaky_binding() is False
    assert log.of("on_healthy") == ["start", "end NATURALLY"]
    broken[0] = False
    await sched.tick()
    assert log.of("on_flaky") == ["start", "end NATURALLY"]


async def test_a_raising_predicate_propagates_with_propagate_failures(
    clock: VirtualClock,
) -> None:
    def broken() -> bool:
        raise OSError("sensor unplugged")

    async with Scheduler(period=None, clock=clock, propagate_failures=True) as sched:
        sched.bind(broken)
        with pytest.raises(OSError, match="sensor unplugged"):
            await sched.tick()


# -- bad input ------------------------------------------------------------------------------------


async def test_bind_needs_a_callable(sched: Scheduler) -> None:
    with pytest.raises(TypeError, match=r"Scheduler.bind: pred must be callable, got True"):
        sched.bind(True)  # type: ignore[arg-type]


async def test_an_action_needs_a_command(sched: Scheduler) -> None:
    with pytest.raises(CommandTypeError, match=r"^Binding.rise: expected a Command, got 'arm'"):
        sched.bind(Button()).rise("arm")  # type: ignore[arg-type]


async def test_binding_a_binding_of_another_scheduler_is_a_value_error(
    sched: Scheduler, clock: VirtualClock
) -> None:
    async with Scheduler(period=None, clock=clock) as other:
        foreign = other.bind(Button())
    with pytest.raises(ValueError, match="belongs to another scheduler"):
        sched.bind(foreign)


async def test_bindings_can_be_made_before_the_scheduler_starts(clock: VirtualClock) -> None:
    log = Log()
    sched = Scheduler(period=None, clock=clock)
    sched.bind(lambda: True).rise(ticking(log, "auto", ticks=0))
    async with sched:
        await sched.tick()
    assert log.of("auto") == ["start", "end NATURALLY"]
    with pytest.raises(IvyError, match="has stopped"):
        sched.bind(lambda: True)


async def test_binding_repr_names_the_condition_and_its_actions(sched: Scheduler) -> None:
    def trigger_pulled() -> bool:
        return False

    binding = sched.bind(trigger_pulled).rise(ticking(Log(), "shoot"))
    assert repr(binding) == "<Binding 'trigger_pulled' [rise(shoot)]>"
    assert (~binding).name == "~trigger_pulled"


async def test_hooks_see_the_interrupted_end_of_a_released_while_held_run(
    sched: Scheduler,
) -> None:
    ends: list[EndCondition] = []
    button = Button(pressed=True)

    @command(on_end=ends.append)
    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    sched.bind(button).rise_to_fall(hold)
    await sched.tick()
    button.pressed = False
    await sched.tick()
    assert ends == [EndCondition.INTERRUPTED]


async def test_binding_a_binding_again_returns_it(sched: Scheduler) -> None:
    binding = sched.bind(Button())
    assert sched.bind(binding) is binding


async def test_a_binding_removed_by_its_own_action_stops_at_once(sched: Scheduler) -> None:
    log, button = Log(), Button(pressed=True)
    first, second = ticking(log, "first", ticks=0), ticking(log, "second", ticks=0)
    binding = sched.bind(button).rise(first).rise(second)

    def remove_on_first(event: object) -> None:  # an event subscriber is user code, too
        if getattr(getattr(event, "run", None), "command", None) is first:
            binding.remove()

    sched.events.subscribe(remove_on_first)
    await sched.tick()
    assert log.of("first") == ["start", "end NATURALLY"]
    assert log.of("second") == []
