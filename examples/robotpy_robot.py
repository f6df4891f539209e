"""A RobotPy robot on ``ivy_async.robotpy.IvyRobot``, half ivy_async and half commands2.

Run it in RobotPy's simulator, or through pyfrc's built-in robot tests (``pip install
'ivy-async[robotpy]'`` brings pyfrc), from this directory::

    python -m robotpy --main robotpy_robot.py sim
    python -m robotpy --main robotpy_robot.py test      # tests/pyfrc_test.py: pyfrc's own tests

``tests/test_robotpy_example.py`` (at the top of the repository) plays a whole match with it.

The robot is what a commands2 team has halfway through moving to ivy_async:

- The arm is still a ``commands2.Subsystem`` and lowering it still a ``commands2.Command``
  class (``LowerArm``), run under ivy_async with ``from_commands2``; raising it and holding it
  are ivy_async commands. One subsystem object arbitrates both kinds.
- The drivetrain is an ivy_async ``Subsystem``; its default drives with the sticks.
- Creeping (half speed while the right bumper is held) is an ivy_async command that commands2's
  own trigger schedules, through ``as_commands2``: the button bindings a team already has keep
  working while the commands behind them move over.
- The other buttons are ivy_async bindings: A raises the arm, B lowers it, Y toggles a spin.
- Autonomous (drive forward for a second, then raise the arm) runs for the length of the
  autonomous period (``autonomous_mode.rise_to_fall``); disabling ends everything.
"""

from __future__ import annotations

import commands2
import wpilib
from commands2.button import CommandXboxController
from wpilib.simulation import EncoderSim

from ivy_async import Command, Context, EndCondition, InterruptedBehavior, Subsystem, command
from ivy_async.gamepad import Gamepad
from ivy_async.robotpy import IvyRobot, as_commands2, from_commands2

ARM_UP = 90.0  # degrees
ARM_DOWN = 0.0
ARM_SPEED = 0.6  # motor output while moving the arm
ARM_DEGREES_PER_SECOND_AT_FULL = 180.0  # the simulated arm's speed at output 1.0


def _clamp(value: float) -> float:
    return max(-1.0, min(1.0, value))


class Drivetrain(Subsystem):
    """Two PWM motor controllers, driven arcade style (an ivy_async subsystem)."""

    def __init__(self) -> None:
        super().__init__(name="drivetrain")
        self.left = wpilib.PWMSparkMax(0)
        self.right = wpilib.PWMSparkMax(1)
        self.right.setInverted(True)

    def arcade(self, forward: float, turn: float) -> None:
        self.left.set(_clamp(forward + turn))
        self.right.set(_clamp(forward - turn))

    def stop(self) -> None:
        self.left.set(0.0)
        self.right.set(0.0)

    def periodic(self) -> None:  # once per tick, before the bindings
        wpilib.SmartDashboard.putNumber("drive left", self.left.get())


class Arm(commands2.Subsystem):
    """One motor and an encoder that reads the arm angle in degrees (still a commands2 one)."""

    def __init__(self) -> None:
        super().__init__()
        self.setName("arm")
        self.motor = wpilib.PWMSparkMax(2)
        self.encoder = wpilib.Encoder(0, 1)

    @property
    def name(self) -> str:  # ivy_async's events, snapshots and traces label a requirement by it
        return self.getName()

    @property
    def angle(self) -> float:
        return self.encoder.getDistance()

    def stop(self) -> None:
        self.motor.set(0.0)

    def periodic(self) -> None:  # commands2's scheduler calls it, just before the ivy tick
        wpilib.SmartDashboard.putNumber("arm angle", self.angle)


class LowerArm(commands2.Command):
    """The team's existing commands2 command, unchanged."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm  # (commands2.Command sets itself up in __new__)
        self.addRequirements(arm)

    def initialize(self) -> None:
        self.arm.motor.set(-ARM_SPEED)

    def isFinished(self) -> bool:
        return self.arm.angle <= ARM_DOWN

    def end(self, interrupted: bool) -> None:
        self.arm.stop()


class Robot(IvyRobot):
    # robotInit (not __init__) is where the scheduler exists: it lives in the robot loop's thread.
    def robotInit(self) -> None:
        sched = self.scheduler
        self.drivetrain = Drivetrain().register(sched)
        self.arm = Arm()
        self.xbox = wpilib.XboxController(0)
        self.gamepad = Gamepad.from_xbox_controller(self.xbox, deadband=0.05)
        self.commands = self._make_commands()
        self.arm_sim = EncoderSim(self.arm.encoder) if self.isSimulation() else None

        cmds, pad = self.commands, self.gamepad
        self.drivetrain.set_default(cmds["drive"])
        sched.set_default(self.arm, cmds["hold arm"])
        sched.bind(pad.a).rise(cmds["raise arm"])
        sched.bind(pad.b).rise(cmds["lower arm"])
        sched.bind(pad.y).toggle_rise(cmds["spin"])
        self.autonomous_mode.rise_to_fall(cmds["autonomous"])
        # commands2's trigger, as the team had it; the command behind it is now ivy_async's.
        self.commands2_controller = CommandXboxController(0)
        self.commands2_controller.rightBumper().whileTrue(as_commands2(cmds["creep"], sched))

    def _make_commands(self) -> dict[str, Command]:
        drivetrain, arm, pad = self.drivetrain, self.arm, self.gamepad

        def stop_drivetrain(condition: EndCondition) -> None:
            drivetrain.stop()

        def stop_arm(condition: EndCondition) -> None:
            arm.stop()

        @command(requires=drivetrain, on_end=stop_drivetrain)
        async def drive(ctx: Context) -> None:
            while True:
                # WPILib sticks read +y *down*: push forward to drive forward.
                drivetrain.arcade(-pad.value("left_y"), pad.value("right_x"))
                await ctx.tick()

        @command(requires=drivetrain, priority=1, on_end=stop_drivetrain)
        async def creep(ctx: Context) -> None:
            while True:
                drivetrain.arcade(-0.5 * pad.value("left_y"), 0.5 * pad.value("right_x"))
                await ctx.tick()

        @command(requires=drivetrain, priority=1, on_end=stop_drivetrain)
        async def spin(ctx: Context) -> None:
            while True:
                drivetrain.arcade(0.0, 0.4)
                await ctx.tick()

        @command(requires=arm, priority=-1, interrupted=InterruptedBehavior.SUSPEND)
        async def hold_arm(ctx: Context) -> None:
            while True:
                arm.motor.set(0.0)
                await ctx.tick()

        @command(requires=arm, on_end=stop_arm)
        async def raise_arm(ctx: Context) -> None:
            arm.motor.set(ARM_SPEED)
            await ctx.wait_until(lambda: arm.angle >= ARM_UP)

        @command(requires=(drivetrain, arm), on_end=stop_drivetrain)
        async def autonomous(ctx: Context) -> None:
            drivetrain.arcade(0.5, 0.0)
            await ctx.sleep(1.0)
            drivetrain.stop()
            await ctx.run(raise_arm)

        return {
            "drive": drive,
            "creep": creep,
            "spin": spin,
            "hold arm": hold_arm.named("hold arm"),
            "raise arm": raise_arm.named("raise arm"),
            "lower arm": from_commands2(LowerArm(arm)),
            "autonomous": autonomous,
        }

    def robotPeriodic(self) -> None:
        # 1. read: the gamepad, before the tick (which runs after this method, every loop).
        self.gamepad.poll()

    # IvyRobot ticks the commands; these only keep WPILib from asking to override them.
    def disabledPeriodic(self) -> None:
        pass

    def autonomousPeriodic(self) -> None:
        pass

    def teleopPeriodic(self) -> None:
        pass

    def _simulationPeriodic(self) -> None:  # RobotPy's name for simulationPeriodic
        # A very simple arm model: the angle moves with the motor output.
        if self.arm_sim is not None:
            step = self.arm.motor.get() * ARM_DEGREES_PER_SECOND_AT_FULL * self.getPeriod()
            self.arm_sim.setDistance(self.arm.angle + step)
