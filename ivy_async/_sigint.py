"""Ctrl+C: deferred out of ivy_async's own bookkeeping, and never lost in code that holds the loop.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be. In command code that
is right (it stops a stuck body). Inside the scheduler's bookkeeping it is not: raised between two
updates of a count (``TickGate.release`` marking a strand owed before the tick adds it to the
busy count, say), it leaves that count wrong, and the shutdown waits for it forever with every
end hook already called. [`SyncScheduler`][ivy_async.sync.SyncScheduler] has its own handler for
this; on trio, `guard_trio_sigint` wraps trio's.

The other way a Ctrl+C fails is that it is never delivered at all, while a command holds the
event loop and never gives it back:

- asyncio's runner turns the first SIGINT into a cancellation of its main task, which waits for
  the loop to run a callback: a body spinning in ``while ...: pass`` never lets it.
- A ``KeyboardInterrupt`` raised inside a finaliser is swallowed ("Exception ignored in ...").
  A loop that forgot the ``await`` of ``ctx.tick()`` makes and drops a coroutine per turn, and
  Python's "never awaited" warning runs Python code inside each one's finaliser: a signal that
  lands there raises into the finaliser and is lost.

Both are a pending, undelivered interrupt, which is a stall: every Ctrl+C is noted here
(`note_interrupt`: from the asyncio runner's handler, which `watch_interrupts` wraps, from
``guard_trio_sigint``'s, and from ``sys.unraisablehook`` for one swallowed), and the stall watchdog
(`ivy_async._watchdog`) raises ``KeyboardInterrupt`` inside the user code that still holds the
loop, the way it raises ``StallError`` there.
"""

from __future__ import annotations

import functools
import signal
import sys
import sysconfig
import threading
import types
from collections.abc import Callable
from time import perf_counter
from types import FrameType
from typing import Any

__all__ = [
    "guard_trio_sigint",
    "in_command_code",
    "interrupt_at",
    "note_interrupt",
    "watch_interrupts",
]

# Modules whose code keeps the scheduler's and the event loop's bookkeeping: Ctrl+C waits for a
# point between two callbacks rather than interrupting them. (ivy_async.examples is user code.)
# A weakref callback is there too: Python ignores an exception raised in one, so a Ctrl+C raised
# there would be lost.
_BOOKKEEPING = ("ivy_async", "asyncio", "anyio", "sniffio", "_weakrefset", "weakref")
_STDLIB = sysconfig.get_paths()["stdlib"]
# Like the standard library, trio's code decides nothing: what called it does (trio's handler
# itself defers a signal in trio's KI-protected code).
_TRANSPARENT = ("trio", "outcome")


def in_command_code(frame: FrameType | None) -> bool:
    """True if the innermost frame not of the standard library (or trio) is the user's code."""
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        top = module.partition(".")[0]
        if top in _BOOKKEEPING and not module.startswith("ivy_async.examples"):
            return False
        if top not in _TRANSPARENT and not frame.f_code.co_filename.startswith(_STDLIB):
            return True
        frame = frame.f_back
    return False


def guard_trio_sigint() -> Callable[[], None] | None:
    """trio: defer a SIGINT that lands in ivy_async's or anyio's code; return the undo.

    trio raises ``KeyboardInterrupt`` at once in unprotected code (every task's, ours included)
    and defers it to the main task's next checkpoint in its own, KI-protected code. This wraps
    trio's handler so that a signal landing in our bookkeeping is treated like one in trio's:
    the handler is called with a frame of KI-protected code. In command code (and trio's) it
    sees the real frame, so a body stuck in a loop is still interrupted at once. Only over
    trio's own handler, in the main thread; ``None`` when there is nothing to wrap.
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    trio_handler: Any = signal.getsignal(signal.SIGINT)
    if getattr(trio_handler, "__module__", None) != "trio._core._ki":
        return None  # not trio's: no trio run here, or a handler of the user's own

    import trio.lowlevel

    @trio.lowlevel.enable_ki_protection
    def deferred(signum: int) -> None:
        trio_handler(signum, sys._getframe())  # a protected frame: trio defers it

    def handler(signum: int, frame: FrameType | None) -> None:
        note_interrupt()
        if in_command_code(frame):
            trio_handler(signum, frame)
        else:
            deferred(signum)

    signal.signal(signal.SIGINT, handler)

    def undo() -> None:
        if signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, trio_handler)

    return undo


# -- interrupts that are not delivered -------------------------------------------------------------


class _Interrupts:
    """The process's last Ctrl+C, and who watches for it (a stall watchdog per open scheduler)."""

    __slots__ = ("at", "before", "watchers")

    def __init__(self) -> None:
        self.at: float | None = None  # perf_counter() of the last Ctrl+C noted
        self.watchers = 0
        self.before: Callable[[Any], Any] | None = None  # the unraisable hook we wrapped


_INTERRUPTS = _Interrupts()


def note_interrupt() -> None:
    """A Ctrl+C arrived (or its ``KeyboardInterrupt`` was swallowed): the watchdogs deliver it
    if the event loop stays held. A plain attribute store: safe in a signal handler."""
    _INTERRUPTS.at = perf_counter()


def interrupt_at() -> float | None:
    """``perf_counter()`` when the last Ctrl+C was noted, or None (none while anyone watched)."""
    return _INTERRUPTS.at


def _unraisable(unraisable: Any) -> None:
    if isinstance(unraisable.exc_value, KeyboardInterrupt):
        note_interrupt()  # lost in a finaliser: still pending
        if threading.current_thread() is threading.main_thread():
            _raise_again_in(sys._getframe(1))
    before = _INTERRUPTS.before or sys.__unraisablehook__
    before(unraisable)


def _raise_again_in(frame: FrameType | None) -> None:
    """A finaliser swallowed a ``KeyboardInterrupt`` while ``frame`` (the code that dropped the
    object) ran: raise it again at that code's next line, if it is command code.

    The finaliser ran inside the user's own frame (a dropped coroutine's "never awaited"
    warning, say), so that frame's next line event is the first point where the interrupt can
    land and stay. A frame's own trace function gets that event: one is set on that frame only
    (under a global one that traces nothing new, when no tracer runs), and both go at once.
    """
    while frame is not None:  # out of the standard library (and trio) to the code that ran
        module = frame.f_globals.get("__name__", "")
        if module.partition(".")[0] not in _TRANSPARENT and not frame.f_code.co_filename.startswith(
            _STDLIB
        ):
            break
        frame = frame.f_back
    if frame is None or not in_command_code(frame):
        return  # ivy_async's or the loop's code: the stall watchdog delivers it
    before = sys.gettrace()
    if before is not None and not isinstance(before, (types.FunctionType, types.MethodType)):
        # A tracer written in C (coverage's) never calls a frame's own trace function, and
        # cannot be put back once replaced: leave the interrupt to the stall watchdog.
        return
    target = frame

    def raise_here(frame: FrameType, event: str, arg: Any) -> Any:
        target.f_trace = None
        if before is None:
            sys.settrace(None)
        raise KeyboardInterrupt

    target.f_trace = raise_here
    target.f_trace_lines = True
    if before is None:
        # A frame's own trace function is called only under a global one: this one traces
        # nothing new meanwhile.
        sys.settrace(_trace_nothing_new)


def _trace_nothing_new(frame: FrameType, event: str, arg: Any) -> None:
    return None  # frames called from now on are not traced


def _is_asyncio_runners(handler: object) -> bool:
    """Is ``handler`` the SIGINT handler of ``asyncio.Runner`` (``asyncio.run``, anyio)?"""
    if not isinstance(handler, functools.partial):
        return False
    runner = getattr(handler.func, "__self__", None)
    asyncio = sys.modules.get("asyncio")
    cls = getattr(asyncio, "Runner", None)  # Python 3.11 on
    return cls is not None and isinstance(runner, cls)


def watch_interrupts() -> Callable[[], None]:
    """Note every Ctrl+C from now on (see the module docstring); return the undo.

    Wraps ``sys.unraisablehook`` (for an interrupt swallowed by a finaliser) and, in the main
    thread, the asyncio runner's SIGINT handler (which only cancels its main task). Every other
    handler is left alone: Python's default one raises at once (a swallowed raise reaches the
    unraisable hook), ivy_async's own ones note it themselves, and a handler of the user's own
    decides for itself what Ctrl+C means.
    """
    state = _INTERRUPTS
    if not state.watchers:
        state.at = None  # a Ctrl+C noted while nobody watched is over
        if sys.unraisablehook is not _unraisable:
            state.before = sys.unraisablehook
            sys.unraisablehook = _unraisable
    state.watchers += 1
    unwrap = _wrap_runner_sigint()

    def undo() -> None:
        if unwrap is not None:
            unwrap()
        state.watchers -= 1
        if not state.watchers:
            state.at = None
            if sys.unraisablehook is _unraisable:
                sys.unraisablehook = state.before or sys.__unraisablehook__
                state.before = None

    return undo


def _wrap_runner_sigint() -> Callable[[], None] | None:
    if threading.current_thread() is not threading.main_thread():
        return None
    runners: Any = signal.getsignal(signal.SIGINT)
    if not _is_asyncio_runners(runners):
        return None

    def handler(signum: int, frame: FrameType | None) -> None:
        note_interrupt()
        runners(signum, frame)

    signal.signal(signal.SIGINT, handler)

    def unwrap() -> None:
        main = threading.current_thread() is threading.main_thread()
        if main and signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, runners)

    return unwrap
