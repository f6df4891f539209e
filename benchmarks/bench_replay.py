"""What replay costs: recording a match, the log's size, and replaying it, each beside the same
robot loop with no log, in the same run.

The robot: three subsystems (a four-module swerve drive, an arm, a two-wheel shooter) and the
driver's gamepad, logging **50 input fields** and **10 outputs** per 20 ms cycle, on a scripted
match: the driver drives about half of the time, the arm moves a few times a minute, the shooter
spins up and fires. The sensors read as real ones do: positions and speeds change only while
the part moves, currents carry noise while a motor is powered (0.1 A steps, as CAN motor
controllers report them), temperatures are whole degrees, idle motors read 0. Only changed
values are written, as on a robot.

- ``recording``: process CPU time per cycle of the recorded loop minus that of the same loop
  without a log (a writer thread, had there been one, would count: it is process time).
- ``log size``: bytes of the recording per minute of match.
- ``replay``: process CPU time to replay a 150 s match (7,500 cycles) through the same code,
  reading the log included, as a factor of real time; beside it, the unlogged loop's own time
  for those 7,500 cycles on a virtual clock.

    python -m benchmarks.bench_replay            # the three figures
"""

from __future__ import annotations

import math
import random
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import anyio

from ivy_async import Command, Context, InterruptedBehavior, Scheduler
from ivy_async.replay import Log, inputs, record, replay
from ivy_async.testing import VirtualClock

__all__ = ["ReplayCosts", "measure"]

PERIOD = 0.02


@inputs
class DriveInputs:
    """Four swerve modules (position, speed, angle, drive and turn current) and a gyro."""

    positions: tuple[float, ...] = (0.0,) * 4
    velocities: tuple[float, ...] = (0.0,) * 4
    angles: tuple[float, ...] = (0.0,) * 4
    drive_amps: tuple[float, ...] = (0.0,) * 4
    turn_amps: tuple[float, ...] = (0.0,) * 4
    fl_position: float = 0.0
    fr_position: float = 0.0
    bl_position: float = 0.0
    br_position: float = 0.0
    fl_velocity: float = 0.0
    fr_velocity: float = 0.0
    bl_velocity: float = 0.0
    br_velocity: float = 0.0
    fl_amps: float = 0.0
    fr_amps: float = 0.0
    bl_amps: float = 0.0
    br_amps: float = 0.0
    fl_angle: float = 0.0
    fr_angle: float = 0.0
    gyro_yaw: float = 0.0
    gyro_rate: float = 0.0
    gyro_connected: bool = True
    modules_connected: bool = True
    battery_volts: float = 12.5


@inputs
class ArmInputs:
    position: float = 0.0
    velocity: float = 0.0
    applied_volts: float = 0.0
    amps: float = 0.0
    temperature: float = 25.0
    at_lower_limit: bool = True
    at_upper_limit: bool = False
    connected: bool = True
    encoder_ticks: int = 0
    fault: str = ""


@inputs
class ShooterInputs:
    top_rpm: float = 0.0
    bottom_rpm: float = 0.0
    top_volts: float = 0.0
    bottom_volts: float = 0.0
    top_amps: float = 0.0
    bottom_amps: float = 0.0
    temperature: float = 25.0
    note_present: bool = True
    connected: bool = True
    state: str = "idle"


@inputs
class DriverInputs:
    left_x: float = 0.0
    left_y: float = 0.0
    right_x: float = 0.0
    buttons: int = 0
    a: bool = False
    b: bool = False


FIELDS = sum(
    len(cls.__dataclass_fields__) for cls in (DriveInputs, ArmInputs, ShooterInputs, DriverInputs)
)


@dataclass
class World:
    """The simulated robot and driver (what the hardware reads in a recording)."""

    rng: random.Random = field(default_factory=lambda: random.Random(6328))
    speed: float = 0.0
    heading: float = 0.0
    distance: float = 0.0
    arm: float = 0.0
    arm_target: float = 0.0
    rpm: float = 0.0
    rpm_target: float = 0.0
    notes: int = 0
    arm_volts: float = 0.0
    last_arm: float = 0.0

    def driver(self, t: float, d: DriverInputs) -> None:
        phase = t % 15.0
        driving = phase < 7.5
        d.left_y = round(-0.6 if driving and phase < 5 else (-0.3 if driving else 0.0), 2)
        d.right_x = 0.35 if 3.0 <= phase < 4.5 else 0.0
        d.left_x = 0.0
        d.a = 8.0 <= phase < 8.1  # arm up
        d.b = 12.0 <= phase < 12.1  # arm down
        d.buttons = (1 if d.a else 0) | (2 if d.b else 0) | (4 if 9.0 <= phase < 9.1 else 0)

    def step(self, volts_drive: float, turn: float, arm_volts: float, shooter_volts: float) -> None:
        self.speed += (volts_drive / 12 * 4.5 - self.speed) * 0.15
        if abs(self.speed) < 1e-3:
            self.speed = 0.0
        self.heading = (self.heading + turn * 4.0) % 360.0
        self.distance += self.speed * PERIOD
        self.arm = min(110.0, max(0.0, self.arm + arm_volts / 12 * 90 * PERIOD))
        self.rpm += (shooter_volts / 12 * 5000 - self.rpm) * 0.08
        if self.rpm < 0.5:
            self.rpm = 0.0

    def _amps(self, powered: bool, base: float) -> float:
        if not powered:
            return 0.0
        return round(base + self.rng.gauss(0.0, 0.4), 1)

    def read(self, dr: DriveInputs, arm: ArmInputs, sh: ShooterInputs) -> None:
        moving = self.speed != 0.0
        pos = round(self.distance / 0.0001) * 0.0001  # encoder resolution
        vel = round(self.speed, 3)
        dr.positions = (pos, pos, pos, pos)
        dr.velocities = (vel, vel, vel, vel)
        dr.angles = (0.0, 0.0, 0.0, 0.0)
        amps = self._amps(moving, abs(self.speed) * 6)
        dr.drive_amps = (amps, amps, amps, amps)
        dr.turn_amps = (0.0, 0.0, 0.0, 0.0)
        dr.fl_position = dr.fr_position = dr.bl_position = dr.br_position = pos
        dr.fl_velocity = dr.fr_velocity = dr.bl_velocity = dr.br_velocity = vel
        dr.fl_amps = dr.fr_amps = dr.bl_amps = dr.br_amps = amps
        dr.fl_angle = dr.fr_angle = 0.0
        dr.gyro_yaw = round(self.heading, 2)
        dr.gyro_rate = 0.0
        dr.battery_volts = round(12.5 - amps * 0.02, 2)
        arm.position = round(self.arm, 2)
        arm.velocity = round((self.arm - self.last_arm) / PERIOD, 1)
        arm.applied_volts = round(self.arm_volts, 2)
        self.last_arm = self.arm
        arm.at_lower_limit = self.arm <= 0.0
        arm.at_upper_limit = self.arm >= 110.0
        arm.encoder_ticks = round(self.arm * 11.37)
        arm.amps = self._amps(abs(self.arm - self.arm_target) > 1.5, 8.0)
        arm.temperature = float(round(25 + self.notes * 0.2))
        sh.top_rpm = sh.bottom_rpm = round(self.rpm)
        sh.top_amps = sh.bottom_amps = self._amps(self.rpm_target > 0, 12.0)
        sh.temperature = float(round(25 + self.notes * 0.5))
        sh.note_present = self.notes % 2 == 0
        sh.state = "spinning" if self.rpm_target > 0 else "idle"


class Robot:
    """The robot's code: its model of the parts (from the inputs) and its commands."""

    def __init__(self) -> None:
        self.drive_in = DriveInputs()
        self.arm_in = ArmInputs()
        self.shooter_in = ShooterInputs()
        self.driver_in = DriverInputs()
        self.drive_volts = 0.0
        self.turn = 0.0
        self.arm_target = 0.0
        self.arm_volts = 0.0
        self.shooter_volts = 0.0
        self.x = self.y = 0.0

    def commands(self) -> tuple[Command, Command, Command, Command]:
        async def drive(ctx: Context) -> None:
            while True:
                self.drive_volts = -self.driver_in.left_y * 12.0
                self.turn = self.driver_in.right_x
                await ctx.tick()

        async def arm_to(ctx: Context) -> None:
            target = 100.0 if self.driver_in.a else 0.0
            self.arm_target = target
            while abs(self.arm_in.position - target) > 1.5:
                self.arm_volts = max(-12.0, min(12.0, (target - self.arm_in.position) * 0.6))
                await ctx.tick()
            self.arm_volts = 0.0

        async def hold(ctx: Context) -> None:
            while True:
                self.arm_volts = 0.0
                await ctx.tick()

        async def shoot(ctx: Context) -> None:
            self.shooter_volts = 11.0
            await ctx.wait_until(lambda: self.shooter_in.top_rpm > 4300)
            await ctx.sleep(0.3)
            self.shooter_volts = 0.0

        return (
            Command(
                drive, name="drive", requires=("drive",), interrupted=InterruptedBehavior.SUSPEND
            ),
            Command(arm_to, name="arm to", requires=("arm",), priority=1),
            Command(hold, name="hold arm", requires=("arm",)),
            Command(shoot, name="shoot", requires=("shooter", "arm"), priority=2),
        )


async def robot_program(log: Log | None, cycles: int, clock: VirtualClock) -> int:
    """The match: ``log`` None is the same loop unlogged. Returns the cycles run."""
    robot = Robot()
    world = World() if log is None or log.recording else None
    drive, arm_to, hold, shoot = robot.commands()
    sched_clock = clock if log is None else log.clock
    async with Scheduler(period=None, clock=sched_clock) as sched:
        if log is not None:
            log.attach(sched)
        sched.set_default("drive", drive)
        sched.set_default("arm", hold)
        sched.bind(lambda: robot.driver_in.a or robot.driver_in.b).rise(arm_to)
        sched.bind(lambda: bool(robot.driver_in.buttons & 4)).rise(shoot)
        k = 0
        while k < cycles and (log is None or log.cycle()):
            t = k * PERIOD
            if world is not None:
                world.driver(t, robot.driver_in)
                world.read(robot.drive_in, robot.arm_in, robot.shooter_in)
            if log is not None:
                log.inputs("Driver", robot.driver_in)
                log.inputs("Drive", robot.drive_in)
                log.inputs("Arm", robot.arm_in)
                log.inputs("Shooter", robot.shooter_in)
            await sched.tick()
            heading = math.radians(robot.drive_in.gyro_yaw)
            robot.x += robot.drive_in.fl_velocity * math.cos(heading) * PERIOD
            robot.y += robot.drive_in.fl_velocity * math.sin(heading) * PERIOD
            if log is not None:
                for i, name in enumerate(("fl", "fr", "bl", "br")):
                    log.output(f"Drive/{name}/setpoint", robot.drive_volts + i * 0.0)
                log.output("Arm/volts", robot.arm_volts)
                log.output("Shooter/top_volts", robot.shooter_volts)
                log.output("Shooter/bottom_volts", robot.shooter_volts)
                log.output("Odometry/x", round(robot.x, 3))
                log.output("Odometry/y", round(robot.y, 3))
                log.output("Odometry/heading", robot.drive_in.gyro_yaw)
            if world is not None:
                world.arm_target = robot.arm_target
                world.arm_volts = robot.arm_volts
                world.rpm_target = robot.shooter_volts
                world.step(robot.drive_volts, robot.turn, robot.arm_volts, robot.shooter_volts)
                if robot.shooter_volts == 0 and world.rpm > 4300:
                    world.notes += 1
            k += 1
            clock.advance(PERIOD)  # recording: the log's clock wraps this one; replaying: unread
    return k


OUTPUTS = 10


@dataclass(frozen=True)
class ReplayCosts:
    """The three figures, each beside the unlogged loop."""

    cycles: int
    fields: int
    outputs: int
    unlogged_us: float
    """Process CPU per cycle of the loop with no log."""
    recorded_us: float
    """Process CPU per cycle of the recorded loop."""
    bytes_per_minute: float
    replay_seconds: float
    """Process CPU to replay the recording (reading the log included)."""
    unlogged_seconds: float
    """Process CPU of the unlogged loop for the same number of cycles."""

    @property
    def recording_cost_us(self) -> float:
        return self.recorded_us - self.unlogged_us

    @property
    def real_time_factor(self) -> float:
        return self.cycles * PERIOD / self.replay_seconds


def _cpu(fn: object, *args: object) -> tuple[float, object]:
    started = time.process_time()
    result: object = anyio.run(fn, *args)  # type: ignore[arg-type]
    return time.process_time() - started, result


def measure(cycles: int = 7500, rounds: int = 3) -> ReplayCosts:
    """Record, replay and run unlogged ``rounds`` times in turn; the medians of each."""
    unlogged: list[float] = []
    recorded: list[float] = []
    replayed: list[float] = []
    size = 0
    with tempfile.TemporaryDirectory(prefix="ivy_async-bench-replay-") as tmp:
        path = Path(tmp) / "match.wpilog"
        for _ in range(rounds):
            cpu, _ = _cpu(robot_program, None, cycles, VirtualClock())
            unlogged.append(cpu)

            async def recording() -> None:
                clock = VirtualClock()
                with record(path, clock=clock) as log:
                    await robot_program(log, cycles, clock)

            cpu, _ = _cpu(recording)
            recorded.append(cpu)
            size = path.stat().st_size

            async def replaying() -> None:
                with replay(path) as log:
                    await robot_program(log, cycles, VirtualClock())

            cpu, _ = _cpu(replaying)
            replayed.append(cpu)
    med = sorted
    unlogged_s = med(unlogged)[len(unlogged) // 2]
    return ReplayCosts(
        cycles=cycles,
        fields=FIELDS,
        outputs=OUTPUTS,
        unlogged_us=unlogged_s / cycles * 1e6,
        recorded_us=med(recorded)[len(recorded) // 2] / cycles * 1e6,
        bytes_per_minute=size / (cycles * PERIOD / 60.0),
        replay_seconds=med(replayed)[len(replayed) // 2],
        unlogged_seconds=unlogged_s,
    )


if __name__ == "__main__":  # pragma: no cover - the command in the module docstring
    costs = measure()
    print(f"{costs.fields} input fields, {costs.outputs} outputs, {costs.cycles} cycles")
    print(
        f"recording: {costs.recording_cost_us:.1f} µs/cycle over the unlogged loop "
        f"({costs.recorded_us:.1f} vs {costs.unlogged_us:.1f} µs/cycle)"
    )
    print(f"log size: {costs.bytes_per_minute / 1e6:.3f} MB per minute of match")
    print(
        f"replay: {costs.replay_seconds:.3f} s of CPU for {costs.cycles * PERIOD:.0f} s of match "
        f"({costs.real_time_factor:.0f}x real time); unlogged loop: {costs.unlogged_seconds:.3f} s"
    )
