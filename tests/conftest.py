"""Shared fixtures: every async test runs on asyncio and trio (anyio's pytest plugin)."""

from __future__ import annotations

import os
from collections.abc import AsyncIterator

import pytest
from hypothesis import HealthCheck, settings

from ivy_async import Scheduler
from ivy_async.testing import VirtualClock

# ivy_async's pytest plugin (ivy_clock, ivy_scheduler), loaded here rather than through its
# entry point, which pyproject.toml blocks for this suite so that coverage sees the package load.
pytest_plugins = ("ivy_async.pytest_plugin", "pytester")

settings.register_profile(
    "dev", max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci", max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))


@pytest.fixture(params=["asyncio", "trio"])
def anyio_backend(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
async def sched(clock: VirtualClock) -> AsyncIterator[Scheduler]:
    """A manually ticked scheduler on a virtual clock (failures are isolated, as on a robot)."""
    async with Scheduler(period=None, clock=clock) as s:
        yield s
