"""A composition's children, nested: in the snapshot, as slices in the trace, as sub-bars in the
timeline."""

from __future__ import annotations

from pathlib import Path

import pytest

from ivy_async import (
    Command,
    Context,
    InterruptedBehavior,
    Scheduler,
    deadline,
    parallel,
    sequential,
    wait,
)
from ivy_async.testing import VirtualClock
from ivy_async.trace import TraceRecorder, render_timeline

from .test_trace import assert_slices_nest, bars, check_chrome_trace

pytestmark = pytest.mark.anyio


def _forever(name: str, *requires: str, kind: str = "body") -> Command:
    if kind == "step":
        return Command.build().named(name).requiring(*requires)

    async def body(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(body, name=name, requires=requires)


def _for(seconds: float, name: str, *requires: str) -> Command:
    return wait(seconds).named(name).requiring(*requires)


@pytest.mark.parametrize("kind", ["body", "step"])
async def test_a_deadlines_children_are_nested_under_it_in_the_snapshot(
    sched: Scheduler, kind: str
) -> None:
    auto = sequential(
        _for(0.0, "settle", "drive"),
        deadline(
            _forever("drive path", "drive", kind=kind), _forever("intake", "intake", kind=kind)
        ),
    ).named("auto")
    sched.schedule(auto)
    for _ in range(3):
        await sched.tick()
    [run] = sched.snapshot().running
    [step] = run.children
    assert step.name == "deadline(drive path, intake)"
    assert [child.name for child in step.children] == ["drive path", "intake"]
    assert all(child.children == () for child in step.children)


async def test_nested_groups_nest_two_deep_in_the_snapshot(sched: Scheduler) -> None:
    inner = parallel(_forever("spin up", "shooter"), _forever("aim", "arm"))
    sched.schedule(sequential(inner, wait(1)).named("shoot"))
    await sched.tick()
    [run] = sched.snapshot().running
    [group] = run.children
    assert group.name == "(spin up & aim)"
    assert sorted(child.name for child in group.children) == ["aim", "spin up"]


async def test_children_are_slices_nested_under_the_holder_bar(
    sched: Scheduler, clock: VirtualClock
) -> None:
    recorder = TraceRecorder(sched, ticks=False)
    auto = sequential(
        _for(0.5, "drive out", "drive"),
        parallel(_for(1.0, "drive back", "drive"), _for(0.5, "raise arm", "arm")),
    ).named("auto")
    sched.schedule(auto)
    await sched.settle()
    for _ in range(100):
        clock.advance(0.02)
        await sched.tick()
    data = recorder.to_dict()
    check_chrome_trace(data)
    assert_slices_nest(data)
    drive = [(n, c, round(s, 2), round(e, 2)) for n, c, s, e in bars(data, 1, "drive")]
    assert drive == [
        ("auto", "holder", 0.0, 1.5),
        ("drive out", "child", 0.0, 0.5),
        ("(drive back & raise arm)", "child", 0.5, 1.5),
        ("drive back", "child", 0.5, 1.5),
    ]
    arm = [(n, c, round(s, 2), round(e, 2)) for n, c, s, e in bars(data, 1, "arm")]
    assert arm == [
        ("auto", "holder", 0.0, 1.5),
        ("(drive back & raise arm)", "child", 0.5, 1.5),
        ("raise arm", "child", 0.5, 1.0),
    ]
    child_args = {e["name"]: e["args"] for e in data["traceEvents"] if e.get("cat") == "child"}
    assert child_args["drive back"]["parent"] == "(drive back & raise arm)"
    assert child_args["drive back"]["depth"] == 2
    assert child_args["drive out"]["parent"] == "auto"
    assert child_args["drive out"]["depth"] == 1


async def test_a_childs_slice_stops_at_a_suspension_and_goes_on_at_the_resumption(
    sched: Scheduler, clock: VirtualClock
) -> None:
    recorder = TraceRecorder(sched, ticks=False)
    hold = (
        sequential(_forever("hold arm", "arm"))
        .named("hold")
        .set_interrupted_behavior(InterruptedBehavior.SUSPEND)
    )
    sched.schedule(hold)
    await sched.settle()
    clock.advance(1.0)
    await sched.tick()
    sched.schedule(_for(0.5, "score", "arm").set_priority(1))
    await sched.settle()
    for _ in range(40):
        clock.advance(0.02)
        await sched.tick()
    data = recorder.to_dict()  # hold is still live: its bars end now, marked open
    assert_slices_nest(data)
    children = [(round(s, 2), round(e, 2)) for n, c, s, e in bars(data, 1, "arm") if c == "child"]
    assert children[0] == (0.0, 1.0)  # until the suspension
    assert children[1][0] == pytest.approx(1.5, abs=0.03)  # from the resumption, open
    assert children[1][1] == pytest.approx(1.8)
    open_child = [e for e in data["traceEvents"] if e.get("cat") == "child"][-1]
    assert open_child["args"]["open"] is True


async def test_the_timeline_draws_children_and_lists_them(
    sched: Scheduler, clock: VirtualClock, tmp_path: Path
) -> None:
    recorder = TraceRecorder(sched, ticks=False)
    sched.schedule(
        sequential(_for(0.2, "drive out", "drive"), _for(0.2, "drive back", "drive")).named("auto")
    )
    for _ in range(25):
        clock.advance(0.02)
        await sched.tick()
    picture = render_timeline(recorder, tmp_path / "auto.png")
    assert picture.rows == ("drive",)
    assert picture.commands == ("auto", "drive out", "drive back")
    assert picture.path.stat().st_size > 0
