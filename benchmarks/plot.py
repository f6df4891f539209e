"""Draw µs per tick against N for busy coroutine commands, and the table as Markdown.

    python -m benchmarks.plot [benchmarks/results/latest.json] [docs/img/benchmarks.png]
    python -m benchmarks.plot --markdown [benchmarks/results/latest.json]
    python -m benchmarks.plot --docs [benchmarks/results/latest.json]   # into docs/benchmarks.md

Drawing needs matplotlib (the ``bench`` and ``plot`` extras).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["environment_line", "markdown", "plot", "update_docs"]

TABLE_MARK = "<!-- the table: python -m benchmarks.plot --markdown -->"

_STYLE = {
    "ivy_async asyncio": ("tab:blue", "-", "o"),
    "ivy_async uvloop": ("tab:cyan", "-", "o"),
    "ivy_async trio": ("tab:purple", "-", "o"),
    "asyncio floor": ("tab:blue", ":", "."),
    "uvloop floor": ("tab:cyan", ":", "."),
    "trio floor": ("tab:purple", ":", "."),
    "commands2": ("tab:red", "--", "s"),
}


def _series(report: dict[str, Any]) -> dict[str, dict[int, float]]:
    series: dict[str, dict[int, float]] = {}
    for row in report["rows"]:
        if row["group"] != "busy coroutine":
            continue
        n = int(row["name"].removeprefix("N="))
        # ivy_async is measured twice (beside the floor, beside commands2): plot the first.
        series.setdefault(f"ivy_async {row['backend']}", {}).setdefault(n, row["value"])
        if row["peer_value"] is not None:
            series.setdefault(row["peer"], {}).setdefault(n, row["peer_value"])
    for row in report["rows"]:  # built commands: ivy_async's fast path, beside commands2
        if row["group"] == "busy built/utility" and row["name"].startswith("Command.build"):
            n = int(row["name"].rpartition("N=")[2])
            series.setdefault("ivy_async built (asyncio)", {})[n] = row["value"]
    return series


def plot(report: dict[str, Any], out: Path) -> None:
    """Write the chart for ``report`` (the JSON the suite writes) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8), dpi=120)
    for name, points in sorted(_series(report).items()):
        ns = sorted(points)
        color, line, marker = _STYLE.get(name, ("tab:green", "-", "^"))
        ax.plot(ns, [points[n] for n in ns], line, marker=marker, color=color, label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("N busy commands (each: count, then wait for the next tick)")
    ax.set_ylabel("µs per tick (median)")
    env = report.get("environment", {})
    ax.set_title(f"Cost of one tick (Python {env.get('python', '?')}, {env.get('machine', '')})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)


def _num(value: float | None) -> str:
    if value is None:
        return ""
    return f"{value:,.1f}" if abs(value) >= 10 else f"{value:.2f}"


def markdown(report: dict[str, Any]) -> str:
    """The report's rows as a Markdown table (what docs/benchmarks.md shows)."""
    lines = [
        "| benchmark | case | backend | ivy_async | peer | ratio | target | verdict |",
        "|---|---|---|---:|---:|---:|---|---|",
    ]
    for row in report["rows"]:
        peer = f"{_num(row['peer_value'])} ({row['peer']})" if row["peer_value"] is not None else ""
        ratio = f"{row['ratio']:.2f}×" if row["ratio"] is not None else ""
        verdict = {True: "met", False: "**missed**", None: ""}[row["met"]]
        case = row["name"] + (f"; {row['note']}" if row["note"] else "")
        lines.append(
            f"| {row['group']} | {case} | {row['backend']} | {_num(row['value'])} {row['unit']}"
            f" | {peer} | {ratio} | {row['target']} | {verdict} |"
        )
    return "\n".join(lines)


def environment_line(report: dict[str, Any]) -> str:
    """The sentence above the table: the machine, the versions, the clock and the run's size."""
    env = report.get("environment", {})
    cfg = report.get("config", {})
    versions = ", ".join(
        f"{name} {env[key]}"
        for key, name in (
            ("python", "Python"),
            ("anyio", "anyio"),
            ("trio", "trio"),
            ("uvloop", "uvloop"),
            ("commands2", "robotpy-commands-v2"),
        )
        if key in env
    )
    return (
        f"Measured on {env.get('cpu', env.get('machine', '?'))} ({env.get('cores', '?')} cores,"
        f" {env.get('platform', '?')}), on {env.get('when', '?')}; {versions};"
        f" clock: {env.get('clock', '?')}; medians over {cfg.get('rounds', '?')} rounds of"
        f" {cfg.get('ticks', '?')} ticks; the whole run took {report.get('seconds', 0):.0f} s."
        " Times are µs unless the unit says otherwise."
    )


def update_docs(report: dict[str, Any], page: Path) -> None:
    """Replace the table of ``page`` (the environment line and the table after
    :data:`TABLE_MARK`, up to the end of its ``<div>``) with the report's."""
    text = page.read_text(encoding="utf-8")
    head, mark, rest = text.partition(TABLE_MARK)
    if not mark:
        raise ValueError(f"{page} has no {TABLE_MARK!r} line")
    end = rest.find("</div>")
    if end < 0:
        raise ValueError(f"{page}: the table's </div> is missing")
    block = (
        f'\n{environment_line(report)}\n\n<div class="compact-table" markdown>\n\n'
        f"{markdown(report)}\n\n"
    )
    page.write_text(head + mark + block + rest[end:], encoding="utf-8")


def main(argv: list[str]) -> None:
    if argv and argv[0] in ("--markdown", "--docs"):
        source = (
            Path(argv[1]) if len(argv) > 1 else Path(__file__).parent / "results" / "latest.json"
        )
        report = json.loads(source.read_text())
        if argv[0] == "--docs":
            page = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
            update_docs(report, page)
            print(f"wrote the table into {page}")
            return
        print(markdown(report))
        return
    source = Path(argv[0]) if argv else Path(__file__).parent / "results" / "latest.json"
    out = Path(argv[1]) if len(argv) > 1 else Path("docs/img/benchmarks.png")
    plot(json.loads(source.read_text()), out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(sys.argv[1:])
