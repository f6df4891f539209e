"""Decisions never depend on hash order or object addresses.

The same program, with the same clock, makes the same decisions in every process and on both
backends: which run a newcomer is queued behind, which holder rejected it, the order in which
one newcomer suspends several holders. A run's requirements are walked in the order they were
declared (duplicates dropped), never in the hash order of a set: string hashes change with
``PYTHONHASHSEED`` and an object's hash is its address.

The busy scenario (12 commands over 5 requirements, mixed priorities, QUEUE and SUSPEND,
cancels and a ``cancel_all``) is made by a seeded ``random.Random``, so it is one fixed program.
It runs in child processes under five hash seeds, with string requirements and with subsystem
objects (whose addresses each child shifts on purpose), on asyncio and trio; every event stream
(each event's text, with its time and kind) must be byte-identical on asyncio. trio runs each
batch of woken tasks in a random order, on purpose, so bodies that return in the same tick's
slices report their natural ends in that order: trio's streams, and asyncio's against trio's, are
compared with each such block of same-instant natural ends sorted (`canonical`); every decision
and every other event is compared in order. The same children also run
the string scenario with requirements walked as a plain frozenset walks them: those streams
differ between seeds, which shows the scenario does reach the ties that hash order would decide.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import subprocess
import sys
from collections.abc import Hashable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import anyio
import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    ConflictBehavior,
    Context,
    InterruptedBehavior,
    Run,
    Scheduler,
)
from ivy_async._requirements import Requirements
from ivy_async.events import Event, Suspended, Tick
from ivy_async.testing import VirtualClock

SEEDS = ("0", "1", "2", "3", "4")
BACKENDS = ("asyncio", "trio")
TICKS = 40
CHILD_TIMEOUT = 120  # seconds for one child's eight scenarios on a loaded machine


class Part:
    """A subsystem object: hashed by its address, as a user's subsystem class is."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return f"<Part {self.name}>"


def render(event: Event) -> str:
    """One line per event: its time, kind and text (a tick's duration is real time: left out)."""
    if isinstance(event, Tick):
        return f"{event.time:.2f} Tick {event.tick}"
    return f"{event.time:.2f} {type(event).__name__}: {event}"


def canonical(lines: list[str]) -> list[str]:
    """``lines`` with each block of natural ends at one instant sorted (trio's wake order)."""
    out: list[str] = []
    for (_, natural), block in itertools.groupby(
        lines, key=lambda line: (line.split()[0], " Ended: " in line and line.endswith(" finished"))
    ):
        rows = list(block)
        out.extend(sorted(rows) if natural else rows)
    return out


def busy_program(reqs: list[Hashable]) -> tuple[list[Command], random.Random]:
    """Twelve commands over ``reqs``, each requiring one to three of them in a random order."""
    rng = random.Random(2026)
    commands = []
    for i in range(12):
        chosen = rng.sample(reqs, rng.randint(1, 3))
        ticks = rng.randint(1, 6)

        async def body(ctx: Context, ticks: int = ticks) -> None:
            for _ in range(ticks):
                await ctx.tick()

        commands.append(
            Command(
                body,
                name=f"c{i}",
                requires=chosen,
                priority=rng.choice((0, 1, 1, 2)),
                interrupted=rng.choice((InterruptedBehavior.END, InterruptedBehavior.SUSPEND)),
                blocked=rng.choice((BlockedBehavior.CANCEL, BlockedBehavior.QUEUE)),
                conflict=rng.choice(
                    (ConflictBehavior.CANCEL, ConflictBehavior.QUEUE, ConflictBehavior.OVERRIDE)
                ),
            )
        )
    return commands, rng


async def busy_scenario(reqs: list[Hashable]) -> list[str]:
    """Run the busy program on a manually ticked scheduler; return its event stream."""
    commands, rng = busy_program(reqs)
    seen: list[str] = []
    clock = VirtualClock()
    live: list[Run] = []
    async with Scheduler(period=None, clock=clock, stall_threshold=None) as sched:
        sched.events.subscribe(lambda event: seen.append(render(event)))
        for t in range(TICKS):
            for _ in range(rng.randint(1, 3)):
                live.append(sched.schedule(rng.choice(commands)))
            if rng.random() < 0.2:
                rng.choice(live).cancel()
            if t == TICKS // 2:
                sched.cancel_all()
            await sched.settle()
            clock.advance(0.02)
            await sched.tick()
    return seen


NAMES = ("arm", "drive", "intake", "shooter", "climber")


def strings() -> list[Hashable]:
    return list(NAMES)


def objects() -> list[Hashable]:
    # Shift this process's addresses by an amount of its own, so that a decision that followed
    # addresses (an object's hash) would differ from one child to the next.
    padding = [object() for _ in range(int(os.environ.get("PYTHONHASHSEED", "0")) * 97 + 13)]
    parts: list[Hashable] = [Part(name) for name in NAMES]
    del padding
    return parts


@contextmanager
def walked_in_hash_order() -> Iterator[None]:
    """Walk requirements as a plain frozenset does (the behaviour this module guards against):
    requirements made meanwhile keep their members in hash order, both when iterated and in the
    ``declared`` tuple the arbiter walks."""
    own_iter, own_new = Requirements.__iter__, Requirements.__new__

    def hash_ordered(cls: type[Requirements], members: Iterable[Hashable] = ()) -> Requirements:
        self = frozenset.__new__(cls, members)
        self.declared = tuple(frozenset.__iter__(self))
        return self

    Requirements.__iter__ = frozenset.__iter__  # type: ignore[method-assign]
    Requirements.__new__ = hash_ordered  # type: ignore[method-assign]
    try:
        yield
    finally:
        Requirements.__iter__ = own_iter  # type: ignore[method-assign]
        Requirements.__new__ = own_new  # type: ignore[method-assign]


def child_main() -> None:
    """In a child process: every scenario's event stream, as JSON on stdout."""
    out: dict[str, list[str]] = {}
    for kind, make in (("strings", strings), ("objects", objects)):
        for backend in BACKENDS:
            out[f"{kind}-{backend}"] = anyio.run(busy_scenario, make(), backend=backend)
    with walked_in_hash_order():
        out["strings-hash-order"] = anyio.run(busy_scenario, strings(), backend="asyncio")
    json.dump(out, sys.stdout)


def run_child(seed: str) -> dict[str, list[str]]:
    env = {**os.environ, "PYTHONHASHSEED": seed}
    done = subprocess.run(
        [sys.executable, str(Path(__file__).resolve())],
        env=env,
        capture_output=True,
        text=True,
        timeout=CHILD_TIMEOUT,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    result: dict[str, list[str]] = json.loads(done.stdout)
    return result


@pytest.fixture(scope="module")
def streams() -> dict[str, dict[str, list[str]]]:
    """Every child's streams, by hash seed (the children run once for the module)."""
    return {seed: run_child(seed) for seed in SEEDS}


@pytest.mark.parametrize("kind", ["strings", "objects"])
def test_the_event_stream_is_the_same_under_every_hash_seed_and_backend(
    streams: dict[str, dict[str, list[str]]], kind: str
) -> None:
    reference = streams[SEEDS[0]][f"{kind}-asyncio"]
    assert len(reference) > 150  # a busy scenario, not an idle one
    for word in ("queued behind", "suspended by", "rejected:", "resumed", "interrupted by"):
        assert any(word in line for line in reference), word
    for seed in SEEDS:
        assert streams[seed][f"{kind}-asyncio"] == reference, seed
        assert canonical(streams[seed][f"{kind}-trio"]) == canonical(reference), seed


def test_strings_and_objects_make_the_same_decisions(
    streams: dict[str, dict[str, list[str]]],
) -> None:
    by_name = streams[SEEDS[0]]["strings-asyncio"]
    by_object = streams[SEEDS[0]]["objects-asyncio"]
    assert len(by_name) == len(by_object)
    # The texts differ only where they name a requirement (a label, not a string).
    assert [line.partition(":")[0] for line in by_name] == [
        line.partition(":")[0] for line in by_object
    ]


def test_the_scenario_reaches_decisions_that_hash_order_would_change(
    streams: dict[str, dict[str, list[str]]],
) -> None:
    walked_by_hash = {tuple(streams[seed]["strings-hash-order"]) for seed in SEEDS}
    assert len(walked_by_hash) > 1


# -- the picks follow the declared order, in process ------------------------------------------


def _holding(name: str, req: Hashable, priority: int = 1, **options: object) -> Command:
    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(body, name=name, requires=(req,), priority=priority, **options)  # type: ignore[arg-type]


def _wanting(order: tuple[Hashable, ...], **options: object) -> Command:
    async def body(ctx: Context) -> None:
        await ctx.tick()

    return Command(body, name="newcomer", requires=order, priority=1, **options)  # type: ignore[arg-type]


ORDERS = [("a", "b", "c"), ("c", "a", "b"), ("b", "c", "a"), ("c", "b", "a")]


@pytest.mark.anyio
@pytest.mark.parametrize("order", ORDERS)
async def test_queued_behind_the_holder_of_its_first_declared_requirement(
    sched: Scheduler, order: tuple[str, ...]
) -> None:
    holders = {req: sched.schedule(_holding(f"holds {req}", req)) for req in "abc"}
    run = sched.schedule(_wanting(order, conflict=ConflictBehavior.QUEUE))
    assert run.blocked_by is holders[order[0]]
    sched.cancel_all()


@pytest.mark.anyio
@pytest.mark.parametrize("order", ORDERS)
async def test_rejected_by_the_holder_of_its_first_declared_requirement(
    sched: Scheduler, order: tuple[str, ...]
) -> None:
    holders = {req: sched.schedule(_holding(f"holds {req}", req)) for req in "abc"}
    run = sched.schedule(_wanting(order, conflict=ConflictBehavior.CANCEL))
    assert run.blocked_by is holders[order[0]]
    sched.cancel_all()


@pytest.mark.anyio
async def test_the_highest_priority_holder_is_blocked_by_whatever_the_declared_order(
    sched: Scheduler,
) -> None:
    sched.schedule(_holding("holds a", "a", priority=1))
    top = sched.schedule(_holding("holds b", "b", priority=3))
    sched.schedule(_holding("holds c", "c", priority=1))
    run = sched.schedule(_wanting(("a", "b", "c"), blocked=BlockedBehavior.QUEUE))
    assert run.blocked_by is top
    sched.cancel_all()


@pytest.mark.anyio
@pytest.mark.parametrize("order", ORDERS)
async def test_holders_are_suspended_in_the_declared_order(
    sched: Scheduler, order: tuple[str, ...]
) -> None:
    suspended: list[str] = []
    sched.events.subscribe(lambda e: suspended.append(e.name), Suspended)
    for req in "abc":
        sched.schedule(
            _holding(f"holds {req}", req, priority=0, interrupted=InterruptedBehavior.SUSPEND)
        )
    sched.schedule(_wanting(order))
    await sched.settle()
    assert suspended == [f"holds {req}" for req in order]
    sched.cancel_all()


@pytest.mark.anyio
async def test_objects_are_walked_in_the_declared_order_too(sched: Scheduler) -> None:
    parts = [Part(n) for n in ("left", "right", "lift")]
    # Declared in reverse address order, so that address order and declared order disagree.
    order = tuple(sorted(parts, key=id, reverse=True))
    holders = {part: sched.schedule(_holding(part.name, part)) for part in parts}
    run = sched.schedule(_wanting(order, conflict=ConflictBehavior.QUEUE))
    assert run.blocked_by is holders[order[0]]
    sched.cancel_all()


# -- the ordered set itself ----------------------------------------------------------------------


def test_requirements_keep_the_declared_order_and_drop_duplicates() -> None:
    reqs = Command(_noop, requires=("shooter", "arm", "shooter", "drive")).requires
    assert list(reqs) == ["shooter", "arm", "drive"]
    assert reqs == frozenset({"arm", "drive", "shooter"})
    assert isinstance(reqs, frozenset)


def test_set_operations_keep_the_declared_order() -> None:
    first = Requirements(["c", "a", "b"])
    second = Requirements(["d", "b", "e"])
    assert list(first | second) == ["c", "a", "b", "d", "e"]
    assert list(first & Requirements(["b", "c"])) == ["c", "b"]
    assert list(first - Requirements(["a"])) == ["c", "b"]
    assert list(frozenset({"b", "c"}) & first) == ["c", "b"]
    assert list(first.union(second)) == ["c", "a", "b", "d", "e"]
    assert list(first.intersection(["b", "a"])) == ["a", "b"]
    assert list(first.difference(["c"])) == ["a", "b"]
    assert first | {"x"} == {"a", "b", "c", "x"}


def test_a_command_adds_requirements_after_its_own() -> None:
    cmd = Command(_noop, requires=("b", "a")).requiring("c", "a")
    assert list(cmd.requires) == ["b", "a", "c"]


def test_a_composition_requires_its_childrens_requirements_in_their_order() -> None:
    from ivy_async import parallel, sequential

    one = Command(_noop, name="one", requires=("z", "y"))
    two = Command(_noop, name="two", requires=("a", "y"))
    assert list(sequential(one, two).requires) == ["z", "y", "a"]
    assert list(parallel(two.named("two"), Command(_noop, requires="q")).requires) == [
        "a",
        "y",
        "q",
    ]


def test_requirements_survive_a_copy_and_a_pickle() -> None:
    import copy
    import pickle

    reqs = Requirements(["c", "a", "b"])
    assert list(pickle.loads(pickle.dumps(reqs))) == ["c", "a", "b"]
    assert list(copy.deepcopy(reqs)) == ["c", "a", "b"]
    assert repr(reqs) == "Requirements(['c', 'a', 'b'])"


async def _noop(ctx: Context) -> None:
    return None


if __name__ == "__main__":
    child_main()


def test_requirements_meet_plain_sets_on_either_side() -> None:
    reqs = Requirements(["c", "a"])
    assert list(reversed(reqs)) == ["a", "c"]
    assert list(frozenset({"x"}) | reqs) == ["x", "c", "a"]  # the plain one's members first
    assert isinstance(frozenset({"x"}) & reqs, Requirements)
    assert reqs | frozenset() == reqs
    with pytest.raises(TypeError):
        reqs | ["x"]  # type: ignore[operator]
    with pytest.raises(TypeError):
        reqs & ["x"]  # type: ignore[operator]
    with pytest.raises(TypeError):
        reqs - ["x"]  # type: ignore[operator]
    with pytest.raises(TypeError):
        ["x"] | reqs  # type: ignore[operator]
    with pytest.raises(TypeError):
        ["x"] & reqs  # type: ignore[operator]
