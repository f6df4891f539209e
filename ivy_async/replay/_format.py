"""The log on disk: WPILOG (robotpy-wpiutil), laid out the way AdvantageKit lays out its logs.

Layout
------
- The file's extra header is ``ivy_async.replay/<format>``: a WPILOG without it was not written
  by ``ivy_async.replay`` (and is refused).
- ``/Timestamp`` (int64, microseconds): one record per cycle, the cycle's time. It opens the
  cycle: every record after it in the file, up to the next one, belongs to that cycle (records
  before the first belong to cycle 0). Record timestamps are the cycle's microseconds too, so
  AdvantageScope shows match time.
- Inputs under their key: ``/Arm/angle``; each entry's metadata names its key and field.
- ``/RealOutputs/...`` in a recording, ``/ReplayOutputs/...`` in a replay's output: the user's
  outputs under their key, the scheduler's decisions under ``ivy_async/Decisions`` (one JSON
  string per decision) and the reports whose content depends on timing (tick overruns, stalls,
  clock steps, hook timeouts) apart, under ``ivy_async/Timing``: never compared.
- ``/RealMetadata/<key>`` (``/ReplayMetadata/...``) strings; ``/ivy_async/Version``; the schema of
  each inputs key (``/ivy_async/Schema/<key>``, JSON); ``/ivy_async/InputKeys``: the keys the
  code logged in a cycle, written when that set changes.
- ``/ivy_async/Flushed`` (int): written just before each flush, the number of whole cycles on
  disk; ``/ivy_async/End`` (int: the cycle count) when the log was closed. A file without
  ``End`` was cut short (power lost, a crash): what follows its last ``Flushed`` is incomplete.

Only changed values are written (AdvantageKit does the same): a replay carries each value
forward from the cycle that last wrote it.

Flushing
--------
robotpy-wpiutil's ``DataLogWriter`` keeps what it was given in memory until ``flush()``, and
once those buffers fill (a megabyte or two) the next append blocks forever. So the writer here
flushes by size as well as by time: at a cycle boundary once 64 kB are pending or half a second
has passed, and in the middle of a cycle whenever ivy_async's one ``.wpilog`` file
(`ivy_async._datalog.DataLogFile`) must, before the writer's buffers could fill.
"""

from __future__ import annotations

import json
import math
import os
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ivy_async._datalog import DataLogFile, record_size
from ivy_async._errors import IvyError

try:
    from wpiutil import log as wpilog
except ImportError as exc:  # pragma: no cover - the nt extra is installed wherever tests run
    raise ImportError(
        "ivy_async.replay needs robotpy-wpiutil (the 'replay' extra): "
        "pip install 'ivy-async[replay]'"
    ) from exc

__all__ = [
    "FORMAT",
    "HEADER_PREFIX",
    "Decision",
    "LogData",
    "ReplayError",
    "Writer",
    "read_log",
]

FORMAT = 1
HEADER_PREFIX = "ivy_async.replay/"

TIMESTAMP = "/Timestamp"
VERSION = "/ivy_async/Version"
SCHEMA = "/ivy_async/Schema/"
INPUT_KEYS = "/ivy_async/InputKeys"
FLUSHED = "/ivy_async/Flushed"
END = "/ivy_async/End"
DECISIONS = "ivy_async/Decisions"
TIMING = "ivy_async/Timing"
REAL, REPLAY = "RealOutputs", "ReplayOutputs"
METADATA = {REAL: "RealMetadata", REPLAY: "ReplayMetadata"}

_FLUSH_BYTES = 64 * 1024
_FLUSH_SECONDS = 0.5


class ReplayError(IvyError):
    """A log that cannot be replayed as asked: a key or field it lacks, a type or schema that
    differs from the code's, a file that is not an ``ivy_async.replay`` WPILOG, a truncated log.

    The message names the file, the cycle and the key, and says what the log holds instead.
    """


@dataclass(frozen=True, slots=True)
class Decision:
    """One decision of a scheduler, as a log holds it.

    ``kind`` is ``scheduled``, ``started``, ``suspended``, ``resumed``, ``queued``,
    ``rejected``, ``ended``, ``failed`` or ``hook failed``; ``run`` is the run's id (stable from
    one run of the program to the next: runs are numbered in the order the log first sees
    them), ``name`` its command's; ``cause``/``cause_name`` the run that caused it (the holder
    it queued behind, the run that suspended or interrupted it), ``requirements`` the
    requirements involved (sorted labels); ``detail`` the terminal state of an end, the error of
    a failure.
    """

    kind: str
    run: int
    name: str
    cause: int | None = None
    cause_name: str = ""
    requirements: str = ""
    detail: str = ""

    def to_json(self) -> str:
        return json.dumps(
            [
                self.kind,
                self.run,
                self.name,
                self.cause,
                self.cause_name,
                self.requirements,
                self.detail,
            ]
        )

    @classmethod
    def from_json(cls, text: str) -> Decision:
        kind, run, name, cause, cause_name, requirements, detail = json.loads(text)
        return cls(kind, run, name, cause, cause_name, requirements, detail)

    def __str__(self) -> str:
        who = f"#{self.run} {self.name!r}"
        cause = f"#{self.cause} {self.cause_name!r}" if self.cause is not None else ""
        over = f" over {self.requirements}" if self.requirements else ""
        kind = self.kind
        if kind == "queued":
            text = f"{who} queued behind {cause or '?'}{over}"
        elif kind == "suspended":
            text = f"{who} suspended by {cause or '?'}{over}"
        elif kind == "rejected":
            text = f"{who} rejected: {cause or 'the scheduler is shutting down'}{over}"
        elif kind == "ended":
            by = f" by {cause}" if cause else ""
            text = f"{who} ended {self.detail}{by}{over}"
        elif kind == "started":
            text = f"{who} started{' holding ' + self.requirements if self.requirements else ''}"
        elif self.detail:
            text = f"{who} {kind}: {self.detail}"
        else:
            text = f"{who} {kind}"
        return text


# -- writing ------------------------------------------------------------------------------------

_APPEND = {
    "boolean": "appendBoolean",
    "int64": "appendInteger",
    "double": "appendDouble",
    "string": "appendString",
    "boolean[]": "appendBooleanArray",
    "int64[]": "appendIntegerArray",
    "double[]": "appendDoubleArray",
    "string[]": "appendStringArray",
}


class Writer:
    """Appends records to one WPILOG file, flushing by size and by time (module docstring)."""

    __slots__ = ("_entries", "_file", "_last_flush", "_log", "cycles", "path", "ts")

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._file = DataLogFile(path, f"{HEADER_PREFIX}{FORMAT}")
        except Exception as exc:
            raise ReplayError(f"cannot write the log {str(path)!r}: {exc}") from exc
        self._log = self._file.writer
        self._entries: dict[str, int] = {}
        self._last_flush = _time.monotonic()
        self.ts = 1
        """The timestamp of the records written now (the cycle's microseconds, at least 1)."""
        self.cycles = 0
        """Cycles begun so far."""

    def entry(self, name: str, type_: str, metadata: str = "") -> int:
        found = self._entries.get(name)
        if found is None:
            found = self._entries[name] = self._log.start(name, type_, metadata, self.ts)
        return found

    def appender(self, type_: str) -> Callable[[int, Any, int], None]:
        """The bound append method for ``type_`` (call it as ``fn(entry, value, ts)``)."""
        fn: Callable[[int, Any, int], None] = getattr(self._log, _APPEND[type_])
        return fn

    def append(self, entry: int, type_: str, value: Any) -> None:
        self.appender(type_)(entry, value, self.ts)
        self._file.wrote(record_size(value))

    def count(self, size: int) -> None:
        """Note ``size`` bytes appended some other way (the file flushes when it must)."""
        self._file.wrote(size)

    def begin_cycle(self, us: int) -> None:
        """Start the next cycle at ``us`` microseconds (flushing the whole cycles before it)."""
        file = self._file
        if file.pending > _FLUSH_BYTES or _time.monotonic() - self._last_flush > _FLUSH_SECONDS:
            self._log.appendInteger(self.entry(FLUSHED, "int64"), self.cycles, self.ts)
            self._flush()
        self.ts = max(1, us)
        self._log.appendInteger(self.entry(TIMESTAMP, "int64"), us, self.ts)
        file.wrote(record_size(us))
        self.cycles += 1

    def _flush(self) -> None:
        self._file.flush()
        self._last_flush = _time.monotonic()

    def close(self) -> None:
        self._log.appendInteger(self.entry(END, "int64"), self.cycles, self.ts)
        self._file.close()


# -- reading ------------------------------------------------------------------------------------


@dataclass(slots=True)
class Cycle:
    """What one cycle of a log holds."""

    time: float
    inputs: list[tuple[str, str, Any]] = field(default_factory=list)
    """The input fields written in this cycle: (key, field, value)."""
    input_keys: tuple[str, ...] | None = None
    """The inputs keys logged in this cycle, when that set changed (else None: as before)."""
    decisions: list[Decision] = field(default_factory=list)
    outputs: list[tuple[str, Any]] = field(default_factory=list)
    """The outputs written in this cycle: (key, value)."""
    timing: list[str] = field(default_factory=list)


@dataclass(slots=True)
class LogData:
    """A whole log, read into memory and split into cycles."""

    path: str
    version: str = ""
    table: str = ""
    """``RealOutputs`` or ``ReplayOutputs``: where its outputs and decisions are."""
    cycles: list[Cycle] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    schemas: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Inputs key -> ``{"class": name, "fields": {field: WPILOG type}}``."""
    input_types: dict[tuple[str, str], str] = field(default_factory=dict)
    """(key, field) -> the WPILOG type its entry has."""
    truncated: bool = False
    """The file ends without the record a closed log ends with."""
    dropped: int = 0
    """Cycles of a truncated log left out because they were not whole on disk."""


_GET: dict[str, Callable[[Any], Any]] = {
    "boolean": lambda r: r.getBoolean(),
    "int64": lambda r: r.getInteger(),
    "double": lambda r: r.getDouble(),
    "string": lambda r: r.getString(),
    "boolean[]": lambda r: tuple(r.getBooleanArray()),
    "int64[]": lambda r: tuple(r.getIntegerArray()),
    "double[]": lambda r: tuple(r.getDoubleArray()),
    "string[]": lambda r: tuple(r.getStringArray()),
}

# What an entry is, by its name or its metadata (see _classify).
_TS, _INPUT, _OUT, _DEC, _TIM, _META, _SCHEMA, _KEYS, _FLUSH, _END, _VERSION, _SKIP = range(12)


def read_log(path: str | os.PathLike[str]) -> LogData:
    """Read and split a log; a `ReplayError` for a file that is not one of ours."""
    name = os.fspath(path)
    if not os.path.isfile(name):
        raise ReplayError(f"{name!r}: no such log file")
    try:
        reader = wpilog.DataLogReader(name)
    except Exception as exc:
        raise ReplayError(f"{name!r}: cannot read it as a WPILOG: {exc}") from exc
    if not reader.isValid():
        raise ReplayError(f"{name!r} is not a WPILOG file (no WPILOG header)")
    header = reader.getExtraHeader()
    if not header.startswith(HEADER_PREFIX):
        raise ReplayError(
            f"{name!r} is a WPILOG, but was not written by ivy_async.replay (its header says "
            f"{header!r}); replay needs a log recorded with ivy_async.replay.record()"
        )
    if header != f"{HEADER_PREFIX}{FORMAT}":
        raise ReplayError(
            f"{name!r} was written in log format {header[len(HEADER_PREFIX) :]!r}; this "
            f"ivy_async reads format {FORMAT}"
        )
    data = LogData(path=name)
    kinds: dict[int, tuple[int, Any, Any, Callable[[Any], Any]]] = {}
    pending = Cycle(time=math.nan)  # records before the first /Timestamp: cycle 0's
    cycles = data.cycles
    current = pending
    whole = 0
    ended = False
    try:
        for record in reader:
            if record.isControl():
                if record.isStart():
                    start = record.getStartData()
                    kinds[start.entry] = _classify(start.name, start.type, start.metadata, data)
                continue
            found = kinds.get(record.getEntry())
            if found is None:
                continue
            kind, a, b, get = found
            if kind == _INPUT:
                current.inputs.append((a, b, get(record)))
            elif kind == _TS:
                us = record.getInteger()
                if cycles or current is not pending:
                    current = Cycle(time=us / 1e6)
                else:
                    current = pending
                    current.time = us / 1e6
                cycles.append(current)
            elif kind == _DEC:
                current.decisions.append(Decision.from_json(record.getString()))
            elif kind == _OUT:
                current.outputs.append((a, get(record)))
            elif kind == _KEYS:
                current.input_keys = tuple(record.getStringArray())
            elif kind == _TIM:
                current.timing.append(record.getString())
            elif kind == _FLUSH:
                whole = record.getInteger()
            elif kind == _END:
                ended = True
            elif kind == _META:
                data.metadata[a] = record.getString()
            elif kind == _SCHEMA:
                data.schemas[a] = json.loads(record.getString())
            elif kind == _VERSION:
                data.version = record.getString()
    except ReplayError:
        raise
    except Exception as exc:  # a record the reader cannot decode: the file is damaged
        raise ReplayError(f"{name!r}: a damaged record: {exc}") from exc
    if not ended:
        data.truncated = True
        data.dropped = len(cycles) - whole
        del cycles[whole:]
    return data


def _classify(
    name: str, type_: str, metadata: str, data: LogData
) -> tuple[int, Any, Any, Callable[[Any], Any]]:
    get = _GET.get(type_, _GET["string"])
    if name == TIMESTAMP:
        return (_TS, None, None, get)
    meta: dict[str, Any] = {}
    if metadata.startswith("{"):
        try:
            meta = json.loads(metadata)
        except ValueError:
            meta = {}
    what = meta.get("ivy")
    if what == "input":
        key, field_ = meta["key"], meta["field"]
        data.input_types[(key, field_)] = type_
        return (_INPUT, key, field_, get)
    if what in ("output", "decisions", "timing"):
        table = meta.get("table", "")
        if data.table and table != data.table:
            raise ReplayError(
                f"{data.path!r} holds both {data.table} and {table}: not a log written by "
                "ivy_async.replay"
            )
        data.table = table
        if what == "decisions":
            return (_DEC, None, None, get)
        if what == "timing":
            return (_TIM, None, None, get)
        return (_OUT, meta["key"], None, get)
    if what == "metadata":
        return (_META, meta["key"], None, get)
    if name.startswith(SCHEMA):
        return (_SCHEMA, name[len(SCHEMA) :], None, get)
    special = {INPUT_KEYS: _KEYS, FLUSHED: _FLUSH, END: _END, VERSION: _VERSION}
    return (special.get(name, _SKIP), None, None, get)


def entry_metadata(**fields: Any) -> str:
    """The metadata string of an entry (JSON, so the reader can tell what it is)."""
    return json.dumps(fields, separators=(",", ":"))
