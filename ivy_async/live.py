"""A live terminal view of a scheduler's snapshot (needs the ``live`` extra: ``rich``).

>>> with LiveView() as view:                                  # doctest: +SKIP
...     while robot_is_on:
...         await sched.tick()
...         view.update(sched.snapshot())

The view shows every live run (state, priority, requirements, time in state, what it runs
inline), who holds and who waits for each requirement, and the tick statistics; lines printed
with [`LiveView.print`][ivy_async.live.LiveView.print] scroll above it.
[`render_snapshot`][ivy_async.live.render_snapshot] builds the same picture as a ``rich``
renderable, for a dashboard of your own.
"""

from __future__ import annotations

from collections.abc import Callable
from types import TracebackType
from typing import TYPE_CHECKING, Any

from ._enums import RunState
from ._snapshot import FrameSnapshot, Snapshot

if TYPE_CHECKING:
    from rich.console import Console, RenderableType

__all__ = ("LiveView", "render_snapshot")

_STATE_STYLE = {
    RunState.RUNNING: "bold green",
    RunState.SUSPENDED: "yellow",
    RunState.QUEUED: "cyan",
}


def _require_rich() -> None:
    try:
        import rich  # noqa: F401
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("the live view needs rich: pip install 'ivy-async[live]'") from exc


def _children(frames: tuple[FrameSnapshot, ...]) -> str:
    parts = []
    for frame in frames:
        inner = _children(frame.children)
        parts.append(f"{frame.name} > {inner}" if inner else frame.name)
    return ", ".join(parts)


def render_snapshot(
    snapshot: Snapshot, *, title: str = "ivy_async", time_origin: float = 0.0
) -> RenderableType:
    """The snapshot as a ``rich`` renderable: runs, requirements and tick statistics.

    The title shows the snapshot's time counted from ``time_origin`` (say, the match start).
    """
    _require_rich()
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    at = snapshot.time - time_origin
    runs = Table(title=f"{title} at {at:.2f} s", expand=True, title_justify="left")
    for column in ("command", "state", "prio", "requires", "for", "inside / waiting for"):
        runs.add_column(column, no_wrap=column in ("state", "prio", "for"))
    for run in snapshot.runs:
        detail = _children(run.children)
        if run.blocked_by is not None:
            detail = f"behind {run.blocked_by}"
        runs.add_row(
            run.name,
            Text(run.state.name.lower(), style=_STATE_STYLE.get(run.state, "")),
            str(run.priority),
            ", ".join(run.requires),
            f"{run.time_in_state:.2f} s",
            detail,
        )
    if not snapshot.runs:
        runs.add_row("(nothing running)", "", "", "", "", "")
    reqs = Table(expand=True)
    for column in ("requirement", "holder", "waiting"):
        reqs.add_column(column)
    for req in snapshot.requirements:
        holder = req.holder or (f"({req.draining} finishing)" if req.draining else "free")
        reqs.add_row(req.label, holder, ", ".join(req.waiters))
    t = snapshot.ticks
    ticks = Text(
        f"ticks {t.count}  last {t.last * 1e3:.2f} ms  mean {t.mean * 1e3:.2f} ms  "
        f"max {t.max * 1e3:.2f} ms  overruns {t.overruns}",
        style="red" if t.overruns else "dim",
    )
    return Group(runs, reqs, ticks)


class LiveView:
    """A refreshing terminal view of the snapshots handed to
    [`update`][ivy_async.live.LiveView.update].

    ``footer`` (optional) returns a line shown under the tables (the demo shows the robot's
    state there). ``console`` is a ``rich.console.Console`` (default: the terminal).
    ``time_origin`` is the scheduler time shown as 0 (set it to ``sched.time`` at the start).
    """

    def __init__(
        self,
        *,
        console: Console | None = None,
        title: str = "ivy_async",
        footer: Callable[[], str] | None = None,
        time_origin: float = 0.0,
    ) -> None:
        _require_rich()
        from rich.console import Console
        from rich.live import Live

        self.console: Console = console if console is not None else Console()
        self._title = title
        self._footer = footer
        self.time_origin = time_origin
        """The scheduler time shown as 0."""
        self._live: Any = Live(console=self.console, auto_refresh=False, transient=False)
        self._last: Snapshot | None = None

    def _render(self) -> RenderableType:
        from rich.console import Group
        from rich.text import Text

        parts: list[RenderableType] = []
        if self._last is not None:
            parts.append(
                render_snapshot(self._last, title=self._title, time_origin=self.time_origin)
            )
        if self._footer is not None:
            parts.append(Text(self._footer(), style="bold"))
        return Group(*parts)

    def update(self, snapshot: Snapshot) -> None:
        """Show ``snapshot`` now."""
        self._last = snapshot
        self._live.update(self._render(), refresh=True)

    def print(self, line: str) -> None:
        """Print ``line`` above the view (it scrolls; the view stays at the bottom)."""
        self.console.print(line, markup=False, highlight=False)

    def __enter__(self) -> LiveView:
        self._live.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._live.stop()
