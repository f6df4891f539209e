"""Two Hatchbot robots, on ``IvyRobot``, for the in-process robot tests.

Modelled on RobotPy's command-based examples HatchbotInlined and HatchbotTraditional: a
differential drive (PWM 0-3, encoders on DIO 0-3) and a hatch grabber on a ``DoubleSolenoid``
(CTRE PCM, channels 0 and 1), button bindings, a default drive command and a chooser of
autonomous routines. The one change a team would make is the base class
(``commands2.TimedCommandRobot`` -> ``IvyRobot``); then each moves one command to ivy_async:
the inlined one releases the hatch with an ivy coroutine bound through commands2
(``as_commands2``), the traditional one halves the drive speed with an ivy command bound on the
robot's own scheduler, and grabs the hatch with its commands2 command wrapped by
``from_commands2``.

A channel can be opened only once per process: a robot that is not freed after its test makes
the next test's ``DoubleSolenoid(0, 1)`` fail with "Attempted to reuse an allocated resource".
Imported only by tests that have already skipped when RobotPy is not installed.
"""

from __future__ import annotations

import commands2
import commands2.button
import commands2.cmd
import wpilib
import wpilib.drive

from ivy_async import Context, command
from ivy_async.robotpy import IvyRobot, as_commands2, from_commands2

# -- constants (as in the examples' constants.py) --------------------------------------------------

LEFT_MOTORS = (0, 1)
RIGHT_MOTORS = (2, 3)
LEFT_ENCODER = (0, 1)
RIGHT_ENCODER = (2, 3)
HATCH_SOLENOID = (0, 1)
DISTANCE_PER_PULSE = (0.15 * 3.14159) / 1024
AUTO_DRIVE_DISTANCE = 1.0
AUTO_BACKUP_DISTANCE = 0.5
AUTO_DRIVE_SPEED = 0.5
DRIVER_PORT = 0


# -- subsystems (shared by both robots) ------------------------------------------------------------


class DriveSubsystem(commands2.Subsystem):
    def __init__(self) -> None:
        super().__init__()
        self.left1 = wpilib.PWMSparkMax(LEFT_MOTORS[0])
        self.left2 = wpilib.PWMSparkMax(LEFT_MOTORS[1])
        self.right1 = wpilib.PWMSparkMax(RIGHT_MOTORS[0])
        self.right2 = wpilib.PWMSparkMax(RIGHT_MOTORS[1])
        self.left1.addFollower(self.left2)
        self.right1.addFollower(self.right2)
        self.right1.setInverted(True)
        self.drive = wpilib.drive.DifferentialDrive(self.left1, self.right1)
        self.left_encoder = wpilib.Encoder(*LEFT_ENCODER)
        self.right_encoder = wpilib.Encoder(*RIGHT_ENCODER, True)
        self.left_encoder.setDistancePerPulse(DISTANCE_PER_PULSE)
        self.right_encoder.setDistancePerPulse(DISTANCE_PER_PULSE)
        self.max_output = 1.0

    def arcadeDrive(self, fwd: float, rot: float) -> None:
        self.drive.arcadeDrive(fwd, rot)

    def resetEncoders(self) -> None:
        self.left_encoder.reset()
        self.right_encoder.reset()

    def getAverageEncoderDistance(self) -> float:
        return (self.left_encoder.getDistance() + self.right_encoder.getDistance()) / 2.0

    def setMaxOutput(self, max_output: float) -> None:
        self.max_output = max_output
        self.drive.setMaxOutput(max_output)


class HatchSubsystem(commands2.Subsystem):
    def __init__(self) -> None:
        super().__init__()
        self.hatch_solenoid = wpilib.DoubleSolenoid(
            wpilib.PneumaticsModuleType.CTREPCM, *HATCH_SOLENOID
        )

    def grab(self) -> None:
        self.hatch_solenoid.set(wpilib.DoubleSolenoid.Value.kForward)

    def release(self) -> None:
        self.hatch_solenoid.set(wpilib.DoubleSolenoid.Value.kReverse)

    def grabHatch(self) -> commands2.Command:
        return self.runOnce(self.grab)

    def releaseHatch(self) -> commands2.Command:
        return self.runOnce(self.release)


# -- HatchbotInlined -------------------------------------------------------------------------------


def simple_auto(drive: DriveSubsystem) -> commands2.Command:
    return (
        commands2.FunctionalCommand(
            drive.resetEncoders,
            lambda: drive.arcadeDrive(AUTO_DRIVE_SPEED, 0),
            lambda interrupted: drive.arcadeDrive(0, 0),
            lambda: drive.getAverageEncoderDistance() >= AUTO_DRIVE_DISTANCE,
            drive,
        )
        .withTimeout(3.0)
        .withName("simple auto")
    )


def complex_auto(drive: DriveSubsystem, hatch: HatchSubsystem) -> commands2.Command:
    return commands2.cmd.sequence(
        commands2.FunctionalCommand(
            drive.resetEncoders,
            lambda: drive.arcadeDrive(AUTO_DRIVE_SPEED, 0),
            lambda interrupted: drive.arcadeDrive(0, 0),
            lambda: drive.getAverageEncoderDistance() >= AUTO_DRIVE_DISTANCE,
            drive,
        ).withTimeout(3.0),
        hatch.releaseHatch(),
        commands2.FunctionalCommand(
            drive.resetEncoders,
            lambda: drive.arcadeDrive(-AUTO_DRIVE_SPEED, 0),
            lambda interrupted: drive.arcadeDrive(0, 0),
            lambda: abs(drive.getAverageEncoderDistance()) >= AUTO_BACKUP_DISTANCE,
            drive,
        ).withTimeout(3.0),
    ).withName("complex auto")


class InlinedContainer:
    def __init__(self, robot: IvyRobot) -> None:
        self.drive = DriveSubsystem()
        self.hatch = HatchSubsystem()
        self.driver = commands2.button.CommandPS4Controller(DRIVER_PORT)
        self.chooser: wpilib.SendableChooser = wpilib.SendableChooser()
        self.chooser.setDefaultOption("Simple Auto", simple_auto(self.drive))
        self.chooser.addOption("Complex Auto", complex_auto(self.drive, self.hatch))
        wpilib.SmartDashboard.putData("Autonomous", self.chooser)

        hatch = self.hatch

        # Moved to ivy_async: releasing the hatch, bound through commands2's trigger.
        @command(requires=hatch)
        async def release_hatch(ctx: Context) -> None:
            hatch.release()
            await ctx.tick()

        self.driver.cross().onTrue(self.hatch.grabHatch())
        self.driver.circle().onTrue(as_commands2(release_hatch, robot.scheduler))
        self.driver.R1().onTrue(commands2.cmd.runOnce(lambda: self.drive.setMaxOutput(0.5)))
        self.driver.R1().onFalse(commands2.cmd.runOnce(lambda: self.drive.setMaxOutput(1.0)))
        self.drive.setDefaultCommand(
            commands2.cmd.run(
                lambda: self.drive.arcadeDrive(-self.driver.getLeftY(), -self.driver.getRightX()),
                self.drive,
            )
        )

    def getAutonomousCommand(self) -> commands2.Command:
        return self.chooser.getSelected()  # type: ignore[no-any-return]


class HatchbotInlined(IvyRobot):
    def robotInit(self) -> None:
        self.container = InlinedContainer(self)
        self.autonomous: commands2.Command | None = None

    def autonomousInit(self) -> None:
        self.autonomous = self.container.getAutonomousCommand()
        self.autonomous.schedule()

    def teleopInit(self) -> None:
        if self.autonomous is not None:
            self.autonomous.cancel()

    def disabledPeriodic(self) -> None:
        pass

    def autonomousPeriodic(self) -> None:
        pass

    def teleopPeriodic(self) -> None:
        pass


# -- HatchbotTraditional ---------------------------------------------------------------------------


class GrabHatch(commands2.InstantCommand):
    def __init__(self, hatch: HatchSubsystem) -> None:
        super().__init__(hatch.grab, hatch)


class ReleaseHatch(commands2.InstantCommand):
    def __init__(self, hatch: HatchSubsystem) -> None:
        super().__init__(hatch.release, hatch)


class DefaultDrive(commands2.Command):
    def __init__(self, drive: DriveSubsystem, forward: object, rotation: object) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self.drive = drive
        self.forward = forward
        self.rotation = rotation
        self.addRequirements(drive)

    def execute(self) -> None:
        self.drive.arcadeDrive(self.forward(), self.rotation())  # type: ignore[operator]


class DriveDistance(commands2.Command):
    def __init__(self, inches: float, speed: float, drive: DriveSubsystem) -> None:
        super().__init__()  # type: ignore[no-untyped-call]
        self.distance = inches
        self.speed = speed
        self.drive = drive
        self.addRequirements(drive)

    def initialize(self) -> None:
        self.drive.resetEncoders()
        self.drive.arcadeDrive(self.speed, 0)

    def execute(self) -> None:
        self.drive.arcadeDrive(self.speed, 0)

    def end(self, interrupted: bool) -> None:
        self.drive.arcadeDrive(0, 0)

    def isFinished(self) -> bool:
        return abs(self.drive.getAverageEncoderDistance()) >= self.distance


class ComplexAuto(commands2.SequentialCommandGroup):
    def __init__(self, drive: DriveSubsystem, hatch: HatchSubsystem) -> None:
        super().__init__(
            DriveDistance(AUTO_DRIVE_DISTANCE, AUTO_DRIVE_SPEED, drive),
            ReleaseHatch(hatch),
            DriveDistance(AUTO_BACKUP_DISTANCE, -AUTO_DRIVE_SPEED, drive),
        )


class TraditionalContainer:
    def __init__(self, robot: IvyRobot) -> None:
        self.drive = DriveSubsystem()
        self.hatch = HatchSubsystem()
        self.driver = wpilib.XboxController(DRIVER_PORT)
        self.drive.setDefaultCommand(
            DefaultDrive(self.drive, lambda: -self.driver.getLeftY(), self.driver.getRightX)
        )
        self.chooser: wpilib.SendableChooser = wpilib.SendableChooser()
        self.chooser.setDefaultOption(
            "Simple Auto", DriveDistance(AUTO_DRIVE_DISTANCE, AUTO_DRIVE_SPEED, self.drive)
        )
        self.chooser.addOption("Complex Auto", ComplexAuto(self.drive, self.hatch))
        wpilib.SmartDashboard.putData("Autonomous", self.chooser)

        drive = self.drive

        # Moved to ivy_async: half speed while the right bumper is held, on the robot's bindings.
        @command
        async def halve_drive_speed(ctx: Context) -> None:
            drive.setMaxOutput(0.5)
            try:
                while True:
                    await ctx.tick()
            finally:
                drive.setMaxOutput(1.0)

        sched = robot.scheduler
        sched.bind(self.driver.getAButton).rise(from_commands2(GrabHatch(self.hatch)))
        commands2.button.JoystickButton(self.driver, wpilib.XboxController.Button.kB).onTrue(
            ReleaseHatch(self.hatch)
        )
        sched.bind(self.driver.getRightBumperButton).rise_to_fall(halve_drive_speed)

    def getAutonomousCommand(self) -> commands2.Command:
        return self.chooser.getSelected()  # type: ignore[no-any-return]


class HatchbotTraditional(IvyRobot):
    def robotInit(self) -> None:
        self.container = TraditionalContainer(self)
        self.autonomous: commands2.Command | None = None

    def autonomousInit(self) -> None:
        self.autonomous = self.container.getAutonomousCommand()
        if self.autonomous is not None:
            self.autonomous.schedule()

    def teleopInit(self) -> None:
        if self.autonomous is not None:
            self.autonomous.cancel()

    def disabledPeriodic(self) -> None:
        pass

    def autonomousPeriodic(self) -> None:
        pass

    def teleopPeriodic(self) -> None:
        pass
