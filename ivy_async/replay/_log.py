"""`Log`: one object, two modes. Recording writes what the robot read and decided; replaying
feeds the recorded inputs back and writes what the code decides now.

Invariants
----------
- A cycle is the unit of replay. Cycle ``k`` begins at the ``k``-th `Log.cycle` call; every
  input, output and decision from then until the next call belongs to cycle ``k``, and what
  comes before the first call belongs to cycle 0 (what comes after the last, the scheduler's
  shutdown, to the last cycle), in both modes alike.
- Within a cycle `Log.clock` reads the cycle's time and nothing else, so every decision reads a
  logged time. Recording, that time is the wrapped clock's, to the microsecond (the resolution
  the log stores), so the recorded program and its replay read the very same floats.
- Run ids are given by the log, in the order it first sees each run: the same program on the
  same inputs numbers its runs the same way in every process (no ``id()``, no hash order).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import anyio
import anyio.lowlevel

from ivy_async import __version__
from ivy_async._clock import Clock, MonotonicClock
from ivy_async._errors import IvyError, IvyTypeError, IvyValueError
from ivy_async._kernel import kernel_of
from ivy_async._protocols import ClosedOnExit
from ivy_async._scheduler import Scheduler
from ivy_async.events import Event
from ivy_async.sync import SyncScheduler

from ._decisions import WATCHED, DecisionRecorder
from ._format import (
    DECISIONS,
    INPUT_KEYS,
    METADATA,
    REAL,
    REPLAY,
    TIMING,
    VERSION,
    Cycle,
    LogData,
    ReplayError,
    Writer,
    entry_metadata,
    read_log,
)
from ._inputs import schema_of
from ._io import InputsReader, InputsWriter, same

if TYPE_CHECKING:
    pass

__all__ = ["Log", "LogClock", "record", "replay"]

T = TypeVar("T")


class LogClock:
    """The clock a [`Log`][ivy_async.replay.Log] gives the scheduler (``log.clock``).

    Within a cycle, `now()` is the cycle's time in both modes. Recording, it wraps the clock
    given to [`record`][ivy_async.replay.record] and `sleep_until` sleeps on it; replaying,
    `sleep_until` returns at once, so the replay runs as fast as the CPU allows. (For a periodic
    scheduler that begins the cycles, ``attach(sched, cycle_each_tick=True)``, it waits for good
    once the log is exhausted: the loop does not tick after the log's last cycle, while the
    program leaves its ``async with`` block.)
    """

    __slots__ = ("_log", "time")

    def __init__(self, log: Log) -> None:
        self._log = log
        self.time: float | None = None
        """The current cycle's time (None before the first cycle)."""

    def now(self) -> float:
        found = self.time
        if found is not None:
            return found
        return self._log._time_before_first_cycle()

    async def sleep_until(self, deadline: float) -> None:
        log = self._log
        if log.recording:
            await log._inner.sleep_until(deadline)
            return
        if log._next >= len(log._cycles) and log._ticks_cycle:
            # A periodic scheduler's loop: no tick after the log's last cycle.
            log._set_exhausted()
            await anyio.sleep_forever()
        await anyio.lowlevel.checkpoint()

    def __repr__(self) -> str:
        return f"<LogClock of {self._log!r}>"


def _micros(seconds: float) -> int:
    return round(seconds * 1e6)


def _kind_of(value: Any, where: str) -> tuple[str, Any]:
    """The WPILOG type of an output value, and the value as it is kept."""
    kind = type(value)
    if kind is bool:
        return "boolean", value
    if kind is int:
        return "int64", value
    if kind is float:
        return "double", value
    if kind is str:
        return "string", value
    if isinstance(value, (list, tuple)):
        items = tuple(value)
        kinds = {type(v) for v in items}
        if kinds <= {float, int} and bool not in kinds:
            if kinds == {int}:
                return "int64[]", items
            return "double[]", tuple(float(v) for v in items)
        if kinds == {bool}:
            return "boolean[]", items
        if kinds == {str}:
            return "string[]", items
    raise IvyTypeError(
        f"{where}: {value!r} ({type(value).__name__}) cannot be logged; outputs are bool, int, "
        "float, str, or a list or tuple of one of those"
    )


class _Writing:
    """What a `Log` writes besides the inputs: outputs, metadata and the scheduler's decisions.

    A base of `Log` (the state is declared here and set by ``Log.__init__``), kept apart so that
    each class reads in one sitting.
    """

    _closed: bool
    _writer: Writer | None
    _table: str
    _stream: list[Cycle]
    _clock: LogClock
    _outputs: dict[str, tuple[int, str, Any]]
    _metadata: dict[str, str]
    _decider: DecisionRecorder
    _ticks_cycle: bool

    def cycle(self) -> bool:
        raise NotImplementedError

    # -- outputs and metadata ------------------------------------------------------------------

    def output(self, key: str, value: object) -> None:
        """Record one of the robot's outputs (a motor voltage, a pose as floats) in this cycle.

        Written under ``RealOutputs/<key>`` when recording and ``ReplayOutputs/<key>`` when
        replaying, only when it changed; [`compare`][ivy_async.replay.compare] compares them.

            log.output("Arm/volts", arm.volts)
            log.output("Drive/pose", [pose.x, pose.y, pose.rotation])
        """
        found = self._outputs.get(key)
        if found is not None and not self._closed:
            last = found[2]
            if value is last or (type(value) is type(last) and value == last):
                return  # unchanged (the common case)
        where = f"Log.output({key!r})"
        if not isinstance(key, str) or not key or key.startswith("/"):
            raise IvyValueError(
                f"Log.output: the key must be a non-empty string not starting with '/', got {key!r}"
            )
        if self._closed:
            raise IvyError(f"{where}: the log is closed")
        kind, kept = _kind_of(value, where)
        writer = self._writer
        if found is None:
            entry = -1
            if writer is not None:
                meta = entry_metadata(ivy="output", key=key, table=self._table)
                entry = writer.entry(f"/{self._table}/{key}", kind, meta)
        else:
            entry, was, last = found
            if kind != was:
                if was == "double" and kind == "int64":
                    kind, kept = "double", float(kept)
                elif was == "double[]" and kind == "int64[]":
                    kind, kept = "double[]", tuple(float(v) for v in kept)
                else:
                    raise IvyTypeError(
                        f"{where}: was {was}, now {kind} ({value!r}); one key, one type"
                    )
            if same(kept, last):
                return
        self._outputs[key] = (entry, kind, kept)
        self._stream[-1].outputs.append((key, kept))
        if writer is not None:
            writer.append(entry, kind, list(kept) if type(kept) is tuple else kept)

    def metadata(self, key: str, value: str) -> None:
        """Record a string about the whole match, once per key (git sha, event, match number).

        log.metadata("git_sha", "3f2c1ab")
        log.metadata("match", "Q42")
        """
        if not isinstance(key, str) or not key:
            raise IvyValueError(f"Log.metadata: the key must be a non-empty string, got {key!r}")
        if not isinstance(value, str):
            raise IvyTypeError(
                f"Log.metadata({key!r}): metadata values are strings, got {value!r} "
                f"({type(value).__name__})"
            )
        if key in self._metadata:
            if self._metadata[key] == value:
                return
            raise IvyValueError(
                f"Log.metadata({key!r}): already recorded as {self._metadata[key]!r}; metadata "
                f"is written once (not {value!r})"
            )
        if self._closed:
            raise IvyError(f"Log.metadata({key!r}): the log is closed")
        self._metadata[key] = value
        writer = self._writer
        if writer is not None:
            table = METADATA[self._table]
            meta = entry_metadata(ivy="metadata", key=key)
            writer.append(writer.entry(f"/{table}/{key}", "string", meta), "string", value)

    # -- decisions ------------------------------------------------------------------------------

    def attach(
        self, scheduler: Scheduler | SyncScheduler, *, cycle_each_tick: bool = False
    ) -> Callable[[], None]:
        """Record every decision ``scheduler`` makes, from now on, in the current cycle.

        Scheduled, started, suspended, resumed, queued, rejected, ended, failed: each with the
        run's id (stable from one run of the program to the next), its command's name, the run
        that caused it and the requirements involved. Reports that depend on timing (tick
        overruns, stalls, clock steps, hook timeouts) go apart and are never compared.

        ``cycle_each_tick=True`` (a periodic scheduler): the scheduler's own loop begins a cycle
        at the start of each tick, before subsystems' ``periodic()`` and the bindings, so read
        inputs there. Replaying, its loop stops after the last cycle; leave the block once
        ``await log.wait_exhausted()`` returns:

            async with Scheduler(period=0.02, clock=log.clock) as sched:
                log.attach(sched, cycle_each_tick=True)
                Arm(log).register(sched)          # its periodic() calls log.inputs("Arm", ...)
                await log.wait_exhausted()        # replaying (recording: until the match ends)

        Returns a function that detaches the log.
        """
        if isinstance(scheduler, SyncScheduler):
            inner = scheduler.scheduler
        elif isinstance(scheduler, Scheduler):
            inner = scheduler
        else:
            raise IvyTypeError(
                f"Log.attach: expected a Scheduler or a SyncScheduler, got {scheduler!r} "
                f"({type(scheduler).__name__})"
            )
        if inner.clock is not self._clock:
            raise IvyValueError(
                f"Log.attach: {inner!r} reads {inner.clock!r}, not this log's clock; make it "
                "with clock=log.clock so that every decision reads a logged time"
            )
        undo = [scheduler.events.subscribe(self._on_event, *WATCHED)]
        if cycle_each_tick:
            if inner.period is None:
                raise IvyValueError(
                    "Log.attach(cycle_each_tick=True): the scheduler is ticked by hand "
                    "(period=None); call log.cycle() in your loop instead"
                )
            undo.append(_first_in_every_tick(inner, self._tick_cycle))
            self._ticks_cycle = True

        def detach() -> None:
            for fn in undo:
                fn()

        return detach

    def _tick_cycle(self) -> None:
        if not self._closed:
            self.cycle()

    def _on_event(self, event: Event) -> None:
        if self._closed:
            return
        decision = self._decider.decide(event)
        if isinstance(decision, str):
            self._write_timing(decision)
            return
        self._stream[-1].decisions.append(decision)
        writer = self._writer
        if writer is not None:
            meta = entry_metadata(ivy="decisions", table=self._table)
            entry = writer.entry(f"/{self._table}/{DECISIONS}", "string", meta)
            writer.append(entry, "string", decision.to_json())

    def _write_timing(self, text: str) -> None:
        self._stream[-1].timing.append(text)
        writer = self._writer
        if writer is not None:
            meta = entry_metadata(ivy="timing", table=self._table)
            writer.append(writer.entry(f"/{self._table}/{TIMING}", "string", meta), "string", text)


class Log(_Writing, ClosedOnExit):
    """A match log, recording or replaying; made by [`record`][ivy_async.replay.record] and
    [`replay`][ivy_async.replay.replay]. The same robot code runs in both modes:

        async def robot_program(log: replay.Log) -> None:
            async with Scheduler(period=None, clock=log.clock) as sched:
                log.attach(sched)                      # every decision goes in the log
                build_bindings(sched)
                while log.cycle():                     # False once a replayed log runs out
                    arm_io.update(arm_inputs)          # what the hardware (or simulator) reads
                    log.inputs("Arm", arm_inputs)      # logged, or overwritten from the log
                    await sched.tick()
                    log.output("Arm/volts", arm.volts)
                    await log.clock.sleep_until(sched.time + 0.02)

        with replay.record("match.wpilog", clock=VirtualClock()) as log:   # on the robot
            await robot_program(log)
        with replay.replay("match.wpilog", output="replayed.wpilog") as log:  # on a laptop
            await robot_program(log)

    Closing the log (leaving the ``with`` block) flushes it; a recording is complete on disk
    only then (a log cut short is replayed only to its last whole cycle, and only when asked).
    """

    def __init__(
        self,
        mode: Literal["record", "replay"],
        *,
        path: Path,
        writer: Writer | None,
        inner: Clock,
        data: LogData | None = None,
    ) -> None:
        self.mode = mode
        """``"record"`` or ``"replay"``."""
        self.path = path
        """The log file: the one written (recording) or read (replaying)."""
        self.output_path = writer.path if writer is not None and mode == "replay" else None
        """Replaying: where the replayed outputs and decisions are written (None: nowhere)."""
        self._writer = writer
        self._inner = inner
        self._data = data
        self._cycles: list[Cycle] = data.cycles if data is not None else []
        self._table = REAL if mode == "record" else REPLAY
        self._clock = LogClock(self)
        self._cycle = -1
        self._next = 0
        self._in_cycle = False
        self._closed = False
        self._done = False  # replaying: the last cycle is over (see wait_exhausted)
        self._ticks_cycle = False  # a periodic scheduler begins the cycles (attach)
        self._exhausted: anyio.Event | None = None
        # What this log's program did, cycle by cycle (for compare): the first entry is
        # cycle 0's, opened now so that what comes before the first cycle() belongs to it.
        self._stream: list[Cycle] = [Cycle(time=math.nan)]
        # Inputs: the keys logged in this cycle, and those of the last cycle that wrote them.
        self._keys_now: dict[str, None] = {}
        self._keys_before: tuple[str, ...] = ()
        self._writes = InputsWriter(writer) if writer is not None else None
        self._reads = InputsReader(data, path) if data is not None else None
        self._outputs: dict[str, tuple[int, str, Any]] = {}
        self._metadata: dict[str, str] = {}
        self._decider = DecisionRecorder()
        self._progress: Callable[[int], None] | None = None  # told each replayed cycle (CLI)
        if writer is not None:
            writer.append(writer.entry(VERSION, "string"), "string", __version__)

    # -- the mode ----------------------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        """True when recording (on the robot), False when replaying."""
        return self.mode == "record"

    @property
    def clock(self) -> LogClock:
        """The clock to give the scheduler (``Scheduler(clock=log.clock)``)."""
        return self._clock

    @property
    def cycle_index(self) -> int:
        """The current cycle's number (from 0; -1 before the first `cycle`)."""
        return self._cycle

    @property
    def cycles(self) -> int:
        """Recording: cycles begun so far. Replaying: cycles the log holds."""
        return self._cycle + 1 if self.recording else len(self._cycles)

    @property
    def time(self) -> float:
        """The current cycle's time (the clock's `now()`)."""
        return self._clock.now()

    @property
    def exhausted(self) -> bool:
        """Replaying: every recorded cycle has been begun and the next `cycle` returns False."""
        return not self.recording and self._next >= len(self._cycles)

    @property
    def truncated(self) -> bool:
        """Replaying: the log was cut short (see [`replay`][ivy_async.replay.replay]'s
        ``partial``)."""
        return self._data is not None and self._data.truncated

    @property
    def recorded_metadata(self) -> dict[str, str]:
        """Replaying: the metadata the recording wrote (``git_sha``, ``event``...)."""
        return dict(self._data.metadata) if self._data is not None else dict(self._metadata)

    @property
    def closed(self) -> bool:
        """True once the log is closed (its file flushed and complete)."""
        return self._closed

    def _time_before_first_cycle(self) -> float:
        if self.recording:
            return _micros(self._inner.now()) / 1e6
        return self._cycles[0].time if self._cycles else 0.0

    # -- cycles --------------------------------------------------------------------------------

    def cycle(self) -> bool:
        """Begin the next cycle; call it at the top of every loop iteration, before reading
        inputs.

        Recording: stamps the cycle's time from the clock and returns True. Replaying: loads the
        next recorded cycle (its time and its inputs) and returns True, or False once the log is
        exhausted (what happens after that, the scheduler's shutdown, still belongs to the last
        cycle).
        """
        if self._closed:
            raise IvyError(f"Log.cycle: the log {str(self.path)!r} is closed")
        self._end_cycle()
        if self.recording:
            now = _micros(self._inner.now())
            self._begin(now / 1e6, now)
            return True
        index = self._next
        if index >= len(self._cycles):
            self._in_cycle = False
            self._set_exhausted()
            return False
        self._next = index + 1
        cycle = self._cycles[index]
        assert self._reads is not None
        self._reads.load(cycle)
        self._begin(cycle.time, _micros(cycle.time))
        if self._progress is not None:
            self._progress(index + 1)
        return True

    def _begin(self, time: float, us: int) -> None:
        self._cycle += 1
        self._in_cycle = True
        self._clock.time = time
        if self._writer is not None:
            self._writer.begin_cycle(us)
        if self._cycle == 0:
            self._stream[0].time = time
        else:
            self._stream.append(Cycle(time=time))

    def _end_cycle(self) -> None:
        """Write the set of inputs keys this cycle logged, if it differs from the last one."""
        if not self._in_cycle:
            return
        keys = tuple(self._keys_now)
        self._keys_now = {}
        if keys != self._keys_before:
            self._keys_before = keys
            writer = self._writer
            if writer is not None:
                writer.append(writer.entry(INPUT_KEYS, "string[]"), "string[]", list(keys))

    def report_progress(self, fn: Callable[[int], None] | None) -> None:
        """Replaying: call ``fn(cycles_begun)`` after each cycle begins (a progress bar;
        ``python -m ivy_async.replay`` draws one on long logs); None stops it."""
        self._progress = fn

    async def wait_exhausted(self) -> None:
        """Replaying: return once the last recorded cycle is over.

        For a periodic scheduler that begins the cycles itself
        (``attach(sched, cycle_each_tick=True)``): its loop stops ticking after the last cycle's
        tick, and this returns then; leave the ``async with`` block.
        """
        if self.recording:
            raise IvyError("Log.wait_exhausted: a recording is never exhausted; only a replay is")
        if self._done:
            return
        if self._exhausted is None:
            self._exhausted = anyio.Event()
        await self._exhausted.wait()

    def _set_exhausted(self) -> None:
        self._done = True
        if self._exhausted is not None:
            self._exhausted.set()

    # -- inputs --------------------------------------------------------------------------------

    def inputs(self, key: str, obj: T) -> T:
        """Log ``obj``'s fields under ``key`` (recording), or overwrite them with the values
        recorded for ``key`` in this cycle (replaying); returns ``obj``.

        ``obj`` is an object of an [`inputs`][ivy_async.replay.inputs] class. Call it once per
        key per cycle, after `cycle`:

            arm_io.update(arm_inputs)
            log.inputs("Arm", arm_inputs)
        """
        where = f"Log.inputs({key!r})"
        if not isinstance(key, str) or not key or key.startswith("/"):
            raise IvyValueError(
                f"Log.inputs: the key must be a non-empty string not starting with '/', got {key!r}"
            )
        schema = schema_of(obj, where)
        if not self._in_cycle:
            state = "the log is closed" if self._closed else "no cycle has begun"
            if not self.recording and self.exhausted and self._cycle >= 0:
                state = "the replayed log is exhausted"
            raise IvyError(
                f"{where} outside a cycle ({state}): call log.cycle() at the top of the loop, "
                "then read the inputs"
            )
        if key in self._keys_now:
            raise IvyValueError(
                f"{where}: logged twice in cycle {self._cycle}; log each key once per cycle"
            )
        self._keys_now[key] = None
        if self._reads is not None:
            self._reads.apply(key, obj, schema, self._cycle, self.time)
        if self._writes is not None:
            self._writes.write(key, obj, schema)
        return obj

    # -- closing ----------------------------------------------------------------------------------

    def close(self) -> None:
        """Flush and close the file(s); a recording is complete on disk from here on."""
        if self._closed:
            return
        try:
            self._end_cycle()
        finally:
            self._closed = True
            self._in_cycle = False
            if self._writer is not None:
                self._writer.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"cycle {self._cycle}"
        return f"<Log {self.mode} {str(self.path)!r} {state}>"


def _first_in_every_tick(sched: Scheduler, fn: Callable[[], None]) -> Callable[[], None]:
    """Call ``fn()`` at the start of every tick of ``sched``, before anything else in it.

    Through the kernel's door (the pre-tick hook the NetworkTables mirror and the bindings
    use), first in line, so that a cycle begins before subsystems' ``periodic()`` read their
    inputs.
    """
    return kernel_of(sched).add_pre_tick(fn, first=True)


# -- making logs -------------------------------------------------------------------------------


def _check_path(path: object, where: str) -> Path:
    if not isinstance(path, (str, os.PathLike)):
        raise IvyTypeError(f"{where}: path must be a file name, got {path!r}")
    file = Path(path)
    if not file.parent.is_dir():
        raise IvyValueError(f"{where}: the directory of {str(file)!r} does not exist")
    return file


def record(path: str | os.PathLike[str], *, clock: Clock | None = None) -> Log:
    """Record a match to the WPILOG file ``path``: a [`Log`][ivy_async.replay.Log] in record mode.

    ``clock`` is the clock the robot runs on (a `MonotonicClock` when None; an FPGA clock on a
    robot, a `VirtualClock` in a simulation); ``log.clock`` wraps it for the scheduler:

        with replay.record("logs/match-12.wpilog") as log:
            log.metadata("event", "2026 Silicon Valley Regional")
            await robot_program(log)
    """
    file = _check_path(path, "replay.record")
    if clock is None:
        clock = MonotonicClock()
    elif not (
        callable(getattr(clock, "now", None)) and callable(getattr(clock, "sleep_until", None))
    ):
        raise IvyTypeError(
            f"replay.record: clock must have now() and async sleep_until(), got {clock!r}"
        )
    if isinstance(clock, LogClock):
        raise IvyValueError("replay.record: clock is another log's clock; give the robot's clock")
    return Log("record", path=file, writer=Writer(file), inner=clock)


def replay(
    path: str | os.PathLike[str],
    *,
    output: str | os.PathLike[str] | None = None,
    partial: bool = False,
) -> Log:
    """Replay the log ``path``: a [`Log`][ivy_async.replay.Log] in replay mode.

    ``output``: a WPILOG file to write the replayed inputs, outputs and decisions to (under
    ``ReplayOutputs/``, for AdvantageScope and [`compare`][ivy_async.replay.compare]); None
    writes no file (the log still keeps them for ``compare(path, log)``).

    A log cut short (the robot lost power before it was closed) raises
    [`ReplayError`][ivy_async.replay.ReplayError]; with ``partial=True`` it is replayed up to
    its last whole cycle, with a warning, and ``log.truncated`` is True.

        with replay.replay("logs/match-12.wpilog", output="logs/match-12-replay.wpilog") as log:
            await robot_program(log)
    """
    file = Path(os.fspath(path)) if isinstance(path, (str, os.PathLike)) else None
    if file is None:
        raise IvyTypeError(f"replay.replay: path must be a file name, got {path!r}")
    data = read_log(file)
    if data.truncated:
        whole = len(data.cycles)
        last = f"cycle {whole - 1} at {data.cycles[-1].time:.3f} s" if whole else "none"
        if not whole:
            raise ReplayError(
                f"{str(file)!r} is truncated before its first whole cycle: nothing to replay"
            )
        if not partial:
            raise ReplayError(
                f"{str(file)!r} is truncated: it ends without the record a closed log ends with "
                f"(the robot lost power, or the program died); its last whole cycle is {last}. "
                "Replay it up to there with replay.replay(..., partial=True) (CLI: --partial)"
            )
        import logging

        logging.getLogger("ivy_async").warning(
            "%s is truncated: replaying its %d whole cycles (the last: %s); %d cycle(s) after "
            "that were not whole on disk",
            file,
            whole,
            last,
            data.dropped,
        )
    writer = None
    if output is not None:
        out = _check_path(output, "replay.replay")
        if out.resolve() == file.resolve():
            raise IvyValueError("replay.replay: output must be another file than the log")
        writer = Writer(out)
    return Log("replay", path=file, writer=writer, inner=MonotonicClock(), data=data)
