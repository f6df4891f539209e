"""Requirement labels: readable and stable, never a memory address."""

from __future__ import annotations

import subprocess
import sys

import pytest

from ivy_async import Command, Context, RequirementError, RunState, Scheduler, lazy, wait
from ivy_async.events import requirement_label

pytestmark = pytest.mark.anyio


def test_a_plain_subsystem_is_labelled_by_its_class_numbered_from_the_second() -> None:
    class Elevator:
        pass

    first, second, third = Elevator(), Elevator(), Elevator()
    assert [requirement_label(r) for r in (first, second, third)] == [
        "Elevator",
        "Elevator#2",
        "Elevator#3",
    ]
    assert requirement_label(second) == "Elevator#2"  # the same object keeps its label


def test_numbers_follow_the_order_commands_require_them() -> None:
    class Wrist:
        pass

    left, right = Wrist(), Wrist()
    wait(1).requiring(right)
    wait(1).requiring(left)
    assert (requirement_label(right), requirement_label(left)) == ("Wrist", "Wrist#2")


def test_a_name_or_an_own_repr_wins_over_the_class_name() -> None:
    class Named:
        name = "claw"

    class Described:
        def __repr__(self) -> str:
            return "Described(port=3)"

    assert requirement_label(Named()) == "claw"
    assert requirement_label(Described()) == "Described(port=3)"
    assert requirement_label("shooter") == "shooter"
    assert requirement_label(("drive", 2)) == "('drive', 2)"


def test_numbering_is_per_class_not_per_class_name() -> None:
    def make() -> object:
        class Drivetrain:
            pass

        return Drivetrain()

    assert (requirement_label(make()), requirement_label(make())) == ("Drivetrain", "Drivetrain")


def test_objects_without_weak_references_are_labelled_too() -> None:
    class Compact:
        __slots__ = ()

    one, two = Compact(), Compact()
    assert (requirement_label(one), requirement_label(two)) == ("Compact", "Compact#2")
    assert requirement_label(one) == "Compact"


async def test_snapshots_name_plain_subsystems_without_addresses(sched: Scheduler) -> None:
    class Intake:
        pass

    intake = Intake()

    async def spin(ctx: Context) -> None:
        while True:
            await ctx.tick()

    sched.schedule(Command(spin, name="spin", requires=intake))
    await sched.settle()
    snap = sched.snapshot()
    [req] = [r for r in snap.requirements if r.requirement is intake]
    assert req.label == "Intake"
    assert snap.runs[0].requires == (req.label,)


def test_labels_are_the_same_in_every_run_of_a_program() -> None:
    program = (
        "from ivy_async import wait\n"
        "from ivy_async.events import requirement_label\n"
        "class Elevator: pass\n"
        "a, b = Elevator(), Elevator()\n"
        "wait(1).requiring(a, b)\n"
        "print(requirement_label(a), requirement_label(b))\n"
    )
    runs = {
        subprocess.run(
            [sys.executable, "-c", program], capture_output=True, text=True, check=True
        ).stdout
        for _ in range(2)
    }
    assert runs == {"Elevator Elevator#2\n"}


async def test_a_child_requiring_what_its_parent_lacks_is_named_by_its_label(
    sched: Scheduler,
) -> None:
    class Arm:
        name = "arm"

    class Claw:  # no name: labelled by its class
        pass

    arm, claw = Arm(), Claw()
    label = requirement_label(claw)
    errors: list[Exception] = []

    async def clumsy(ctx: Context) -> None:
        try:
            await ctx.run(wait(1).requiring(arm, claw, "wrist").named("grab"))
        except RequirementError as exc:
            errors.append(exc)

    sched.schedule(Command(clumsy, name="clumsy"))
    await sched.settle()
    (error,) = errors
    assert str(error) == (
        f"ctx.run('grab') in 'clumsy': the child requires 'wrist', {label}, arm, which 'clumsy' "
        "does not hold; add it with .requiring(...)"
    )
    assert "object at 0x" not in str(error)


async def test_lazy_names_an_undeclared_requirement_by_its_label(sched: Scheduler) -> None:
    class Arm:
        name = "arm"

    arm = Arm()
    run = sched.schedule(lazy(lambda: wait(1).requiring(arm)).named("later"))
    assert await run.wait() is RunState.FAILED
    assert isinstance(run.exception, RequirementError)
    assert "requires arm, which was not declared" in str(run.exception)
