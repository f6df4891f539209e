"""The timeline picture that ``ivy_async.trace.render_timeline`` draws with matplotlib.

It reads an exported trace only: one row per requirement track, holders as coloured bars (a
composition's children as labelled sub-bars inside its bar, a lane per level of nesting),
suspended and queued claims as hatched and dotted bars under them, markers for interruptions,
suspensions, rejections (named: which command was refused) and failures, and a dashed line at
every overrun.

Every bar is named: inside it when its name fits, else beside it (right, then left) when the gap
to its neighbour on that line fits the name, else by a number just above it that the legend
spells out ("1  stow (queued) at 2.30 s").
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ._chrome import COMMANDS_PID, REQUIREMENTS_PID

__all__ = ["draw"]

TraceEventView = Mapping[str, Any]

# The children's lanes inside a holder bar (which spans y - 0.05 to y + 0.40): from just under
# the strip that names the composition down to the bar's bottom.
_CHILD_TOP = 0.29
_CHILD_LANES = 0.33

# 10 in at 110 dpi: shown at a docs page's width (about 1000 px), the 8 pt labels read at about
# 11 px (at 13 in they shrank to 6 or 7 px).
_FIGURE_WIDTH_IN = 10.0
_PLOT_WIDTH_PX = 950  # the axes' width at 10 in and 110 dpi, give or take the labels

_OUTLINED = {"markeredgecolor": "black", "markeredgewidth": 0.5}
_MARKERS: dict[str, dict[str, Any]] = {
    "interruption": {"marker": "X", "color": "crimson", "markersize": 9, **_OUTLINED},
    "suspension": {"marker": "v", "color": "darkorange", "markersize": 8, **_OUTLINED},
    "rejection": {
        "marker": "o",
        "color": "white",
        "markersize": 7,
        "markeredgecolor": "dimgrey",
        "markeredgewidth": 1.5,
    },
    "failure": {"marker": "*", "color": "red", "markersize": 13, **_OUTLINED},
}
"""How each instant on a requirement track is marked, by its category."""


def draw(
    data: Mapping[str, Any], path: Path, title: str | None
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Draw ``data``'s requirement tracks to ``path``; returns its rows and its commands."""
    fig, picture = figure(data, title)
    fig.savefig(path, dpi=110)
    return picture.rows, picture.commands


def figure(data: Mapping[str, Any], title: str | None) -> tuple[Figure, _Picture]:
    """The timeline of ``data`` as a matplotlib figure, and the picture that drew it."""
    events: list[TraceEventView] = list(data.get("traceEvents", ()))
    tids, rows = _rows(events)
    commands = tuple(
        dict.fromkeys(
            str(e["name"])
            for e in events
            if e.get("ph") == "X" and e.get("pid") == REQUIREMENTS_PID
        )
    )
    fig = Figure(figsize=(_FIGURE_WIDTH_IN, 1.6 + 0.75 * max(1, len(rows))), layout="constrained")
    picture = _Picture(fig.add_subplot(), events, tids, rows, commands)
    for e in events:
        picture.draw(e)
    picture.frame(title)
    handles = _legend(picture.colour) + picture.tag_handles()
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(6, len(handles)),
        fontsize=8,
        frameon=False,
    )
    return fig, picture


def _rows(events: list[TraceEventView]) -> tuple[list[int], tuple[str, ...]]:
    """The requirement tracks in their sort order, and their names."""
    names: dict[int, str] = {}
    order: dict[int, int] = {}
    for e in events:
        if e.get("ph") == "M" and e.get("pid") == REQUIREMENTS_PID:
            if e.get("name") == "thread_name":
                names[int(e["tid"])] = str(e["args"]["name"])
            elif e.get("name") == "thread_sort_index":
                order[int(e["tid"])] = int(e["args"]["sort_index"])
    tids = sorted(names, key=lambda t: order.get(t, t))
    return tids, tuple(names[t] for t in tids)


def _end(events: list[TraceEventView]) -> float:
    """The time (s) of the last thing in the trace, at least a millisecond."""
    end = 0.0
    for e in events:
        if e.get("ph") == "X":
            end = max(end, (float(e["ts"]) + float(e.get("dur", 0))) / 1e6)
        elif "ts" in e:
            end = max(end, float(e["ts"]) / 1e6)
    return max(end, 1e-3)


def _seconds(e: TraceEventView) -> tuple[float, float]:
    """A bar's start and duration, in seconds."""
    return float(e["ts"]) / 1e6, float(e.get("dur", 0)) / 1e6


class _Picture:
    """One timeline being drawn: the axes, a row per requirement, a colour per command."""

    def __init__(
        self,
        ax: Axes,
        events: list[TraceEventView],
        tids: list[int],
        rows: tuple[str, ...],
        commands: tuple[str, ...],
    ) -> None:
        self.ax = ax
        self.rows = rows
        self.row_of_tid = {tid: i for i, tid in enumerate(tids)}
        self.row_of_label = {label: i for i, label in enumerate(rows)}
        palette = _palette(len(commands))
        self.colour = {name: palette[i] for i, name in enumerate(commands)}
        self.end = _end(events)
        # A composition's children are drawn inside its bar, one lane per depth (the outermost
        # at the top), and its own name moves to a strip above them.
        self.children = [
            e
            for e in events
            if e.get("ph") == "X" and e.get("pid") == REQUIREMENTS_PID and e.get("cat") == "child"
        ]
        self.lanes: dict[int, int] = {}
        for e in self.children:
            tid, depth = int(e["tid"]), int(e.get("args", {}).get("depth", 1))
            self.lanes[tid] = max(self.lanes.get(tid, 0), depth)
        self.commands = commands
        # What shares a line with a bar, for naming it beside: (start, stop) of the bars on it.
        self.lines: dict[tuple[Any, ...], list[tuple[float, float]]] = {}
        for e in events:
            if e.get("ph") != "X":
                continue
            start, dur = _seconds(e)
            args = e.get("args", {})
            if e.get("pid") == REQUIREMENTS_PID and e.get("cat") == "child":
                key: tuple[Any, ...] = ("child", e.get("tid"), int(args.get("depth", 1)))
            elif e.get("pid") == REQUIREMENTS_PID:
                key = ("holder", e.get("tid"))
            elif e.get("pid") == COMMANDS_PID and e.get("cat") in ("suspended", "queued"):
                for label in args.get("requires", ()):
                    self.lines.setdefault(("waiting", label), []).append((start, start + dur))
                continue
            else:
                continue
            self.lines.setdefault(key, []).append((start, start + dur))
        self.tags: list[str] = []
        """What the numbered bars are, in number order (for the legend)."""
        self.named: list[tuple[str, str]] = []
        """Every name put on the picture and how: ("inside" | "beside" | "tag" | "marker")."""
        self._marked: dict[tuple[int, str], float] = {}

    def y_of(self, row: int) -> float:
        return float(len(self.rows) - 1 - row)  # first row at the top

    def fits(self, text: str, dur: float, scale: float = 1.0) -> bool:
        """Whether ``text`` (at font size 8, or ``scale`` times it) fits in a bar ``dur`` long."""
        return dur / self.end * _PLOT_WIDTH_PX > (len(text) * 5.2 * scale + 6)

    def name_bar(
        self,
        text: str,
        span: tuple[float, float],
        y: float,
        fontsize: float,
        line: tuple[Any, ...],
        within: tuple[float, float] | None = None,
        **style: Any,
    ) -> None:
        """Name the bar ``span`` (start, stop) on ``line`` at height ``y``: inside, beside, or by a
        number the legend spells out; ``within`` bounds the room beside it (a child's parent)."""
        start, stop = span
        scale = fontsize / 8
        if self.fits(text, stop - start, scale):
            self.label((start + stop) / 2, y, text, fontsize, **style)
            self.named.append((text, "inside"))
            return
        low, high = within if within is not None else (0.0, self.end * 1.01)
        others = [s for s in self.lines.get(line, ()) if s != span]
        right = min([high, *(a for a, _ in others if a >= stop)]) - stop
        left = start - max([low, *(b for _, b in others if b <= start)])
        pad = self.end / 400
        for room, x, ha in ((right, stop + pad, "left"), (left, start - pad, "right")):
            if self.fits(text, room - 2 * pad, scale):
                self.ax.text(x, y, text, ha=ha, va="center", fontsize=fontsize, clip_on=True)
                self.named.append((text, "beside"))
                return
        self.tags.append(f"{text} at {start:.2f} s")
        number = str(len(self.tags))
        self.ax.text(
            (start + stop) / 2, y, number, ha="center", va="center", fontsize=6,
            fontweight="bold", clip_on=True,
            bbox={"facecolor": "white", "edgecolor": "black", "linewidth": 0.4, "pad": 0.6},
        )  # fmt: skip
        self.named.append((text, "tag"))

    def tag_handles(self) -> list[Any]:
        """Legend entries for the numbered bars: ``1  stow (queued) at 2.30 s``."""
        return [
            Line2D(
                [], [], marker=f"${n}$", color="black", linestyle="none", markersize=7, label=tag
            )
            for n, tag in enumerate(self.tags, 1)
        ]

    def rejected(self, e: TraceEventView, row: int) -> None:
        """A rejection's marker, with the refused command's name to its left: once per stretch of
        refusals of that command (a button held down is refused at every tick), so the name
        stands before the markers instead of under them."""
        x, y = float(e["ts"]) / 1e6, self.y_of(row) + 0.5
        self.ax.plot([x], [y], zorder=5, **_MARKERS["rejection"])
        name = str(e.get("args", {}).get("command", ""))
        if not name:
            return
        last = self._marked.get((row, name))
        self._marked[(row, name)] = x
        if (
            last is not None
            and x - last <= (len(name) * 5.2 * 0.8 + 12) / _PLOT_WIDTH_PX * self.end
        ):
            return
        self.ax.annotate(
            name, (x, y), xytext=(-6, 0), textcoords="offset points", ha="right", va="center",
            fontsize=6.5, color="dimgrey", style="italic", annotation_clip=True,
        )  # fmt: skip
        self.named.append((name, "marker"))

    def bar(self, start: float, dur: float, bottom: float, height: float, **style: Any) -> None:
        """A bar at least a sliver wide, so an instant's holder still shows."""
        self.ax.broken_barh([(start, max(dur, self.end / 2000))], (bottom, height), **style)

    def label(self, x: float, y: float, text: str, fontsize: float, **style: Any) -> None:
        self.ax.text(x, y, text, ha="center", va="center", fontsize=fontsize, clip_on=True, **style)

    def draw(self, e: TraceEventView) -> None:
        """Draw one trace event, if it shows on the picture."""
        ph, pid, on_a_row = e.get("ph"), e.get("pid"), e.get("tid") in self.row_of_tid
        if ph == "X" and pid == REQUIREMENTS_PID:
            if on_a_row and e.get("cat") == "child":
                self.child_bar(e)
            elif on_a_row:
                self.holder_bar(e)
        elif ph == "X" and pid == COMMANDS_PID and e.get("cat") in ("suspended", "queued"):
            self.waiting_bars(e)
        elif ph == "i" and pid == REQUIREMENTS_PID and on_a_row:
            style = _MARKERS.get(str(e.get("cat")))
            if e.get("cat") == "rejection":
                self.rejected(e, self.row_of_tid[int(e["tid"])])
            elif style is not None:
                y = self.y_of(self.row_of_tid[int(e["tid"])])
                self.ax.plot([float(e["ts"]) / 1e6], [y + 0.5], zorder=5, **style)
        elif ph == "i" and e.get("cat") == "overrun":
            self.ax.axvline(float(e["ts"]) / 1e6, color="red", linestyle="--", linewidth=0.8)

    def child_bar(self, e: TraceEventView) -> None:
        """A composition's child, in its lane inside the composition's bar."""
        start, dur = _seconds(e)
        y = self.y_of(self.row_of_tid[int(e["tid"])])
        name = str(e["name"])
        depth = int(e.get("args", {}).get("depth", 1))
        lane = _CHILD_LANES / self.lanes[int(e["tid"])]
        bottom = y + _CHILD_TOP - depth * lane
        self.bar(
            start,
            dur,
            bottom + 0.01,
            lane - 0.02,
            facecolors=self.colour[name],
            edgecolor="black",
            linewidth=0.3,
        )
        if lane >= 0.09:
            tid = int(e["tid"])
            parent = next(
                (s for s in self.lines.get(("holder", tid), ()) if s[0] <= start < s[1]), None
            )
            self.name_bar(
                name, (start, start + dur), bottom + lane / 2, 6.5, ("child", tid, depth), parent
            )

    def holder_bar(self, e: TraceEventView) -> None:
        """A holder's bar, named in its middle (or in a strip above its children)."""
        start, dur = _seconds(e)
        y = self.y_of(self.row_of_tid[int(e["tid"])])
        name = str(e["name"])
        self.bar(
            start,
            dur,
            y - 0.05,
            0.45,
            facecolors=self.colour[name],
            edgecolor="black",
            linewidth=0.4,
        )
        nested = self.has_children(e)
        line = ("holder", e.get("tid"))
        self.name_bar(
            name, (start, start + dur), y + (0.34 if nested else 0.175), 7 if nested else 8, line
        )

    def has_children(self, e: TraceEventView) -> bool:
        start, stop = float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0))
        run = e.get("args", {}).get("run")
        return any(
            c["tid"] == e["tid"]
            and c.get("args", {}).get("run") == run
            and start <= float(c["ts"]) < stop
            for c in self.children
        )

    def waiting_bars(self, e: TraceEventView) -> None:
        """A suspended (hatched) or queued (dotted) claim, under each requirement it wants."""
        start, dur = _seconds(e)
        name = str(e.get("args", {}).get("command", ""))
        suspended = e.get("cat") == "suspended"
        text = f"{name} ({'suspended' if suspended else 'queued'})"
        for label in e.get("args", {}).get("requires", ()):
            if label not in self.row_of_label:
                continue
            y = self.y_of(self.row_of_label[label])
            self.bar(
                start,
                dur,
                y - 0.4,
                0.28,
                facecolors="white",
                edgecolor=self.colour.get(name, "grey"),
                hatch="////" if suspended else "...",
                linewidth=0.8,
            )
            white = {"facecolor": "white", "edgecolor": "none", "pad": 0.5}
            self.name_bar(text, (start, start + dur), y - 0.26, 7, ("waiting", label), bbox=white)

    def frame(self, title: str | None) -> None:
        """The axes around the bars: a tick per row, the time axis, the title."""
        ax = self.ax
        ax.set_yticks([self.y_of(i) + 0.175 for i in range(len(self.rows))], labels=list(self.rows))
        ax.set_ylim(-0.6, len(self.rows) - 0.3)
        ax.set_xlim(0, self.end * 1.01)
        ax.set_xlabel("scheduler time (s)")
        ax.grid(axis="x", linestyle=":", linewidth=0.5)
        ax.set_title(title or "ivy_async: who held each requirement")


def _legend(colour: Mapping[str, Any]) -> list[Any]:
    handles: list[Any] = [Patch(facecolor=c, edgecolor="black", label=n) for n, c in colour.items()]
    handles += [
        Patch(
            facecolor="white", edgecolor="grey", hatch="////", label="suspended (waits to resume)"
        ),
        Patch(facecolor="white", edgecolor="grey", hatch="...", label="queued"),
        Line2D([], [], marker="X", color="crimson", linestyle="none", label="interrupted"),
        Line2D([], [], marker="v", color="darkorange", linestyle="none", label="suspended"),
        Line2D([], [], marker="*", color="red", linestyle="none", markersize=11, label="failed"),
        Line2D(
            [],
            [],
            marker="o",
            color="white",
            markeredgecolor="dimgrey",
            linestyle="none",
            label="rejected",
        ),
    ]
    return handles


def _palette(n: int) -> list[Any]:
    cmap = colormaps["tab20" if n > 10 else "tab10"]
    size = 20 if n > 10 else 10
    return [cmap(i % size) for i in range(n)]
