"""Commands: commands are immutable values; the builder, the decorator and the class API.

The rules these tests check: docs/commands.md.
"""

from __future__ import annotations

import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    CommandTypeError,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyTypeError,
    RequirementError,
    RunState,
    Scheduler,
    command,
)

from .helpers import Log

pytestmark = pytest.mark.anyio


async def _noop(ctx: Context) -> None:
    pass


def test_decorator_bare_and_with_options() -> None:
    @command
    async def intake(ctx: Context) -> None:
        pass

    @command(requires=("arm",), priority=2, interrupted=InterruptedBehavior.SUSPEND)
    async def raise_arm(ctx: Context) -> None:
        pass

    assert intake.name == "intake"
    assert intake.requires == frozenset()
    assert raise_arm.name == "raise_arm"
    assert raise_arm.requires == frozenset({"arm"})
    assert raise_arm.priority == 2
    assert raise_arm.interrupted is InterruptedBehavior.SUSPEND


def test_defaults() -> None:
    cmd = Command(_noop)
    assert cmd.priority == 0
    assert cmd.interrupted is InterruptedBehavior.END
    assert cmd.blocked is BlockedBehavior.CANCEL
    assert cmd.conflict is ConflictBehavior.OVERRIDE


def test_builder_methods_return_new_commands() -> None:
    base = Command.build()
    changed = (
        base.requiring("arm")
        .set_priority(3)
        .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
        .set_blocked_behavior(BlockedBehavior.QUEUE)
        .set_conflict_behavior(ConflictBehavior.CANCEL)
        .named("arm up")
    )
    assert base.requires == frozenset()
    assert base.priority == 0
    assert base.name == "built"
    assert changed.requires == frozenset({"arm"})
    assert (changed.priority, changed.name) == (3, "arm up")
    assert changed.interrupted is InterruptedBehavior.SUSPEND
    assert changed.blocked is BlockedBehavior.QUEUE
    assert changed.conflict is ConflictBehavior.CANCEL


def test_requiring_adds_and_never_removes() -> None:
    cmd = Command(_noop, requires=("arm",)).requiring("wrist")
    assert cmd.requires == frozenset({"arm", "wrist"})


def test_built_name_comes_from_its_functions() -> None:
    def spin_intake() -> None:
        pass

    assert Command.build().set_execute(spin_intake).name == "spin_intake"


def test_lifecycle_setters_are_for_built_commands_only() -> None:
    with pytest.raises(IvyTypeError, match="set_execute applies to built commands"):
        Command(_noop, name="drive").set_execute(lambda: None)


def test_lifecycle_functions_must_be_plain() -> None:
    async def execute() -> None:
        pass

    with pytest.raises(IvyTypeError, match="is an async function"):
        Command.build().set_execute(execute)


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"priority": True}, IvyTypeError, r"priority must be an int, got True"),
        ({"priority": 1.5}, IvyTypeError, r"priority must be an int, got 1.5"),
        ({"requires": [["a"]]}, RequirementError, r"requirement \['a'\] \(list\) is not hashable"),
        ({"interrupted": "END"}, IvyTypeError, r"interrupted must be one of .* got 'END'"),
        ({"blocked": ConflictBehavior.QUEUE}, IvyTypeError, r"blocked must be one of"),
        ({"on_end": 3}, IvyTypeError, r"on_end must be callable, got 3"),
        ({"name": ""}, IvyTypeError, r"name must be a non-empty str"),
    ],
)
def test_bad_options_fail_at_once(kwargs: dict[str, object], error: type, pattern: str) -> None:
    with pytest.raises(error, match=pattern):
        Command(_noop, **kwargs)  # type: ignore[arg-type]


def test_body_must_be_async() -> None:
    def body(ctx: Context) -> None:
        pass

    with pytest.raises(IvyTypeError, match="is not an async function"):
        Command(body)  # type: ignore[arg-type]


async def test_schedule_rejects_non_commands(sched: Scheduler) -> None:
    with pytest.raises(CommandTypeError, match=r"Scheduler.schedule: expected a Command, got 42"):
        sched.schedule(42)  # type: ignore[arg-type]


async def test_each_run_gets_fresh_coroutine_state(sched: Scheduler) -> None:
    seen: list[int] = []

    async def body(ctx: Context) -> None:
        count = 0
        count += 1
        seen.append(count)

    cmd = Command(body)
    for _ in range(3):
        await sched.schedule(cmd).wait()
    assert seen == [1, 1, 1]


# -- the class API -------------------------------------------------------------------------------


class RaiseArm(Command):
    """A team's class-style command (start/execute/done/end)."""

    def __init__(self, log: Log, target: int) -> None:
        self.log = log
        self.target = target
        super().__init__(requires=("arm",), priority=1)

    def start(self) -> None:
        self.height = 0  # per-run state: lives on the run's own copy
        self.log.add("raise", "start")

    def execute(self) -> None:
        self.height += 1

    def done(self) -> bool:
        return self.height >= self.target

    def end(self, condition: EndCondition) -> None:
        self.log.add("raise", f"end {condition.name} at {self.height}")


class Patrol(Command):
    """A class-style command written as a coroutine."""

    def __init__(self, log: Log) -> None:
        self.log = log
        super().__init__(requires=("drive",), interrupted=InterruptedBehavior.SUSPEND)

    async def run(self, ctx: Context) -> None:
        self.log.add("patrol", "start")
        await ctx.tick()
        self.log.add("patrol", "done")

    def resume(self) -> None:
        self.log.add("patrol", "resume")


async def test_class_api_lifecycle(sched: Scheduler) -> None:
    log = Log()
    cmd = RaiseArm(log, target=2)
    assert cmd.name == "RaiseArm"
    assert cmd.priority == 1
    run = sched.schedule(cmd)
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("raise") == ["start", "end NATURALLY at 2"]
    assert not hasattr(cmd, "height")  # the command object itself holds no run state


async def test_class_api_coroutine_and_resume(sched: Scheduler) -> None:
    log = Log()
    run = sched.schedule(Patrol(log))
    await sched.settle()

    async def take(ctx: Context) -> None:
        pass

    sched.schedule(Command(take, requires=("drive",), priority=3))
    await sched.settle()
    await sched.tick()
    await sched.tick()
    assert run.state is RunState.FINISHED
    assert log.of("patrol") == ["start", "resume", "done"]


def test_class_api_builder_methods_keep_the_class() -> None:
    cmd = RaiseArm(Log(), 1).set_priority(7)
    assert isinstance(cmd, RaiseArm)
    assert cmd.priority == 7


def test_class_api_needs_run_or_lifecycle() -> None:
    class Empty(Command):
        pass

    with pytest.raises(IvyTypeError, match="needs a body"):
        Empty()


def test_repr_names_the_command() -> None:
    assert repr(Command(_noop, name="aim", priority=2)) == "<Command 'aim' priority=2>"
