"""Peer benchmark: the floor ladder, what each guarantee ivy_async keeps costs on the bare loop.

Each ladder starts at a bare event-loop floor and climbs one rung per guarantee: a rung is the
rung below it plus ONE piece of the work ivy_async does to keep that guarantee, written with the
event loop and anyio alone (no ivy_async), so the step from one rung to the next is what that
guarantee costs at the least. A *side* rung (its key primed) is an alternative to the step
just climbed, or an addition ivy_async does not make: it is measured against the last rung
climbed before it (or the one it names), and is not climbed on.

- **Handover** (:data:`HANDOVER_RUNGS`, :func:`handover_rung_us`): a task parked at the tick is
  cancelled, its end runs and starts a newcomer's task, whose first line ends the sample; the
  same as :func:`.floor.asyncio_handover_floor_us` at the bottom rung.
- **Memory** (:data:`MEMORY_RUNGS`, :func:`memory_per_parked_task`): bytes per task parked on a
  shared future (``tracemalloc``, the method of the memory rows).
- **Busy tick** (:data:`BUSY_RUNGS`, :func:`busy_rung_us`): N tasks woken once per tick, the
  floor of :func:`.floor.floor_tick_us` at the bottom rung.

Timing matches the other peers: thread CPU time (``_timing.clock_ns``), warm-up first, the cyclic
GC collected and paused. Every rung checks that it did its work (each victim's scope caught its
own cancellation, each hook and newcomer ran, each task parked) and raises ``RuntimeError``
otherwise. Run ``python -m benchmarks.peers.ladder`` to print the ladders.
"""

from __future__ import annotations

import asyncio
import gc
import sys
import tracemalloc
import types
from collections import deque
from collections.abc import Callable, Coroutine, Generator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import anyio
import anyio.lowlevel

from ._timing import clock_ns, gc_paused, median
from .floor import _asyncio_round

if TYPE_CHECKING:
    import anyio.abc

__all__ = [
    "BUSY_RUNGS",
    "HANDOVER_RUNGS",
    "MEMORY_RUNGS",
    "TRIO_HANDOVER_RUNGS",
    "BusyRung",
    "HandoverRung",
    "MemoryRung",
    "Rung",
    "TrioHandoverRung",
    "busy_rung_us",
    "handover_rung_us",
    "memory_per_parked_task",
    "trio_handover_rung_us",
]

_WARMUP = 20


class Rung(Protocol):
    """What every ladder's rungs have: a key (``"a"`` at the bottom; a side rung's has a
    prime), what the rung adds, and whether it is a side rung (measured against the last rung
    climbed before it, or the rung ``over`` names, and not climbed on)."""

    @property
    def key(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def side(self) -> bool: ...
    @property
    def over(self) -> str: ...


# -- the driver: what stepping a body through ivy_async's delegating driver costs ---------------


class _Tick:
    """The marker a body's ``await _tick()`` yields to its driver (``ctx.tick()``'s ``TICK``)."""

    __slots__ = ()


_TICK = _Tick()


@types.coroutine
def _tick() -> Generator[_Tick, None, None]:
    """``await ctx.tick()``: one frame, whose one yield reaches the driver."""
    yield _TICK


class _Strand:
    """What the driver reads and writes around each slice of one body (``Strand``'s hot fields):
    whether body code runs, the tick gate it parks at, whether the run is paused (suspended)
    or has ended while it waited."""

    __slots__ = ("ended", "executing", "gate", "park_gen", "paused")

    def __init__(self, gate: _Gate) -> None:
        self.gate = gate
        self.executing = False
        self.paused = False
        self.ended = False
        self.park_gen = -1


class _Gate:
    """A tick gate: the future its strands park on (re-read at every park) and a generation."""

    __slots__ = ("gen", "tick")

    def __init__(self, tick: asyncio.Future[None]) -> None:
        self.tick = tick
        self.gen = 0


def _cancelling() -> bool:
    """Is the current task's cancellation its own (ivy_async's collateral check)?"""
    task = asyncio.current_task()
    if sys.version_info < (3, 11):  # no Task.cancelling(): take every cancellation as its own
        return True
    return task is None or task.cancelling() > 0  # type: ignore[attr-defined,unused-ignore]


@types.coroutine
def _drive(strand: _Strand, coro: Coroutine[Any, Any, None]) -> Generator[Any, Any, None]:
    """Step ``coro`` one slice at a time, as ivy_async's driver does on asyncio's fast path.

    Every slice: the executing flag up and down around ``send``/``throw``; at ``_TICK`` the
    strand joins its gate (its generation, a cancelled future never parked on, the Task's
    blocking mark) and the driver yields the gate's future itself; an exception thrown at the
    park is checked for collateral (another task's cancellation, ``Task.cancelling()``) and
    forwarded to the body; after every wake-up the paused and ended checks (a suspended run's
    result is held, an ended run's cancellation delivered). What suspension, which no await can
    do from outside, rests on: the body never sees a result while its run is paused.
    """
    send: Any = None
    error: BaseException | None = None
    while True:
        strand.executing = True
        try:
            yielded = coro.send(send) if error is None else coro.throw(error)
        except StopIteration:
            return
        finally:
            strand.executing = False
        send = None
        error = None
        if yielded is _TICK:
            gate = strand.gate
            strand.park_gen = gate.gen
            future = gate.tick
            if future.cancelled():  # pragma: no cover - never parked on: each sample's own
                raise RuntimeError("the ladder's driver found its gate's future cancelled")
            future._asyncio_future_blocking = True
            try:
                yield future
            except BaseException as exc:
                if not (isinstance(exc, asyncio.CancelledError) and _cancelling()):
                    raise  # pragma: no cover - no collateral wake-up on the ladder
                strand.park_gen = -1
                error = exc
        else:  # pragma: no cover - the ladder's bodies await only _tick()
            try:
                send = yield yielded
            except BaseException as exc:
                error = exc
        if strand.paused or strand.ended:  # pragma: no cover - never suspended on the ladder
            raise RuntimeError("the ladder's driver never suspends or ends a run")


# -- the handover ladder ------------------------------------------------------------------------


@dataclass(frozen=True)
class HandoverRung:
    """One rung of the handover ladder: the bare handover plus the guarantees switched on.

    ``own_scope``: each body runs inside its own anyio cancel scope (the backend's concrete
    class, as ivy_async makes a run's), which swallows its own cancellation, and the victim is
    cancelled with ``scope.cancel()``. ``spawn``: how a task is started: ``"loop"``
    (``loop.create_task``), ``"ivy"`` (as ivy_async's asyncio backend spawns a body: a named
    loop task kept in a set, with a done callback that drops it and reads its outcome) or
    ``"group"`` (an anyio task group's ``start_soon``). ``shielded_hook``: the victim's end
    hook is a coroutine awaited inside a shielded cancel scope once the body has left its own.
    ``cancel_soon``: ``scope.cancel()`` runs in a callback of the loop's own (``call_soon``),
    where there is no current task, rather than in the deciding task (anyio's ``cancel()``
    formats the current task's repr into its reason). ``decided``: the handover is decided
    synchronously, as ``schedule()`` decides: the decision queues the newcomer's start as a job
    and cancels the victim (its scope from the loop's callback, or without ``own_scope`` its
    task, which takes the cancellation back with ``uncancel()`` once its body has left); the
    victim's task, its hook over, drains the queue. ``driven``: every body is stepped by a
    delegating driver (:func:`_drive`).
    """

    key: str
    name: str
    own_scope: bool = False
    spawn: str = "loop"
    shielded_hook: bool = False
    sync_hook: bool = False
    cancel_soon: bool = False
    decided: bool = False
    driven: bool = False
    side: bool = False
    """A side rung: measured against the last rung climbed before it, not climbed on."""
    over: str = ""
    """The key of the rung a side rung is measured against, if not the last one climbed."""


HANDOVER_RUNGS: tuple[HandoverRung, ...] = (
    HandoverRung("a", "bare floor: task.cancel(), its finally starts the newcomer's task"),
    HandoverRung("b", "+ each body in its own anyio CancelScope, scope.cancel()", own_scope=True),
    HandoverRung(
        "b'", "b, scope.cancel() from a loop callback (no task repr) instead",
        own_scope=True, cancel_soon=True, side=True,
    ),
    HandoverRung(
        "c", "+ spawned as ivy_async spawns (named task, set, done callback)",
        own_scope=True, spawn="ivy",
    ),
    HandoverRung(
        "c'", "b, spawned by an anyio task group (tg.start_soon) instead",
        own_scope=True, spawn="group", side=True,
    ),
    HandoverRung(
        "d", "+ an awaiting end hook, in a shielded CancelScope",
        own_scope=True, spawn="ivy", shielded_hook=True,
    ),
    HandoverRung(
        "e", "+ decided synchronously: start queued, cancel from call_soon",
        own_scope=True, spawn="ivy", shielded_hook=True, cancel_soon=True, decided=True,
    ),
    HandoverRung(
        "f", "+ each body stepped by a delegating driver",
        own_scope=True, spawn="ivy", shielded_hook=True, cancel_soon=True, decided=True,
        driven=True,
    ),
    HandoverRung(
        "f'", "f, its end hook synchronous (no shield: the handover rows' victim)",
        own_scope=True, spawn="ivy", sync_hook=True, cancel_soon=True, decided=True,
        driven=True, side=True,
    ),
    HandoverRung(
        "f''", "f', no anyio scopes: task.cancel(), uncancel() (rung b given up)",
        spawn="ivy", sync_hook=True, decided=True, driven=True, side=True, over="f'",
    ),
)  # fmt: skip
"""The asyncio handover ladder, bottom up (side rungs after the rung they are measured against).

What each rung stands for in ivy_async (on asyncio):

- **b**: a body runs in a cancel scope of its own (``_body_task``'s ``new_scope()``, the
  backend's concrete class), so the scopes the body opens itself, shielded ones included, nest
  inside it and are respected; ending the run cancels that scope, not the task. The newcomer's
  first line runs inside its scope too. **b'**: the same scope cancelled from a callback of the
  loop's own, as the asyncio backend's ``cancel`` does (no current task: no repr).
- **c**: the asyncio backend's spawner (a named ``loop.create_task``, kept in a set, with a done
  callback); **c'**: the anyio task group it replaced.
- **d**: the victim's end hooks run in its own task once the body has left its scope, inside a
  shielded scope while they await (``_end_hooks``); ivy_async pays the shield only for a hook
  that awaits. The handover rows' victim has a synchronous one, which skips it: **f'** is the
  ladder's top as those rows climb it. **f''** is f' without rung b's guarantee (the run's
  task itself cancelled, and uncancelled once its body has left): what b costs at the top.
- **e**: ``schedule()`` decides at once and returns; the cancellation reaches the victim from the
  loop's callback, and the newcomer's start is a queued job that the victim's task, free of
  command code once its hooks are over, runs itself (``drain_jobs``), with no reactor round trip.
- **f**: every body is stepped by the driver (``drive``), which makes suspension real (no result
  reaches a suspended body) and accounts for each slice; the victim's cancellation comes to it
  at its park and is thrown into the body.
"""


def _cancel(scope: anyio.CancelScope) -> None:
    scope.cancel()


Spawner = Callable[..., "asyncio.Task[None] | None"]


def _spawner(
    kind: str,
    loop: asyncio.AbstractEventLoop,
    tg: anyio.abc.TaskGroup | None,
    keep: list[asyncio.Task[None]],
    live: set[asyncio.Task[None]],
    errors: list[BaseException],
) -> Spawner:
    """``spawn(fn, *args)`` starts ``fn(*args)`` as a task the ``kind`` way (see
    :class:`HandoverRung`) and returns it (``None`` from a task group). A ``"loop"`` task is
    kept in ``keep``, an ``"ivy"`` one in ``live`` until it is done (its outcome, if an
    exception, in ``errors``), a task group's by the group."""
    create_task = loop.create_task
    if kind == "loop":

        def spawn_loop(fn: Callable[..., Coroutine[Any, Any, None]], *args: Any) -> Any:
            task = create_task(fn(*args))
            keep.append(task)
            return task

        return spawn_loop
    if kind == "ivy":
        tasks = live

        def done(task: asyncio.Task[None]) -> None:
            tasks.discard(task)
            if task.cancelled():
                return
            exc = task.exception()
            if exc is not None:
                errors.append(exc)  # (ivy_async logs it, or stops the scheduler)

        def spawn_ivy(fn: Callable[..., Coroutine[Any, Any, None]], *args: Any) -> Any:
            task = create_task(fn(*args), name=f"ivy_async: {fn.__name__}")
            tasks.add(task)
            task.add_done_callback(done)
            return task

        return spawn_ivy
    if kind == "group":
        if tg is None:  # pragma: no cover - handover_rung_us opens it
            raise ValueError("a task-group spawn needs the task group")
        start_soon = tg.start_soon

        def spawn_group(fn: Callable[..., Coroutine[Any, Any, None]], *args: Any) -> Any:
            start_soon(fn, *args, name=f"ivy_async: {fn.__name__}")
            return None

        return spawn_group
    raise ValueError(f"handover ladder: no spawn {kind!r}; the spawns: loop, ivy, group")


class _Counts:
    """What every sample must have done: checked once the samples are over."""

    __slots__ = ("caught", "hooks", "newcomers", "victims")

    def __init__(self) -> None:
        self.victims = 0
        self.caught = 0
        self.hooks = 0
        self.newcomers = 0


async def handover_rung_us(rung: HandoverRung, samples: int) -> float:
    """Median microseconds of one asyncio handover at ``rung`` (see :class:`HandoverRung`).

    Run it under the loop being measured, e.g. ``asyncio.run(handover_rung_us(rung, 200))``::

        d = next(r for r in HANDOVER_RUNGS if r.key == "d")
        asyncio.run(handover_rung_us(d, 200))   # µs: cancel → shielded hook → first line

    Raises ``ValueError`` for ``samples < 1`` and ``RuntimeError`` when a rung did not do its
    work (a victim's scope that did not catch its cancellation, a hook or newcomer missing).
    """
    if samples < 1:
        raise ValueError(f"handover ladder: samples must be >= 1, not {samples!r}")
    if rung.spawn == "group":
        async with anyio.create_task_group() as tg:
            return await _handover(rung, samples, tg)
    return await _handover(rung, samples, None)


async def _handover(rung: HandoverRung, samples: int, tg: anyio.abc.TaskGroup | None) -> float:
    loop = asyncio.get_running_loop()
    new_scope = type(anyio.CancelScope())  # the backend's class, as a run's scope is made
    parked: asyncio.Future[None] = loop.create_future()  # the newcomers park here till the end
    newcomers_gate = _Gate(parked)
    marks = [0]
    first: list[asyncio.Future[None]] = [loop.create_future()]
    scopes: list[Any] = [None]  # the victim's scope, once it is parked
    jobs: deque[tuple[Callable[..., Any], tuple[Any, ...]]] = deque()
    keep: list[asyncio.Task[None]] = []
    live: set[asyncio.Task[None]] = set()
    errors: list[BaseException] = []
    counts = _Counts()
    spawn = _spawner(rung.spawn, loop, tg, keep, live, errors)
    own_scope, shielded, sync_hook = rung.own_scope, rung.shielded_hook, rung.sync_hook
    cancel_soon, decided, driven = rung.cancel_soon, rung.decided, rung.driven

    async def newcomer_body() -> None:
        marks[0] = clock_ns()  # its first line
        counts.newcomers += 1
        first[0].set_result(None)
        await _tick()

    async def newcomer_driven() -> None:
        with new_scope():
            await _drive(_Strand(newcomers_gate), newcomer_body())

    async def newcomer_driven_unscoped() -> None:
        await _drive(_Strand(newcomers_gate), newcomer_body())

    async def newcomer_scoped() -> None:
        with new_scope():
            marks[0] = clock_ns()  # its first line
            counts.newcomers += 1
            first[0].set_result(None)
            await parked

    async def newcomer_bare() -> None:
        marks[0] = clock_ns()  # its first line
        counts.newcomers += 1
        first[0].set_result(None)
        await parked

    newcomer = (
        (newcomer_driven if own_scope else newcomer_driven_unscoped) if driven
        else newcomer_scoped if own_scope else newcomer_bare
    )  # fmt: skip

    async def end_hook() -> None:
        counts.hooks += 1

    def sync_end_hook() -> None:
        counts.hooks += 1

    async def victim_body() -> None:
        while True:
            await _tick()

    async def victim_bare(tick: asyncio.Future[None]) -> None:
        counts.victims += 1
        try:
            await tick
        finally:
            spawn(newcomer)  # the end hook has run: hand over

    async def victim_scoped(tick: asyncio.Future[None]) -> None:
        counts.victims += 1
        with new_scope() as scope:
            scopes[0] = scope
            if driven:
                await _drive(_Strand(_Gate(tick)), victim_body())
            else:
                await tick
        if scope.cancelled_caught:
            counts.caught += 1
        if shielded:
            with new_scope(shield=True):
                await end_hook()
        elif sync_hook:
            sync_end_hook()
        if decided:
            while jobs:  # the decision's jobs, drained by the task the end left free
                job, args = jobs.popleft()
                job(*args)
        else:
            spawn(newcomer)

    async def victim_unscoped(tick: asyncio.Future[None]) -> None:
        # The run's end without a scope of its own: the task itself is cancelled, and takes
        # the cancellation back (``uncancel``, as a scope that caught it does) to end its run.
        counts.victims += 1
        try:
            if driven:
                await _drive(_Strand(_Gate(tick)), victim_body())
            else:
                await tick
        except asyncio.CancelledError:
            task = asyncio.current_task()
            if task is not None and sys.version_info >= (3, 11):
                task.uncancel()  # type: ignore[attr-defined,unused-ignore]
            counts.caught += 1
        if sync_hook:
            sync_end_hook()
        if decided:
            while jobs:
                job, args = jobs.popleft()
                job(*args)
        else:
            spawn(newcomer)

    victim = (
        victim_scoped if own_scope
        else victim_unscoped if driven or decided or sync_hook
        else victim_bare
    )  # fmt: skip

    # What the handover's decision does to the victim, and when the newcomer starts.
    def decide_task(task: asyncio.Task[None] | None) -> None:
        assert task is not None
        task.cancel()

    def decide_scope(task: asyncio.Task[None] | None) -> None:
        scope = scopes[0]
        assert scope is not None
        scope.cancel()

    def decide_soon(task: asyncio.Task[None] | None) -> None:
        loop.call_soon(_cancel, scopes[0])

    def decide_queued(task: asyncio.Task[None] | None) -> None:
        jobs.append((spawn, (newcomer,)))
        loop.call_soon(_cancel, scopes[0])

    def decide_queued_task(task: asyncio.Task[None] | None) -> None:
        assert task is not None
        jobs.append((spawn, (newcomer,)))
        task.cancel()

    decide = (
        (decide_queued if own_scope else decide_queued_task) if decided
        else decide_soon if cancel_soon
        else decide_scope if own_scope else decide_task
    )  # fmt: skip

    times: list[float] = []
    with gc_paused():
        for i in range(samples + _WARMUP):
            scopes[0] = None
            task = spawn(victim, loop.create_future())
            await asyncio.sleep(0)  # parked on its tick's future
            if own_scope and scopes[0] is None:  # pragma: no cover - a task group's is too
                await asyncio.sleep(0)
            first[0] = loop.create_future()
            start = clock_ns()
            decide(task)
            await first[0]
            if i >= _WARMUP:
                times.append((marks[0] - start) / 1000.0)
    parked.set_result(None)
    if keep or live:
        await asyncio.gather(*keep, *live, return_exceptions=True)
    _check_handover(rung, counts, errors, samples + _WARMUP)
    return median(times)


def _check_handover(
    rung: HandoverRung, counts: _Counts, errors: list[BaseException], total: int
) -> None:
    bare_end = rung.driven or rung.decided or rung.sync_hook  # a victim without a scope
    want = {
        "victims": total,
        "newcomers": total,
        "victims that caught their own cancellation": total if rung.own_scope or bare_end else 0,
        "end hooks": total if rung.shielded_hook or rung.sync_hook else 0,
    }
    got = {
        "victims": counts.victims,
        "newcomers": counts.newcomers,
        "victims that caught their own cancellation": counts.caught,
        "end hooks": counts.hooks,
    }
    if errors:
        raise RuntimeError(f"handover rung {rung.key}: a task failed: {errors[0]!r}")
    wrong = [f"{what}: {got[what]} of {want[what]}" for what in want if got[what] != want[what]]
    if wrong:
        raise RuntimeError(f"handover rung {rung.key} did not do its work: {'; '.join(wrong)}")


# -- the trio handover ladder -------------------------------------------------------------------


@dataclass(frozen=True)
class TrioHandoverRung:
    """One rung of the trio handover ladder. trio cancels only through scopes, so its bare floor
    already has one per body (trio's own); ``anyio_scope`` makes it anyio's (what ivy_async
    uses on every backend), ``anyio_group`` spawns through anyio's task group instead of the
    nursery (ivy_async's spawn on trio), ``shielded_hook`` as :class:`HandoverRung`."""

    key: str
    name: str
    anyio_scope: bool = False
    anyio_group: bool = False
    shielded_hook: bool = False
    side: bool = False
    over: str = ""


TRIO_HANDOVER_RUNGS: tuple[TrioHandoverRung, ...] = (
    TrioHandoverRung("a", "bare trio floor: own trio.CancelScope, nursery.start_soon"),
    TrioHandoverRung("b", "+ anyio's CancelScope instead of trio's", anyio_scope=True),
    TrioHandoverRung(
        "c", "+ spawned by an anyio task group", anyio_scope=True, anyio_group=True
    ),
    TrioHandoverRung(
        "d", "+ an awaiting end hook, in a shielded CancelScope",
        anyio_scope=True, anyio_group=True, shielded_hook=True,
    ),
)  # fmt: skip
"""The trio handover ladder, bottom up."""


async def trio_handover_rung_us(rung: TrioHandoverRung, samples: int) -> float:
    """Median microseconds of one trio handover at ``rung``; run it under ``trio.run``::

        trio.run(trio_handover_rung_us, TRIO_HANDOVER_RUNGS[0], 200)

    Each body parks with ``wait_task_rescheduled`` (as ivy_async's trio gate does); the
    newcomer's first line reschedules the measuring task. Raises as :func:`handover_rung_us`.
    """
    import trio
    import trio.lowlevel

    if samples < 1:
        raise ValueError(f"handover ladder: samples must be >= 1, not {samples!r}")
    park = trio.lowlevel.wait_task_rescheduled
    reschedule = trio.lowlevel.reschedule
    me = trio.lowlevel.current_task()
    succeeded = trio.lowlevel.Abort.SUCCEEDED

    def abort_ok(_: object) -> trio.lowlevel.Abort:
        return succeeded

    new_scope: Callable[..., Any] = (
        type(anyio.CancelScope()) if rung.anyio_scope else trio.CancelScope
    )
    marks = [0]
    scopes: list[Any] = [None]
    counts = _Counts()

    async def newcomer() -> None:
        with new_scope():
            marks[0] = clock_ns()  # its first line
            counts.newcomers += 1
            reschedule(me)
            await park(abort_ok)  # till the group is cancelled at the end

    async def end_hook() -> None:
        counts.hooks += 1

    async def victim(start_soon: Callable[..., Any]) -> None:
        counts.victims += 1
        with new_scope() as scope:
            scopes[0] = scope
            await park(abort_ok)
        if scope.cancelled_caught:
            counts.caught += 1
        if rung.shielded_hook:
            with anyio.CancelScope(shield=True):
                await end_hook()
        start_soon(newcomer)

    times: list[float] = []
    group: Any = anyio.create_task_group() if rung.anyio_group else trio.open_nursery()
    async with group as tg:
        start_soon = tg.start_soon
        with gc_paused():
            for i in range(samples + _WARMUP):
                scopes[0] = None
                start_soon(victim, start_soon)
                while scopes[0] is None:
                    await trio.lowlevel.checkpoint()  # till it is parked
                start = clock_ns()
                scopes[0].cancel()
                await park(abort_ok)  # the newcomer's first line reschedules us
                if i >= _WARMUP:
                    times.append((marks[0] - start) / 1000.0)
        tg.cancel_scope.cancel()
    total = samples + _WARMUP
    handover_rung = HandoverRung(
        rung.key, rung.name, own_scope=True, shielded_hook=rung.shielded_hook
    )
    _check_handover(handover_rung, counts, [], total)
    return median(times)


# -- the memory ladder --------------------------------------------------------------------------


@dataclass(frozen=True)
class MemoryRung:
    """One rung of the memory ladder: a task parked on a shared future, plus ``own_scope``
    (its own anyio cancel scope around the wait), ``spawn`` (as :class:`HandoverRung`) and
    ``driven`` (the wait through a body coroutine stepped by :func:`_drive`, and its strand)."""

    key: str
    name: str
    own_scope: bool = False
    spawn: str = "loop"
    driven: bool = False
    side: bool = False
    over: str = ""


MEMORY_RUNGS: tuple[MemoryRung, ...] = (
    MemoryRung("a", "bare task parked on a shared future"),
    MemoryRung("b", "+ its own anyio CancelScope", own_scope=True),
    MemoryRung(
        "c", "+ spawned as ivy_async spawns (named task, set, done callback)",
        own_scope=True, spawn="ivy",
    ),
    MemoryRung(
        "c'", "b, spawned by an anyio task group instead",
        own_scope=True, spawn="group", side=True,
    ),
    MemoryRung(
        "d", "+ its body stepped by a delegating driver",
        own_scope=True, spawn="ivy", driven=True,
    ),
    MemoryRung(
        "d'", "d without its anyio CancelScope (rung b given up)",
        spawn="ivy", driven=True, side=True,
    ),
)  # fmt: skip
"""The memory ladder, bottom up (side rungs after the rung they are measured against)."""


async def memory_per_parked_task(rung: MemoryRung, n: int) -> float:
    """Bytes traced by ``tracemalloc`` per task, over ``n`` tasks parked at ``rung``.

    The method of the memory rows: every path warmed up once, then ``gc.collect()`` and the
    traced memory before the tasks are spawned and after they have all parked (a task group,
    if any, is opened before). Raises ``RuntimeError`` if a task did not park::

        asyncio.run(memory_per_parked_task(MEMORY_RUNGS[1], 10_000))   # bytes a scoped task
    """
    if n < 1:
        raise ValueError(f"memory ladder: n must be >= 1, not {n!r}")
    if rung.spawn == "group":
        async with anyio.create_task_group() as tg:
            return await _memory(rung, n, tg)
    return await _memory(rung, n, None)


async def _memory(rung: MemoryRung, n: int, tg: anyio.abc.TaskGroup | None) -> float:
    loop = asyncio.get_running_loop()
    new_scope = type(anyio.CancelScope())
    keep: list[asyncio.Task[None]] = []
    live: set[asyncio.Task[None]] = set()
    errors: list[BaseException] = []
    spawn = _spawner(rung.spawn, loop, tg, keep, live, errors)
    parked = [0]

    async def body() -> None:
        parked[0] += 1
        await _tick()

    async def bare(gate: _Gate) -> None:
        parked[0] += 1
        await gate.tick

    async def scoped(gate: _Gate) -> None:
        with new_scope():
            parked[0] += 1
            await gate.tick

    async def driven(gate: _Gate) -> None:
        with new_scope():
            await _drive(_Strand(gate), body())

    async def driven_unscoped(gate: _Gate) -> None:
        await _drive(_Strand(gate), body())

    fn = (
        (driven if rung.own_scope else driven_unscoped) if rung.driven
        else scoped if rung.own_scope else bare
    )  # fmt: skip

    warm = _Gate(loop.create_future())
    spawn(fn, warm)
    for _ in range(3):
        await asyncio.sleep(0)
    warm.tick.set_result(None)
    gate = _Gate(loop.create_future())
    await asyncio.sleep(0)
    parked[0] = 0
    gc.collect()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for _ in range(n):
            spawn(fn, gate)
        for _ in range(3):
            await asyncio.sleep(0)
        gc.collect()
        after = tracemalloc.get_traced_memory()[0]
    finally:
        tracemalloc.stop()
    gate.tick.set_result(None)
    if keep or live:
        await asyncio.gather(*keep, *live, return_exceptions=True)
    if errors:
        raise RuntimeError(f"memory rung {rung.key}: a task failed: {errors[0]!r}")
    if parked[0] != n:
        raise RuntimeError(f"memory rung {rung.key}: {parked[0]} of {n} tasks parked")
    return (after - before) / n


# -- the busy tick ladder -----------------------------------------------------------------------


@dataclass(frozen=True)
class BusyRung:
    """One rung of the busy tick ladder: how each of the N tasks awaits the tick. ``"bare"``:
    the shared future itself (:func:`.floor.floor_tick_us`); ``"wrapper"``: through one
    Python-level coroutine (``await tick(gate)``, as a ``ctx.tick()`` written ``async def``
    would be); ``"driver"``: a body's one-frame ``await _tick()`` reaches a delegating driver
    that parks it (:func:`_drive`, ivy_async's structure); ``"checkpoint"``: the bare wait plus
    ``anyio.lowlevel.checkpoint()`` after each wake-up (what an anyio cancellation point costs
    each task each tick)."""

    key: str
    name: str
    wait: str
    side: bool = False
    over: str = ""


BUSY_RUNGS: tuple[BusyRung, ...] = (
    BusyRung("a", "bare floor: N tasks on one shared future", "bare"),
    BusyRung("a'", "a + anyio.lowlevel.checkpoint() after each wake-up", "checkpoint", True),
    BusyRung("b", "+ one Python-level coroutine frame per await (ctx.tick())", "wrapper"),
    BusyRung("c", "+ a delegating driver between the body and the loop", "driver"),
)
"""The busy tick ladder, bottom up. Rung c is ivy_async's structure: the body's one-frame
``ctx.tick()`` (rung b's frame) yields to a driver, which parks the strand itself."""


async def _wrapped_wait(gate: Any) -> None:
    await gate.tick


def _parker(wait: str) -> Callable[[Any], Coroutine[Any, Any, None]]:
    """The task each of the N runs for ``wait`` (see :class:`BusyRung`)."""
    if wait == "wrapper":

        async def wrapped(gate: Any) -> None:
            gate.started += 1
            while True:
                await _wrapped_wait(gate)
                gate.remaining -= 1
                if gate.remaining == 0:
                    gate.done.set_result(None)

        return wrapped
    if wait == "checkpoint":
        checkpoint = anyio.lowlevel.checkpoint

        async def checkpointed(gate: Any) -> None:
            gate.started += 1
            while True:
                await gate.tick
                await checkpoint()
                gate.remaining -= 1
                if gate.remaining == 0:
                    gate.done.set_result(None)

        return checkpointed
    if wait == "driver":

        async def body(gate: Any) -> None:
            while True:
                await _tick()
                gate.remaining -= 1
                if gate.remaining == 0:
                    gate.done.set_result(None)

        async def driven(gate: Any) -> None:
            gate.started += 1
            await _drive(_Strand(gate), body(gate))

        return driven
    raise ValueError(f"busy ladder: no wait {wait!r}; the waits: bare, wrapper, checkpoint, driver")


async def busy_rung_us(rung: BusyRung, n: int, ticks: int) -> float:
    """Microseconds per tick to wake ``n`` asyncio tasks waiting at ``rung`` (one round of the
    floor's measure: its warm-up ticks, then ``ticks`` timed ones)::

        asyncio.run(busy_rung_us(BUSY_RUNGS[3], 1000, 200))   # the driver's tick, N=1000

    The floor's own countdown checks every task woke each tick (the tick waits for the last).
    """
    if n < 1:
        raise ValueError(f"busy ladder: n must be >= 1, not {n!r}")
    parker = None if rung.wait == "bare" else _parker(rung.wait)
    return await _asyncio_round(n, ticks, parker)


def _print(title: str, rungs: tuple[Rung, ...], measure: Callable[[Any], float]) -> None:
    rounds = 5
    print(title)
    results = {r.key: median([measure(r) for _ in range(rounds)]) for r in rungs}
    floor = results[rungs[0].key]
    for rung in rungs:
        value = results[rung.key]
        print(f"  {rung.key:<3} {rung.name:<66} {value:8.2f} {value / floor:5.2f}×")


def _main() -> None:
    _print(
        "asyncio handover ladder (median µs)", HANDOVER_RUNGS,
        lambda r: asyncio.run(handover_rung_us(r, 200)),
    )  # fmt: skip
    try:
        import trio
    except ModuleNotFoundError:
        print("trio handover ladder: trio not installed")
    else:
        _print(
            "trio handover ladder (median µs)", TRIO_HANDOVER_RUNGS,
            lambda r: float(trio.run(trio_handover_rung_us, r, 200)),
        )  # fmt: skip
    _print(
        "memory ladder (KiB per parked task, 10,000 tasks)", MEMORY_RUNGS,
        lambda r: asyncio.run(memory_per_parked_task(r, 10_000)) / 1024,
    )  # fmt: skip
    _print(
        "busy tick ladder (median µs per tick, N=1000)", BUSY_RUNGS,
        lambda r: asyncio.run(busy_rung_us(r, 1000, 50)),
    )  # fmt: skip


if __name__ == "__main__":
    _main()
