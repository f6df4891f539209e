"""Every row of the benchmark table, measured side by side with its peer, round by round.

A row is ivy_async's figure beside its peer's (the bare event-loop floor or robotpy commands2),
both measured in the same run: each round measures every side once, in turn, and the row keeps
the median of each side over the rounds, so a noisy neighbour on a shared machine hits both
sides alike. The ratio is ivy_async's median over the peer's; the target says what the
ratio, or the figure itself, should be. ``--only`` runs a few groups (:func:`select_groups`).
"""

from __future__ import annotations

import asyncio
import os
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import ivy_async

from . import _ivy
from .peers import commands2_peer, ladder
from .peers.floor import asyncio_handover_floor_us, floor_tick_us, trio_floor_tick_us

__all__ = ["GROUPS", "Config", "Row", "run_suite", "select_groups"]


@dataclass(frozen=True)
class Config:
    """How much to measure. :meth:`smoke` is tiny (seconds, for CI); the default takes minutes."""

    ticks: int = 200
    rounds: int = 5
    sizes: tuple[int, ...] = (10, 100, 1000)
    parked: int = 10_000
    memory_runs: int = 10_000
    schedule_live: tuple[int, int] = (10, 10_000)
    schedule_samples: int = 300
    waiting_line: tuple[int, int] = (100, 10_000)
    waiting_line_samples: int = 200
    handover_samples: int = 200
    periodic_ticks: int = 1000
    periodic_commands: int = 100
    composition_size: int = 100
    smoke: bool = False

    @classmethod
    def smoke_run(cls) -> Config:
        return cls(
            ticks=5,
            rounds=1,
            sizes=(10,),
            parked=99,
            memory_runs=60,
            schedule_live=(10, 100),
            schedule_samples=5,
            waiting_line=(10, 100),
            waiting_line_samples=5,
            handover_samples=3,
            periodic_ticks=10,
            periodic_commands=5,
            composition_size=10,
            smoke=True,
        )


@dataclass
class Row:
    """One line of the table."""

    group: str
    name: str
    backend: str
    value: float
    unit: str
    peer: str = ""
    peer_value: float | None = None
    target: str = ""
    limit: float | None = None  # the ratio (or the value: see limit_of) must be <= this
    limit_of: str = "ratio"  # "ratio", or "value" for targets on the figure itself
    note: str = ""
    samples: dict[str, list[float]] = field(default_factory=dict)

    @property
    def ratio(self) -> float | None:
        if self.peer_value is None or self.peer_value == 0:
            return None
        return self.value / self.peer_value

    @property
    def met(self) -> bool | None:
        if self.limit is None:
            return None
        measured = self.ratio if self.limit_of == "ratio" else self.value
        return None if measured is None else measured <= self.limit

    def as_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["ratio"] = self.ratio
        data["met"] = self.met
        return data


Sample = Callable[[], float]


def _interleaved(rounds: int, sides: dict[str, Sample]) -> dict[str, list[float]]:
    """Each round measures every side once, in turn; returns every side's samples."""
    samples: dict[str, list[float]] = {name: [] for name in sides}
    for _ in range(rounds):
        for name, sample in sides.items():
            samples[name].append(sample())
    return samples


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


def _parallel_us(backend: str, n: int, ticks: int) -> float:
    return _ivy.run_on(backend, _ivy.composition_us, "parallel", n, ticks)[0]


def _floor(backend: str, n: int, ticks: int) -> Sample:
    if backend == "trio":
        import trio

        return lambda: float(trio.run(trio_floor_tick_us, n, ticks, 1))
    if backend == "uvloop":
        import uvloop

        return lambda: float(uvloop.run(floor_tick_us(n, ticks, 1)))
    return lambda: float(asyncio.run(floor_tick_us(n, ticks, 1)))


def _commands2_available() -> bool:
    try:
        import commands2  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def _pair(
    group: str,
    name: str,
    backend: str,
    rounds: int,
    ivy: Sample,
    peer_name: str,
    peer: Sample | None,
    *,
    unit: str = "µs/tick",
    target: str = "",
    limit: float | None = None,
) -> Row:
    sides: dict[str, Sample] = {"ivy_async": ivy}
    if peer is not None:
        sides[peer_name] = peer
    samples = _interleaved(rounds, sides)
    return Row(
        group=group,
        name=name,
        backend=backend,
        value=_median(samples["ivy_async"]),
        unit=unit,
        peer=peer_name if peer is not None else "",
        peer_value=_median(samples[peer_name]) if peer is not None else None,
        target=target,
        limit=limit if peer is not None else None,
        samples=samples,
    )


def _watchdog_cost(cfg: Config, kind: str) -> Row:
    """What the stall watchdog adds to each slice: ``N`` busy commands with it on beside ``N``
    with it off, ticked in turn (:func:`._ivy.watchdog_on_off_us`), once made on-first and once
    off-first per round; the figure is the median over rounds of the difference, over N."""
    n = max(cfg.sizes)
    rounds = 1 if cfg.smoke else max(cfg.rounds, 7)  # a difference of a few percent: more rounds
    on: list[float] = []
    off: list[float] = []
    per_slice: list[float] = []
    for _ in range(rounds):
        pairs = [
            _ivy.run_on("asyncio", _ivy.watchdog_on_off_us, kind, n, cfg.ticks, on_first)
            for on_first in (True, False)
        ]
        on += [pair[0] for pair in pairs]
        off += [pair[1] for pair in pairs]
        per_slice.append(sum(a - b for a, b in pairs) / 2 / n)
    return Row(
        group="stall watchdog",
        name=f"busy {kind} N={n}: on − off, per slice",
        backend="asyncio",
        value=_median(per_slice),
        unit="µs/slice",
        target="≤ 0.1 µs",
        limit=0.1,
        limit_of="value",
        note=f"µs per tick: on {_median(on):.1f}, off {_median(off):.1f} ({rounds} rounds)",
        samples={"on": on, "off": off, "per slice": per_slice},
    )


@dataclass(frozen=True)
class _Setup:
    """What every group needs: the sizes, the backends and peers installed here."""

    cfg: Config
    backends: list[str]
    commands2: bool

    @property
    def big(self) -> int:
        return max(self.cfg.sizes)


Group = Callable[[_Setup], Iterator[Row]]
GROUPS: dict[str, Group] = {}


def _group(name: str) -> Callable[[Group], Group]:
    """Register a group of rows under ``name`` (what ``--only`` selects), in table order."""

    def register(fn: Group) -> Group:
        GROUPS[name] = fn
        return fn

    return register


@_group("busy coroutine")
def _busy_coroutine(s: _Setup) -> Iterator[Row]:
    """Busy coroutine commands against the floor of their own event loop, and commands2."""
    ticks, rounds, big = s.cfg.ticks, s.cfg.rounds, s.big
    for backend in s.backends:
        floor_name = "trio floor" if backend == "trio" else f"{backend} floor"
        for n in s.cfg.sizes:
            target, limit = "", None
            if n == big and backend in ("asyncio", "trio"):
                target, limit = f"≤ 1.5× {floor_name}", 1.5
            yield _pair(
                "busy coroutine", f"N={n}", backend, rounds,
                partial(_ivy.run_on, backend, _ivy.busy_coroutine_us, n, ticks), floor_name,
                _floor(backend, n, ticks), target=target, limit=limit,
            )  # fmt: skip
    if not s.commands2:
        return
    for backend in s.backends:
        if backend == "trio":
            continue
        for n in s.cfg.sizes:
            target, limit = "", None
            if n == 10 and backend == "asyncio":  # a real robot's size
                target, limit = "≤ 1.5× commands2", 1.5
            if n == big and backend == "uvloop":
                target, limit = "≤ 1.0× commands2", 1.0
            yield _pair(
                "busy coroutine", f"N={n}", backend, rounds,
                partial(_ivy.run_on, backend, _ivy.busy_coroutine_us, n, ticks),
                "commands2", partial(commands2_peer.busy_tick_us, n, ticks, 1),
                target=target, limit=limit,
            )  # fmt: skip


@_group("busy built/utility")
def _busy_built(s: _Setup) -> Iterator[Row]:
    """Built commands and synchronous utilities against commands2 (they run inline in the
    tick). The target is on built commands; the utilities keep the earlier ≤ 1.0×."""
    ticks, rounds, big = s.cfg.ticks, s.cfg.rounds, s.big
    kinds = ["Command.build().set_execute(fn)", *_ivy.utilities()]
    for kind in kinds:
        built = kind.startswith("Command.build")
        for n in s.cfg.sizes:
            target, limit = "", None
            if n == big:
                target, limit = ("≤ 0.4× commands2", 0.4) if built else ("≤ 1.0× commands2", 1.0)
            ivy_side = (
                partial(_ivy.run_on, "asyncio", _ivy.busy_built_us, n, ticks)
                if built
                else partial(_ivy.run_on, "asyncio", _ivy.utility_us, kind, n, ticks)
            )
            yield _pair(
                "busy built/utility", f"{kind} N={n}", "asyncio", rounds, ivy_side, "commands2",
                partial(commands2_peer.busy_tick_us, n, ticks, 1) if s.commands2 else None,
                target=target, limit=limit,
            )  # fmt: skip
    if hasattr(ivy_async, "instant"):
        yield _pair(
            "busy built/utility", f"instant(fn): schedule {big} + settle", "asyncio", rounds,
            partial(_ivy.run_on, "asyncio", _ivy.instant_us, big, 3), "", None, unit="µs",
        )  # fmt: skip


@_group("stall watchdog")
def _stall_watchdog(s: _Setup) -> Iterator[Row]:
    """The stall watchdog's slice record, on the two hot paths it touches."""
    for kind in ("coroutine", "built"):
        yield _watchdog_cost(s.cfg, kind)


@_group("mixed 10% busy / 90% sleeping")
def _mixed(s: _Setup) -> Iterator[Row]:
    """Mixed: 10% busy, 90% on long timers."""
    for backend in [b for b in s.backends if b != "trio"]:
        yield _pair(
            "mixed 10% busy / 90% sleeping", f"N={s.big}", backend, s.cfg.rounds,
            partial(_ivy.run_on, backend, _ivy.mixed_us, s.big, s.cfg.ticks), "commands2",
            partial(commands2_peer.mixed_tick_us, s.big, s.cfg.ticks, 1) if s.commands2 else None,
            target="≤ 0.2× commands2", limit=0.2 if backend == "asyncio" else None,
        )  # fmt: skip


@_group("parked")
def _parked(s: _Setup) -> Iterator[Row]:
    """Parked: 10 working + many waiting, against the 10 alone."""
    cfg = s.cfg
    for backend in s.backends:
        yield _pair(
            "parked", f"10 working + {cfg.parked} waiting", backend, cfg.rounds,
            partial(_ivy.run_on, backend, _ivy.parked_us, 10, cfg.parked, cfg.ticks),
            "10 alone",
            partial(_ivy.run_on, backend, _ivy.parked_us, 10, 0, cfg.ticks),
            target="≤ 1.2× the 10 alone", limit=1.2 if backend == "asyncio" else None,
        )  # fmt: skip


@_group("schedule()")
def _schedule(s: _Setup) -> Iterator[Row]:
    """schedule() with few and many live runs."""
    cfg = s.cfg
    few, many = cfg.schedule_live
    for backend in s.backends:
        yield _pair(
            "schedule()", f"{many} live vs {few} live", backend, cfg.rounds,
            partial(_ivy.run_on, backend, _ivy.schedule_cost_us, many, cfg.schedule_samples),
            f"{few} live",
            partial(_ivy.run_on, backend, _ivy.schedule_cost_us, few, cfg.schedule_samples),
            unit="µs", target="ratio ≤ 1.2", limit=1.2 if backend == "asyncio" else None,
        )  # fmt: skip
    if s.commands2:
        yield _pair(
            "schedule()", f"commands2: {many} live vs {few} live", "-", cfg.rounds,
            partial(commands2_peer.schedule_cost_us, many, cfg.schedule_samples),
            f"{few} live", partial(commands2_peer.schedule_cost_us, few, cfg.schedule_samples),
            unit="µs",
        )  # fmt: skip


@_group("waiting line")
def _waiting_line(s: _Setup) -> Iterator[Row]:
    """The waiting line: serving it costs O(log N) per waiter started or resumed, not O(N)."""
    cfg = s.cfg
    few, many = cfg.waiting_line
    for kind, name in (
        ("bumper", "bumper schedule+cancel"),
        ("handover", "cancel holder, next starts"),
    ):
        for backend in s.backends:
            yield _pair(
                "waiting line", f"{name}: {many} vs {few} waiters", backend, cfg.rounds,
                partial(_ivy.run_on, backend, _ivy.waiting_line_us, kind, many,
                        cfg.waiting_line_samples),
                f"{few} waiters",
                partial(_ivy.run_on, backend, _ivy.waiting_line_us, kind, few,
                        cfg.waiting_line_samples),
                unit="µs", target="ratio ≤ 2", limit=2.0,
            )  # fmt: skip


# The handovers measured: (victim, newcomer, the target's ratio to commands2 on asyncio or None).
HANDOVERS: tuple[tuple[str, str, float | None], ...] = (
    ("coroutine", "coroutine", 3.0),
    ("built", "built", 1.5),
    ("coroutine", "built", None),
)


@_group("handover")
def _handover(s: _Setup) -> Iterator[Row]:
    """Handover: schedule a higher-priority command onto a running one's requirement → the
    victim's end hook → the newcomer's first line (a coroutine's first line, a built command's
    ``start()``), against commands2's interrupting ``schedule()`` (which does it all in the call),
    measured in turn round by round. Any extra tick misses the target whatever the ratio."""
    cfg = s.cfg
    for backend in s.backends:
        for victim, newcomer, ratio_limit in HANDOVERS:
            results: list[_ivy.HandoverResult] = []
            peer: list[float] = []
            for _ in range(cfg.rounds):
                results.append(
                    _ivy.run_on(backend, _ivy.handover, cfg.handover_samples, victim, newcomer)
                )
                if s.commands2:
                    peer.append(
                        commands2_peer.interrupt_schedule_us(cfg.handover_samples).median_us
                    )
            ticks_taken = max(r.max_ticks for r in results)
            limit = None
            target = "0 extra ticks"
            if ratio_limit is not None:
                target = f"≤ {ratio_limit:g}× commands2, 0 extra ticks"
                if backend == "asyncio" and peer:
                    limit = ratio_limit if ticks_taken == 0 else 0.0
            yield Row(
                group="handover",
                name=f"{victim} → {newcomer}: schedule → first line",
                backend=backend,
                value=_median([r.to_first_line_us for r in results]),
                unit="µs",
                peer="commands2 schedule()" if peer else "",
                peer_value=_median(peer) if peer else None,
                target=target,
                limit=limit,
                note=(
                    f"victim's end hook at {_median([r.to_end_hook_us for r in results]):.1f} µs;"
                    f" extra ticks: {ticks_taken}"
                ),
                samples={"first line": [r.to_first_line_us for r in results], "commands2": peer},
            )
    yield from _handover_floor(s)
    yield from _handover_calls(s)


HANDOVER_CALL_LIMIT = 120
"""Python calls per handover, ``schedule()`` to the newcomer's first line (the target)."""


def _handover_floor(s: _Setup) -> Iterator[Row]:
    """The coroutine handover beside the bare-asyncio floor of one (cancel a task parked on
    the tick's future, its ``finally`` starts the newcomer's task, whose first line ends it:
    `asyncio_handover_floor_us`), measured in turn round by round."""
    if "asyncio" not in s.backends:
        return
    cfg = s.cfg
    results: list[_ivy.HandoverResult] = []

    def ivy() -> float:
        result = _ivy.run_on("asyncio", _ivy.handover, cfg.handover_samples)
        results.append(result)
        return result.to_first_line_us

    def floor() -> float:
        return asyncio.run(asyncio_handover_floor_us(cfg.handover_samples))

    row = _pair(
        "handover",
        "coroutine → coroutine, against the bare-asyncio handover floor",
        "asyncio",
        cfg.rounds,
        ivy,
        "asyncio handover floor",
        floor,
        unit="µs",
        target="≤ 3× the floor, 0 extra ticks",
        limit=3.0,
    )
    ticks = max(r.max_ticks for r in results)
    if ticks and row.limit is not None:
        row.limit = 0.0  # any extra tick misses the target whatever the ratio
    row.note = f"extra ticks: {ticks}"
    yield row


def _handover_calls(s: _Setup) -> Iterator[Row]:
    """Python calls per handover, counted with ``sys.setprofile`` (deterministic: one count
    is the figure), for both kinds of command and both ways of being displaced."""
    for backend in [b for b in s.backends if b in ("asyncio", "trio")]:
        for kind in ("coroutine", "built"):
            for interrupted in ("suspend", "end"):
                count = _ivy.run_on(backend, _ivy.handover_calls, kind, interrupted)
                yield Row(
                    group="handover",
                    name=f"Python calls: {kind} → {kind}, victim {interrupted.upper()}",
                    backend=backend,
                    value=float(count.calls),
                    unit="calls",
                    target=f"≤ {HANDOVER_CALL_LIMIT} calls",
                    limit=float(HANDOVER_CALL_LIMIT),
                    limit_of="value",
                    note=(
                        f"ivy_async's own: {count.ivy_calls} calls in {count.modules} modules "
                        f"(the kernel one; {count.files} files), {count.switches} module "
                        f"switches; extra ticks: {count.extra_ticks}"
                    ),
                )


# The memory rows: (kind for memory_per_parked_run, name, limit in KiB).
MEMORY_KINDS: tuple[tuple[str, str, float], ...] = (
    ("tick", "coroutine at ctx.tick()", 3.0),
    ("sleep", "coroutine asleep", 3.0),
    ("suspended", "coroutine suspended", 3.0),
    ("built", "built, executing", 1.0),
    ("built suspended", "built, suspended", 1.0),
)


@_group("memory")
def _memory(s: _Setup) -> Iterator[Row]:
    """Memory per live run, parked in each way it can wait."""
    n = s.cfg.memory_runs
    for kind, name, limit in MEMORY_KINDS:
        value = _ivy.run_on("asyncio", _ivy.memory_per_parked_run, kind, n)
        yield Row(
            group="memory",
            name=f"per run: {name} (tracemalloc, {n} runs)",
            backend="asyncio",
            value=value / 1024.0,
            unit="KiB",
            target=f"≤ {limit:g} KiB",
            limit=limit,
            limit_of="value",
        )


# -- the floor ladders: what each guarantee costs on the bare event loop (peers/ladder.py) --------


def _rung_note(rungs: Sequence[ladder.Rung], values: dict[str, float], i: int, unit: str) -> str:
    """How far rung ``i`` is from the step below it: the rung before it on the ladder, or for a
    side rung the one it names (``over``), else the last rung climbed before it."""
    rung = rungs[i]
    below = [r for r in rungs[:i] if not r.side]
    if not below:
        return "the floor"
    base = below[-1].key if not rung.over else rung.over
    delta = values[rung.key] - values[base]
    if rung.side:
        return f"against rung {base}: {delta:+.2f} {unit} (a side rung: not climbed on)"
    return f"step from rung {base}: {delta:+.2f} {unit}"


def _ladder_rows(
    what: str,
    backend: str,
    rungs: Sequence[ladder.Rung],
    samples: dict[str, list[float]],
    unit: str,
    top: tuple[str, list[float], str] | None = None,
) -> Iterator[Row]:
    """One row per rung (its median, × the bottom rung), then ivy_async's own figure (``top``:
    its name, its samples and the key of the rung it climbs from), if any, beside the same
    floor, all from the same interleaved rounds."""
    values = {key: _median(got) for key, got in samples.items()}
    floor_key = rungs[0].key
    for i, rung in enumerate(rungs):
        yield Row(
            group="floors",
            name=f"{what} {rung.key}: {rung.name}",
            backend=backend,
            value=values[rung.key],
            unit=unit,
            peer=f"rung {floor_key} (bare floor)",
            peer_value=values[floor_key],
            note=_rung_note(rungs, values, i, unit),
            samples={"rung": samples[rung.key], "floor": samples[floor_key]},
        )
    if top is not None:
        name, got, over = top
        value = _median(got)
        yield Row(
            group="floors",
            name=f"{what}: {name}",
            backend=backend,
            value=value,
            unit=unit,
            peer=f"rung {floor_key} (bare floor)",
            peer_value=values[floor_key],
            note=f"over rung {over}: {value - values[over]:+.2f} {unit}, the guarantees not "
            "on the ladder",
            samples={"ivy_async": got, "floor": samples[floor_key]},
        )


def _handover_ladder(s: _Setup) -> Iterator[Row]:
    cfg = s.cfg
    n = cfg.handover_samples
    rungs = ladder.HANDOVER_RUNGS
    sides: dict[str, Sample] = {
        rung.key: partial(lambda r: asyncio.run(ladder.handover_rung_us(r, n)), rung)
        for rung in rungs
    }
    sides["floor row"] = lambda: asyncio.run(asyncio_handover_floor_us(n))
    sides["ivy_async"] = lambda: _ivy.run_on("asyncio", _ivy.handover, n).to_first_line_us
    samples = _interleaved(cfg.rounds, sides)
    yield from _ladder_rows(
        "handover", "asyncio", rungs, samples, "µs",
        ("ivy_async's coroutine → coroutine handover", samples["ivy_async"], "f'"),
    )  # fmt: skip
    floor = _median(samples["floor row"])
    yield Row(
        group="floors",
        name="handover a, as the handover group measures it (asyncio_handover_floor_us)",
        backend="asyncio",
        value=floor,
        unit="µs",
        peer="rung a (bare floor)",
        peer_value=_median(samples["a"]),
        note="the same work as rung a: the ratio says what the ladder's harness adds",
        samples={"floor row": samples["floor row"], "floor": samples["a"]},
    )
    if "trio" not in s.backends:
        return
    import trio

    trio_rungs = ladder.TRIO_HANDOVER_RUNGS
    trio_sides: dict[str, Sample] = {
        rung.key: partial(lambda r: float(trio.run(ladder.trio_handover_rung_us, r, n)), rung)
        for rung in trio_rungs
    }
    trio_sides["ivy_async"] = lambda: _ivy.run_on("trio", _ivy.handover, n).to_first_line_us
    trio_samples = _interleaved(cfg.rounds, trio_sides)
    yield from _ladder_rows(
        "handover", "trio", trio_rungs, trio_samples, "µs",
        ("ivy_async's coroutine → coroutine handover", trio_samples["ivy_async"], "c"),
    )  # fmt: skip


def _memory_ladder(s: _Setup) -> Iterator[Row]:
    n = s.cfg.memory_runs
    rungs = ladder.MEMORY_RUNGS
    samples = {
        rung.key: [asyncio.run(ladder.memory_per_parked_task(rung, n)) / 1024.0] for rung in rungs
    }
    # (ivy_async's own figure is the memory group's "coroutine at ctx.tick()" row, measured the
    # same way: it takes seconds under tracemalloc, so it is not measured twice.)
    yield from _ladder_rows(f"memory per parked task ({n} tasks)", "asyncio", rungs, samples, "KiB")


def _busy_ladder(s: _Setup) -> Iterator[Row]:
    cfg = s.cfg
    n, ticks = s.big, max(1, cfg.ticks // 10)  # a tenth of the busy rows' ticks: seconds
    rungs = ladder.BUSY_RUNGS
    sides: dict[str, Sample] = {
        rung.key: partial(lambda r: asyncio.run(ladder.busy_rung_us(r, n, ticks)), rung)
        for rung in rungs
    }
    sides["ivy_async"] = partial(_ivy.run_on, "asyncio", _ivy.busy_coroutine_us, n, ticks)
    samples = _interleaved(cfg.rounds, sides)
    yield from _ladder_rows(
        f"busy N={n}", "asyncio", rungs, samples, "µs/tick",
        ("ivy_async's busy coroutine commands", samples["ivy_async"], "c"),
    )  # fmt: skip


@_group("floors")
def _floors(s: _Setup) -> Iterator[Row]:
    """The floor ladders (``benchmarks/peers/ladder.py``): each rung is the bare event-loop
    floor plus the work of one more guarantee ivy_async keeps, with ivy_async's own figure on
    top; every row is × the bottom rung, and its note says how far it is from the step below.
    Handover (asyncio, and trio), memory per parked task (ivy_async's figure: the memory
    group's), and the busy tick (N = the largest size, a tenth of the ticks). The figures
    explain the handover, memory and busy rows' misses; no target is judged here."""
    if "asyncio" not in s.backends:  # pragma: no cover - asyncio is always there
        return
    yield from _handover_ladder(s)
    yield from _memory_ladder(s)
    yield from _busy_ladder(s)


@_group("periodic loop")
def _periodic(s: _Setup) -> Iterator[Row]:
    """The periodic loop on the real clock."""
    cfg = s.cfg
    period = 0.01
    result = _ivy.run_on(
        "asyncio", _ivy.periodic, period, cfg.periodic_ticks, cfg.periodic_commands
    )
    yield Row(
        group="periodic loop",
        name=f"100 Hz, {result.ticks} ticks, {cfg.periodic_commands} commands: period error",
        backend="asyncio",
        value=result.period_error_pct,
        unit="%",
        target="≤ 0.2%",
        limit=0.2,
        limit_of="value",
        note=(
            f"mean period {result.mean_period_ms:.4f} ms; lateness p50 "
            f"{result.lateness_p50_ms:.3f} ms, p99 {result.lateness_p99_ms:.3f} ms; "
            f"overruns {result.overruns}"
        ),
    )


@_group("compositions")
def _compositions(s: _Setup) -> Iterator[Row]:
    """Compositions, once they exist."""
    cfg = s.cfg
    n = cfg.composition_size
    if hasattr(ivy_async, "sequential") and hasattr(ivy_async, "instant"):
        us, took = _ivy.run_on("asyncio", _ivy.composition_us, "sequential", n, cfg.rounds)
        yield Row(
            group="compositions",
            name=f"sequential of {n} instants: schedule → done",
            backend="asyncio",
            value=us,
            unit="µs",
            target="report (hand-offs cost no tick)",
            note=f"ticks taken: {took}",
        )
    if hasattr(ivy_async, "parallel"):
        for backend in s.backends:
            yield _pair(
                "compositions", f"parallel of {n} busy coroutines", backend, cfg.rounds,
                partial(_parallel_us, backend, n, cfg.ticks),
                f"{n} scheduled alone",
                partial(_ivy.run_on, backend, _ivy.busy_coroutine_us, n, cfg.ticks),
                target="report",
            )  # fmt: skip


@_group("sync bridge")
def _sync_bridge(s: _Setup) -> Iterator[Row]:
    """The sync bridge, once it exists."""
    try:
        from .bench_sync_bridge import measure as sync_measure
    except ImportError:  # pragma: no cover - the bridge is not in this tree
        return
    for commands in (10, 100) if not s.cfg.smoke else (10,):
        cost = sync_measure(commands, s.cfg.ticks * 5, s.cfg.rounds)
        yield Row(
            group="sync bridge",
            name=f"SyncScheduler.tick() vs await tick(), {commands} commands",
            backend="asyncio",
            value=cost.sync_tick * 1e6,
            unit="µs/tick",
            peer="await sched.tick()",
            peer_value=cost.async_tick * 1e6,
            target="report the ratio",
        )


@_group("robotpy interop")
def _robotpy(s: _Setup) -> Iterator[Row]:
    """RobotPy interop: a commands2 command wrapped by from_commands2, ticked the way IvyRobot
    ticks it, against the same command in commands2's own scheduler."""
    if not s.commands2:
        return
    from .bench_robotpy import measure as robotpy_measure

    for commands in (1, 10) if not s.cfg.smoke else (1,):
        wrap = robotpy_measure(commands, s.cfg.ticks * 5, s.cfg.rounds)
        yield Row(
            group="robotpy interop",
            name=f"from_commands2: {commands} wrapped, SyncScheduler.tick()",
            backend="asyncio",
            value=wrap.ivy_us,
            unit="µs/tick",
            peer="commands2 run()",
            peer_value=wrap.commands2_us,
            target="report the ratio",
            note=f"the same under await sched.tick(): {wrap.ivy_async_us:.2f} µs",
        )
    from .bench_robotpy import measure_idle

    idle = measure_idle(ticks=s.cfg.ticks * 5, rounds=s.cfg.rounds)
    yield Row(
        group="robotpy interop",
        name=f"idle robot ({idle.subsystems} subsystems, {idle.bindings} bindings), "
        "SyncScheduler.tick()",
        backend="asyncio",
        value=idle.ivy_us,
        unit="µs/tick",
        peer="commands2 run()",
        peer_value=idle.commands2_us,
        target="below commands2",
        note=f"nothing registered: {idle.bare_us:.2f} µs; under await sched.tick(): "
        f"{idle.async_us:.2f} µs",
    )


@_group("replay")
def _replay(s: _Setup) -> Iterator[Row]:
    """ivy_async.replay (benchmarks/bench_replay.py): recording, the log's size and replaying a
    3-subsystem robot logging 50 input fields and 10 outputs, beside the same loop unlogged."""
    from .bench_replay import measure as replay_measure

    # (smoke: enough cycles that the recording cost, a difference, stands above the noise)
    c = replay_measure(500 if s.cfg.smoke else 7500, 1 if s.cfg.smoke else s.cfg.rounds)
    smoke = s.cfg.smoke
    yield Row(
        group="replay",
        name=f"recording {c.fields} input fields + {c.outputs} outputs: CPU over unlogged",
        backend="asyncio",
        value=c.recording_cost_us,
        unit="µs/cycle",
        peer="unlogged loop",
        peer_value=c.unlogged_us,
        target="<= 100 µs/cycle (process CPU)",
        limit=None if smoke else 100.0,
        limit_of="value",
        note=f"recorded loop {c.recorded_us:.1f} µs/cycle",
    )
    yield Row(
        group="replay",
        name=f"log size, {c.fields} input fields + {c.outputs} outputs",
        backend="asyncio",
        value=c.bytes_per_minute / 1e6,
        unit="MB/min",
        target="<= 1 MB per minute of match",
        limit=None if smoke else 1.0,
        limit_of="value",
    )
    yield Row(
        group="replay",
        name=f"replay of {c.cycles} cycles ({c.cycles * 0.02:.0f} s match), 3 subsystems",
        backend="asyncio",
        value=c.replay_seconds,
        unit="s CPU",
        peer="unlogged loop",
        peer_value=c.unlogged_seconds,
        target="<= 0.75 s for 7,500 cycles (>= 200x real time)",
        limit=None if smoke else 0.75,
        limit_of="value",
        note=f"{c.real_time_factor:.0f}x real time",
    )


def select_groups(spec: str | None) -> list[str]:
    """The groups named by ``spec`` (``--only``): comma-separated, each a group's name or the
    start of one, case-insensitive (``busy`` is both busy groups); ``None`` selects every group.
    Raises ``ValueError`` naming the groups when a part matches none."""
    if spec is None:
        return list(GROUPS)
    chosen: list[str] = []
    for part in (p.strip().lower() for p in spec.split(",")):
        if not part:
            continue
        exact = [g for g in GROUPS if g.lower() == part]
        matches = exact or [g for g in GROUPS if g.lower().startswith(part)]
        if not matches:
            raise ValueError(f"no benchmark group {part!r}; the groups: {', '.join(GROUPS)}")
        chosen += [g for g in matches if g not in chosen]
    return [g for g in GROUPS if g in chosen]  # table order


def _rows(cfg: Config, groups: list[str]) -> Iterator[Row]:
    setup = _Setup(cfg, _ivy.available_backends(), _commands2_available())
    for name in groups:
        yield from GROUPS[name](setup)


def run_suite(
    cfg: Config,
    progress: Callable[[str], None] | None = None,
    groups: list[str] | None = None,
) -> list[Row]:
    """Measure every row of ``groups`` (default: every group, see :func:`select_groups`);
    ``progress`` is told about each as it is done.

    A smoke run judges no target: its sizes are too small to mean anything.
    """
    rows: list[Row] = []
    for row in _rows(cfg, list(GROUPS) if groups is None else groups):
        if cfg.smoke:
            row.limit = None
        rows.append(row)
        if progress is not None:
            progress(format_row(row))
    return rows


def format_row(row: Row) -> str:
    peer = f"{row.peer_value:10.2f}  {row.peer:<22}" if row.peer_value is not None else " " * 34
    ratio = f"{row.ratio:6.2f}×" if row.ratio is not None else "       "
    met = {True: "met", False: "MISSED", None: ""}[row.met]
    line = (
        f"{row.group:<30} {row.name:<52} {row.backend:<8} {row.value:10.2f} {row.unit:<8}"
        f" {peer} {ratio}  {row.target:<24} {met}"
    )
    if row.note:
        line += f"\n{'':<30} {row.note}"
    return line


def header() -> str:
    return (
        f"{'benchmark':<30} {'case':<52} {'backend':<8} {'ivy_async':>10} {'unit':<8}"
        f" {'peer':>10}  {'':<22} {'ratio':>7}  {'target':<24}"
    )


def _cpu_model() -> str:
    """The processor's model name, where the system says it (Linux), else ``""``."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.lower().startswith("model name"):
                    return line.partition(":")[2].strip()
    except OSError:
        pass
    return ""


def environment() -> dict[str, str]:
    import platform

    info = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": _cpu_model() or platform.processor() or platform.machine(),
        "cores": str(os.cpu_count() or "?"),
        "when": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "ivy_async": ivy_async.__version__,
    }
    # The installed distributions' versions: anyio and commands2 have no __version__.
    from importlib import metadata

    for module, dist in (
        ("anyio", "anyio"),
        ("trio", "trio"),
        ("uvloop", "uvloop"),
        ("commands2", "robotpy-commands-v2"),
    ):
        try:
            info[module] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            continue
    return info
