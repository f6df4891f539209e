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
tick like any built command's functions. While both schedulers run, a ``commands2.Subsystem`` has
one owner: a commands2 command holding it holds it in ivy_async too, and an ivy_async run holding
it holds it in commands2 too, so each newcomer meets the holder under its own scheduler's rules.
"""

from __future__ import annotations

import logging
import os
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

from . import _subsystem, gamepad
from ._bindings import Binding, wiring
from ._clock import Clock
from ._command import Command, check_command
from ._context import Context
from ._enums import BlockedBehavior, ConflictBehavior, EndCondition, InterruptedBehavior
from ._errors import IvyError, IvyTypeError
from ._run import Run
from ._scheduler import Scheduler
from ._validate import on_behalf_of, pass_through_frames_of, user_location
from .gamepad import Gamepad
from .replay import _robot as _logged
from .sync import SyncScheduler, robot_scheduler, robot_tick, start_robot_scheduler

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

logger = logging.getLogger("ivy_async")

# commands2 calls a wrapper's initialize() from its own scheduler: the user's line is past it.
pass_through_frames_of(os.path.dirname(os.path.abspath(commands2.__file__)))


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
        self._made_at = user_location()  # its runs are "scheduled at" the as_commands2 call
        self.setName(cmd.name)
        self.addRequirements(*(r for r in cmd.requires if isinstance(r, commands2.Subsystem)))

    def initialize(self) -> None:
        self._started_it = self.scheduler.run_of(self.ivy_command) is None
        outer = on_behalf_of(self._made_at)
        try:
            self.run = self.scheduler.schedule(self.ivy_command)
        finally:
            on_behalf_of(outer)
        _WRAPPED.add(self.ivy_command)  # this wrapper holds its subsystems in commands2 already

    def isFinished(self) -> bool:
        return self.run is None or self.run.done

    def end(self, interrupted: bool) -> None:
        _WRAPPED.discard(self.ivy_command)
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


# -- one owner per commands2 subsystem, across both schedulers ------------------------------------

# Commands whose run a scheduled as_commands2 wrapper drives (it holds their subsystems in
# commands2 itself).
_WRAPPED: weakref.WeakSet[Command] = weakref.WeakSet()


class _Claim(commands2.Command):
    """An ivy_async run's hold on commands2 subsystems, as commands2 sees it."""

    def __init__(self, bridge: _Claims, run: Run, subsystems: list[commands2.Subsystem]) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self.bridge = bridge
        self.ivy_run = run
        self.withdrawn = False  # the bridge itself is ending it: the run is not to be touched
        self.setName(f"{run.command.name} (ivy_async)")
        self.addRequirements(*subsystems)

    def isFinished(self) -> bool:
        return self.ivy_run.done

    def getInterruptionBehavior(self) -> commands2.InterruptionBehavior:
        # The mirror of from_commands2's rule: priority 1 or more is "nobody interrupts me".
        if self.ivy_run.command.priority >= 1:
            return commands2.InterruptionBehavior.kCancelIncoming
        return commands2.InterruptionBehavior.kCancelSelf

    def runsWhenDisabled(self) -> bool:
        return runs_when_disabled(self.ivy_run.command)

    def end(self, interrupted: bool) -> None:
        self.bridge.claim_ended(self, interrupted)


class _Claims:
    """Keeps one owner per ``commands2.Subsystem`` when an ``IvyRobot`` runs both schedulers.

    - A commands2 command that requires commands2 subsystems holds them in ivy_async too, as a
      holder run named ``"<name> (commands2)"``, of priority 1 if its interruption behaviour is
      ``kCancelIncoming``, else 0: ivy_async commands scheduled later follow ivy_async's rules
      against it (a higher priority, or an equal one with ``OVERRIDE``, takes over and commands2
      cancels its command; a lower one is rejected or queues).
    - An ivy_async run that holds commands2 subsystems holds them in commands2 too, as a command
      named ``"<name> (ivy_async)"``, ``kCancelIncoming`` if its priority is 1 or more, else
      ``kCancelSelf``: commands2 commands scheduled later follow commands2's rules against it
      (interrupting it cancels the ivy_async run, with its end hooks), and commands2's default
      command of the subsystem waits.

    Commands2 commands are seen through commands2's own init/finish/interrupt callbacks, ivy_async
    runs through the holders of the commands2 subsystems after each tick.
    """

    def __init__(self, sync: SyncScheduler) -> None:
        self._sync = sync
        self._c2: commands2.CommandScheduler | None = None
        self._started: list[commands2.Command] = []
        self._ended: list[commands2.Command] = []
        self._holders: dict[commands2.Command, Command] = {}  # commands2 command -> its ivy holder
        self._claims: dict[Run, _Claim] = {}  # ivy run -> its commands2 claim
        self._seen: dict[commands2.Subsystem, None] = {}  # the commands2 subsystems known
        self._registered = 0  # how many commands2 had registered when last looked

    # -- commands2's side, seen from ivy_async -----------------------------------------------

    def watch(self) -> commands2.CommandScheduler:
        """Follow commands2's scheduler (again, if a test made a new one): before it runs."""
        c2 = commands2.CommandScheduler.getInstance()
        if c2 is not self._c2:  # first loop, or a test reset commands2's singleton
            self._c2 = c2
            self._started.clear()
            self._ended.clear()
            self._holders.clear()
            self._claims.clear()
            # Weakly: commands2's scheduler is a process-wide singleton, and would keep this
            # robot's scheduler (and its subsystems' hardware) alive after the robot is gone.
            me = weakref.ref(self)

            def started(cmd: commands2.Command) -> None:
                claims = me()
                if claims is not None:
                    claims._on_start(cmd)

            def ended(cmd: commands2.Command) -> None:
                claims = me()
                if claims is not None:
                    claims._on_end(cmd)

            c2.onCommandInitialize(started)
            c2.onCommandFinish(ended)
            c2.onCommandInterrupt(ended)
        return c2

    def _on_start(self, cmd: commands2.Command) -> None:
        if not isinstance(cmd, (_Claim, _IvyCommand)) and self._subsystems_of(cmd):
            self._started.append(cmd)

    def _on_end(self, cmd: commands2.Command) -> None:
        if cmd in self._holders or cmd in self._started:
            self._ended.append(cmd)

    def _subsystems_of(self, cmd: commands2.Command) -> list[commands2.Subsystem]:
        found = [r for r in cmd.getRequirements() if isinstance(r, commands2.Subsystem)]
        self._seen.update(dict.fromkeys(found))
        return found

    def before_tick(self) -> None:
        """commands2's claims since the last loop become (or stop being) ivy_async holders."""
        c2 = self._c2
        if c2 is None or not (self._started or self._ended):
            return
        started, self._started = self._started, []
        ended, self._ended = self._ended, []
        for cmd in ended:
            holder = self._holders.pop(cmd, None)
            if holder is not None:
                self._sync.cancel(holder)
        for cmd in started:
            if cmd in ended or not c2.isScheduled(cmd):
                continue
            self._hold_for(c2, cmd)

    def _hold_for(self, c2: commands2.CommandScheduler, cmd: commands2.Command) -> None:
        subsystems = self._subsystems_of(cmd)
        incoming = cmd.getInterruptionBehavior() is commands2.InterruptionBehavior.kCancelIncoming

        async def hold(ctx: Context) -> None:
            while True:
                await ctx.tick()

        def on_end(condition: EndCondition) -> None:
            # Displaced in ivy_async (not ended because commands2 ended it): commands2 lets go.
            if self._holders.get(cmd) is holder:
                del self._holders[cmd]
                if c2.isScheduled(cmd):
                    c2.cancel(cmd)

        holder = Command(
            hold,
            name=f"{cmd.getName()} (commands2)",
            requires=tuple(subsystems),
            priority=1 if incoming else 0,
            on_end=on_end,
        )
        if cmd.runsWhenDisabled():
            _IGNORING_DISABLE.add(holder)
        self._holders[cmd] = holder
        run = self._sync.schedule(holder)
        if not run.state.live:
            by = run.blocked_by
            logger.warning(
                "commands2 command %r was cancelled: it requires %s, held in ivy_async by %r "
                "(priority %d), which commands2's scheduler did not know of",
                cmd.getName(),
                ", ".join(s.getName() for s in subsystems),
                by.command.name if by is not None else "another command",
                by.command.priority if by is not None else 0,
            )

    # -- ivy_async's side, seen from commands2 -----------------------------------------------

    def after_tick(self) -> None:
        """ivy_async runs holding commands2 subsystems claim them in commands2 too."""
        c2 = self._c2
        if c2 is None:
            return
        subsystems = getattr(c2, "_subsystems", None)  # commands2's registered subsystems
        if subsystems and len(subsystems) != self._registered:
            self._registered = len(subsystems)
            self._seen.update(dict.fromkeys(subsystems))
        held: dict[Run, list[commands2.Subsystem]] = {}
        holders = set(self._holders.values())
        for subsystem in self._seen:
            run = self._sync.holder(subsystem)
            if run is not None and run.command not in holders and run.command not in _WRAPPED:
                held.setdefault(run, []).append(subsystem)
        for run, claim in list(self._claims.items()):
            if set(held.get(run, ())) != claim.getRequirements() and run in self._claims:
                self._withdraw(c2, run)
        for run, parts in held.items():
            if run not in self._claims:
                self._claim(c2, run, parts)

    def _claim(
        self, c2: commands2.CommandScheduler, run: Run, parts: list[commands2.Subsystem]
    ) -> None:
        claim = self._claims[run] = _Claim(self, run, parts)
        rivals = {c2.requiring(part) for part in parts} - {None}
        c2.schedule(claim)
        if not c2.isScheduled(claim):  # a kCancelIncoming commands2 command holds one of them
            del self._claims[run]
            logger.warning(
                "ivy_async command %r was cancelled: it requires %s, held in commands2 by %s "
                "(kCancelIncoming)",
                run.command.name,
                ", ".join(part.getName() for part in parts),
                ", ".join(repr(rival.getName()) for rival in rivals if rival is not None),
            )
            self._sync.cancel(run)

    def _withdraw(self, c2: commands2.CommandScheduler, run: Run) -> None:
        claim = self._claims.pop(run)
        claim.withdrawn = True
        c2.cancel(claim)

    def claim_ended(self, claim: _Claim, interrupted: bool) -> None:
        """commands2 ended ``claim``: interrupted by a commands2 command, the ivy run ends too."""
        run = claim.ivy_run
        if self._claims.get(run) is claim:
            del self._claims[run]
        if claim.withdrawn or not interrupted or run.done or self._sync.closed:
            return
        self._sync.cancel(run)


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


class IvyRobot(wpilib.TimedRobot):
    """A ``TimedRobot`` whose commands run on ivy_async: ``self.scheduler`` is ticked every loop.

    ::

        class Robot(IvyRobot):
            def __init__(self) -> None:
                super().__init__()
                self.arm = Arm()                      # an ivy Subsystem registers itself here
                self.pad = Gamepad.from_xbox_controller(wpilib.XboxController(0))  # polled for you
                self.arm.set_default(hold_arm)
                self.scheduler.bind(self.pad.a).rise(raise_arm)
                self.autonomous_mode.rise_to_fall(auto_routine)   # through autonomous

    What it wires, once per loop, in this order:

    1. your ``robotPeriodic()`` and the mode's ``...Init``/``...Periodic`` (WPILib calls them);
    2. every [`Gamepad`][ivy_async.gamepad.Gamepad] with a source made while the robot is built
       or runs is polled;
    3. commands2's ``CommandScheduler.run()`` (unless ``uses_commands2 = False``): commands2
       subsystems' ``periodic()``, its triggers, its commands;
    4. ``self.scheduler.tick()``: ivy subsystems' ``periodic()``, bindings, defaults, commands.

    Like commands2's ``TimedCommandRobot``, the tick runs as a ``TimedRobot`` periodic callback
    5 ms after ``robotPeriodic``, so it does not depend on your overrides calling ``super()``.
    The robot ticks its scheduler itself: a ``self.scheduler.tick()`` of yours raises, rather
    than running every command twice per loop.

    ``self.scheduler`` works from the constructor on (WPILib's advice is to set a robot up in
    ``__init__``; ``robotInit`` works too): bindings, defaults and subsystems made there are
    kept, and the scheduler starts in the robot loop's own thread when the loop starts (so
    scheduling a command waits for ``robotInit`` or a mode's ``...Init``). An ivy
    [`Subsystem`][ivy_async.Subsystem] made while the robot is being built or runs registers
    itself with its scheduler, as commands2 subsystems do.

    Disabled: on the first tick of a disabled robot every live run ends (its end hooks stop the
    motors), queued and suspended runs included. While the robot stays disabled no default is
    scheduled, what a binding schedules ends before it begins, and what your code schedules ends
    at the next tick; only commands made by
    [`ignoring_disable`][ivy_async.robotpy.ignoring_disable] (or wrapped commands2 commands that
    run when disabled) are left alone. Nothing resumes on enabling.

    The scheduler is closed when the robot loop ends (every run ends with its hooks); options:
    ``clock`` (default [`FPGAClock`][ivy_async.robotpy.FPGAClock]), ``hook_timeout``,
    ``propagate_failures``, as for [`SyncScheduler`][ivy_async.sync.SyncScheduler]. The
    scheduler and everything it wired reach back to the robot only weakly: a finished robot is
    freed, with its subsystems and their hardware handles (the next test's robot can open the
    same channels).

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
            self._ivy_logged_loop = _logged.LoggedLoop(self, self._ivy_log)
        self._ivy_options: dict[str, object] = {
            "clock": clock if clock is not None else FPGAClock(),
            "hook_timeout": hook_timeout,
            "propagate_failures": propagate_failures,
        }
        sched = self._ivy_scheduler = robot_scheduler(
            f"{type(self).__name__} (an IvyRobot)", **self._ivy_options
        )
        self._mode_bindings: dict[str, Binding] = {}
        self._gamepads: list[Gamepad] = []
        self._claims = _Claims(sched) if self.uses_commands2 else None
        # Everything that the scheduler and WPILib keep reaches the robot weakly: the periodic
        # callback is held by the C++ TimedRobot, a reference that the garbage collector
        # cannot see through, so a strong one would keep a finished robot alive for ever.
        me = weakref.ref(self)
        wired = wiring(sched.scheduler)
        if self._ivy_logged_loop is None:
            wired.defaults_paused = wpilib.DriverStation.isDisabled
        else:  # replay: the mode the cycle logged
            wired.defaults_paused = self._ivy_logged_loop.mode("disabled")
        wired.after_defaults.append(_weakly(me, IvyRobot._disabled_gate))
        if self._ivy_logged_loop is None:
            self.addPeriodic(_weakly(me, IvyRobot._ivy_loop), period, self.scheduler_offset)
        else:
            self._ivy_logged_loop.plug(_weakly(me, IvyRobot._ivy_loop))
        _enter_home(me)

    @property
    def scheduler(self) -> SyncScheduler:
        """The robot's [`SyncScheduler`][ivy_async.sync.SyncScheduler], from ``__init__`` on.

        Bind, set defaults and register subsystems from the constructor on; schedule once the
        loop runs (``robotInit``, a mode's ``...Init``, your commands). The robot ticks it.
        """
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
        return self._mode("autonomous", wpilib.DriverStation.isAutonomousEnabled)

    @property
    def teleop_mode(self) -> Binding:
        """A binding true while teleop is enabled (``.rise(cmd)`` is a ``teleopInit`` command)."""
        return self._mode("teleop", wpilib.DriverStation.isTeleopEnabled)

    @property
    def test_mode(self) -> Binding:
        """A binding true while test mode is enabled."""
        return self._mode("test", wpilib.DriverStation.isTestEnabled)

    @property
    def disabled_mode(self) -> Binding:
        """A binding true while the robot is disabled; what it schedules must be made by
        [`ignoring_disable`][ivy_async.robotpy.ignoring_disable], or it ends before it begins."""
        return self._mode("disabled", wpilib.DriverStation.isDisabled)

    # -- the loop --------------------------------------------------------------------------------

    def startCompetition(self) -> None:
        sched = self._ivy_scheduler
        # in the robot loop's thread, which runs every command from now on
        start_robot_scheduler(sched)
        if self._claims is not None:
            self._claims.watch()  # before robotInit: what it schedules in commands2 is seen
        try:
            logged = self._ivy_logged_loop  # replay: a replayed log runs its own loop
            if logged is None or not logged.replay(self._ivy_scheduler):
                super().startCompetition()
            else:  # TimedRobot's loop never ran: stop its notifier (it would hold up simulation)
                super().endCompetition()
        finally:
            # The loop is over: every command ends, and its end hook stops its motors.
            _leave_home(self)
            sched.close()

    def _ivy_disabled(self) -> bool:
        logged = self._ivy_logged_loop  # replay: the mode the cycle logged
        return self.isDisabled() if logged is None else logged.mode("disabled")()

    def endCompetition(self) -> None:
        if self._ivy_logged_loop is not None:  # replay: stop the log's loop
            self._ivy_logged_loop.stop()
        super().endCompetition()

    def robotInit(self) -> None:
        """Robot-wide setup, once the loop runs (``__init__`` works as well). Override it (no
        ``super()`` needed)."""

    def _ivy_loop(self) -> None:
        for pad in self._gamepads:
            pad.poll()
        claims = self._claims
        if claims is None:
            robot_tick(self._ivy_scheduler)
            return
        claims.watch().run()
        claims.before_tick()
        robot_tick(self._ivy_scheduler)
        claims.after_tick()

    def _disabled_gate(self) -> None:
        if not self._ivy_disabled():
            return
        sched = self._ivy_scheduler.scheduler
        snapshot = sched.snapshot()
        # Waiting runs first, so that ending a holder starts or resumes none of them.
        for entry in (*snapshot.queued, *snapshot.suspended, *snapshot.running):
            run = entry.run
            if run is not None and not run.done and run.command not in _IGNORING_DISABLE:
                sched.cancel(run)


def _weakly(ref: weakref.ref[IvyRobot], method: Callable[[IvyRobot], None]) -> Callable[[], None]:
    """``method(robot)`` while the robot lives; nothing once it is gone."""

    def call() -> None:
        robot = ref()
        if robot is not None:
            method(robot)

    return call


# -- the robot being built or run: where new subsystems register and new gamepads are polled ------

_home_robot: weakref.ref[IvyRobot] | None = None


def _enter_home(ref: weakref.ref[IvyRobot]) -> None:
    global _home_robot
    _home_robot = ref

    def scheduler() -> Scheduler | None:
        robot = ref()
        if robot is None or robot._ivy_scheduler.closed:
            return None
        return robot._ivy_scheduler.scheduler

    def poll(pad: Gamepad) -> None:
        robot = ref()
        if robot is not None and not robot._ivy_scheduler.closed:
            robot._gamepads.append(pad)

    _subsystem.register_new_subsystems_with(scheduler)
    gamepad.poll_new_gamepads_with(poll)


def _leave_home(robot: IvyRobot) -> None:
    global _home_robot
    if _home_robot is not None and _home_robot() is robot:
        _home_robot = None
        _subsystem.register_new_subsystems_with(None)
        gamepad.poll_new_gamepads_with(None)
