"""The kernel: the one owner of a run's life, and its door.

Everything a run's life touches lives in this package and is changed only by it: the run's
record (`RunRecord`), its strands and their debts to the ledger, the step set, the jobs, the
closing flag, the hooks' line, the tick gate and the timers, and the backends that wait and
wake on each event loop. Inside the package, private access is the package's own business (as in
trio's ``_core``); outside it, nothing reads or writes ``run._rec``, a kernel's fields, or a
part's private state.

The package reads top to bottom in parts: `_run` (the handle and its record), `_ledger` (owed
work), `_park` (where strands wait) and `_backends` (how they wait on each event loop),
`_driver` (one body coroutine, a slice at a time), `_hooks` (hook sequencing), `_lifecycle`
(admission, grant, suspend, resume, end: the life of a run in one place), `_ticking` (the tick),
`_fatal` (base exceptions from user code) and `_core` (the `Kernel` that holds them together).

The door
--------
What the rest of ivy_async uses of the kernel, in the spirit of ``trio.lowlevel``. This is the
one place it is documented; nothing else of the package is for use outside it.

- `kernel_of(scheduler)` and `kernel_of_run(run)`: a scheduler's `Kernel`; `scheduler_of(run)`:
  the scheduler a run belongs to; `backend_of(scheduler)`: its backend (``None`` before entry).
- On a `Kernel` (see its "door" section): ``add_pre_tick(fn, first=False) -> remove`` (bindings,
  default commands, mirrors, replays: called at the start of every tick; ``first`` puts it
  before the others, as a replay log's cycle must be), ``pre_tick_hooks()``,
  ``start_service(fn, *args, name=...)`` (a task that runs no command code), ``spawn(fn, *args,
  name=...)`` (a run's task, through the backend), ``report(run, what, exc)``,
  ``keep_failure(exc)``, ``abort(exc, run=None)``, ``accepting()``, ``is_paused(run)``,
  ``is_finalized(run)``, ``frames(run)`` (``watched_frames(run)`` to watch them),
  ``push_frame``/``pop_frame``, ``strands(run)``, ``add_strand``/``drop_strand``,
  ``since(run)``, ``activation(run)``, ``wake_at(run)``,
  ``now()`` (the scheduler's time: never raises for a failing clock, it holds the last good
  reading) and ``read_clock(what, then)`` (raises ``ClockError`` when the clock fails); and the
  parts' public methods it holds: ``ledger`` (`Ledger`: ``owe_slice``/``pay_slice`` for a
  strand), ``gate.park(strand)``, ``timers.sleep(strand, deadline)`` and
  ``timers.wait_until(strand, pred)``, ``hooks`` (`Hooks`: ``call``, ``await_all``, ``then``),
  ``arbiter`` (read: ``owner``, ``waiting()``, ``table_sizes()``), ``cancelled_exc``,
  ``closing``.
- Records and values: `Run`, `Strand` (with `drive`, which steps a body coroutine), `TICK`,
  `HookCall` and `end_calls`, the backends' `current_backend`, `forced` and
  `portable_backend`.

The scheduler (`ivy_async.Scheduler`) builds its kernel with `Kernel.build`, enters it with
`Kernel.open` (the task group, the backend, and what the backend spawns runs' tasks into), and
keeps only what is public: its events (``sched.events``), ``snapshot()`` and ``statistics()``
are unchanged.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._backends import Backend, current_backend, forced, portable_backend
from ._core import Kernel
from ._driver import Strand, drive
from ._hooks import HookCall, end_calls
from ._ledger import Ledger
from ._park import TICK
from ._run import Run

if TYPE_CHECKING:
    from ivy_async._scheduler import Scheduler

__all__ = [
    "TICK",
    "Backend",
    "HookCall",
    "Kernel",
    "Ledger",
    "Run",
    "Strand",
    "backend_of",
    "current_backend",
    "drive",
    "end_calls",
    "forced",
    "kernel_of",
    "kernel_of_run",
    "portable_backend",
    "scheduler_of",
]


def kernel_of(scheduler: Scheduler) -> Kernel:
    """``scheduler``'s kernel (the one read of the facade's own field, ``_kernel``)."""
    return scheduler._kernel


def kernel_of_run(run: Run) -> Kernel:
    """The kernel ``run`` belongs to."""
    return run._kernel


def scheduler_of(run: Run) -> Scheduler:
    """The scheduler ``run`` belongs to."""
    return run._kernel.sched


def backend_of(scheduler: Scheduler) -> Backend | None:
    """The backend ``scheduler`` chose when it was entered (``None`` before)."""
    return scheduler._kernel.backend
