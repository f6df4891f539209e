"""ivy_async's pytest plugin: the ``ivy_clock`` and ``ivy_scheduler`` fixtures.

pytest loads it by itself once ivy_async is installed (the ``pytest11`` entry point named
``ivy_async``); nothing to add to a ``conftest.py``. Both fixtures are fresh for each test.

- ``ivy_clock``: a ``VirtualClock`` at 0.0.
- ``ivy_scheduler``: a started ``Scheduler(period=None, clock=ivy_clock,
  propagate_failures=True)``; after the test it is shut down, every run ended with its hooks. A
  command that raises fails the test at the next ``tick()``/``settle()``; override the
  ``ivy_scheduler_options`` fixture to change the scheduler's options.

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
from collections.abc import AsyncIterator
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


@pytest.fixture
def ivy_scheduler_options() -> dict[str, Any]:
    """Keyword options for ``ivy_scheduler``'s Scheduler, besides its clock; override to change.

    >>> @pytest.fixture                                   # doctest: +SKIP
    ... def ivy_scheduler_options() -> dict[str, Any]:
    ...     return {"propagate_failures": False, "hook_timeout": 0.1}
    """
    return {"period": None, "propagate_failures": True}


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


def _make(clock: VirtualClock, options: dict[str, Any]) -> Scheduler:
    # Typed as Any on purpose: the options are the user's, and Scheduler checks each at once.
    merged: dict[str, Any] = {"period": None, **options, "clock": clock}
    return Scheduler(**merged)


@pytest.fixture
async def _ivy_scheduler_anyio(
    ivy_clock: VirtualClock, ivy_scheduler_options: dict[str, Any]
) -> AsyncIterator[Scheduler]:
    # anyio's plugin runs this setup, the test and this teardown in one task.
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
        ivy_clock: VirtualClock, ivy_scheduler_options: dict[str, Any]
    ) -> AsyncIterator[Scheduler]:
        async with _hosted(_make(ivy_clock, ivy_scheduler_options)) as sched:
            yield sched
