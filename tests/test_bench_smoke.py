"""The benchmarks never rot: ``python -m benchmarks --smoke`` runs every row (no timing checked)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmarks.__main__ import main
from benchmarks._suite import GROUPS, select_groups


# Every row on three backends: seconds alone, but a shared 2-core machine under load (a suite on
# both cores beside it) has taken it past the default minute.
@pytest.mark.timeout(300)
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
    # Every handover, coroutine and built, and the memory of coroutine and built runs.
    names = {row["name"] for row in report["rows"] if row["group"] == "handover"}
    assert {"coroutine → coroutine: schedule → first line"} <= names
    assert {"built → built: schedule → first line"} <= names
    memory = [row["name"] for row in report["rows"] if row["group"] == "memory"]
    assert sum("coroutine" in name for name in memory) == 3
    assert sum("built" in name for name in memory) == 2
    # The floor ladders: every rung of each, each against its bottom rung, ivy_async on top.
    floors = [row for row in report["rows"] if row["group"] == "floors"]
    rungs = {row["name"].split(":")[0] for row in floors}
    assert {
        f"handover {key}" for key in ("a", "b", "b'", "c", "c'", "d", "e", "f", "f'", "f''")
    } <= rungs
    assert {f"busy N=10 {key}" for key in ("a", "a'", "b", "c")} <= rungs
    assert sum(row["name"].startswith("memory per parked task") for row in floors) == 6
    assert all(row["ratio"] is not None and row["target"] == "" for row in floors)
    # Every row with a target says it, so a full run judges each one.
    targeted = [row for row in report["rows"] if row["target"]]
    assert any("commands2" in row["target"] for row in targeted)


def test_a_floor_rung_that_skips_its_work_is_refused() -> None:
    from benchmarks.peers.ladder import HANDOVER_RUNGS, _check_handover, _Counts

    counts = _Counts()
    counts.victims = counts.newcomers = 3
    counts.caught = 2  # one victim's scope did not catch its own cancellation
    with pytest.raises(RuntimeError, match=r"rung b .*their own cancellation: 2 of 3"):
        _check_handover(HANDOVER_RUNGS[1], counts, [], 3)
    counts.caught = 3
    _check_handover(HANDOVER_RUNGS[1], counts, [], 3)
    with pytest.raises(RuntimeError, match="rung b: a task failed: ValueError"):
        _check_handover(HANDOVER_RUNGS[1], counts, [ValueError("boom")], 3)


def test_the_floor_ladders_refuse_an_empty_measure() -> None:
    import asyncio

    from benchmarks.peers import ladder

    with pytest.raises(ValueError, match="samples must be >= 1, not 0"):
        asyncio.run(ladder.handover_rung_us(ladder.HANDOVER_RUNGS[0], 0))
    with pytest.raises(ValueError, match="n must be >= 1, not 0"):
        asyncio.run(ladder.memory_per_parked_task(ladder.MEMORY_RUNGS[0], 0))
    with pytest.raises(ValueError, match="n must be >= 1, not -1"):
        asyncio.run(ladder.busy_rung_us(ladder.BUSY_RUNGS[0], -1, 5))


def test_only_runs_the_groups_named(tmp_path: Path) -> None:
    out = tmp_path / "some.json"
    assert main(["--smoke", "--only", "memory,HANDOVER", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert {row["group"] for row in report["rows"]} == {"handover", "memory"}
    assert report["config"]["groups"] == ["handover", "memory"]


def test_only_selects_by_name_or_start() -> None:
    assert select_groups(None) == list(GROUPS)
    assert select_groups("busy") == ["busy coroutine", "busy built/utility"]
    assert select_groups("memory, busy coroutine") == ["busy coroutine", "memory"]
    with pytest.raises(ValueError, match="the groups: busy coroutine"):
        select_groups("nothing")


def test_only_rejects_an_unknown_group(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--smoke", "--only", "nothing"])
    assert "no benchmark group 'nothing'" in capsys.readouterr().err


def test_the_docs_table_is_replaced_from_a_report(tmp_path: Path) -> None:
    from benchmarks.plot import TABLE_MARK, update_docs

    page = tmp_path / "benchmarks.md"
    page.write_text(f"# B\n\n{TABLE_MARK}\nold line\n\n| old |\n\n</div>\n\n![plot](x.png)\n")
    report = {
        "config": {"rounds": 5, "ticks": 200},
        "environment": {"cpu": "A CPU", "cores": "2", "python": "3.11.7", "anyio": "4.16.0"},
        "seconds": 100.0,
        "rows": [
            {"group": "g", "name": "n", "backend": "asyncio", "value": 1.0, "unit": "µs",
             "peer": "", "peer_value": None, "ratio": None, "target": "", "met": None,
             "note": ""},
        ],
    }  # fmt: skip
    update_docs(report, page)
    text = page.read_text()
    assert "old" not in text
    assert "Measured on A CPU (2 cores" in text
    assert "Python 3.11.7, anyio 4.16.0" in text
    assert "| g | n | asyncio | 1.00 µs |" in text
    assert text.endswith("</div>\n\n![plot](x.png)\n")


def test_help_lists_every_group(capsys: pytest.CaptureFixture[str]) -> None:
    # A group's name may hold a "%" ("mixed 10% busy / 90% sleeping"), which argparse's help
    # formatting would take for a placeholder.
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for group in GROUPS:
        assert " ".join(group.split()) in out
