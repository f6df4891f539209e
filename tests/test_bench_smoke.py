"""The benchmarks never rot: ``python -m benchmarks --smoke`` runs every row (no timing checked)."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.__main__ import main


def test_smoke_run_measures_every_row_and_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "latest.json"
    assert main(["--smoke", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    groups = {row["group"] for row in report["rows"]}
    assert {"busy coroutine", "busy built/utility", "mixed 10% busy / 90% sleeping"} <= groups
    assert {"parked", "schedule()", "waiting line", "handover", "memory", "periodic loop"} <= groups
    assert {"stall watchdog"} <= groups
    # The periodic loop's error and the watchdog's cost (a difference of two timings) may be 0.
    differences = ("periodic loop", "stall watchdog")
    assert all(row["value"] > 0 for row in report["rows"] if row["group"] not in differences)
    assert all(row["met"] is None for row in report["rows"])  # a smoke run judges nothing
