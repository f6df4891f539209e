"""ivy_async.sync (the scheduler for synchronous loops) and the Ivy-style cmd.schedule() helpers."""

from __future__ import annotations

import contextvars
import importlib.util
import logging
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from ivy_async import (
    BlockedBehavior,
    Command,
    Context,
    EndCondition,
    InterruptedBehavior,
    IvyError,
    RunState,
    Scheduler,
    SchedulerNotRunningError,
    command,
)
from ivy_async.sync import SyncScheduler
from ivy_async.testing import VirtualClock

from .helpers import Log, ticking

pytestmark = pytest.mark.anyio


@pytest.fixture
def sync(clock: VirtualClock) -> Iterator[SyncScheduler]:
    bridge = SyncScheduler(clock=clock)
    yield bridge
    bridge.close()


# -- plain calls ----------------------------------------------------------------------------------


def test_tick_runs_every_due_slice_as_a_plain_call(sync: SyncScheduler) -> None:
    log = Log()
    sync.schedule(ticking(log, "arm"))
    sync.tick()
    sync.tick()
    assert log.of("arm") == ["start", "tick 1", "tick 2"]


def test_schedule_returns_once_the_start_segment_ran(sync: SyncScheduler) -> None:
    log = Log()
    run = sync.schedule(ticking(log, "arm"))
    assert run.state is RunState.RUNNING
    assert log.of("arm") == ["start"]


def test_schedule_returns_once_the_displaced_run_ended(sync: SyncScheduler) -> None:
    log = Log()
    low = sync.schedule(ticking(log, "low", requires=("arm",)))
    sync.schedule(ticking(log, "high", requires=("arm",), priority=1))
    assert low.state is RunState.INTERRUPTED
    assert log.entries == [("low", "start"), ("low", "end INTERRUPTED"), ("high", "start")]


def test_cancel_returns_once_the_end_hook_ran(sync: SyncScheduler) -> None:
    log = Log()
    arm = ticking(log, "arm")
    sync.schedule(arm)
    sync.cancel(arm)
    assert log.of("arm") == ["start", "end INTERRUPTED"]
    assert not sync.is_scheduled(arm)


def test_cancel_all_ends_every_run(sync: SyncScheduler) -> None:
    log = Log()
    runs = [sync.schedule(ticking(log, name)) for name in ("a", "b")]
    sync.cancel_all()
    assert [r.state for r in runs] == [RunState.INTERRUPTED, RunState.INTERRUPTED]


def test_sleep_and_time_follow_the_clock(sync: SyncScheduler, clock: VirtualClock) -> None:
    done: list[float] = []

    @command
    async def wait_half_a_second(ctx: Context) -> None:
        await ctx.sleep(0.5)
        done.append(ctx.time)

    sync.schedule(wait_half_a_second)
    for _ in range(30):
        clock.advance(0.02)
        sync.tick()
    assert done == [pytest.approx(0.5)]
    assert sync.time == pytest.approx(0.6)


def test_bodies_run_in_the_calling_thread(sync: SyncScheduler) -> None:
    threads: list[int] = []

    @command
    async def where(ctx: Context) -> None:
        threads.append(threading.get_ident())
        await ctx.tick()
        threads.append(threading.get_ident())

    sync.schedule(where)
    sync.tick()
    assert threads == [threading.get_ident()] * 2


def test_bindings_and_defaults_work_through_the_bridge(sync: SyncScheduler) -> None:
    log, pressed = Log(), [False]
    drive = ticking(log, "drive", requires=("drivetrain",))
    aim = ticking(log, "aim", requires=("drivetrain",), ticks=1)
    sync.set_default("drivetrain", drive)
    sync.bind(lambda: pressed[0]).rise(aim)
    sync.tick()
    assert sync.run_of(drive) is not None
    pressed[0] = True
    sync.tick()
    assert log.of("drive")[-1] == "end INTERRUPTED"
    sync.tick()  # aim finishes
    sync.tick()  # the drivetrain is idle: its default comes back
    assert sync.is_scheduled(drive)


def test_a_failing_command_fails_alone_and_the_loop_goes_on(
    sync: SyncScheduler, caplog: pytest.LogCaptureFixture
) -> None:
    log = Log()
    ends: list[EndCondition] = []

    @command(on_end=ends.append)
    async def broken(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("encoder unplugged")

    steady = ticking(log, "steady")
    failing = sync.schedule(broken)
    sync.schedule(steady)
    with caplog.at_level(logging.ERROR, logger="ivy_async"):
        sync.tick()
    sync.tick()
    assert failing.state is RunState.FAILED
    assert isinstance(failing.exception, RuntimeError)
    assert ends == [EndCondition.ERROR]
    assert any("encoder unplugged" in r.getMessage() for r in caplog.records)
    assert log.of("steady") == ["start", "tick 1", "tick 2"]


def test_a_failure_propagates_from_tick_with_propagate_failures(clock: VirtualClock) -> None:
    @command
    async def broken(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("encoder unplugged")

    with SyncScheduler(clock=clock, propagate_failures=True) as sync:
        sync.schedule(broken)
        with pytest.raises(RuntimeError, match="encoder unplugged"):
            sync.tick()
        sync.tick()  # reported once; the scheduler carries on


# -- shutdown -------------------------------------------------------------------------------------


def test_close_ends_every_run_with_its_hooks_and_withdraws_the_queued(clock: VirtualClock) -> None:
    log = Log()
    sync = SyncScheduler(clock=clock)
    running = sync.schedule(ticking(log, "drive", requires=("drivetrain",)))
    suspended = sync.schedule(
        ticking(log, "hold", requires=("arm",), interrupted=InterruptedBehavior.SUSPEND)
    )
    sync.schedule(ticking(log, "score", requires=("arm",), priority=1))
    queued = sync.schedule(ticking(log, "stow", requires=("arm",), blocked=BlockedBehavior.QUEUE))
    assert suspended.state is RunState.SUSPENDED
    sync.close()
    assert running.state is RunState.INTERRUPTED
    assert suspended.state is RunState.INTERRUPTED
    assert queued.state is RunState.CANCELLED
    assert log.of("drive")[-1] == "end INTERRUPTED"
    assert log.of("hold")[-1] == "end INTERRUPTED"
    assert log.of("stow") == []
    assert sync.closed
    sync.close()  # idempotent


def test_close_leaves_no_task_and_closes_the_loop(clock: VirtualClock) -> None:
    sync = SyncScheduler(clock=clock)
    sync.schedule(ticking(Log(), "forever"))
    loop = sync._loop
    sync.close()
    assert loop.is_closed()


def test_the_context_manager_closes_and_lets_the_error_through(clock: VirtualClock) -> None:
    log = Log()
    with pytest.raises(KeyError, match="boom"), SyncScheduler(clock=clock) as sync:
        sync.schedule(ticking(log, "drive"))
        raise KeyError("boom")
    assert sync.closed
    assert log.of("drive") == ["start", "end INTERRUPTED"]


def test_a_closed_scheduler_refuses_calls(clock: VirtualClock) -> None:
    sync = SyncScheduler(clock=clock)
    sync.close()
    for call in (sync.tick, sync.settle, lambda: sync.schedule(ticking(Log(), "x"))):
        with pytest.raises(SchedulerNotRunningError, match="closed"):
            call()


def test_close_raises_a_kept_failure_after_shutting_down(clock: VirtualClock) -> None:
    ends: list[EndCondition] = []

    @command(on_end=ends.append)
    async def broken(ctx: Context) -> None:
        raise RuntimeError("at start")

    sync = SyncScheduler(clock=clock, propagate_failures=True)
    with pytest.raises(RuntimeError, match="at start"):
        sync.schedule(broken)
    other = sync.schedule(ticking(Log(), "other"))
    sync.close()
    assert other.state is RunState.INTERRUPTED
    assert ends == [EndCondition.ERROR]


# -- misuse ---------------------------------------------------------------------------------------


def test_calls_from_another_thread_are_refused(sync: SyncScheduler) -> None:
    errors: list[BaseException] = []

    def other_thread() -> None:
        try:
            sync.tick()
        except IvyError as exc:
            errors.append(exc)

    worker = threading.Thread(target=other_thread)
    worker.start()
    worker.join()
    assert len(errors) == 1
    assert "another thread" in str(errors[0])


def test_tick_from_inside_a_command_is_refused(sync: SyncScheduler) -> None:
    seen: list[str] = []

    @command
    async def nested(ctx: Context) -> None:
        try:
            sync.tick()
        except IvyError as exc:
            seen.append(str(exc))

    sync.schedule(nested)
    assert seen == [
        "SyncScheduler.tick() called from inside a command; there, await "
        "`ctx.scheduler.tick()` or let the robot loop call it"
    ]


def test_schedule_from_inside_a_command_decides_at_once(sync: SyncScheduler) -> None:
    log = Log()
    helper = ticking(log, "helper")

    @command
    async def starter(ctx: Context) -> None:
        run = sync.schedule(helper)
        log.add("starter", run.state.name)

    sync.schedule(starter)
    assert log.entries == [("starter", "RUNNING"), ("helper", "start")]


async def test_it_refuses_to_be_made_inside_async_code() -> None:
    with pytest.raises(IvyError, match=r"SyncScheduler is for synchronous code"):
        SyncScheduler()


# -- Ivy-style helpers on the current scheduler ---------------------------------------------------


async def test_helpers_use_the_scheduler_of_the_async_with_block(sched: Scheduler) -> None:
    arm = ticking(Log(), "arm")
    run = arm.schedule()
    assert run is sched.run_of(arm)
    assert arm.is_scheduled()
    arm.cancel()
    assert not arm.is_scheduled()
    assert run.state is RunState.INTERRUPTED


async def test_helpers_work_inside_a_command_body(sched: Scheduler) -> None:
    log = Log()
    helper = ticking(log, "helper")

    @command
    async def starter(ctx: Context) -> None:
        helper.schedule()
        log.add("starter", str(helper.is_scheduled()))

    sched.schedule(starter)
    await sched.settle()
    assert log.entries == [("starter", "True"), ("helper", "start")]


async def test_helpers_without_a_running_scheduler_name_the_fix() -> None:
    arm = ticking(Log(), "arm")
    with pytest.raises(SchedulerNotRunningError, match=r"^Command.schedule\(\): no ivy_async"):
        arm.schedule()
    with pytest.raises(SchedulerNotRunningError, match=r"^Command.is_scheduled\(\)"):
        arm.is_scheduled()


def test_helpers_use_this_threads_sync_scheduler(sync: SyncScheduler) -> None:
    log = Log()
    arm = ticking(log, "arm")
    run = arm.schedule()
    assert log.of("arm") == ["start"]  # through the bridge: settled like sync.schedule
    assert arm.is_scheduled()
    arm.cancel()
    assert run.state is RunState.INTERRUPTED
    assert log.of("arm") == ["start", "end INTERRUPTED"]


def test_helpers_forget_a_closed_sync_scheduler(clock: VirtualClock) -> None:
    arm = ticking(Log(), "arm")
    with SyncScheduler(clock=clock):
        pass
    with pytest.raises(SchedulerNotRunningError):
        arm.schedule()


def test_helpers_inside_a_sync_bridge_body_use_the_inner_scheduler(sync: SyncScheduler) -> None:
    log = Log()
    helper: Command = ticking(log, "helper")

    @command
    async def starter(ctx: Context) -> None:
        run = helper.schedule()
        log.add("starter", run.state.name)

    sync.schedule(starter)
    assert log.entries == [("starter", "RUNNING"), ("helper", "start")]


def test_the_bridge_benchmark_runs_and_reports_a_ratio(monkeypatch: pytest.MonkeyPatch) -> None:
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_sync_bridge.py"
    spec = importlib.util.spec_from_file_location("bench_sync_bridge", path)
    assert spec is not None
    assert spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_sync_bridge", bench)  # dataclasses look it up
    spec.loader.exec_module(bench)
    cost = bench.measure(commands=10, ticks=100, repeats=1)
    assert cost.async_tick > 0
    assert 0 < cost.ratio < 10  # one loop turn per tick, not a thread hop or a busy wait


# -- the rest of the surface ----------------------------------------------------------------------


def test_settle_lets_effects_happen_between_ticks(sync: SyncScheduler) -> None:
    log = Log()
    sync.scheduler.schedule(ticking(log, "arm"))  # the async scheduler's own call: not settled
    assert log.of("arm") == []
    sync.settle()
    assert log.of("arm") == ["start"]


def test_cancel_and_cancel_all_from_inside_a_command_decide_at_once(sync: SyncScheduler) -> None:
    log = Log()
    victim, bystander = ticking(log, "victim"), ticking(log, "bystander")

    @command
    async def stopper(ctx: Context) -> None:
        sync.cancel(victim)
        log.add("stopper", str(sync.is_scheduled(victim)))
        await ctx.tick()
        sync.cancel_all()
        log.add("stopper", str(sync.is_scheduled(bystander)))

    sync.schedule(victim)
    sync.schedule(bystander)
    sync.schedule(stopper)
    sync.tick()
    assert log.of("stopper") == ["False", "False"]


def test_close_is_refused_from_another_thread_and_from_inside_a_command(
    clock: VirtualClock,
) -> None:
    sync = SyncScheduler(clock=clock)
    errors: list[str] = []

    @command
    async def closer(ctx: Context) -> None:
        try:
            sync.close()
        except IvyError as exc:
            errors.append(str(exc))

    sync.schedule(closer)
    worker = threading.Thread(target=lambda: errors.append(_refusal(sync.close)))
    worker.start()
    worker.join()
    assert errors == [
        "SyncScheduler.close() called from inside a command",
        "SyncScheduler.close: call it from the thread that created it",
    ]
    assert not sync.closed
    sync.close()


def _refusal(call: Callable[[], None]) -> str:
    try:
        call()
    except IvyError as exc:
        return str(exc)
    return "no error"


def test_closing_in_another_context_still_forgets_the_scheduler(clock: VirtualClock) -> None:
    sync = SyncScheduler(clock=clock)
    contextvars.copy_context().run(sync.close)
    assert sync.closed
    with SyncScheduler(clock=clock):
        pass
    with pytest.raises(SchedulerNotRunningError):
        ticking(Log(), "arm").is_scheduled()


def test_a_failing_close_is_logged_when_another_error_is_on_its_way_out(
    clock: VirtualClock, caplog: pytest.LogCaptureFixture
) -> None:
    def stop_motor(condition: EndCondition) -> None:
        raise RuntimeError("motor controller unplugged")

    @command(on_end=stop_motor)
    async def drive(ctx: Context) -> None:
        while True:
            await ctx.tick()

    with (
        caplog.at_level(logging.ERROR, logger="ivy_async"),
        pytest.raises(KeyError),
        SyncScheduler(clock=clock, propagate_failures=True) as sync,
    ):
        sync.schedule(drive)  # its end hook will fail while close() shuts down
        raise KeyError("the error that matters")
    assert any("close() failed" in r.getMessage() for r in caplog.records)


def test_repr_and_properties(sync: SyncScheduler, clock: VirtualClock) -> None:
    clock.advance(1.5)
    assert repr(sync) == "<SyncScheduler open time=1.5>"
    assert isinstance(sync.scheduler, Scheduler)
    assert sync.holder("arm") is None
    sync.close()
    assert repr(sync) == "<SyncScheduler closed time=1.5>"


# -- where a failure points ------------------------------------------------------------------------


def test_a_failure_under_the_bridge_names_the_users_line_not_asyncio(
    caplog: pytest.LogCaptureFixture,
) -> None:
    async def broken(ctx: Context) -> None:
        await ctx.tick()
        raise RuntimeError("encoder unplugged")

    cmd = Command(broken, name="broken")
    with SyncScheduler(clock=VirtualClock()) as sync, caplog.at_level(logging.ERROR):
        run = sync.schedule(cmd)  # the line the failure must name
        line = sys._getframe().f_lineno - 1
        sync.tick()
        assert run.state is RunState.FAILED
        assert run.scheduled_at == f"{__file__}:{line}"
    (record,) = [r for r in caplog.records if "command 'broken' failed" in r.getMessage()]
    assert f"scheduled at {__file__}:{line}" in record.getMessage()
    assert "asyncio" not in record.getMessage()


def test_a_default_and_a_binding_schedule_at_the_lines_that_made_them() -> None:
    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    default = Command(hold, name="default", requires="arm")
    bound = Command(hold, name="bound", requires="intake")
    with SyncScheduler(clock=VirtualClock()) as sync:
        sync.set_default("arm", default)
        default_line = sys._getframe().f_lineno - 1
        sync.bind(lambda: True).rise(bound)
        bound_line = sys._getframe().f_lineno - 1
        sync.tick()
        assert sync.run_of(default).scheduled_at == f"{__file__}:{default_line}"  # type: ignore[union-attr]
        assert sync.run_of(bound).scheduled_at == f"{__file__}:{bound_line}"  # type: ignore[union-attr]


# -- Ctrl+C between ticks, without `with` ----------------------------------------------------------

_UNGUARDED_LOOP = """
import sys, time
from ivy_async import Command, Context
from ivy_async.sync import SyncScheduler

async def drive(ctx: Context) -> None:
    while True:
        await ctx.tick()

def stop(condition: object) -> None:
    print("motor stopped:", condition, flush=True)

sched = SyncScheduler()                     # no `with`, no try/finally
sched.schedule(Command(drive, name="drive", on_end=stop))
sched.tick()
print("ready", flush=True)
while True:
    time.sleep(30)                          # where Ctrl+C lands: the user's own sleep
    sched.tick()
"""


def test_ctrl_c_in_the_users_sleep_still_runs_every_end_hook(tmp_path: Path) -> None:
    import signal
    import subprocess

    script = tmp_path / "robot.py"
    script.write_text(_UNGUARDED_LOOP, encoding="utf-8")
    child = subprocess.Popen(
        [sys.executable, str(script)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        assert child.stderr is not None
        line = child.stdout.readline()  # the child failed to start if this is not "ready"
        assert line == "ready\n", line or child.stderr.read()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.communicate()
    assert "KeyboardInterrupt" in err
    assert out == "motor stopped: EndCondition.INTERRUPTED\n", err
