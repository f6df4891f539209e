"""``Subsystem``: a requirement with a readable name, a ``periodic()`` hook and a default command.

What it is for
--------------
Any hashable object can be a requirement, and most robots need nothing more. Teams coming from
commands2 also expect three comforts from a subsystem base class, and this gives them without a
singleton scheduler: a name that reads well in logs and traces, a ``periodic()`` method called
once per tick before the bindings are polled (read the sensors there, so every binding and command
of the tick sees the same values), and a slot for the default command.

The choices made
----------------
commands2 registers every subsystem with its one global scheduler when the object is created.
Here a scheduler is an object a robot (or a test) makes, so a subsystem registers itself when it
is made where a scheduler is current: inside a command or an ``async with Scheduler()`` block
(that scheduler), in a thread with an open ``SyncScheduler`` (that one), or while an ``IvyRobot``
is being built or run (the robot's). Anywhere else (at import time, in a test before its
scheduler exists) it is registered explicitly, with ``register(sched)``; it may be registered
with several schedulers (a test makes a fresh one), and ``register`` on the scheduler it chose by
itself is a no-op, so code written for explicit registration works unchanged.

``periodic()`` runs in the scheduler's tick, ahead of step 1 (bindings), in registration order.
A ``periodic()`` that raises is reported once per streak of failures and the tick carries on, the
way a binding predicate that raises is treated: one broken sensor read must not stop the robot.
Base exceptions (Ctrl+C) are not failures and stop the tick.
"""

from __future__ import annotations

import logging
import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeVar

from ._bindings import wiring
from ._command import check_command
from ._current import current_target
from ._errors import IvyTypeError, IvyValueError, RequirementError, SchedulerNotRunningError
from ._scheduler import Scheduler

if TYPE_CHECKING:
    from ._command import Command
    from .sync import SyncScheduler

__all__ = ["Subsystem"]

logger = logging.getLogger("ivy_async")

S = TypeVar("S", bound="Subsystem")


class Subsystem:
    """A part of the robot that commands require: a name, ``periodic()`` and a default command.

    Subclass it, register the instance with the scheduler, and use the instance itself as the
    requirement:

        class Arm(Subsystem):
            def __init__(self) -> None:
                super().__init__(name="arm")
                self.motor = wpilib.PWMSparkMax(2)
                self.encoder = wpilib.Encoder(0, 1)
                self.angle = 0.0

            def periodic(self) -> None:          # once per tick, before the bindings
                self.angle = self.encoder.getDistance()

        arm = Arm().register(sched)
        arm.set_default(hold_arm)                 # hold_arm requires arm

    ``name`` defaults to the class name; events, snapshots and traces show it.
    """

    def __init__(self, *, name: str | None = None) -> None:
        if name is None:
            name = type(self).__name__
        elif not isinstance(name, str) or not name:
            raise IvyTypeError(f"Subsystem: name must be a non-empty str, got {name!r}")
        self._name = name
        self._default: Command | None = None
        self._schedulers: weakref.WeakSet[Scheduler] = weakref.WeakSet()
        self._failing = False
        # The scheduler it registered with by itself at construction (an explicit register()
        # with it is then a no-op rather than "registered twice").
        self._auto: weakref.ref[Scheduler] | None = None
        home = _current_home()
        if home is not None:
            self._register(home)
            self._auto = weakref.ref(home)

    @property
    def name(self) -> str:
        """The readable name (a requirement's label in events, snapshots and traces)."""
        return self._name

    def periodic(self) -> None:
        """Called once per tick of every scheduler this subsystem is registered with, before
        the bindings are polled. Override it to read sensors or update state; the default does
        nothing."""

    @property
    def default_command(self) -> Command | None:
        """The command that runs whenever nothing else requires this subsystem (or None)."""
        return self._default

    def set_default(self, cmd: Command | None) -> None:
        """Run ``cmd`` whenever no command holds or waits for this subsystem; ``None`` clears it.

        ``cmd`` must require this subsystem. It applies to every scheduler the subsystem is
        registered with, now and later. Replacing a default does not end a running old one.

        >>> drivetrain.set_default(drive_with_sticks)       # doctest: +SKIP
        """
        if cmd is not None:
            check_command(cmd, f"{self._name}.set_default")
            if self not in cmd.requires:
                raise RequirementError(
                    f"{self._name}.set_default({cmd.name!r}): {cmd.name!r} does not require "
                    f"{self._name!r}; add it with .requiring({self._name})"
                )
        self._default = cmd
        for sched in self._schedulers:
            sched.set_default(self, cmd)

    def register(self: S, scheduler: Scheduler | SyncScheduler) -> S:
        """Call ``periodic()`` in every tick of ``scheduler`` and give it the default command.

        Returns the subsystem, so ``arm = Arm().register(sched)`` reads in one line. Registering
        twice with one scheduler is a ``ValueError``; registering with the scheduler it registered
        itself with when it was made (see the module's docs) returns it unchanged.
        """
        sched = _async_scheduler(scheduler, f"{self._name}.register")
        if sched in self._schedulers:
            auto = self._auto
            if auto is not None and auto() is sched:
                self._auto = None  # this call confirms the registration made at construction
                return self
            raise IvyValueError(f"{self._name}.register: already registered with {sched!r}")
        return self._register(sched)

    def _register(self: S, sched: Scheduler) -> S:
        _periodics(sched).append(self)
        self._schedulers.add(sched)
        if self._default is not None:
            sched.set_default(self, self._default)
        return self

    def _run_periodic(self) -> None:
        try:
            self.periodic()
        except Exception as exc:
            if not self._failing:
                self._failing = True
                logger.error(
                    "%s.periodic() raised %s: %s; the tick carries on (reported once until it "
                    "stops raising)",
                    self._name,
                    type(exc).__name__,
                    exc,
                    exc_info=exc,
                )
        else:
            self._failing = False

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self._name!r}>"


# Where a subsystem made outside any scheduler registers itself: the robot being built or run. Set
# by ivy_async.robotpy.IvyRobot to a function that holds the robot weakly; None elsewhere.
_home: Callable[[], Scheduler | None] | None = None


def register_new_subsystems_with(home: Callable[[], Scheduler | None] | None) -> None:
    """Where a subsystem made outside any scheduler registers itself from now on: ``home()``
    (None: nowhere). ``IvyRobot`` sets it while it is built and runs."""
    global _home
    _home = home


def _current_home() -> Scheduler | None:
    """The scheduler a subsystem made here and now registers with, if any."""
    try:
        target = current_target("Subsystem")
    except SchedulerNotRunningError:
        return _home() if _home is not None else None
    return _async_scheduler(target, "Subsystem")


def _periodics(sched: Scheduler) -> list[Subsystem]:
    """The subsystems registered with ``sched``, their periodic() hooked into its tick once.

    The list lives in the scheduler's wiring, so it goes when the scheduler goes."""
    wired = wiring(sched)
    found = wired.subsystems
    if found is None:
        wired._check_usable("Subsystem.register")
        found = wired.subsystems = []
        wired.before_bindings.append(_caller(found))
    return found


def _caller(subsystems: list[Subsystem]) -> Callable[[], None]:
    def call_periodics() -> None:
        for subsystem in subsystems:
            subsystem._run_periodic()

    return call_periodics


def _async_scheduler(scheduler: object, where: str) -> Scheduler:
    if isinstance(scheduler, Scheduler):
        return scheduler
    inner = getattr(scheduler, "scheduler", None)  # a SyncScheduler, without importing sync
    if isinstance(inner, Scheduler):
        return inner
    raise IvyTypeError(
        f"{where}: expected a Scheduler or a SyncScheduler, got {scheduler!r} "
        f"({type(scheduler).__name__})"
    )
