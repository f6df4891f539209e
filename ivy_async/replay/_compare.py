"""`compare`: did a replay reproduce the match, and if not, where did it first part ways?

Two logs are compared cycle by cycle: the cycle's time, then its decisions in order, then the
value of every output the cycle wrote in either log (values carry forward, as in the file).
Only what is deterministic is compared. Reports whose content depends on timing (tick
durations, overruns, stalls, clock steps, hook timeouts) are written apart by the log itself,
so no skip list is needed. The first difference is the divergence; everything after it is
outside the replay bubble (the recorded inputs answer what the robot did then, not what this
code would have done), so the comparison stops there.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from ivy_async._errors import IvyTypeError

from ._format import DECISIONS, Cycle, Decision, read_log
from ._io import same
from ._log import Log

__all__ = ["Comparison", "Divergence", "compare"]

TIMESTAMP_KEY = "Timestamp"
_MISSING: Any = object()


@dataclass(frozen=True)
class Divergence:
    """Where two logs first differ.

    ``cycle`` (from 0) and ``time`` (seconds, the cycle's time in the expected log) say when;
    ``key`` is what differs: ``"ivy_async/Decisions"`` for a scheduler decision (then
    ``expected`` and ``actual`` are [`Decision`][ivy_async.replay.Decision]s, or None where one
    log has no more decisions in that cycle), ``"Timestamp"`` for the cycle's time or a log
    that ends before the other (None for the missing cycle), or an output's key (None where
    one log never wrote it).
    """

    cycle: int
    time: float
    key: str
    expected: Any
    actual: Any
    index: int = 0
    """For a decision: its position among the cycle's decisions (from 0)."""

    def __str__(self) -> str:
        lines = [
            f"first divergence at cycle {self.cycle} (t = {self.time:.3f} s), key {self.key!r}",
            f"  expected: {_show(self.expected)}",
            f"  actual:   {_show(self.actual)}",
        ]
        if self.key == DECISIONS:
            lines[0] += f" (decision {self.index + 1} of the cycle)"
            for label, d in (("expected", self.expected), ("actual", self.actual)):
                if isinstance(d, Decision):
                    cause = f"{d.cause_name!r} (#{d.cause})" if d.cause is not None else "none"
                    lines.append(
                        f"  {label} decision: command {d.name!r} (#{d.run}) {d.kind}; "
                        f"cause: {cause}; requirement: {d.requirements or 'none'}"
                    )
        return "\n".join(lines)


def _show(value: Any) -> str:
    if value is None:
        return "(nothing)"
    if isinstance(value, Decision):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    return repr(value)


@dataclass(frozen=True)
class Comparison:
    """What [`compare`][ivy_async.replay.compare] found. ``str()`` is a readable report.

    ``cycles`` is how many cycles were compared and found equal (up to the divergence, or all
    of them); ``divergence`` is None when the logs match.
    """

    cycles: int
    divergence: Divergence | None
    expected: str = "expected"
    """The first log's name."""
    actual: str = "actual"
    """The second log's name."""
    expected_cycles: int = 0
    actual_cycles: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    """What the comparison left out, and why (a truncated log's last cycle)."""
    streams: tuple[list[Cycle], list[Cycle]] = field(
        default_factory=lambda: ([], []), repr=False, compare=False
    )
    """The two logs' cycles, as compared (what `draw_timeline` draws)."""

    @property
    def matched(self) -> bool:
        """True when the logs match (no divergence)."""
        return self.divergence is None

    def __str__(self) -> str:
        head = f"{self.expected} (expected) vs {self.actual} (actual)"
        d = self.divergence
        if d is None:
            lines = [f"{head}: they match, {self.cycles} cycles compared."]
        else:
            lines = [
                f"{head}: they DIVERGE.",
                str(d),
                f"The {self.cycles} cycle(s) before it match. Everything after cycle {d.cycle} "
                "is outside the replay bubble: the recorded inputs say what the robot did then, "
                "not what this code would have done, so later differences are not reported.",
            ]
        lines.extend(self.notes)
        return "\n".join(lines)


def _stream(source: object, where: str) -> tuple[str, list[Cycle], bool]:
    if isinstance(source, Log):
        return str(source.output_path or source.path), source._stream, False
    if isinstance(source, (str, os.PathLike)):
        data = read_log(source)
        return os.fspath(source), data.cycles, data.truncated
    raise IvyTypeError(f"{where}: expected a log file name or a replay.Log, got {source!r}")


def compare(a: str | os.PathLike[str] | Log, b: str | os.PathLike[str] | Log) -> Comparison:
    """Compare two logs written by ``ivy_async.replay``; name the first divergence.

    Each may be a recording (its ``RealOutputs``), a replay's output (its ``ReplayOutputs``) or
    a [`Log`][ivy_async.replay.Log] object (what it wrote). ``a`` is the expected one:

        comparison = replay.compare("match.wpilog", "match-replay.wpilog")
        assert comparison.divergence is None, str(comparison)
    """
    name_a, cycles_a, cut_a = _stream(a, "replay.compare")
    name_b, cycles_b, cut_b = _stream(b, "replay.compare")
    notes: list[str] = []
    n = min(len(cycles_a), len(cycles_b))
    limit = n
    if cut_a or cut_b:
        which = name_a if cut_a else name_b
        if n:
            limit = n - 1
            notes.append(
                f"{which} is truncated: its last whole cycle ({limit}) is not compared, since "
                "what the robot did after it (its shutdown) is missing."
            )
    found = _first_divergence(cycles_a, cycles_b, limit)
    if found is None and not (cut_a or cut_b) and len(cycles_a) != len(cycles_b):
        time = cycles_a[n].time if n < len(cycles_a) else cycles_b[n].time
        expected = cycles_a[n].time if n < len(cycles_a) else None
        actual = cycles_b[n].time if n < len(cycles_b) else None
        found = Divergence(n, time, TIMESTAMP_KEY, expected, actual)
        notes.append(
            f"{name_a} has {len(cycles_a)} cycles, {name_b} has {len(cycles_b)}: "
            f"{'the second' if len(cycles_b) < len(cycles_a) else 'the first'} ends first."
        )
    return Comparison(
        cycles=found.cycle if found is not None else limit,
        divergence=found,
        expected=name_a,
        actual=name_b,
        expected_cycles=len(cycles_a),
        actual_cycles=len(cycles_b),
        notes=tuple(notes),
        streams=(cycles_a, cycles_b),
    )


def _first_divergence(a: list[Cycle], b: list[Cycle], n: int) -> Divergence | None:
    out_a: dict[str, Any] = {}
    out_b: dict[str, Any] = {}
    for c in range(n):
        ca, cb = a[c], b[c]
        if ca.time != cb.time:
            return Divergence(c, ca.time, TIMESTAMP_KEY, ca.time, cb.time)
        da, db = ca.decisions, cb.decisions
        if da != db:
            for i in range(max(len(da), len(db))):
                x = da[i] if i < len(da) else None
                y = db[i] if i < len(db) else None
                if x != y:
                    return Divergence(c, ca.time, DECISIONS, x, y, index=i)
        if ca.outputs or cb.outputs:
            changed: dict[str, None] = {}
            for key, value in ca.outputs:
                out_a[key] = value
                changed[key] = None
            for key, value in cb.outputs:
                out_b[key] = value
                changed[key] = None
            for key in sorted(changed):
                x = out_a.get(key, _MISSING)
                y = out_b.get(key, _MISSING)
                if x is _MISSING or y is _MISSING or not same(x, y):
                    return Divergence(
                        c,
                        ca.time,
                        key,
                        None if x is _MISSING else x,
                        None if y is _MISSING else y,
                    )
    return None
