"""A WPILib data log (``.wpilog``) file that never blocks its writer: flushed by size as well.

robotpy-wpiutil's ``DataLogWriter`` keeps what is appended in a pool of 16 KiB buffers that only
``flush()`` hands to the file. Once about 1 MiB is waiting, the next ``append`` waits for a free
buffer, and nothing but a flush from the same thread would free one: a burst of records between
two flushes (20,000 schedules with no tick between) froze the robot loop forever and left a
0-byte file. `DataLogFile` counts what it was given since the last flush and flushes once that
passes `FLUSH_BYTES`, a quarter of the pool, whatever else decides when to flush (a rate, the end
of a cycle). The count is an overestimate of the record sizes (a record's header is at most 17
bytes; a string counts one byte per UTF-8 byte at most four per character), so the pool is never
near full.

Every writer of ``.wpilog`` files in ivy_async goes through it (`ivy_async.nt.log_to_wpilog`;
a recorder of its own needs only robotpy-wpiutil, not ntcore):

    log = DataLogFile(path, "ivy_async")
    speed = wpilog.DoubleLogEntry(log.writer, "/ivy/speed", 1)
    log.wrote(DataLogFile.START)            # an entry's start record
    log.append(speed, 0.5, timestamp_us)
    log.close()
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

__all__ = ["DataLogFile", "record_size"]

_HEADER = 17  # a record's header at its largest: 1 length-bits byte, 4 id, 4 size, 8 timestamp


def record_size(value: object) -> int:
    """An upper bound of the bytes a record of ``value`` takes in the log."""
    if isinstance(value, str):
        return _HEADER + 4 * len(value)
    if isinstance(value, (bytes, bytearray)):
        return _HEADER + len(value)
    if isinstance(value, Sequence):
        return _HEADER + sum(record_size(v) - _HEADER + 4 for v in value)
    return _HEADER + 8  # a number or a boolean


class DataLogFile:
    """A ``.wpilog`` file written through ``wpiutil.DataLogWriter``, flushed by size as well.

    Make the log's entries on `writer`; append through `append` (or tell `wrote` the size of a
    record written some other way), and the file is flushed whenever `FLUSH_BYTES` have been
    given since the last flush. `flush` and `close` are as the writer's.

    >>> log = DataLogFile("match.wpilog", "ivy_async")                  # doctest: +SKIP
    >>> events = wpilog.StringLogEntry(log.writer, "/ivy/events", 1)    # doctest: +SKIP
    >>> log.append(events, "intake started", 20_000)                    # doctest: +SKIP
    """

    FLUSH_BYTES = 256 * 1024
    """Flush once this much was given since the last flush (the writer blocks near 1 MiB)."""

    START = 128
    """What to count (`wrote`) for an entry's start or finish record: its name and type are
    short."""

    __slots__ = ("_pending", "writer")

    def __init__(self, path: str | os.PathLike[str], extra_header: str = "") -> None:
        import wpiutil

        self.writer: Any = wpiutil.DataLogWriter(os.fspath(path), extra_header)
        """The ``wpiutil.DataLogWriter``: make the entries on it."""
        self._pending = 0

    def append(self, entry: Any, value: Any, timestamp: int) -> None:
        """``entry.append(value, timestamp)``, flushing first if the pool would fill up."""
        entry.append(value, timestamp)
        self.wrote(record_size(value))

    def wrote(self, size: int) -> None:
        """Count ``size`` bytes written to the log some other way; flush if it is time."""
        self._pending += size
        if self._pending >= self.FLUSH_BYTES:
            self.flush()

    @property
    def pending(self) -> int:
        """Bytes given (at most) since the last flush."""
        return self._pending

    def flush(self) -> None:
        """Hand everything appended so far to the file."""
        self._pending = 0
        self.writer.flush()

    def close(self) -> None:
        """Flush and close the file (the log's entries must be dropped before)."""
        self.flush()
        self.writer.stop()
