"""Ctrl+C that lands in ivy_async's own bookkeeping waits for a safe point instead.

Python raises ``KeyboardInterrupt`` wherever the main thread happens to be. In command code that
is right (it stops a stuck body). Inside the scheduler's bookkeeping it is not: raised between two
updates of a count (``TickGate.release`` marking a strand owed before the tick adds it to the
busy count, say), it leaves that count wrong, and the shutdown waits for it forever with every
end hook already called. [`SyncScheduler`][ivy_async.sync.SyncScheduler] has its own handler for
this; on trio, `guard_trio_sigint` wraps trio's.
"""

from __future__ import annotations

import signal
import sys
import sysconfig
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

__all__ = ["guard_trio_sigint", "in_command_code"]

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
        if in_command_code(frame):
            trio_handler(signum, frame)
        else:
            deferred(signum)

    signal.signal(signal.SIGINT, handler)

    def undo() -> None:
        if signal.getsignal(signal.SIGINT) is handler:
            signal.signal(signal.SIGINT, trio_handler)

    return undo
