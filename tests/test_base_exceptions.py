"""Ctrl+C stops the program, never freezes it: base exceptions raised anywhere in user code.

A ``KeyboardInterrupt``, ``SystemExit`` or any other ``BaseException`` that is not the backend's
own cancellation is not a command failure: the scheduler shuts down (every started run gets its
one terminal end, INTERRUPTED; the raiser's own run ``end(ERROR)`` if it had begun), and then the
same exception leaves ``tick()``, ``settle()``, the periodic loop and ``async with Scheduler()``,
unwrapped. Each test runs under a time bound, so a hang fails instead of stalling the suite.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable, Coroutine, Iterator
from contextlib import asynccontextmanager
from typing import Any

import anyio
import pytest

from ivy_async import (
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    RunState,
    Scheduler,
    SchedulerNotRunningError,
    parallel,
)
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio

BOUND = 5.0  # seconds of real time: far more than any of these needs; a hang fails


class Halt(BaseException):
    """A base exception of the user's own (not KeyboardInterrupt, not SystemExit)."""


@asynccontextmanager
async def scheduler(
    *, period: float | None = None, clock: VirtualClock | None = None
) -> AsyncIterator[Scheduler]:
    with anyio.fail_after(BOUND):
        async with Scheduler(period=period, clock=clock or VirtualClock()) as sched:
            yield sched


def raising_body(
    exc: BaseException, *, after_ticks: int = 1
) -> Callable[[Context], Coroutine[Any, Any, None]]:
    async def body(ctx: Context) -> None:
        for _ in range(after_ticks):
            await ctx.tick()
        raise exc

    return body


def recorder(log: Log, name: str) -> Callable[[EndCondition], None]:
    return lambda condition: log.add(name, f"end {condition.name}")


@pytest.mark.parametrize("exc_type", [KeyboardInterrupt, SystemExit, Halt])
async def test_a_body_raising_a_base_exception_ends_every_run_and_leaves_tick(
    exc_type: type[BaseException],
) -> None:
    log = Log()
    raised = exc_type()
    with pytest.raises(exc_type) as caught:
        async with scheduler() as sched:
            raiser = sched.schedule(
                Command(raising_body(raised), requires="arm", on_end=recorder(log, "arm"))
            )
            other = sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            await sched.tick()
    assert caught.value is raised  # the same exception, not wrapped
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive") == ["start", "tick 1", "end INTERRUPTED"]
    assert raiser.state is RunState.FAILED
    assert raiser.exception is raised
    assert other.state is RunState.INTERRUPTED
    with anyio.fail_after(BOUND):
        assert await raiser.wait() is RunState.FAILED


async def test_the_scheduler_refuses_ticks_after_it_stopped() -> None:
    log = Log()
    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.schedule(Command(raising_body(KeyboardInterrupt()), on_end=recorder(log, "a")))
            await sched.settle()
            try:
                await sched.tick()
            except KeyboardInterrupt:
                with pytest.raises(SchedulerNotRunningError, match="KeyboardInterrupt"):
                    await sched.tick()
                raise
    assert log.of("a") == ["end ERROR"]


async def test_a_queued_run_is_withdrawn_and_a_suspended_one_interrupted() -> None:
    log = Log()
    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.schedule(
                ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
            )
            await sched.settle()
            sched.schedule(
                Command(
                    raising_body(KeyboardInterrupt()),
                    requires="arm",
                    priority=1,
                    on_end=recorder(log, "score"),
                )
            )
            from ivy_async import BlockedBehavior

            queued = sched.schedule(
                ticking(log, "later", requires=("arm",), blocked=BlockedBehavior.QUEUE)
            )
            await sched.settle()
            await sched.tick()
    assert log.of("hold") == ["start", "end SUSPENDED", "end INTERRUPTED"]
    assert log.of("score") == ["end ERROR"]
    assert log.of("later") == []
    assert queued.state is RunState.CANCELLED


@pytest.mark.parametrize("kind", ["sync", "async"])
async def test_an_end_hook_raising_keyboard_interrupt_on_cancel(kind: str) -> None:
    log = Log()

    def sync_end(condition: EndCondition) -> None:
        log.add("arm", f"end {condition.name}")
        raise KeyboardInterrupt

    async def async_end(condition: EndCondition) -> None:
        log.add("arm", f"end {condition.name}")
        await anyio.lowlevel.checkpoint()
        raise KeyboardInterrupt

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            arm = sched.schedule(
                Command(forever, requires="arm", on_end=sync_end if kind == "sync" else async_end)
            )
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            arm.cancel()
            await sched.settle()
    assert log.of("arm") == ["end INTERRUPTED"]
    assert log.of("drive") == ["start", "end INTERRUPTED"]


async def test_a_wait_until_predicate_raising_keyboard_interrupt() -> None:
    log = Log()
    polls = [0]

    def pred() -> bool:
        polls[0] += 1
        if polls[0] == 2:  # the start segment's check passes; the first tick's poll raises
            raise KeyboardInterrupt
        return False

    async def body(ctx: Context) -> None:
        await ctx.wait_until(pred)

    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            waiter = sched.schedule(Command(body, requires="arm", on_end=recorder(log, "arm")))
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            await sched.tick()
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive")[-1] == "end INTERRUPTED"
    assert waiter.state is RunState.FAILED


async def test_a_binding_predicate_raising_keyboard_interrupt() -> None:
    log = Log()

    def button() -> bool:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            sched.bind(button).rise(ticking(log, "never"))
            await sched.settle()
            await sched.tick()
    assert log.of("drive") == ["start", "end INTERRUPTED"]
    assert log.of("never") == []


@pytest.mark.parametrize("where", ["start", "execute", "done"])
async def test_a_built_command_raising_keyboard_interrupt(where: str) -> None:
    log = Log()

    def maybe_raise(name: str) -> None:
        if name == where:
            raise KeyboardInterrupt

    def done() -> bool:
        maybe_raise("done")
        return False

    cmd = (
        Command.build()
        .named("arm")
        .requiring("arm")
        .set_start(lambda: maybe_raise("start"))
        .set_execute(lambda: maybe_raise("execute"))
        .set_done(done)
        .set_end(recorder(log, "arm"))
    )
    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            run = sched.schedule(cmd)
            await sched.settle()
            await sched.tick()
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive")[-1] == "end INTERRUPTED"
    assert run.state is RunState.FAILED


async def test_on_resume_raising_keyboard_interrupt() -> None:
    log = Log()

    def on_resume() -> None:
        raise KeyboardInterrupt

    async def forever(ctx: Context) -> None:
        while True:
            await ctx.tick()

    hold = Command(
        forever,
        requires="arm",
        interrupted=InterruptedBehavior.SUSPEND,
        on_end=recorder(log, "hold"),
        on_resume=on_resume,
    )
    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.schedule(hold)
            await sched.settle()
            bump = sched.schedule(ticking(log, "score", requires=("arm",), priority=1))
            await sched.settle()
            bump.cancel()
            await sched.settle()
    assert log.of("hold") == ["end SUSPENDED", "end INTERRUPTED"]
    assert log.of("score") == ["start", "end INTERRUPTED"]


async def test_an_event_subscriber_raising_keyboard_interrupt() -> None:
    log = Log()
    from ivy_async.events import Suspended

    def subscriber(event: object) -> None:
        if isinstance(event, Suspended):
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            sched.events.subscribe(subscriber)
            sched.schedule(
                ticking(log, "a", requires=("a",), interrupted=InterruptedBehavior.SUSPEND)
            )
            await sched.settle()
            sched.schedule(ticking(log, "b", requires=("a",), priority=1))
            await sched.settle()
    # The stop overtook the suspension before its end(SUSPENDED) ran: coalesced into the end.
    assert log.of("a") == ["start", "end INTERRUPTED"]
    assert log.of("b") == []  # it never began: the stop came first


async def test_a_clock_raising_keyboard_interrupt() -> None:
    log = Log()

    class FailingClock(VirtualClock):
        armed = False

        def now(self) -> float:
            if self.armed:
                self.armed = False
                raise KeyboardInterrupt
            return super().now()

    clock = FailingClock()
    with pytest.raises(KeyboardInterrupt):
        async with scheduler(clock=clock) as sched:
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            clock.armed = True
            await sched.tick()
    assert log.of("drive")[0] == "start"
    assert log.of("drive")[-1] == "end INTERRUPTED"


async def test_a_child_of_a_parallel_raising_keyboard_interrupt() -> None:
    log = Log()
    child = Command(raising_body(KeyboardInterrupt()), name="intake", requires="intake")
    child = child.set_end(recorder(log, "intake"))
    group = parallel(child, ticking(log, "shooter", requires=("shooter",))).set_end(
        recorder(log, "group")
    )
    with pytest.raises(KeyboardInterrupt):
        async with scheduler() as sched:
            run = sched.schedule(group)
            await sched.settle()
            await sched.tick()
    assert log.of("intake") == ["end ERROR"]
    assert log.of("shooter")[-1] == "end INTERRUPTED"
    assert log.of("group") == ["end ERROR"]
    assert run.state is RunState.FAILED


async def test_the_periodic_loop_stops_the_block_with_the_same_exception() -> None:
    """The host is awaiting something of its own: it is interrupted, and the block raises."""
    log = Log()
    raised = KeyboardInterrupt()
    with pytest.raises(KeyboardInterrupt) as caught:
        async with scheduler(period=0.02) as sched:
            sched.schedule(
                Command(
                    raising_body(raised, after_ticks=3), requires="arm", on_end=recorder(log, "arm")
                )
            )
            sched.schedule(ticking(log, "drive", requires=("drive",)))
            await anyio.sleep_forever()
    assert caught.value is raised
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive")[-1] == "end INTERRUPTED"


async def test_a_base_exception_between_ticks_interrupts_a_host_waiting_on_a_run() -> None:
    log = Log()
    with pytest.raises(SystemExit):
        async with scheduler() as sched:
            event = anyio.Event()

            async def body(ctx: Context) -> None:
                await event.wait()  # a foreign await: it completes outside any tick
                raise SystemExit(3)

            sched.schedule(Command(body, requires="arm", on_end=recorder(log, "arm")))
            other = sched.schedule(ticking(log, "drive", requires=("drive",)))
            await sched.settle()
            event.set()
            await other.wait()
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive") == ["start", "end INTERRUPTED"]


# -- the sync bridge (its own asyncio loop; no anyio backend) -----------------------------------


@pytest.mark.parametrize("anyio_backend", ["asyncio"])  # the bridge runs its own asyncio loop
def test_a_sync_scheduler_closes_itself_when_a_command_raises_keyboard_interrupt(
    anyio_backend: str,
) -> None:
    from ivy_async.sync import SyncScheduler

    log = Log()
    sched = SyncScheduler(clock=VirtualClock())
    sched.schedule(Command(raising_body(KeyboardInterrupt()), on_end=recorder(log, "arm")))
    sched.schedule(ticking(log, "drive", requires=("drive",)))
    with pytest.raises(KeyboardInterrupt):
        sched.tick()
    assert sched.closed  # no `with` needed: the motors have stopped
    assert log.of("arm") == ["end ERROR"]
    assert log.of("drive") == ["start", "tick 1", "end INTERRUPTED"]


@pytest.fixture
def python_sigint() -> Iterator[None]:
    """SIGINT with Python's own handler, whatever an earlier test in this process (or the test
    runner's worker) left installed: the sync scheduler only replaces Python's own handler."""
    import signal

    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.parametrize("anyio_backend", ["asyncio"])
@pytest.mark.usefixtures("python_sigint")
def test_the_sync_schedulers_sigint_handler_defers_inside_bookkeeping(anyio_backend: str) -> None:
    """Called as the signal would call it: in command code it raises, in the loop it defers."""
    import signal
    import sys

    from ivy_async.sync import SyncScheduler

    log = Log()
    seen: list[str] = []
    with SyncScheduler(clock=VirtualClock()) as sched:
        handler = signal.getsignal(signal.SIGINT)
        assert callable(handler)
        assert handler is not signal.default_int_handler

        async def body(ctx: Context) -> None:
            frame = sys._getframe()
            with pytest.raises(KeyboardInterrupt):
                handler(signal.SIGINT, frame)  # command code: raised at once, as Python would
            seen.append("raised in command code")
            await ctx.tick()

        sched.schedule(Command(body, on_end=recorder(log, "a")))
        outside = sys._getframe()
        with pytest.raises(KeyboardInterrupt):
            handler(signal.SIGINT, outside)  # the loop is not running: Python's own behaviour
        assert not sched.closed

        def in_the_loop() -> None:
            # A frame of the event loop's own code: the handler must not raise here...
            handler(signal.SIGINT, sys._getframe().f_back)
            seen.append("deferred")

        import asyncio

        async def interrupt_from_inside() -> None:
            asyncio.get_running_loop().call_soon(in_the_loop)
            await asyncio.sleep(0)

        with pytest.raises(KeyboardInterrupt):  # ...but at the next point between callbacks
            sched._call(interrupt_from_inside())
        assert sched.closed
    assert seen == ["raised in command code", "deferred"]
    assert log.of("a") == ["end INTERRUPTED"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
