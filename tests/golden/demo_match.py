"""The demo's scripted match as a replayable robot program: the golden-log example.

The demo robot (``ivy_async.examples.demo``) reads its sensors straight from its simulated
parts. Here the same robot and the same commands run behind an IO layer: each cycle the
"hardware" (the physics and the scripted driver) fills one inputs object per part, the log
records it (or, replaying, overwrites it), and only then are the values handed to the robot's
model, so the commands see exactly what was logged. ``demo_match.wpilog`` beside this file is a
recording of it; ``tests/test_replay_golden.py`` replays it in CI and asserts no divergence.

Regenerate the log after a deliberate behaviour change (and review the diff of decisions
``python -m ivy_async.replay`` prints first):

    python -m tests.golden.demo_match tests/golden/demo_match.wpilog
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import anyio

from ivy_async import Scheduler
from ivy_async.examples.demo import (
    CAMERA_UNPLUGGED_AT,
    MATCH_LENGTH,
    PERIOD,
    SCRIPT,
    Commands,
    Robot,
    bind_gamepad,
    build_commands,
)
from ivy_async.gamepad import Gamepad
from ivy_async.replay import Log, inputs, record
from ivy_async.testing import VirtualClock

__all__ = ["GOLDEN", "program"]

GOLDEN = Path(__file__).with_name("demo_match.wpilog")
"""The recorded match."""

_BUTTONS = ("a", "b", "x", "y", "dpad_down", "right_bumper")


@inputs
class GamepadInputs:
    """What the driver's gamepad reads."""

    left_y: float = 0.0
    right_x: float = 0.0
    buttons: tuple[bool, ...] = (False,) * len(_BUTTONS)


@inputs
class DrivetrainInputs:
    """The drivetrain's encoders and gyro."""

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    speed: float = 0.0
    turn_rate: float = 0.0


@inputs
class MechanismInputs:
    """The arm's angle, the flywheel's speed, the camera's link."""

    arm_angle: float = 0.0
    shooter_rpm: float = 0.0
    notes: int = 0
    camera_connected: bool = True


class _Hardware:
    """The simulated world the recording ran against: the physics and the scripted driver."""

    def __init__(self, robot: Robot) -> None:
        self.robot = robot
        self.pad = Gamepad()
        self.script = list(SCRIPT)

    def read(
        self, now: float, pad: GamepadInputs, dt: DrivetrainInputs, m: MechanismInputs
    ) -> None:
        while self.script and self.script[0][0] <= now + 1e-9:
            self.pad.update(self.script.pop(0)[2])
        pad.left_y = self.pad.value("left_y")
        pad.right_x = self.pad.value("right_x")
        pad.buttons = tuple(self.pad.pressed(b) for b in _BUTTONS)
        r = self.robot
        dt.x, dt.y, dt.heading = r.drivetrain.x, r.drivetrain.y, r.drivetrain.heading
        dt.speed, dt.turn_rate = r.drivetrain.speed, r.drivetrain.turn_rate
        m.arm_angle, m.shooter_rpm, m.notes = r.arm.angle, r.shooter.rpm, r.shooter.notes
        m.camera_connected = now < CAMERA_UNPLUGGED_AT - 1e-9


def _apply(
    robot: Robot, pad: Gamepad, gp: GamepadInputs, dt: DrivetrainInputs, m: MechanismInputs
) -> None:
    """Hand the (logged) inputs to the robot's model: the only place the commands read from."""
    pad.update(
        {"left_y": gp.left_y, "right_x": gp.right_x, **dict(zip(_BUTTONS, gp.buttons, strict=True))}
    )
    d = robot.drivetrain
    d.x, d.y, d.heading, d.speed, d.turn_rate = dt.x, dt.y, dt.heading, dt.speed, dt.turn_rate
    robot.arm.angle, robot.shooter.rpm, robot.shooter.notes = m.arm_angle, m.shooter_rpm, m.notes
    robot.camera.connected = m.camera_connected


async def program(
    log: Log,
    *,
    change: Callable[[Commands], Commands] | None = None,
    match_length: float = MATCH_LENGTH,
) -> None:
    """The match: one cycle per 20 ms loop, inputs first, then the tick, then the outputs.

    ``change`` edits the commands before they are bound (a test's deliberate change).
    """
    robot = Robot()
    hardware = _Hardware(Robot())  # the world as it was; the robot model below sees only inputs
    pad = Gamepad()
    cmds = build_commands(robot, pad)
    if change is not None:
        cmds = change(cmds)
    gp, dt, m = GamepadInputs(), DrivetrainInputs(), MechanismInputs()
    log.metadata("robot", "ivy_async demo")
    async with Scheduler(period=None, clock=log.clock) as sched:
        log.attach(sched)
        bind_gamepad(sched, pad, robot, cmds)
        start = sched.time
        while log.cycle():
            now = sched.time - start
            if now >= match_length - 1e-9:
                break
            hardware.read(now, gp, dt, m)
            log.inputs("Gamepad", gp)
            log.inputs("Drivetrain", dt)
            log.inputs("Mechanisms", m)
            _apply(robot, pad, gp, dt, m)
            await sched.tick()
            log.output("Drivetrain/forward", robot.drivetrain._forward)
            log.output("Drivetrain/turn", robot.drivetrain._turn)
            log.output("Arm/power", robot.arm.power)
            log.output("Shooter/target_rpm", robot.shooter.target_rpm)
            # The world moves on (recording): its motors follow what the commands asked for.
            _drive_world(hardware.robot, robot)
            hardware.robot.simulate(PERIOD)
            await log.clock.sleep_until(sched.time + PERIOD)


def _drive_world(world: Robot, robot: Robot) -> None:
    world.drivetrain.drive(robot.drivetrain._forward, robot.drivetrain._turn)
    world.arm.power = robot.arm.power
    world.shooter.target_rpm = robot.shooter.target_rpm
    world.shooter.notes = robot.shooter.notes


def record_golden(path: str | Path = GOLDEN) -> Path:
    """Record the match to ``path`` (on a virtual clock, so it takes well under a second)."""

    async def main() -> None:
        with record(path, clock=VirtualClock()) as log:
            await program(log)

    anyio.run(main)
    return Path(path)


if __name__ == "__main__":  # pragma: no cover - the regeneration command above
    print(record_golden(sys.argv[1] if len(sys.argv) > 1 else GOLDEN))
