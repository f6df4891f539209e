"""The stall watchdog: names the code that holds the event loop, while it holds it.

What it is for
--------------
A command body that never reaches an await (a ``while True:`` with no ``await``, a
``time.sleep``, a blocking read) freezes every other command with it. The periodic loop's overrun
report only speaks once the tick is over, so it is silent about the stall that never ends, and
there is no tick to overrun with manual ticking, between ticks, or on the sync bridge. Nothing
that runs on the event loop can notice: the loop is the thing being held. So the watchdog is a
daemon thread, one per scheduler, started when the scheduler opens and stopped when it closes.

How it works
------------
The loop thread keeps a tiny record on this object of what it is executing: ``who`` (the run, a
label for run-less tick work, or None between slices), ``what`` (None for a body slice, else the
part: ``start``, ``step``, a hook's label) and ``since`` (``perf_counter`` when the loop was taken).
The driver and the tick's step loop write it inline, a few attribute stores per slice; the rarer
sites (a step program's start, hooks, bindings, predicates) go through `Watchdog.enter` and
`Watchdog.leave`, which nest: code run inside a slice (a child's end hook awaited in its
parent's body) names itself for as long as it runs and then gives the record back, keeping the
``since`` of the outermost slice, since that is when the loop was taken.

The thread wakes every quarter threshold and reads the record. When it has watched one hold
last longer than the threshold, it takes the loop thread's current frame
(``sys._current_frames()``), walks out to the innermost frame of user code, reads the record again
(unchanged, or the frame may belong to a later slice), and reports: a WARNING on the ``ivy_async``
logger at once, and a [`Stalled`][ivy_async.events.Stalled] event that the loop thread emits as soon
as it runs again (the event bus and its consumers live on the loop thread). One report per hold,
however long it lasts.

Only time the thread watched the loop thread spend in the hold counts towards the threshold. A
look that comes late, because a garbage collection held the GIL or the whole process was
descheduled, adds no more than a normal gap between looks; time the loop thread spent runnable
but waiting for a CPU (Linux keeps it per thread, in ``/proc/self/task/<id>/schedstat``) adds
nothing. So a loaded machine is not blamed on whichever slice it happened to interrupt. The
report still says how long the loop was held in all.

Failing a stall in place
------------------------
With ``stall_action="fail"`` the watchdog then raises [`StallError`][ivy_async.StallError] inside
the loop thread, in the stalled code, with CPython's ``PyThreadState_SetAsyncExc``; the code fails
the way any raising command fails, and everyone else carries on. The exception must land in user
code, never in ivy_async's own bookkeeping (a raise between two lines of the scheduler would break
its invariants), and once raised it cannot be taken back (see `Watchdog._raise`). So the
watchdog first takes the GIL afresh, which leaves the loop thread unable to run for a switch
interval (5 ms); then, holding a lock that closing the scheduler also takes, it checks that the
record still names the same hold and that the innermost frame outside the standard library is
user code, and raises only if those checks took less than a fifth of the switch interval. The
only instructions between its last check and the raise are a comparison and the call.

CPython delivers the exception at the next bytecode the loop thread executes. A ``time.sleep`` or
a blocking read releases the GIL, so it is reported while it lasts, and the exception arrives
when the call returns. A C call that holds the GIL (``sum(range(10**9))``, a catastrophic regular
expression, a big ``sorted``) stops this thread too: it cannot look while the call lasts, so the
call is reported only if the slice goes on holding the loop for a threshold after it returns.
A caught exception (``except Exception:`` around the stalled loop) is raised again after every
further threshold the hold lasts.

Delivering a Ctrl+C that is stuck
---------------------------------
A Ctrl+C that arrives while a command holds the loop can stay undelivered for as long as the
hold lasts (asyncio's runner waits for the loop to cancel its main task; a ``KeyboardInterrupt``
raised inside a finaliser is swallowed; see ``ivy_async._sigint``, which notes every one). The
watchdog treats it as a stall: once a hold that began before the interrupt is still held
`INTERRUPT_GRACE` after it, it raises ``KeyboardInterrupt`` inside the user code that holds the
loop, by the same protocol as a ``StallError`` but only where the innermost frame is user code
(a frame of the standard library on top may be a finaliser, which would swallow it again; after
another `INTERRUPT_GRACE` a user frame anywhere outside the standard library will do). A hold
that began after the interrupt (the shutdown it started, say) is left `INTERRUPT_LATE` or the
threshold, whichever is longer, before it is interrupted: end hooks must run; one that began more
than 5 s after it is left alone (the program caught the interrupt and went on). Only a loop on the
main thread is interrupted (Python delivers Ctrl+C there), whatever ``stall_action`` says.

Invariants
----------
- Only the loop thread writes ``who``, ``what`` and ``since``; only this thread raises.
- Between slices (at every await of the scheduler's tasks) ``who`` is None.
- At most one report per hold (a hold is identified by its ``since``).
- No exception is raised once `Watchdog.stop` has returned.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
import site
import sys
import sysconfig
import threading
import time
import types
from collections import deque
from collections.abc import Awaitable, Callable, Generator
from dataclasses import dataclass
from importlib.util import find_spec
from time import perf_counter
from types import FrameType
from typing import TYPE_CHECKING, Any

from ._errors import (
    IvyTypeError,
    IvyValueError,
    StallError,
    leave_stall_details,
    withdraw_stall_details,
)
from ._events import Stalled
from ._sigint import interrupt_at, watch_interrupts

if TYPE_CHECKING:
    from ._run import Run
    from ._scheduler import Scheduler

__all__ = [
    "DEFAULT_MANUAL_THRESHOLD",
    "UNWATCHED",
    "Unwatched",
    "Watchdog",
    "check_stall_options",
]

logger = logging.getLogger("ivy_async")

DEFAULT_MANUAL_THRESHOLD = 0.1
"""The stall threshold of a manually ticked scheduler (and the sync bridge), in seconds."""

_MIN_INTERVAL = 0.001  # the thread never wakes more often than this, whatever the threshold

INTERRUPT_GRACE = 0.1
"""Seconds a hold may go on after a Ctrl+C before the watchdog raises it inside (see above)."""

INTERRUPT_LATE = 0.5
"""The least a hold that began after a Ctrl+C may last before it is interrupted too."""

_INTERRUPT_LOOK = 0.005  # how often the thread looks while a Ctrl+C is pending
_INTERRUPT_WINDOW = 5.0  # a hold that began this long after a Ctrl+C is not the shutdown's


def check_stall_options(
    threshold: object, action: object, period: float | None, where: str
) -> tuple[float | None, bool]:
    """Validate ``stall_threshold`` and ``stall_action``: (threshold in seconds or None, fail)."""
    if isinstance(action, str):
        if action not in ("report", "fail"):
            raise IvyValueError(f'{where}: stall_action must be "report" or "fail", got {action!r}')
    else:
        raise IvyTypeError(f'{where}: stall_action must be "report" or "fail", got {action!r}')
    fail = action == "fail"
    if threshold is None:
        if fail:
            raise IvyValueError(
                f'{where}: stall_action="fail" needs the stall watchdog, and '
                "stall_threshold=None turns it off"
            )
        return None, False
    if isinstance(threshold, str) and threshold == "auto":
        seconds = DEFAULT_MANUAL_THRESHOLD if period is None else 2 * period
    elif isinstance(threshold, bool) or not isinstance(threshold, (int, float)):
        raise IvyTypeError(
            f'{where}: stall_threshold must be a number of seconds, "auto" or None (off), '
            f"got {threshold!r}"
        )
    elif not (0 < threshold < float("inf")):
        raise IvyValueError(
            f"{where}: stall_threshold must be positive and finite, got {threshold!r}"
        )
    else:
        seconds = float(threshold)
    if fail and sys.implementation.name != "cpython":
        raise IvyValueError(
            f'{where}: stall_action="fail" raises into the stalled code with CPython\'s '
            f"PyThreadState_SetAsyncExc, which {sys.implementation.name} does not have"
        )
    if fail and not getattr(sys, "_is_gil_enabled", lambda: True)():
        raise IvyValueError(
            f'{where}: stall_action="fail" relies on the GIL to raise only into user code; '
            "this interpreter runs without it"
        )
    return seconds, fail


# -- whose code a frame is -----------------------------------------------------------------------

_USER, _INSTALLED, _STDLIB, _OURS, _LOOP = range(5)


def _dir_of(module: str) -> str | None:
    spec = find_spec(module)
    if spec is None or not spec.submodule_search_locations:
        return None
    return os.path.join(os.path.abspath(next(iter(spec.submodule_search_locations))), "")


_PACKAGE_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "")
_EXAMPLES_DIR = os.path.join(_PACKAGE_DIR, "examples", "")  # the bundled demo is user code
_LOOP_DIRS = tuple(
    d
    for d in (_dir_of(m) for m in ("anyio", "trio", "sniffio", "outcome", "asyncio"))
    if d is not None
)
_INSTALLED_DIRS = tuple(
    {
        os.path.join(os.path.abspath(d), "")
        for d in (
            *site.getsitepackages(),
            site.getusersitepackages(),
            sysconfig.get_paths()["purelib"],
            sysconfig.get_paths()["platlib"],
        )
    }
)
_STDLIB_DIRS = tuple(
    {
        os.path.join(os.path.abspath(sysconfig.get_paths()[key]), "")
        for key in ("stdlib", "platstdlib")
    }
)


@functools.lru_cache(maxsize=1024)
def _kind(filename: str) -> int:
    if filename.startswith(_PACKAGE_DIR) and not filename.startswith(_EXAMPLES_DIR):
        return _OURS
    if filename.startswith(_LOOP_DIRS):
        return _LOOP
    if filename.startswith(_INSTALLED_DIRS):
        return _INSTALLED
    if filename.startswith(_STDLIB_DIRS) or filename.startswith("<frozen "):
        return _STDLIB
    return _USER


@dataclass(frozen=True)
class Site:
    """Where the loop thread is: the user code to name, and whether a raise may land there.

    ``where`` (``file:line``) and ``function`` are the innermost user code; ``via`` is the user
    function ivy_async called to get there (the body or hook), when that is another one
    (``"aim() at robot.py:40"``), else "".
    """

    where: str
    function: str
    via: str
    raisable: bool


def _line(frame: types.FrameType) -> str:
    return f"{frame.f_code.co_filename}:{frame.f_lineno}"


def site_of(frame: types.FrameType | None) -> Site:
    """Name the innermost user code of the loop thread's stack, from its innermost ``frame``.

    User code is anything outside the standard library, installed packages, ivy_async and the
    event loop's libraries; failing that, an installed package's code. The walk stops at the event
    loop's frames below ivy_async's (beyond them is the code that runs the loop). A raise may
    land only if the innermost frame outside the standard library is user or installed code.
    """
    raisable: bool | None = None
    named: types.FrameType | None = None  # the innermost user frame
    entry: types.FrameType | None = None  # the outermost user frame above ivy_async's
    installed: types.FrameType | None = None
    seen_ours = False
    while frame is not None:
        kind = _kind(frame.f_code.co_filename)
        if kind == _LOOP and seen_ours:
            break
        if raisable is None and kind != _STDLIB:
            raisable = kind in (_USER, _INSTALLED)
        if kind == _OURS:
            if named is not None:
                break  # ivy_async called the user code named: the body or hook
            seen_ours = True
        elif kind == _USER:
            named = named or frame
            entry = frame
        elif kind == _INSTALLED and named is None and installed is None:
            installed = frame
        frame = frame.f_back
    if named is None:
        named = entry = installed
    if named is None:
        return Site("<no user code>", "?", "", False)
    via = "" if entry is None or entry is named else f"{entry.f_code.co_name}() at {_line(entry)}"
    return Site(_line(named), named.f_code.co_name, via, bool(raisable))


# -- the hand-off to StallError ------------------------------------------------------------------


class _RunQueueWait:
    """How long a thread has waited for a CPU, runnable but not running (Linux's schedstat).

    Elsewhere, or where the kernel does not keep it, it reads as never.
    """

    __slots__ = ("_fd", "_last")

    def __init__(self, native_id: int) -> None:
        try:
            self._fd: int | None = os.open(f"/proc/self/task/{native_id}/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None
        self._last = self._read()

    def _read(self) -> float:
        if self._fd is None:
            return 0.0
        try:
            return int(os.pread(self._fd, 64, 0).split()[1]) / 1e9
        except (OSError, IndexError, ValueError):
            return 0.0

    def since_last(self) -> float:
        """Seconds of waiting since the last call (or since this was made)."""
        now = self._read()
        waited, self._last = max(now - self._last, 0.0), now
        return waited

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class _Report:
    """One stall, as the watchdog saw it; the loop thread turns it into a Stalled event."""

    __slots__ = ("failed", "held", "run", "since", "site", "what")

    def __init__(self, who: Run | str, what: str | None, since: float, site: Site, held: float):
        self.run = None if isinstance(who, str) else who
        # A body slice has no ``what``; run-less tick work is named by its label.
        self.what = who if isinstance(who, str) else (what or "body")
        self.since = since
        self.site = site
        self.held = held
        self.failed = False


class Watchdog:
    """One scheduler's stall watchdog: the loop thread's slice record and the thread that reads it.

    Made by the scheduler when ``stall_threshold`` is not None; see the module docstring.
    """

    __slots__ = (
        "_interrupted",
        "_lock",
        "_loop_is_main",
        "_loop_native",
        "_loop_thread",
        "_sched",
        "_started_at",
        "_stopped",
        "_thread",
        "_unwatch_interrupts",
        "_wake",
        "fail",
        "reported",
        "since",
        "threshold",
        "what",
        "who",
    )

    def __init__(self, sched: Scheduler, threshold: float, fail: bool) -> None:
        # The record (loop thread only).
        self.who: Run | str | None = None
        self.what: str | None = None
        self.since = 0.0
        self.threshold = threshold
        self.fail = fail
        self._sched = sched
        self.reported: deque[_Report] = deque()
        """Stalls the watchdog's thread reported and `flush` has not emitted yet: the loop
        thread reads it (a read, not a call, after every slice and step), only `flush` and the
        watchdog's thread change it."""
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopped = False
        self._loop_thread = 0
        self._loop_native = 0
        self._loop_is_main = False
        self._started_at = 0.0
        self._interrupted = (0.0, 0.0)  # (the hold's since, the first Ctrl+C pending in it)
        self._unwatch_interrupts: Callable[[], None] | None = None
        self._thread: threading.Thread | None = None

    # -- the loop thread's side ------------------------------------------------------------------

    def start(self) -> None:
        """Watch the calling thread (the event loop's) from now on."""
        self._loop_thread = threading.get_ident()
        self._loop_native = threading.get_native_id()
        self._loop_is_main = threading.current_thread() is threading.main_thread()
        self._started_at = perf_counter()
        self._unwatch_interrupts = watch_interrupts()
        self._thread = threading.Thread(
            target=self._watch, name="ivy_async stall watchdog", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop watching; no StallError is raised after this returns."""
        with self._lock:
            self._stopped = True
        self._wake.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        self._thread = None
        unwatch, self._unwatch_interrupts = self._unwatch_interrupts, None
        if unwatch is not None:
            unwatch()

    def enter(self, who: Run | str, what: str | None) -> tuple[Run | str | None, str | None]:
        """The loop thread starts executing ``who``'s ``what``; returns what to give back."""
        prev = (self.who, self.what)
        if prev[0] is None:
            self.since = perf_counter()  # written before ``who``: the thread reads ``who`` first
        self.what = what
        self.who = who
        return prev

    def leave(self, prev: tuple[Run | str | None, str | None]) -> None:
        """The code entered last is done; ``prev`` (from `enter`) is executing again."""
        self.what = prev[1]
        self.who = prev[0]
        if prev[0] is None and self.reported:
            self.flush()

    @types.coroutine
    def watched(self, run: Run, what: str, awaitable: Awaitable[Any]) -> Generator[Any, Any, Any]:
        """Await ``awaitable`` (an async hook) with each of its steps on the record."""
        steps = awaitable.__await__()
        send: Any = None
        error: BaseException | None = None
        while True:
            prev = self.enter(run, what)
            try:
                if error is None:
                    yielded = steps.send(send)
                elif hasattr(steps, "throw"):
                    yielded = steps.throw(error)
                else:  # a bare iterator cannot take it: the awaitable simply fails with it
                    raise error
            except StopIteration as stop:
                return stop.value
            finally:
                self.leave(prev)
            try:
                send, error = (yield yielded), None
            except BaseException as exc:  # forwarded to the hook, as the event loop meant it
                send, error = None, exc

    def flush(self) -> None:
        """Emit a Stalled event for every stall reported so far (loop thread, between slices)."""
        sched = self._sched
        while self.reported:
            report = self.reported.popleft()
            if sched.events:
                sched.events.emit(
                    Stalled(
                        sched.time,
                        report.run,
                        what=report.what,
                        where=report.site.where,
                        function=report.site.function,
                        via=report.site.via,
                        held=report.held,
                        threshold=self.threshold,
                        failed=report.failed,
                    )
                )

    # -- the watchdog thread ---------------------------------------------------------------------

    def _watch(self) -> None:
        interval = max(self.threshold / 4, _MIN_INTERVAL)
        # Only time this thread saw the loop thread spend in the hold counts towards a stall: a
        # look that comes late (a garbage collection or a C call holding the GIL, the process
        # descheduled) adds at most a normal gap, and time the loop thread spent waiting for a
        # CPU (Linux tells, per thread) adds nothing, so that a busy machine is not blamed on
        # whichever slice it happened to interrupt.
        gap = 2 * interval + sys.getswitchinterval()
        waited = _RunQueueWait(self._loop_native)
        watched_since = -1.0  # the ``since`` of the hold being watched
        seen = last_look = 0.0  # how long the hold has been seen held; when it was last looked at
        report: _Report | None = None  # the last hold reported
        retry_at = 0.0  # when to raise into that hold (again), with stall_action="fail"
        interrupt_retry = 0.0  # when to raise a pending Ctrl+C into a hold again
        try:
            while not self._wake.wait(interval if interrupt_at() is None else _INTERRUPT_LOOK):
                now = perf_counter()
                who, what, since = self.who, self.what, self.since
                if who is None:
                    continue
                came = self._interrupt_due(since, now) if now >= interrupt_retry else None
                if came is not None and self._deliver_interrupt(who, since, now, came):
                    interrupt_retry = perf_counter() + max(self.threshold, INTERRUPT_GRACE)
                lost = waited.since_last()
                if since != watched_since:
                    watched_since, seen = since, min(max(now - since - lost, 0.0), gap)
                else:
                    seen += min(max(now - last_look - lost, 0.0), gap)
                last_look = now
                if seen < self.threshold:
                    continue
                known = report is not None and report.since == since
                if known and not (self.fail and now >= retry_at):
                    continue  # reported once; with "fail", raised and not yet due again
                site = site_of(sys._current_frames().get(self._loop_thread))
                if self.who is not who or self.what is not what or self.since != since:
                    continue  # the frame may be a later slice's: look again next time
                if report is None or not known:
                    report = _Report(who, what, since, site, now - since)
                    # Pending first, then logged: code that waits for the log line and then
                    # ends its slice must find the report there for the Stalled event.
                    self.reported.append(report)
                    self._log(report)
                if self.fail and site.raisable and self._raise(report, now - since):
                    report.failed = True
                    retry_at = perf_counter() + self.threshold
        except Exception:  # pragma: no cover - a bug in the watchdog must not go unnoticed
            logger.exception("the ivy_async stall watchdog failed; stalls are no longer reported")
        finally:
            waited.close()

    def _interrupt_due(self, since: float, now: float) -> float | None:
        """If a Ctrl+C is pending that the hold which began at ``since`` has kept from arriving
        long enough, when it came (the first one in this hold: one swallowed again by a
        finaliser does not start the wait over)."""
        at = interrupt_at()
        if at is None or at < self._started_at or not self._loop_is_main:
            return None
        held, first = self._interrupted
        if held != since or first < self._started_at:
            first = at
            self._interrupted = (since, at)
        if since <= first:
            return first if now - first >= INTERRUPT_GRACE else None
        if since - first > _INTERRUPT_WINDOW:
            return None  # long over: the program caught it and went on
        return first if now - since >= max(self.threshold, INTERRUPT_LATE) else None

    def _deliver_interrupt(self, who: Run | str, since: float, now: float, at: float) -> bool:
        """Raise ``KeyboardInterrupt`` in the loop thread if it is still in this hold's user code
        (the protocol of `_raise_if`); True if it was raised."""
        # A frame of the standard library on top may be a finaliser's: only a user frame will do,
        # until the hold has outlasted another grace (then any user code under it).
        strict = now - max(at, since) < 2 * INTERRUPT_GRACE

        def ready(frame: FrameType | None) -> bool:
            if frame is None:
                return False
            if strict:
                return _kind(frame.f_code.co_filename) in (_USER, _INSTALLED)
            return site_of(frame).raisable

        frame = self._raise_if(KeyboardInterrupt, who, since, ready)
        if frame is None:
            return False
        site = site_of(frame)
        logger.warning(
            "Ctrl+C: %s held the event loop, so the interrupt could not arrive; raised "
            "KeyboardInterrupt at %s in %s()",
            f"command {who.command.name!r}" if not isinstance(who, str) else f"the tick's {who}",
            site.where,
            site.function,
        )
        return True

    def _log(self, report: _Report) -> None:
        if report.run is not None:
            subject = f"command {report.run.command.name!r} ({report.what})"
        else:
            subject = f"the tick's {report.what}"
        site = report.site
        logger.warning(
            "stall: %s has held the event loop for %.0f ms (threshold %.0f ms), at %s in %s()%s%s",
            subject,
            report.held * 1e3,
            self.threshold * 1e3,
            site.where,
            site.function,
            f" (from {site.via})" if site.via else "",
            "; failing it in place" if self.fail else "",
        )

    def _raise(self, report: _Report, held: float) -> bool:
        """Raise StallError in the loop thread if it is still in this hold's user code (the
        protocol of `_raise_if`); True if it was raised."""
        run = report.run
        if run is None:
            return False  # tick work of no run: there is no command to fail
        thread = self._loop_thread

        def ready(frame: FrameType | None) -> bool:
            site = site_of(frame)
            if not site.raisable:
                return False  # in ivy_async's or the event loop's code now: next time
            details = (run.command.name, report.what, site.where, site.function, site.via, held)
            leave_stall_details(thread, details)
            return True

        undo = functools.partial(withdraw_stall_details, thread)
        return self._raise_if(StallError, run, report.since, ready, undo) is not None

    def _raise_if(
        self,
        exc: type[BaseException],
        who: Run | str,
        since: float,
        ready: Callable[[FrameType | None], bool],
        undo: Callable[[], object] | None = None,
    ) -> FrameType | None:
        """Raise ``exc`` in the loop thread if it still runs the hold of ``who`` begun at
        ``since`` and ``ready(its innermost frame)`` says yes; the frame if it was raised.

        A raise cannot be taken back: ``PyThreadState_SetAsyncExc`` with NULL clears the
        thread's exception, but CPython (3.11, 3.12) then keeps its interpreter-wide "an
        asynchronous exception is pending" flag up, and under a tracer (coverage, a debugger)
        every thread spins on it at its next instruction, for good. So the checks come first,
        with the loop thread unable to run until the raise: this thread takes the GIL afresh
        (the loop thread cannot be handed it back before a switch interval, 5 ms, has passed),
        looks, and raises only if the looking took less than a fifth of that (else ``undo()``
        takes back what ``ready`` left for the raise).
        """
        thread = self._loop_thread
        raise_in = ctypes.pythonapi.PyThreadState_SetAsyncExc
        args = (ctypes.c_ulong(thread), ctypes.py_object(exc))
        safe = sys.getswitchinterval() / 5
        with self._lock:
            time.sleep(0.0001)  # give the GIL up, so as to hold it afresh
            fresh = perf_counter()
            frame = sys._current_frames().get(thread)
            if self._stopped or self.who is not who or self.since != since or not ready(frame):
                return None
            if perf_counter() - fresh > safe:  # slowed down (a tracer, a descheduled thread)
                if undo is not None:
                    undo()
                return None
            raise_in(*args)  # nothing between the clock's read and here can hand the GIL over
        return frame


class Unwatched:
    """The record of a scheduler without a watchdog: the rarer sites call it and nothing happens
    (the driver and the step loop test for None instead, which is cheaper still)."""

    __slots__ = ()

    def enter(self, who: Run | str, what: str | None) -> tuple[Run | str | None, str | None]:
        return (None, None)

    def leave(self, prev: tuple[Run | str | None, str | None]) -> None:
        pass

    def watched(self, run: Run, what: str, awaitable: Awaitable[Any]) -> Awaitable[Any]:
        return awaitable


UNWATCHED = Unwatched()
