"""RobotPy interop: adopt ivy_async one command at a time in a commands2 robot.

>>> from ivy_async.robotpy import IvyRobot, as_commands2, from_commands2
>>> class Robot(IvyRobot):                                 # doctest: +SKIP
...     def robotInit(self) -> None:
...         self.arm = Arm()                              # a commands2.Subsystem
...         self.scheduler.bind(pad.a).rise(from_commands2(RaiseArm(self.arm)))
...         self.autonomous_mode.rise_to_fall(auto_routine)

Three pieces, each usable alone (install with ``pip install 'ivy-async[robotpy]'``):

- [`from_commands2`][ivy_async.robotpy.from_commands2] runs any ``commands2.Command`` under
  ivy_async, as a built command: ``initialize()`` at start, ``execute()`` then ``isFinished()``
  each tick, ``end(interrupted)`` once at its terminal end. Its requirements are the commands2
  subsystems themselves, so one subsystem arbitrates ivy commands and wrapped ones alike.
- [`as_commands2`][ivy_async.robotpy.as_commands2] goes the other way: an ivy_async command as a
  ``commands2.Command``, so a team keeps ``CommandScheduler`` and its button bindings and moves
  one routine at a time.
- [`IvyRobot`][ivy_async.robotpy.IvyRobot] is a ``wpilib.TimedRobot`` that owns a
  [`SyncScheduler`][ivy_async.sync.SyncScheduler] (``self.scheduler``), ticks it once per loop
  after ``robotPeriodic`` (like commands2's ``TimedCommandRobot``), ends every run when the robot
  is disabled and keeps commands from running while it stays disabled, except those marked with
  [`ignoring_disable`][ivy_async.robotpy.ignoring_disable].

Under [`IvyRobot`][ivy_async.robotpy.IvyRobot] everything runs in the robot loop's thread,
through the sync bridge: command bodies stay ``async def``, and commands2 code is called from the
tick like any built command's functions.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

try:
    import commands2
    import wpilib
except ModuleNotFoundError as exc:  # pragma: no cover - the robotpy extra is installed in CI
    raise ModuleNotFoundError(
        f"ivy_async.robotpy needs RobotPy ({exc.name} is missing): "
        "pip install 'ivy-async[robotpy]'",
        name=exc.name,
    ) from exc

import anyio

from ._bindings import Binding, wiring
from ._clock import Clock
from ._command import Command, check_command
from ._enums import BlockedBehavior, ConflictBehavior, EndCondition, InterruptedBehavior
from ._errors import IvyError, IvyTypeError
from ._run import Run
from .replay import _robot as _logged
from .sync import SyncScheduler

if TYPE_CHECKING:
    from .replay import Log

__all__ = (
    "FPGAClock",
    "IvyRobot",
    "as_commands2",
    "from_commands2",
    "ignoring_disable",
    "runs_when_disabled",
)

_IGNORING_DISABLE: weakref.WeakSet[Command] = weakref.WeakSet()


# -- running when disabled -------------------------------------------------------------------------


def ignoring_disable(cmd: Command) -> Command:
    """A copy of ``cmd`` that keeps running while the robot is disabled (commands2's
    ``ignoringDisable(True)``).

    [`IvyRobot`][ivy_async.robotpy.IvyRobot] ends every other run when the robot is disabled, and
    keeps the others from running while it stays disabled:

        reset_pose = ignoring_disable(instant(drivetrain.reset_odometry).named("reset pose"))
        self.scheduler.bind(pad.start).rise(reset_pose)     # works while disabled too

    The mark belongs to the command that is scheduled: put it on the composition, not on one of
    its children.
    """
    check_command(cmd, "ignoring_disable")
    marked = cmd.named(cmd.name)  # a new command object: the original still stops when disabled
    _IGNORING_DISABLE.add(marked)
    return marked


def runs_when_disabled(cmd: Command) -> bool:
    """True if ``cmd`` was made by [`ignoring_disable`][ivy_async.robotpy.ignoring_disable] (or
    wraps a commands2 command whose ``runsWhenDisabled()`` is true)."""
    check_command(cmd, "runs_when_disabled")
    return cmd in _IGNORING_DISABLE


# -- commands2 commands under ivy_async -----------------------------------------------------------

_ACTIVE: weakref.WeakSet[commands2.Command] = weakref.WeakSet()


def from_commands2(
    cmd: commands2.Command,
    *,
    priority: int | None = None,
    interrupted: InterruptedBehavior = InterruptedBehavior.END,
    blocked: BlockedBehavior = BlockedBehavior.CANCEL,
    conflict: ConflictBehavior = ConflictBehavior.OVERRIDE,
) -> Command:
    """Any ``commands2.Command`` as an ivy_async command (a built command calling its methods).

    - ``initialize()`` in the start segment; at every following tick ``execute()`` and then
      ``isFinished()``; when that is true, the run finishes.
    - ``end(interrupted)`` exactly once, at the run's terminal end: ``end(False)`` when it
      finished, ``end(True)`` when it was interrupted, cancelled or failed.
    - Suspended (``interrupted=InterruptedBehavior.SUSPEND``): no method is called at all until it
      resumes, and then ``execute()`` continues at the next tick (no second ``initialize()``, and
      no ``end`` at the suspension: commands2 commands know no pause).
    - Requirements: ``getRequirements()`` at wrap time, the subsystem objects themselves. Name:
      ``getName()``.
    - ``priority`` defaults to 0, or to 1 when ``getInterruptionBehavior()`` is
      ``kCancelIncoming``: "nobody may interrupt me" becomes "commands of the ordinary priority
      are rejected (or queue) while I run"; a higher priority still takes over.
    - ``runsWhenDisabled()`` true marks the result as
      [`ignoring_disable`][ivy_async.robotpy.ignoring_disable] does.

    ::

        raise_arm = from_commands2(RaiseArm(arm, 90))
        sched.bind(pad.a).rise(raise_arm)
        climb = from_commands2(Climb(arm), priority=2, interrupted=InterruptedBehavior.SUSPEND)

    A commands2 command object keeps its own state, so it runs in one place at a time: starting it
    while another run of it, or commands2's scheduler, is running it fails that start.
    """
    if not isinstance(cmd, commands2.Command):
        raise IvyTypeError(
            f"from_commands2: expected a commands2.Command, got {cmd!r} ({type(cmd).__name__})"
        )
    name = cmd.getName()
    if priority is None:
        incoming = cmd.getInterruptionBehavior() is commands2.InterruptionBehavior.kCancelIncoming
        priority = 1 if incoming else 0
    wrapped = _FromCommands2(
        cmd,
        name=name,
        requires=tuple(cmd.getRequirements()),
        priority=priority,
        interrupted=interrupted,
        blocked=blocked,
        conflict=conflict,
    )
    if cmd.runsWhenDisabled():
        _IGNORING_DISABLE.add(wrapped)
    return wrapped


class _FromCommands2(Command):
    """The class API does the work: each run gets its own shallow copy, so ``_owns`` is per run
    (a run refused at its start must not end the commands2 command another run is driving)."""

    def __init__(self, cmd: commands2.Command, **options: Any) -> None:
        super().__init__(**options)
        self.commands2_command = cmd
        self._owns = False

    def start(self) -> None:
        cmd = self.commands2_command
        if cmd in _ACTIVE:
            raise IvyError(
                f"{self.name}: this commands2 command is already running in another ivy_async "
                "run; a commands2 command object keeps its own state, so wrap a second instance"
            )
        if commands2.CommandScheduler.getInstance().isScheduled(cmd):
            raise IvyError(
                f"{self.name}: this commands2 command is scheduled on commands2's "
                "CommandScheduler; run it in one scheduler at a time"
            )
        _ACTIVE.add(cmd)
        self._owns = True
        cmd.initialize()  # type: ignore[no-untyped-call]  # commands2 leaves it unannotated

    def execute(self) -> None:
        self.commands2_command.execute()  # type: ignore[no-untyped-call]

    def done(self) -> bool:
        return bool(self.commands2_command.isFinished())

    def end(self, condition: EndCondition) -> None:
        if condition is EndCondition.SUSPENDED or not self._owns:
            return
        self._owns = False
        _ACTIVE.discard(self.commands2_command)
        self.commands2_command.end(condition is not EndCondition.NATURALLY)


# -- ivy_async commands under commands2 -----------------------------------------------------------


class _IvyCommand(commands2.Command):
    """An ivy_async command as a commands2 command (what ``as_commands2`` makes)."""

    def __init__(self, cmd: Command, scheduler: SyncScheduler) -> None:
        super().__init__()  # type: ignore[no-untyped-call]  # commands2 leaves it unannotated
        self.ivy_command = cmd
        self.scheduler = scheduler
        self.run: Run | None = None
        self._started_it = False
        self.setName(cmd.name)
        self.addRequirements(*(r for r in cmd.requires if isinstance(r, commands2.Subsystem)))

    def initialize(self) -> None:
        self._started_it = self.scheduler.run_of(self.ivy_command) is None
        self.run = self.scheduler.schedule(self.ivy_command)

    def isFinished(self) -> bool:
        return self.run is None or self.run.done

    def end(self, interrupted: bool) -> None:
        run, self.run = self.run, None
        if (
            interrupted
            and run is not None
            and self._started_it
            and not run.done
            and not self.scheduler.closed
        ):
            self.scheduler.cancel(run)

    def runsWhenDisabled(self) -> bool:
        return runs_when_disabled(self.ivy_command)


def as_commands2(cmd: Command, scheduler: SyncScheduler) -> commands2.Command:
    """An ivy_async command (coroutine, built or composition) as a ``commands2.Command``.

    ``initialize()`` schedules ``cmd`` on ``scheduler``; ``isFinished()`` is true once that run is
    done (at once if it was rejected); ``end(True)`` cancels the run if it is still live and this
    wrapper started it (a run that was already live is left alone, as ``proxy()`` does). Its
    commands2 requirements are those of ``cmd``'s requirements that are ``commands2.Subsystem``
    objects. So a robot keeps its ``CommandScheduler`` and button bindings:

        controller.a().whileTrue(as_commands2(raise_arm, self.scheduler))

    The ivy run is ticked by ``scheduler`` (by [`IvyRobot`][ivy_async.robotpy.IvyRobot], after
    commands2's scheduler), so a run that ends in a tick is seen finished by commands2 in the next
    loop.
    """
    check_command(cmd, "as_commands2")
    if not isinstance(scheduler, SyncScheduler):
        raise IvyTypeError(
            f"as_commands2({cmd.name}): scheduler must be a SyncScheduler (commands2 runs in "
            f"plain calls), got {scheduler!r} ({type(scheduler).__name__})"
        )
    return _IvyCommand(cmd, scheduler)


# -- the robot -------------------------------------------------------------------------------------


class FPGAClock:
    """The robot's clock, ``wpilib.Timer.getFPGATimestamp()``: simulated time in simulation, so
    pausing and stepping the simulator steps the commands' timers too.

    >>> sched = SyncScheduler(clock=FPGAClock())          # doctest: +SKIP
    """

    def now(self) -> float:
        """Seconds since the robot program started (simulated in simulation)."""
        return float(wpilib.Timer.getFPGATimestamp())

    async def sleep_until(self, deadline: float) -> None:
        """Sleep until ``deadline`` (used only by a periodic ``Scheduler``)."""
        await anyio.sleep(max(0.0, deadline - self.now()))


_NOT_YET = (
    "IvyRobot.scheduler exists once the robot loop starts: make commands, bindings and defaults "
    "in robotInit() (it runs in the robot loop's thread, where the scheduler lives), not in "
    "__init__"
)


class IvyRobot(wpilib.TimedRobot):
    """A ``TimedRobot`` whose commands run on ivy_async: ``self.scheduler`` is ticked every loop.

    ::

        class Robot(IvyRobot):
            def robotInit(self) -> None:
                self.arm = Arm()
                self.scheduler.set_default(self.arm, hold_arm)
                self.scheduler.bind(self.gamepad.a).rise(raise_arm)
                self.autonomous_mode.rise_to_fall(auto_routine)   # through autonomous

    What it wires, once per loop, in this order:

    1. your ``robotPeriodic()`` and the mode's ``...Init``/``...Periodic`` (WPILib calls them);
    2. commands2's ``CommandScheduler.run()`` (unless ``uses_commands2 = False``): commands2
       subsystems' ``periodic()``, its triggers, its commands;
    3. ``self.scheduler.tick()``: ivy subsystems' ``periodic()``, bindings, defaults, commands.

    Like commands2's ``TimedCommandRobot``, the tick runs as a ``TimedRobot`` periodic callback
    5 ms after ``robotPeriodic``, so it does not depend on your overrides calling ``super()``.

    Disabled: on the first tick of a disabled robot every live run ends (its end hooks stop the
    motors), queued and suspended runs included. While the robot stays disabled no default is
    scheduled, what a binding schedules ends before it begins, and what your code schedules ends
    at the next tick; only commands made by
    [`ignoring_disable`][ivy_async.robotpy.ignoring_disable] (or wrapped commands2 commands that
    run when disabled) are left alone. Nothing resumes on enabling.

    The scheduler is made when the robot loop starts and closed when it ends (every run ends with
    its hooks); options: ``clock`` (default [`FPGAClock`][ivy_async.robotpy.FPGAClock]),
    ``hook_timeout``, ``propagate_failures``, as for
    [`SyncScheduler`][ivy_async.sync.SyncScheduler].

    ``log``: a [`replay.record`][ivy_async.replay.record] or
    [`replay.replay`][ivy_async.replay.replay] log. The robot then runs its loop itself (as
    AdvantageKit's ``LoggedRobot`` does): ``log.cycle()`` at the top of every loop, before any
    of your code; the driver station's state and joysticks logged as the inputs
    ``DriverStation`` (replaying: fed back to WPILib's simulated driver station); the scheduler
    on ``log.clock`` with every decision in the log. Replaying, the loop runs the log's cycles
    as fast as it can and returns at its end. ``addPeriodic`` callbacks do not run in that loop.
    """

    uses_commands2: ClassVar[bool] = True
    """Run commands2's ``CommandScheduler`` before each tick (its ``periodic()`` calls, triggers
    and commands); with nothing registered there it costs a few microseconds. Set it to False in
    a robot that uses no commands2 at all."""

    scheduler_offset: ClassVar[float] = 0.005
    """Seconds after ``robotPeriodic`` at which the tick runs (commands2 uses 5 ms too)."""

    def __init__(
        self,
        period: float = 0.02,
        *,
        clock: Clock | None = None,
        hook_timeout: float = 1.0,
        propagate_failures: bool = False,
        log: Log | None = None,
    ) -> None:
        super().__init__(period)
        # -- replay: the log given, or the one `python -m ivy_async.replay` replays.
        self._ivy_log = _logged.log_for_robot(log, clock)
        self._ivy_logged_loop: _logged.LoggedLoop | None = None
        if self._ivy_log is not None:
            clock = self._ivy_log.clock
            self._ivy_logged_loop = _logged.LoggedLoop(self, self._ivy_log, self._ivy_loop)
        self._ivy_options: dict[str, object] = {
            "clock": clock if clock is not None else FPGAClock(),
            "hook_timeout": hook_timeout,
            "propagate_failures": propagate_failures,
        }
        self._ivy_scheduler: SyncScheduler | None = None
        self._mode_bindings: dict[str, Binding] = {}
        if self._ivy_logged_loop is None:
            self.addPeriodic(self._ivy_loop, period, self.scheduler_offset)

    @property
    def scheduler(self) -> SyncScheduler:
        """The robot's [`SyncScheduler`][ivy_async.sync.SyncScheduler], from the loop's start."""
        if self._ivy_scheduler is None:
            raise IvyError(_NOT_YET)
        return self._ivy_scheduler

    # -- mode bindings ---------------------------------------------------------------------------

    def _mode(self, name: str, pred: Callable[[], bool]) -> Binding:
        binding = self._mode_bindings.get(name)
        if binding is None:
            if self._ivy_logged_loop is not None:  # replay: the mode the cycle logged
                pred = self._ivy_logged_loop.mode(name)
            binding = self._mode_bindings[name] = self.scheduler.bind(pred)
        return binding

    @property
    def autonomous_mode(self) -> Binding:
        """A binding true while autonomous is enabled: ``.rise_to_fall(auto)`` runs ``auto`` for
        the length of autonomous (ended when teleop starts or the robot is disabled)."""
        return self._mode("autonomous", self.isAutonomousEnabled)

    @property
    def teleop_mode(self) -> Binding:
        """A binding true while teleop is enabled (``.rise(cmd)`` is a ``teleopInit`` command)."""
        return self._mode("teleop", self.isTeleopEnabled)

    @property
    def test_mode(self) -> Binding:
        """A binding true while test mode is enabled."""
        return self._mode("test", self.isTestEnabled)

    @property
    def disabled_mode(self) -> Binding:
        """A binding true while the robot is disabled; what it schedules must be made by
        [`ignoring_disable`][ivy_async.robotpy.ignoring_disable], or it ends before it begins."""
        return self._mode("disabled", self.isDisabled)

    # -- the loop --------------------------------------------------------------------------------

    def startCompetition(self) -> None:
        self._ivy_scheduler = SyncScheduler(**self._ivy_options)  # type: ignore[arg-type]
        wired = wiring(self._ivy_scheduler.scheduler)
        wired.defaults_paused = self._ivy_disabled
        wired.after_defaults.append(self._disabled_gate)
        try:
            logged = self._ivy_logged_loop  # replay: a replayed log runs its own loop
            if logged is None or not logged.replay(self._ivy_scheduler):
                super().startCompetition()
            else:  # TimedRobot's loop never ran: stop its notifier (it would hold up simulation)
                super().endCompetition()
        finally:
            # The loop is over: every command ends, and its end hook stops its motors.
            self._ivy_scheduler.close()

    def _ivy_disabled(self) -> bool:
        logged = self._ivy_logged_loop  # replay: the mode the cycle logged
        return self.isDisabled() if logged is None else logged.mode("disabled")()

    def endCompetition(self) -> None:
        if self._ivy_logged_loop is not None:  # replay: stop the log's loop
            self._ivy_logged_loop.stop()
        super().endCompetition()

    def robotInit(self) -> None:
        """Robot-wide setup; ``self.scheduler`` exists here. Override it (no ``super()`` needed)."""

    def _ivy_loop(self) -> None:
        if self.uses_commands2:
            commands2.CommandScheduler.getInstance().run()
        self.scheduler.tick()

    def _disabled_gate(self) -> None:
        if not self._ivy_disabled():
            return
        snapshot = self.scheduler.scheduler.snapshot()
        # Waiting runs first, so that ending a holder starts or resumes none of them.
        for entry in (*snapshot.queued, *snapshot.suspended, *snapshot.running):
            run = entry.run
            if run is not None and not run.done and run.command not in _IGNORING_DISABLE:
                self.scheduler.scheduler.cancel(run)
