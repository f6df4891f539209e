"""The soak, shortened for CI: churn for 25,000 ticks per backend, and nothing may grow.

``make soak`` runs the long one (1,000,000 ticks); see benchmarks/soak.py for what is checked.
"""

from __future__ import annotations

import pytest

from benchmarks.soak import check, counted_reports, soak

# `make test-long` runs it; `make test` leaves it out.
pytestmark = [pytest.mark.anyio, pytest.mark.long]

TICKS = 25_000


@pytest.mark.timeout(300)
async def test_soak_keeps_memory_tasks_and_tables_flat(anyio_backend: str) -> None:
    with counted_reports() as reports:
        report = await soak(TICKS, backend=anyio_backend)
    print(report.summary())
    assert check(report) == []
    assert report.started == report.ended > 0
    assert reports.count >= report.injected > 0  # every injected failure was reported
    assert report.suspensions > 0
    assert (report.schedules + report.cancels) / (TICKS * 0.02) > 200  # churn per robot second
