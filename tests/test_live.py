"""The live view renders a snapshot: runs, requirements, tick statistics."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from ivy_async import (
    Command,
    ConflictBehavior,
    Context,
    InterruptedBehavior,
    Scheduler,
)
from ivy_async.live import LiveView, render_snapshot

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


def text_of(renderable: object) -> str:
    console = Console(file=io.StringIO(), width=120, force_terminal=False)
    console.print(renderable)
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert isinstance(out, str)
    return out


async def test_render_shows_runs_waiters_and_children(sched: Scheduler) -> None:
    log = Log()
    sched.schedule(
        ticking(log, "driver", requires=("drive",), interrupted=InterruptedBehavior.SUSPEND)
    )
    await sched.settle()
    inner = ticking(log, "turn in place", requires=("drive",))

    async def align(ctx: Context) -> None:
        await ctx.run(inner)

    sched.schedule(Command(align, name="align", requires=("drive",), priority=1))
    sched.schedule(ticking(log, "lower", requires=("arm",)))
    sched.schedule(ticking(log, "shoot", requires=("arm",), conflict=ConflictBehavior.QUEUE))
    await sched.settle()
    await sched.tick()
    out = text_of(render_snapshot(sched.snapshot(), title="robot"))
    assert "robot at 0.00 s" in out
    assert "turn in place" in out
    assert "suspended" in out
    assert "behind lower" in out
    assert "ticks 1" in out


async def test_render_an_idle_scheduler(sched: Scheduler) -> None:
    out = text_of(render_snapshot(sched.snapshot()))
    assert "(nothing running)" in out


async def test_live_view_prints_above_and_updates(sched: Scheduler) -> None:
    console = Console(file=io.StringIO(), width=100, force_terminal=False)
    with LiveView(console=console, footer=lambda: "robot ok") as view:
        view.print("hello [not markup]")
        view.update(sched.snapshot())
    out = console.file.getvalue()  # type: ignore[attr-defined]
    assert "hello [not markup]" in out
    assert "robot ok" in out


def test_a_sync_scheduler_is_shown_as_the_async_one_is() -> None:
    from ivy_async.sync import SyncScheduler
    from ivy_async.testing import VirtualClock

    log = Log()
    clock = VirtualClock()
    with SyncScheduler(clock=clock) as sched:
        sched.schedule(ticking(log, "driver", requires=("drive",)))
        for _ in range(5):
            clock.advance(0.02)
            sched.tick()
        text = text_of(render_snapshot(sched.snapshot(), title="robot"))
    assert "robot at 0.10 s" in text
    assert "driver" in text
    assert "running" in text
    assert "ticks 5" in text
