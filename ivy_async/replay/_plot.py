"""`draw_timeline`: a replayed match as a picture, one row per requirement, with the first
divergence marked.

The rows are rebuilt from the decisions in the log alone (started and resumed runs hold their
requirements until they end or are suspended), so any log written by ``ivy_async.replay`` can
be drawn, a recording or a replay's output. Needs matplotlib (the ``plot`` extra); draws
off-screen.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ivy_async._errors import IvyTypeError

from ._compare import Comparison, Divergence
from ._format import Cycle, read_log
from ._log import Log

__all__ = ["draw_timeline"]

_PALETTE = (
    "#4e79a7",
    "#f28e2b",
    "#59a14f",
    "#b07aa1",
    "#edc948",
    "#76b7b2",
    "#ff9da7",
    "#9c755f",
    "#bab0ac",
    "#e15759",
)


def _bars(
    cycles: list[Cycle],
) -> tuple[list[str], list[tuple[str, str, float, float, str]], float]:
    """(rows, bars (row, command, start, end, how it ended), end time) from the decisions."""
    holding: dict[int, tuple[str, list[str], float]] = {}  # run id -> (name, rows, since)
    requires: dict[int, list[str]] = {}
    rows: dict[str, None] = {}
    bars: list[tuple[str, str, float, float, str]] = []
    end = 0.0
    for cycle in cycles:
        t = cycle.time
        end = max(end, t)
        for d in cycle.decisions:
            if d.kind == "started":
                names = [r for r in d.requirements.split(", ") if r]
                requires[d.run] = names
                for r in names:
                    rows[r] = None
            if d.kind in ("started", "resumed"):
                holding[d.run] = (d.name, requires.get(d.run, []), t)
            elif d.kind in ("suspended", "ended") and d.run in holding:
                name, names, since = holding.pop(d.run)
                how = "suspended" if d.kind == "suspended" else d.detail
                bars.extend((r, name, since, t, how) for r in names)
    for name, names, since in holding.values():
        bars.extend((r, name, since, end, "running") for r in names)
    return list(rows), bars, end


def _cycles_of(log: str | os.PathLike[str] | Log) -> tuple[list[Cycle], str]:
    if isinstance(log, Log):
        return log._stream, str(log.output_path or log.path)
    if isinstance(log, (str, os.PathLike)):
        return read_log(log).cycles, os.fspath(log)
    raise IvyTypeError(f"draw_timeline: expected a log file name or a Log, got {log!r}")


def draw_timeline(
    log: str | os.PathLike[str] | Log | None,
    path: str | os.PathLike[str],
    *,
    comparison: Comparison | None = None,
    title: str | None = None,
) -> Path:
    """Draw who held each requirement over a match, and mark a comparison's first divergence.

    With ``comparison`` (and ``log=None``) both of its logs are drawn, the recording's row of
    each requirement above the replay's, with the first divergence as a red line and the rest
    of the match shaded: outside the replay bubble. With a ``log`` alone, that log's rows. The
    format follows ``path``'s suffix (``.png``, ``.svg``); returns the file written:

        comparison = replay.compare("match.wpilog", "replayed.wpilog")
        replay.draw_timeline(None, "replayed.png", comparison=comparison)
    """
    tracks: list[tuple[str, list[Cycle]]] = []
    if log is not None:
        cycles, name = _cycles_of(log)
        tracks.append(("", cycles))
    elif comparison is not None:
        tracks.append(("recorded", comparison.streams[0]))
        tracks.append(("replayed", comparison.streams[1]))
        name = comparison.actual
    else:
        raise IvyTypeError("draw_timeline: give a log, or a comparison to draw")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - the plot extra is part of dev
        raise ImportError("draw_timeline needs matplotlib: pip install 'ivy-async[plot]'") from exc
    drawn = [(label, *_bars(cycles)) for label, cycles in tracks]
    requirements: dict[str, None] = {}
    for _, rows, _, _ in drawn:
        requirements.update(dict.fromkeys(rows))
    start = min((c[0].time for _, c in tracks if c), default=0.0)
    end = max((e for _, _, _, e in drawn), default=start) - start
    n = len(requirements) * len(drawn)
    fig, ax = plt.subplots(figsize=(11, 1.4 + 0.45 * max(1, n)))
    try:
        colors = _draw_rows(ax, list(requirements), drawn, start)
        ax.set_xlim(0, max(end, 0.1))
        ax.set_xlabel("match time (s)")
        d = comparison.divergence if comparison is not None else None
        if d is not None:
            _mark(ax, d, start, end, n)
        from matplotlib.patches import Patch

        handles = [Patch(color=c, label=command) for command, c in colors.items()]
        if handles:
            ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        ax.set_title(title or f"{Path(name).name}: who held each subsystem", fontsize=10)
        fig.tight_layout()
        target = Path(path).resolve()
        fig.savefig(target, dpi=110)
    finally:
        plt.close(fig)
    return target


_Drawn = tuple[str, list[str], list[tuple[str, str, float, float, str]], float]


def _draw_rows(
    ax: Any, requirements: list[str], drawn: list[_Drawn], start: float
) -> dict[str, str]:
    """One row per requirement and track, top to bottom; returns each command's colour."""
    colors: dict[str, str] = {}
    labels: list[str] = []
    n = len(requirements) * len(drawn)
    y = n
    for requirement in requirements:
        for label, _, bars, _ in drawn:
            y -= 1
            labels.append(f"{requirement} ({label})" if label else requirement)
            for row, command, since, until, how in bars:
                if row != requirement:
                    continue
                color = colors.setdefault(command, _PALETTE[len(colors) % len(_PALETTE)])
                width = max(until - since, 0.02)
                hatch = "//" if how == "failed" else None
                ax.barh(
                    y,
                    width,
                    left=since - start,
                    height=0.8,
                    color=color,
                    edgecolor="white",
                    hatch=hatch,
                    zorder=2,
                )
                if width > 0.5:
                    ax.text(
                        since - start + 0.04,
                        y,
                        command,
                        va="center",
                        fontsize=7,
                        color="white",
                        zorder=3,
                        clip_on=True,
                    )
    ax.set_yticks(range(n - 1, -1, -1), labels, fontsize=8)
    ax.set_ylim(-0.6, n - 0.4)
    return colors


def _mark(ax: Any, d: Divergence, start: float, end: float, rows: int) -> None:
    """The first divergence: a red line, and the rest of the match shaded."""
    x = d.time - start
    ax.axvspan(x, max(end, x + 0.01), color="0.3", alpha=0.18, zorder=4)
    ax.axvline(x, color="#d62728", linewidth=2, zorder=5)
    what = "a decision" if d.key.endswith("Decisions") else repr(d.key)
    ax.annotate(
        f"first divergence: cycle {d.cycle}, t = {d.time - start:.2f} s, {what}\n"
        "(shaded: outside the replay bubble)",
        xy=(x, rows - 0.4),
        xytext=(4, -4),
        textcoords="offset points",
        va="top",
        fontsize=8,
        color="#d62728",
        zorder=6,
        bbox={"boxstyle": "round", "fc": "white", "ec": "#d62728", "alpha": 0.9},
    )
