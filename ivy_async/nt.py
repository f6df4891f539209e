"""The scheduler on the dashboards and in the logs FRC teams already use: NetworkTables and WPILOG.

>>> from ivy_async import nt
>>> dashboard = nt.publish(sched)                          # doctest: +SKIP
>>> recorder = nt.log_to_wpilog(sched, "match.wpilog")     # doctest: +SKIP

Both need the ``nt`` extra (``pip install 'ivy-async[nt]'``: pyntcore and robotpy-wpiutil).
``docs/dashboards.md`` says which dashboard widget shows what.

What is published
-----------------
The same keys, under a table (``/ivy`` unless told otherwise), go to NetworkTables 4
([`publish`][ivy_async.nt.publish]) and to a WPILib data log
([`log_to_wpilog`][ivy_async.nt.log_to_wpilog]):

- ``Scheduler/Names`` (string[]) and ``Scheduler/Ids`` (int[]): every live run (running, then
  suspended, then queued) and its id, in the same order.
- ``requirements/<requirement>/holder`` (string, "" when free) and ``.../waiting`` (string[]:
  the suspended and queued runs that want it, in the order they would be served).
- ``runs/<command>/state`` (string: ``RUNNING``, ``SUSPENDED``, ``QUEUED``), ``.../priority``
  (int), ``.../time_in_state`` (double, seconds), ``.../requires`` (string[]), ``.../id`` (int).
- ``events`` (string): one entry per scheduler event, ``str(event)`` (ticks left out).
- ``time`` (double: scheduler time of the update), ``ticks/count`` and ``ticks/overruns`` (int),
  ``ticks/last_ms`` and ``ticks/max_ms`` (double).

On NetworkTables, ``Scheduler`` is also a table in the layout of WPILib's own command scheduler
(``.type`` = ``"Scheduler"``, ``.name``, and the integer array ``Cancel``), so the stock
scheduler widget of Shuffleboard and Elastic lists the live runs, and an id the dashboard writes
into ``Cancel`` cancels that run. A requirement stays listed once it has been seen; a run's keys
go away when it ends. Requirements are labelled as in the event stream (a subsystem's ``name``);
a ``/`` in a label becomes ``_`` (it would nest tables), and a second live run or requirement
with the same label gets `` (2)``.

Updates happen at the start of a tick, ``rate`` times per second of scheduler time (10 by
default); events are written as they happen. A handle stops with the scheduler or at
`close`: its topics are unpublished, the NetworkTables instance it created
(if it did) is destroyed with its threads, and the data log is flushed and closed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

try:
    import ntcore
    from wpiutil import log as wpilog
except ImportError as exc:  # pragma: no cover - the nt extra is installed wherever tests run
    raise ImportError(
        "ivy_async.nt needs the 'nt' extra (pyntcore and robotpy-wpiutil): "
        "pip install 'ivy-async[nt]'"
    ) from exc

from ._datalog import DataLogFile
from ._errors import IvyTypeError, IvyValueError
from ._mirror import Kind, Mirror, Sink, Value, check_rate, check_table, scheduler_of
from ._scheduler import Scheduler
from .sync import SyncScheduler

__all__ = ("NTPublisher", "WpilogWriter", "log_to_wpilog", "publish")


# -- NetworkTables -------------------------------------------------------------------------------


# The topic of each kind of value (an instance's getStringTopic, getIntegerTopic...).
_TOPIC_OF: dict[Kind, Callable[[ntcore.NetworkTableInstance, str], Any]] = {
    "string": ntcore.NetworkTableInstance.getStringTopic,
    "string[]": ntcore.NetworkTableInstance.getStringArrayTopic,
    "int": ntcore.NetworkTableInstance.getIntegerTopic,
    "int[]": ntcore.NetworkTableInstance.getIntegerArrayTopic,
    "double": ntcore.NetworkTableInstance.getDoubleTopic,
}


class _NTSink(Sink):
    def __init__(
        self, instance: ntcore.NetworkTableInstance, table: str, owned: Path | None
    ) -> None:
        self._inst = instance
        self._table = table
        self._owned = owned  # the temporary directory of an instance this handle created
        self._pubs: dict[str, tuple[Callable[[Any], None], Callable[[], None]]] = {}
        scheduler = f"{table}/Scheduler"
        self._type = instance.getStringTopic(f"{scheduler}/.type").publishEx(
            "string", {"SmartDashboard": "Scheduler"}
        )
        self._type.set("Scheduler")
        self._name = instance.getStringTopic(f"{scheduler}/.name").publish()
        self._name.set("Scheduler")
        cancel = instance.getIntegerArrayTopic(f"{scheduler}/Cancel")
        # Reset to [] after each request even if [] was the last value this side wrote.
        self._cancel_pub = cancel.publish(ntcore.PubSubOptions(keepDuplicates=True))
        self._cancel_pub.set([])
        self._cancel_sub = cancel.subscribe(
            [], ntcore.PubSubOptions(excludePublisher=self._cancel_pub, pollStorage=16)
        )
        self._events = instance.getStringTopic(f"{table}/events").publish(
            ntcore.PubSubOptions(sendAll=True, keepDuplicates=True)
        )

    def write(self, key: str, kind: Kind, value: Value, time: float) -> None:
        found = self._pubs.get(key)
        if found is None:
            found = self._pubs[key] = self._publisher(f"{self._table}/{key}", kind)
        found[0](value)

    def _publisher(self, name: str, kind: Kind) -> tuple[Callable[[Any], None], Callable[[], None]]:
        publisher = _TOPIC_OF[kind](self._inst, name).publish()
        return publisher.set, publisher.close

    def drop(self, key: str, time: float) -> None:
        found = self._pubs.pop(key, None)
        if found is not None:
            found[1]()

    def event(self, text: str, time: float) -> None:
        self._events.set(text)

    def cancel_requests(self) -> list[int]:
        requests = self._cancel_sub.readQueue()
        if not requests:
            return []
        self._cancel_pub.set([])
        return [run_id for request in requests for run_id in request.value]

    def close(self, time: float) -> None:
        for _, close in self._pubs.values():
            close()
        self._pubs.clear()
        for handle in (self._type, self._name, self._cancel_sub, self._cancel_pub, self._events):
            handle.close()
        if self._owned is not None:
            ntcore.NetworkTableInstance.destroy(self._inst)
            shutil.rmtree(self._owned, ignore_errors=True)


class NTPublisher(Mirror):
    """The handle [`publish`][ivy_async.nt.publish] returns: keeps the scheduler's table up to date.

    Use it as a context manager, call `close`, or let the scheduler's shutdown stop it.
    """

    def __init__(
        self,
        sched: Scheduler | SyncScheduler,
        sink: _NTSink,
        rate: float,
        where: str,
    ) -> None:
        self._nt = sink
        super().__init__(sched, sink, rate, where)

    @property
    def instance(self) -> ntcore.NetworkTableInstance:
        """The NetworkTables instance it publishes to (the one passed in, or its own)."""
        return self._nt._inst

    @property
    def table(self) -> str:
        """The table everything is published under, like ``"/ivy"``."""
        return self._nt._table

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"<NTPublisher {self.table!r} {state}>"


def publish(
    sched: Scheduler | SyncScheduler,
    *,
    table: str = "/ivy",
    instance: ntcore.NetworkTableInstance | None = None,
    rate: float = 10.0,
    server: str | None = None,
    port: int = 5810,
) -> NTPublisher:
    """Publish the scheduler to NetworkTables 4 while it runs (layout in the module docstring).

    ``instance`` is the NetworkTables instance to publish to: pass the one your robot program
    already runs (RobotPy's ``ntcore.NetworkTableInstance.getDefault()``). With ``None`` the
    handle makes its own: an NT4 server listening on ``port`` (its persistent file goes to a
    temporary directory, not the current one), or, with ``server="10.12.34.2"``, a client of the
    NT4 server at that address and ``port``. Updates happen at the start of a tick, ``rate``
    times per second of scheduler time at most.

    Call it inside ``async with Scheduler() as sched:`` (or on an open ``SyncScheduler``):

        dashboard = nt.publish(sched, instance=ntcore.NetworkTableInstance.getDefault())
    """
    where = "ivy_async.nt.publish"
    table = check_table(table, where)
    rate = check_rate(rate, where)
    scheduler_of(sched, where)
    if instance is not None and not isinstance(instance, ntcore.NetworkTableInstance):
        raise IvyTypeError(
            f"{where}: instance must be an ntcore.NetworkTableInstance or None, got {instance!r}"
        )
    if server is not None and not isinstance(server, str):
        raise IvyTypeError(f"{where}: server must be a host name or address, got {server!r}")
    if isinstance(port, bool) or not isinstance(port, int) or not (0 < port < 65536):
        raise IvyValueError(f"{where}: port must be an integer in 1..65535, got {port!r}")
    owned: Path | None = None
    if instance is None:
        instance = ntcore.NetworkTableInstance.create()
        owned = Path(tempfile.mkdtemp(prefix="ivy_async-nt-"))
        if server is None:
            # NT4 only (port3=0); the persistent file in our own directory, removed at close.
            instance.startServer(str(owned / "networktables.json"), "", 0, port)
        else:
            instance.setServer(server, port)
            instance.startClient4("ivy_async")
    elif server is not None:
        raise IvyValueError(f"{where}: server={server!r} applies only with instance=None")
    sink = _NTSink(instance, table, owned)
    try:
        return NTPublisher(sched, sink, rate, where)
    except BaseException:
        sink.close(0.0)
        raise


# -- WPILib data log -----------------------------------------------------------------------------


class _LogSink(Sink):
    final_update = True

    def __init__(self, path: Path, table: str, start: float) -> None:
        # Flushed by size too: a burst between two updates would fill the writer's buffers,
        # and it then blocks for good (see _datalog).
        self._log = DataLogFile(path, "ivy_async")
        self._table = table
        self._start = start
        self._entries: dict[str, Any] = {}
        self._events = wpilog.StringLogEntry(
            self._log.writer, f"{table}/events", timestamp=self._us(start)
        )
        self._log.wrote(DataLogFile.START)

    def _us(self, time: float) -> int:
        # Microseconds of scheduler time since the log began; 0 would mean "now" to DataLog.
        return max(1, round((time - self._start) * 1e6))

    def write(self, key: str, kind: Kind, value: Value, time: float) -> None:
        ts = self._us(time)
        entry = self._entries.get(key)
        if entry is None:
            entry = self._entries[key] = _LOG_ENTRIES[kind](
                self._log.writer, f"{self._table}/{key}", timestamp=ts
            )
            self._log.wrote(DataLogFile.START + 4 * len(key))
        self._log.append(entry, value, ts)

    def drop(self, key: str, time: float) -> None:
        entry = self._entries.pop(key, None)
        if entry is not None:
            entry.finish(self._us(time))
            self._log.wrote(DataLogFile.START)

    def event(self, text: str, time: float) -> None:
        self._log.append(self._events, text, self._us(time))

    def flush(self) -> None:
        self._log.flush()

    def close(self, time: float) -> None:
        self._entries.clear()
        del self._events
        self._log.close()


_LOG_ENTRIES: dict[Kind, Callable[..., Any]] = {
    "string": wpilog.StringLogEntry,
    "string[]": wpilog.StringArrayLogEntry,
    "int": wpilog.IntegerLogEntry,
    "int[]": wpilog.IntegerArrayLogEntry,
    "double": wpilog.DoubleLogEntry,
}


class WpilogWriter(Mirror):
    """The handle [`log_to_wpilog`][ivy_async.nt.log_to_wpilog] returns: keeps writing the scheduler
    to the file."""

    def __init__(
        self, sched: Scheduler | SyncScheduler, sink: _LogSink, rate: float, where: str, path: Path
    ) -> None:
        self._path = path
        super().__init__(sched, sink, rate, where)

    @property
    def path(self) -> Path:
        """The ``.wpilog`` file."""
        return self._path

    def __repr__(self) -> str:
        state = "closed" if self.closed else "open"
        return f"<WpilogWriter {str(self._path)!r} {state}>"


def log_to_wpilog(
    sched: Scheduler | SyncScheduler,
    path: str | os.PathLike[str],
    *,
    table: str = "/ivy",
    rate: float = 10.0,
) -> WpilogWriter:
    """Write what [`publish`][ivy_async.nt.publish] shows to a WPILib data log (``.wpilog``)
    AdvantageScope opens.

    Entries are named like the NetworkTables topics (``/ivy/requirements/arm/holder``...), minus
    the dashboard plumbing (``.type``, ``Cancel``). Timestamps are scheduler time since the log
    began, so a match replayed on a virtual clock shows match time. The file is flushed at every
    update, and whenever 256 KiB have been written since the last flush (so a burst of events
    between two updates never blocks the loop), and closed with the scheduler (or `close`):

        recorder = nt.log_to_wpilog(sched, "logs/match-12.wpilog")
    """
    where = "ivy_async.nt.log_to_wpilog"
    table = check_table(table, where)
    rate = check_rate(rate, where)
    inner = scheduler_of(sched, where)
    if not isinstance(path, (str, os.PathLike)):
        raise IvyTypeError(f"{where}: path must be a file name, got {path!r}")
    file = Path(path)
    if not file.parent.is_dir():
        raise IvyValueError(f"{where}: the directory of {str(file)!r} does not exist")
    sink = _LogSink(file, table, inner.time)
    try:
        return WpilogWriter(sched, sink, rate, where, file)
    except BaseException:
        sink.close(inner.time)
        raise
