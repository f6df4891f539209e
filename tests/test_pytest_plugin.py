"""The pytest plugin, as a team's own test suite meets it: a fresh pytest in a subprocess that
finds the plugin through its entry point, under pytest-asyncio (strict and auto mode) and under
anyio's plugin on both backends."""

from __future__ import annotations

import pytest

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
