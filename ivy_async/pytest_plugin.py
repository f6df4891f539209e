"""ivy_async's pytest plugin: the ``ivy_clock`` and ``ivy_scheduler`` fixtures.

pytest loads it by itself once ivy_async is installed (the ``pytest11`` entry point named
``ivy_async``); nothing to add to a ``conftest.py``. Both fixtures are fresh for each test.

- ``ivy_clock``: a ``VirtualClock`` at 0.0.
- ``ivy_scheduler``: a started ``Scheduler(period=None, clock=ivy_clock,
  propagate_failures=True, stall_action="fail")``; after the test it is shut down, every run
  ended with its hooks. Override the ``ivy_scheduler_options`` fixture to change an option (the
  ones it leaves out keep these defaults).

In a test, what would be a silent bug on the robot is a failure:

- a command that raises fails the test at the next ``tick()``/``settle()``;
- a body that holds the event loop (``while not arm.at_top(): pass``) is failed in place by the
  stall watchdog after 0.1 s, naming its line, instead of hanging the test (``stall_action=
  "fail"``; ``"report"`` where the interpreter cannot raise into running code, or when the
  options turn the watchdog off);
- an ivy_async coroutine called without ``await`` (``ctx.sleep(1.0)``, which does nothing and
  lets the body run on) fails the test, naming the line and the command.

>>> @pytest.mark.asyncio                                   # or @pytest.mark.anyio
... async def test_hold_resumes_after_scoring(ivy_scheduler: Scheduler) -> None:
...     holding = ivy_scheduler.schedule(hold_arm)
...     ivy_scheduler.schedule(score)
...     await advance(ivy_scheduler, 1.0)
...     assert holding.state is RunState.RUNNING

Why ``ivy_scheduler`` is not simply ``async with Scheduler() as s: yield s``
-----------------------------------------------------------------------------
A running scheduler owns an anyio task group, and a task group must be left by the task that
entered it. anyio's pytest plugin runs a test's fixtures and the test in one task, so there the
fixture does just that. pytest-asyncio runs an async fixture's setup and its teardown as two
separate tasks, and leaving the scheduler there fails with anyio's "Attempted to exit cancel
scope in a different task than it was entered in". So under pytest-asyncio the scheduler is
entered and left by a *host* task of its own, which waits in between; the test calls it from
its own task, as ``SyncScheduler`` calls the scheduler it hosts.

The two plugins also disagree on which async fixtures are theirs, so ``ivy_scheduler`` itself is
a plain fixture that asks for the async one of whichever plugin runs the test.
"""

from __future__ import annotations

import asyncio
import contextlib
import linecache
import multiprocessing
import os
import sys
import traceback
import types
import warnings
from collections.abc import AsyncIterator, Iterator
from pathlib import Path
from typing import Any

import pytest

from ._current import scheduler_var
from ._scheduler import Scheduler
from .testing import VirtualClock

try:
    import pytest_asyncio
except ImportError:  # pragma: no cover - pytest-asyncio is optional
    pytest_asyncio = None  # type: ignore[assignment]

__all__ = ("ivy_clock", "ivy_scheduler", "ivy_scheduler_options")


@pytest.fixture
def ivy_clock() -> VirtualClock:
    """A fresh ``VirtualClock`` at 0.0; ``ivy_scheduler`` runs on it."""
    return VirtualClock()


# What a test wants that a robot does not: failures and stalls fail the test.
_DEFAULTS: dict[str, Any] = {"period": None, "propagate_failures": True, "stall_action": "fail"}


@pytest.fixture
def ivy_scheduler_options() -> dict[str, Any]:
    """Keyword options for ``ivy_scheduler``'s Scheduler, besides its clock; override to change.

    The options an override leaves out keep the plugin's defaults: ``period=None``,
    ``propagate_failures=True`` and ``stall_action="fail"``.

    >>> @pytest.fixture                                   # doctest: +SKIP
    ... def ivy_scheduler_options() -> dict[str, Any]:
    ...     # failures logged and isolated, as on the robot; stalls reported, not failed
    ...     return {"propagate_failures": False, "stall_action": "report"}
    """
    return dict(_DEFAULTS)


@pytest.fixture
def ivy_scheduler(request: pytest.FixtureRequest) -> Scheduler:
    """A started scheduler on ``ivy_clock``, shut down after the test with every run ended.

    For ``@pytest.mark.asyncio`` (pytest-asyncio) and ``@pytest.mark.anyio`` tests.
    """
    if "anyio_backend" in request.fixturenames:
        return request.getfixturevalue("_ivy_scheduler_anyio")  # type: ignore[no-any-return]
    if request.node.get_closest_marker("asyncio") is not None and pytest_asyncio is not None:
        return request.getfixturevalue("_ivy_scheduler_asyncio")  # type: ignore[no-any-return]
    raise pytest.UsageError(
        f"{request.node.nodeid}: ivy_scheduler needs an async test run by an async plugin; "
        "mark it @pytest.mark.asyncio (pytest-asyncio) or @pytest.mark.anyio"
    )


def _can_fail_stalls() -> bool:
    # What Scheduler itself requires of stall_action="fail" (it refuses it elsewhere).
    return sys.implementation.name == "cpython" and getattr(sys, "_is_gil_enabled", lambda: True)()


def _scheduler_options(options: dict[str, Any]) -> dict[str, Any]:
    """The Scheduler options ``ivy_scheduler`` uses: the plugin's defaults, then ``options``.

    ``stall_action="fail"`` is a default only where it can work: not when ``options`` turn the
    watchdog off (``stall_threshold=None``), nor on an interpreter that cannot raise into running
    code; there stalls are reported.

    >>> _scheduler_options({"stall_threshold": None})["stall_action"]
    'report'
    """
    # Typed as Any on purpose: the options are the user's, and Scheduler checks each at once.
    merged: dict[str, Any] = {**_DEFAULTS, **options}
    if "stall_action" not in options and (
        options.get("stall_threshold", "auto") is None or not _can_fail_stalls()
    ):
        merged["stall_action"] = "report"
    return merged


def _make(clock: VirtualClock, options: dict[str, Any]) -> Scheduler:
    return Scheduler(**{**_scheduler_options(options), "clock": clock})


# -- coroutines called without await ------------------------------------------------------------
#
# `ctx.sleep(1.0)` without `await` makes a coroutine that never runs: the body goes straight on
# and the command ends early, and Python only warns "coroutine 'Context.sleep' was never awaited"
# (once per line, and not at all under some warning filters). In a test it is a failure. CPython
# reports every coroutine that is dropped before it started through
# `warnings._warn_unawaited_coroutine(coro)`, looked up on the warnings module each time; while a
# test holds `ivy_scheduler`, that function is replaced by one that notes ivy_async's own
# coroutines, then warns exactly as the original does (the same message, at the same line).
# Where the interpreter has no such function the check is off.

_PACKAGE = str(Path(__file__).resolve().parent) + os.sep


class _Unawaited:
    """The ivy_async coroutines dropped without ``await`` while it is installed, as messages.

    >>> with _Unawaited() as unawaited:                    # doctest: +SKIP
    ...     ...                                           # a body forgets ``await ctx.tick()``
    >>> unawaited.found
    ["robot.py:12: ctx.tick() in command 'hold' was never awaited, ..."]
    """

    def __init__(self) -> None:
        self.found: list[str] = []
        self.reported = 0
        self._patch = pytest.MonkeyPatch()

    def __enter__(self) -> _Unawaited:
        if hasattr(warnings, "_warn_unawaited_coroutine"):
            self._patch.setattr(warnings, "_warn_unawaited_coroutine", self._warn)
        return self

    def __exit__(self, *exc: object) -> None:
        self._patch.undo()

    def _warn(self, coro: types.CoroutineType[Any, Any, Any]) -> None:
        # Called by the interpreter where the coroutine was dropped: frame 1 is that code.
        with contextlib.suppress(Exception):  # never fail inside a finaliser
            if coro.cr_code.co_filename.startswith(_PACKAGE):
                self.found.append(_describe(coro, sys._getframe(1)))
        message = f"coroutine '{coro.__qualname__}' was never awaited"
        if coro.cr_origin is not None:  # origin tracking on (asyncio's debug mode)
            origin = [(f, n, name, linecache.getline(f, n)) for f, n, name in coro.cr_origin]
            created = "".join(traceback.format_list(list(reversed(origin))))
            message += "\nCoroutine created at (most recent call last)\n" + created.rstrip("\n")
        warnings.warn(message, RuntimeWarning, stacklevel=2, source=coro)

    def new(self) -> list[str]:
        """The messages found since the last call."""
        found, self.reported = self.found[self.reported :], len(self.found)
        return found


def _describe(coro: types.CoroutineType[Any, Any, Any], frame: types.FrameType | None) -> str:
    owner = coro.cr_frame.f_locals.get("self") if coro.cr_frame is not None else None
    run = getattr(owner, "run_handle", None)  # a Context: whose body forgot it
    call = f"ctx.{coro.__name__}()" if run is not None else f"{coro.__qualname__}()"
    where, fix = "?", f"await {call}"
    if frame is not None:
        filename = frame.f_code.co_filename
        line = linecache.getline(filename, frame.f_lineno).split(" #", 1)[0].strip()
        if line.startswith(call[: -len("()")] + "("):  # the call alone: the fix is to await it
            fix = f"await {line}"
        with contextlib.suppress(ValueError):  # another drive on Windows
            if not os.path.relpath(filename).startswith(".."):
                filename = os.path.relpath(filename)
        where = f"{filename}:{frame.f_lineno}"
    who = f" in command {run.command.name!r}" if run is not None else ""
    return (
        f"{where}: {call}{who} was never awaited, so it did nothing (a coroutine runs only when "
        f"awaited): write `{fix}`"
    )


def _fail_if_unawaited(unawaited: _Unawaited, when: str) -> None:
    found = unawaited.new()
    if found:
        count = "1 ivy_async coroutine was" if len(found) == 1 else f"{len(found)} were"
        pytest.fail(f"{count} never awaited {when}:\n" + "\n".join(found), pytrace=False)


_UNAWAITED = pytest.StashKey[_Unawaited]()


@contextlib.contextmanager
def _watching(request: pytest.FixtureRequest) -> Iterator[None]:
    """Record unawaited ivy_async coroutines from here to the scheduler's shutdown; the test
    fails for those of its call (``pytest_runtest_call``), its teardown for the rest."""
    with _Unawaited() as unawaited:
        request.node.stash[_UNAWAITED] = unawaited
        yield
    _fail_if_unawaited(unawaited, "while the scheduler shut down")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    """Fail a test that used ``ivy_scheduler`` for the ivy_async coroutines it never awaited."""
    unawaited = item.stash.get(_UNAWAITED, None)
    try:
        result = yield
    except BaseException:
        if unawaited is not None and unawaited.found:
            item.add_report_section("call", "ivy_async", "\n".join(unawaited.new()))
        raise
    if unawaited is not None:
        _fail_if_unawaited(unawaited, "in the test")
    return result


@pytest.fixture
async def _ivy_scheduler_anyio(
    request: pytest.FixtureRequest, ivy_clock: VirtualClock, ivy_scheduler_options: dict[str, Any]
) -> AsyncIterator[Scheduler]:
    # anyio's plugin runs this setup, the test and this teardown in one task.
    with _watching(request):
        async with _make(ivy_clock, ivy_scheduler_options) as sched:
            yield sched


@contextlib.asynccontextmanager
async def _hosted(sched: Scheduler) -> AsyncIterator[Scheduler]:
    """``async with sched``, entered and left by a host task, so that the code around this may
    resume in another task (pytest-asyncio's teardown) without leaving the task group there."""
    loop = asyncio.get_running_loop()
    opened: asyncio.Future[None] = loop.create_future()
    stop: asyncio.Future[None] = loop.create_future()

    async def host() -> None:
        async with sched:
            opened.set_result(None)
            await stop

    task = loop.create_task(host(), name="ivy_async scheduler host (pytest)")
    await asyncio.wait((opened, task), return_when=asyncio.FIRST_COMPLETED)
    if not opened.done():  # the scheduler failed to start: say why
        task.result()
    # The host's context holds the current scheduler; the test's must too, for
    # current_scheduler() and cmd.schedule().
    token = scheduler_var.set(sched)
    try:
        yield sched
    finally:
        with contextlib.suppress(ValueError):  # a teardown run in another context
            scheduler_var.reset(token)
        stop.set_result(None)
        await task  # shutdown: every run ends; a kept command failure is raised here


if pytest_asyncio is not None:

    @pytest_asyncio.fixture
    async def _ivy_scheduler_asyncio(
        request: pytest.FixtureRequest,
        ivy_clock: VirtualClock,
        ivy_scheduler_options: dict[str, Any],
    ) -> AsyncIterator[Scheduler]:
        with _watching(request):
            async with _hosted(_make(ivy_clock, ivy_scheduler_options)) as sched:
                yield sched


# -- quiet under `robotpy test` -----------------------------------------------------------------
#
# `robotpy test` (pyfrc) imports the robot, hence ivy_async and anyio, before it starts pytest,
# and runs each robot test again in a process of its own. Two warnings follow that say nothing
# about the team's code:
#
# - pytest marks each plugin's package for assertion rewriting when it starts; ivy_async and anyio
#   are imported already, so it warns "Module already imported so cannot be rewritten" for them.
#   What pytest rewrites them for, their plugin modules, are imported only later, as plugins,
#   and rewritten then; the warning is dropped from the summary when that is so.
# - pytest-asyncio's "asyncio_default_fixture_loop_scope is unset" deprecation is printed by
#   every run of pytest, so once per test; a run in a child process that reports to its parent
#   (no terminal of its own) leaves it to the parent, which shows it once.

_REWRITE_WARNING = "Module already imported so cannot be rewritten"
_LOOP_SCOPE_UNSET = 'The configuration option "asyncio_default_fixture_loop_scope" is unset'


def _plugin_was_rewritten(package: str) -> bool:
    plugin = sys.modules.get(f"{package}.pytest_plugin")
    loader = getattr(plugin, "__loader__", None)
    return type(loader).__name__ == "AssertionRewritingHook"


def _spurious_rewrite_warning(message: str) -> bool:
    """Whether ``message`` is pytest's rewrite warning for ivy_async or anyio imported before
    pytest started, while their plugin modules were still rewritten (so nothing was lost)."""
    for package in ("ivy_async", "anyio"):
        for separator in (": ", "; "):  # pytest before 8.4 and since
            if f"{_REWRITE_WARNING}{separator}{package}\n" in f"{message}\n":
                return _plugin_was_rewritten(package)
    return False


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """In a run that reports to a parent pytest (pyfrc's isolated robot tests), leave
    pytest-asyncio's configuration deprecation to the parent, which shows it once."""
    if multiprocessing.parent_process() is not None and config.pluginmanager.is_blocked(
        "terminalreporter"
    ):
        # Inside pytest's own warnings context for pytest_configure: undone when it ends.
        warnings.filterwarnings(
            "ignore", message=_LOOP_SCOPE_UNSET, category=pytest.PytestDeprecationWarning
        )


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Drop the rewrite warnings that ``_spurious_rewrite_warning`` recognises from the summary
    (this runs inside the terminal reporter's own ``pytest_sessionfinish``, before it prints)."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    stats: dict[str, list[Any]] = getattr(reporter, "stats", {})
    found = stats.get("warnings")
    if found:
        found[:] = [w for w in found if not _spurious_rewrite_warning(getattr(w, "message", ""))]
        if not found:
            del stats["warnings"]
