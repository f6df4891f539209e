"""The pytest plugin, as a team's own test suite meets it: a fresh pytest in a subprocess that
finds the plugin through its entry point, under pytest-asyncio (strict and auto mode) and under
anyio's plugin on both backends."""

from __future__ import annotations

import warnings

import pytest

from ivy_async import Command, Context, Scheduler
from ivy_async.pytest_plugin import _scheduler_options, _spurious_rewrite_warning, _Unawaited

ROBOT = """
from ivy_async import Command, Context, EndCondition, InterruptedBehavior, RunState

ENDS: list[str] = []


def hold_arm() -> Command:
    async def hold(ctx: Context) -> None:
        while True:
            await ctx.tick()

    return Command(hold, name="hold", requires="arm", interrupted=InterruptedBehavior.SUSPEND,
                   on_end=lambda condition: ENDS.append(condition.name))
"""

TESTS = """
import pytest

from ivy_async import RunState, Scheduler, current_scheduler
from ivy_async.testing import VirtualClock, advance
from robot import ENDS, hold_arm

SEEN = []


@MARK
async def test_uses_the_scheduler(ivy_scheduler: Scheduler, ivy_clock: VirtualClock) -> None:
    assert ivy_scheduler.clock is ivy_clock and current_scheduler() is ivy_scheduler
    SEEN.append(ivy_scheduler)
    run = ivy_scheduler.schedule(hold_arm())
    assert await advance(ivy_scheduler, 0.5) == 25
    assert run.state is RunState.RUNNING


@MARK
async def test_the_last_run_was_ended_at_teardown(ivy_scheduler: Scheduler) -> None:
    assert ENDS[-1] == "INTERRUPTED"
    assert SEEN[-1] is not ivy_scheduler
"""

ANYIO_CONFTEST = """
import pytest


@pytest.fixture(params=["asyncio", "trio"])
def anyio_backend(request):
    return request.param
"""


NATURAL = """
import pytest, pytest_asyncio
from ivy_async import Scheduler
from ivy_async.testing import VirtualClock


@pytest_asyncio.fixture
async def sched():
    async with Scheduler(period=None, clock=VirtualClock()) as s:
        yield s


@pytest.mark.asyncio
async def test_passes_then_its_teardown_fails(sched):
    await sched.tick()
"""

FORGOT_THE_MARK = """
def test_forgot_the_mark(ivy_scheduler):
    pass
"""


def _suite(pytester: pytest.Pytester, mark: str, conftest: str = "") -> None:
    pytester.makepyfile(robot=ROBOT, test_robot=TESTS.replace("MARK", mark))
    if conftest:
        pytester.makeconftest(conftest)


def _run(pytester: pytest.Pytester, *args: str) -> pytest.RunResult:
    # Both plugins are loaded in every run, as in a team's environment (anyio comes with
    # ivy_async; pytest-asyncio is what most teams use).
    return pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "-W", "error::pytest.PytestUnraisableExceptionWarning", *args
    )


def test_the_fixtures_work_under_pytest_asyncio_in_strict_mode(pytester: pytest.Pytester) -> None:
    _suite(pytester, "pytest.mark.asyncio")
    # In the same run: the fixture a team would write first, and a test that forgot its mark.
    pytester.makepyfile(test_natural=NATURAL, test_unmarked=FORGOT_THE_MARK)
    result = _run(pytester, "-o", "asyncio_mode=strict", "-rE")
    result.assert_outcomes(passed=3, errors=2)
    # The natural fixture: passes, then its teardown fails; the plugin's fixtures do not.
    result.stdout.fnmatch_lines(
        [
            "*ERROR at teardown of test_passes_then_its_teardown_fails*",
            "*cancel scope in a different task*",
        ]
    )
    result.stdout.no_fnmatch_line("*ERROR at teardown of test_uses_the_scheduler*")
    # The unmarked test is told what to do.
    result.stdout.fnmatch_lines(
        ["*ivy_scheduler needs an async test*mark it @pytest.mark.asyncio*or @pytest.mark.anyio*"]
    )


def test_the_fixtures_work_under_pytest_asyncio_in_auto_mode(pytester: pytest.Pytester) -> None:
    _suite(pytester, "pytest.mark.asyncio")
    result = _run(pytester, "-o", "asyncio_mode=auto")
    result.assert_outcomes(passed=2)
    result.stdout.no_fnmatch_line("*cancel scope in a different task*")


def test_the_fixtures_work_under_anyio_on_both_backends(pytester: pytest.Pytester) -> None:
    _suite(pytester, "pytest.mark.anyio", ANYIO_CONFTEST)
    result = _run(pytester)
    result.assert_outcomes(passed=4)


# -- what is a bug in a test: a stall, a coroutine never awaited ----------------------------------

MISTAKES = """
import time

import pytest

from ivy_async import Context, Scheduler, command
from ivy_async.testing import advance


@command
async def spin(ctx: Context) -> None:
    while True:  # forgot the await ctx.tick() that lets the loop run
        pass


@command
async def arm_up(ctx: Context) -> None:
    ctx.sleep(1.0)


@command
async def hold(ctx: Context) -> None:
    try:
        while True:
            await ctx.tick()
    finally:
        ctx.wait_until(lambda: True)


async def helper() -> None:
    pass


@MARK
async def test_runaway(ivy_scheduler: Scheduler) -> None:
    ivy_scheduler.schedule(spin)
    await advance(ivy_scheduler, 0.1)


@MARK
async def test_forgot_await(ivy_scheduler: Scheduler) -> None:
    ivy_scheduler.schedule(arm_up)
    await advance(ivy_scheduler, 0.1)


@MARK
async def test_forgot_await_at_shutdown(ivy_scheduler: Scheduler) -> None:
    ivy_scheduler.schedule(hold)
    await advance(ivy_scheduler, 0.1)


@MARK
async def test_forgot_its_own_coroutine(ivy_scheduler: Scheduler) -> None:
    helper()  # not ivy_async's: Python's warning only
    await advance(ivy_scheduler, 0.1)
"""


@pytest.mark.parametrize(
    ("mark", "conftest", "runs"),
    [("pytest.mark.asyncio", "", 1), ("pytest.mark.anyio", ANYIO_CONFTEST, 2)],
    ids=["pytest-asyncio", "anyio"],
)
def test_a_stall_and_a_forgotten_await_fail_the_test(
    pytester: pytest.Pytester, mark: str, conftest: str, runs: int
) -> None:
    path = pytester.makepyfile(test_mistakes=MISTAKES.replace("MARK", mark))
    lines = path.read_text().splitlines()

    def line(of: str) -> int:
        return next(n for n, text in enumerate(lines, 1) if of in text)

    if conftest:
        pytester.makeconftest(conftest)
    # A runaway body used to hang here until an outside timeout; now the watchdog fails it.
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "-o", "asyncio_default_fixture_loop_scope=function",
        "-p", "timeout", "--timeout=30", timeout=120,
    )  # fmt: skip
    # The test that forgot an await at shutdown passes, then its teardown errors.
    result.assert_outcomes(passed=2 * runs, failed=2 * runs, errors=runs)
    spin = line("while True:  # forgot")
    result.stdout.fnmatch_lines(
        [f"*StallError: 'spin' (body) held the event loop for * at *test_mistakes.py:{spin} in *"]
    )
    result.stdout.fnmatch_lines(
        [
            "1 ivy_async coroutine was never awaited in the test:",
            f"test_mistakes.py:{line('ctx.sleep(1.0)')}: ctx.sleep() in command 'arm_up' was "
            "never awaited, so it did "
            "nothing (a coroutine runs only when awaited): write `await ctx.sleep(1.0)`",
        ]
    )
    result.stdout.fnmatch_lines(
        [
            "*ERROR at teardown of test_forgot_await_at_shutdown*",
            "1 ivy_async coroutine was never awaited while the scheduler shut down:",
            f"test_mistakes.py:{line('ctx.wait_until')}: ctx.wait_until() in command 'hold' was "
            "never awaited*",
        ]
    )
    # The team's own coroutine is Python's business (its warning), not a failure.
    result.stdout.fnmatch_lines(["*coroutine 'helper' was never awaited*"])
    result.stdout.no_fnmatch_line("*helper() * was never awaited, so it did nothing*")


def test_the_options_an_override_leaves_out_keep_the_plugins_defaults() -> None:
    assert _scheduler_options({}) == {
        "period": None,
        "propagate_failures": True,
        "stall_action": "fail",
    }
    assert _scheduler_options({"hook_timeout": 0.1}) == {
        "period": None,
        "propagate_failures": True,
        "stall_action": "fail",
        "hook_timeout": 0.1,
    }
    assert _scheduler_options({"stall_action": "report"})["stall_action"] == "report"
    # Failing a stall needs the watchdog: off, stalls are not failed (nor refused).
    assert _scheduler_options({"stall_threshold": None})["stall_action"] == "report"


def test_an_override_can_report_stalls_instead(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(
        test_report="""
import time, logging
import pytest
from ivy_async import Context, Scheduler, command
from ivy_async.testing import advance


@pytest.fixture
def ivy_scheduler_options():
    return {"stall_action": "report", "stall_threshold": 0.05}


@command
async def slow(ctx: Context) -> None:
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        pass


@pytest.mark.asyncio
async def test_slow(ivy_scheduler: Scheduler, caplog) -> None:
    run = ivy_scheduler.schedule(slow)
    await advance(ivy_scheduler, 0.1)
    assert run.exception is None
    assert "stall: command 'slow' (body)" in caplog.text
"""
    )
    result = pytester.runpytest_subprocess(
        "-p", "no:cacheprovider", "-o", "asyncio_default_fixture_loop_scope=function", timeout=120
    )
    result.assert_outcomes(passed=1)


# -- quiet under a runner that imports the robot first (`robotpy test`) ---------------------------

IMPORTS_FIRST = """
import sys

import ivy_async  # what `robotpy test` does: it imports the robot before it starts pytest

import pytest

sys.exit(pytest.main(["-p", "no:cacheprovider", "test_one.py", *sys.argv[1:]]))
"""

CHILD = """
import multiprocessing
import sys

import pytest


def run() -> None:
    # pyfrc's isolated robot tests: pytest again in a child process, reporting to the parent.
    sys.exit(pytest.main(["-p", "no:cacheprovider", "-p", "no:terminalreporter", *ARGS]))


if __name__ == "__main__":
    child = multiprocessing.get_context("spawn").Process(target=run)
    child.start()
    child.join(60)
    sys.exit(child.exitcode)
"""


def test_no_rewrite_warning_when_the_robot_was_imported_first(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_one="def test_one():\n    assert True\n")
    script = pytester.makepyfile(first=IMPORTS_FIRST)
    quiet = pytester.runpython(script)
    assert quiet.ret == 0, quiet.stdout.str()
    quiet.stdout.fnmatch_lines(["*1 passed*"])
    quiet.stdout.no_fnmatch_line("*cannot be rewritten*")
    # Without the plugin, pytest does warn: the check above can fail.
    loud = pytester.runpython_c(IMPORTS_FIRST.replace("*sys.argv[1:]", '"-p", "no:ivy_async"'))
    loud.stdout.fnmatch_lines(["*cannot be rewritten*anyio*"])


def test_spurious_rewrite_warning_names_only_the_two_packages() -> None:
    prefix = "x.py:1: PytestAssertRewriteWarning: Module already imported so cannot be rewritten"
    assert _spurious_rewrite_warning(f"{prefix}; anyio\n  self._mark(hook)\n")
    assert _spurious_rewrite_warning(f"{prefix}: ivy_async")
    assert not _spurious_rewrite_warning(f"{prefix}; anyio_extras")
    assert not _spurious_rewrite_warning(f"{prefix}; robot")


@pytest.mark.parametrize("plugin", ["ivy_async", None], ids=["with-plugin", "without"])
def test_a_child_run_leaves_pytest_asyncios_deprecation_to_its_parent(
    pytester: pytest.Pytester, plugin: str | None
) -> None:
    pytester.makepyfile(test_one="def test_one():\n    assert True\n")
    args = '["test_one.py"]' if plugin else '["test_one.py", "-p", "no:ivy_async"]'
    script = pytester.makepyfile(child=CHILD.replace("*ARGS", f"*{args}"))
    result = pytester.runpython(script)
    assert result.ret == 0, result.stdout.str() + result.stderr.str()
    printed = "asyncio_default_fixture_loop_scope" in result.stdout.str() + result.stderr.str()
    assert printed is (plugin is None)


@pytest.mark.anyio
async def test_unawaited_notes_ivy_async_coroutines_and_warns_as_python_does(
    sched: Scheduler,
) -> None:
    async def helper() -> None:
        pass

    async def arm_up(ctx: Context) -> None:
        ctx.sleep(1.0)  # type: ignore[unused-coroutine]
        helper()  # type: ignore[unused-coroutine]

    with _Unawaited() as unawaited, warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter("always")
        sched.schedule(Command(arm_up, name="arm up"))
        await sched.settle()
    assert sorted(str(w.message) for w in warned) == [
        "coroutine 'Context.sleep' was never awaited",
        "coroutine 'test_unawaited_notes_ivy_async_coroutines_and_warns_as_python_does.<locals>."
        "helper' was never awaited",
    ]
    assert {w.filename for w in warned} == {__file__}  # the line that forgot it, as Python says
    (found,) = unawaited.new()
    assert found.endswith(
        ": ctx.sleep() in command 'arm up' was never awaited, so it did nothing (a coroutine runs "
        "only when awaited): write `await ctx.sleep(1.0)`"
    )
    assert unawaited.new() == []
