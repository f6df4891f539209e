"""The demo: a simulated robot plays a short scripted match, and ivy_async shows what it did.

``python -m ivy_async demo`` (or ``make demo``) runs it. The robot has three subsystems with
simple physics: a **drivetrain** (speed and turn rate follow the motors with a lag), an **arm**
(an angle driven by a proportional controller) and a **shooter** (a flywheel that spins up).
A scripted driver works a gamepad, and bindings turn its buttons into commands:

- *driver control* is the drivetrain's default command: low priority, and *suspendable*;
- **A** runs *auto-align*, which outranks the driver: driver control is suspended, then resumes;
- **Y** runs *raise arm*; **B** runs *lower arm*, which overrides the raise (same priority);
- **X** runs *shoot*, a composition (spin up and aim at once, then feed) that needs the arm too,
  so it *queues* behind *lower arm*;
- **D-pad down** runs *stow arm*, which is *rejected*: the shot holds the arm at higher priority;
- **right bumper** runs *vision align*, whose camera fails mid-way: the failure is isolated,
  driver control resumes and the rest of the robot carries on.

Everything runs on a [`VirtualClock`][ivy_async.testing.VirtualClock] (a 9-second match replays in
well under a second) unless ``--realtime``. The event log is printed as it happens (or a live view
of the scheduler's snapshot with ``--live``), and the run is saved as ``demo-trace.json`` (Chrome
trace: open it in https://ui.perfetto.dev) and drawn as ``demo-timeline.png``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ivy_async import (
    Command,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    MonotonicClock,
    Scheduler,
    parallel,
    sequential,
)
from ivy_async.events import Ended, Event, Failed, Queued, Scheduled, Snapshot, Tick
from ivy_async.gamepad import Gamepad
from ivy_async.testing import VirtualClock
from ivy_async.trace import TraceRecorder

__all__ = ["MATCH_LENGTH", "DemoResult", "Robot", "run_demo"]

PERIOD = 0.02
"""The robot loop's period (50 Hz, as on an FRC robot)."""
MATCH_LENGTH = 9.0
"""Seconds of match time the script covers."""

TRACE_FILE = "demo-trace.json"
TIMELINE_FILE = "demo-timeline.png"


# -- the simulated robot -----------------------------------------------------------------------


def _clamp(value: float, low: float = -1.0, high: float = 1.0) -> float:
    return max(low, min(high, value))


def _wrap_degrees(angle: float) -> float:
    return (angle + 180.0) % 360.0 - 180.0


class Drivetrain:
    """A differential drive: the motors' speed and turn rate follow their commands with a lag."""

    name = "drivetrain"
    MAX_SPEED = 3.0  # m/s
    MAX_TURN = 240.0  # deg/s
    LAG = 0.12  # s, the motors' time constant

    def __init__(self) -> None:
        self.x = 0.0
        self.y = 0.0
        self.heading = 0.0  # degrees, 0 = downfield
        self.speed = 0.0
        self.turn_rate = 0.0
        self._forward = 0.0
        self._turn = 0.0

    def drive(self, forward: float, turn: float) -> None:
        self._forward = _clamp(forward)
        self._turn = _clamp(turn)

    def stop(self) -> None:
        self.drive(0.0, 0.0)

    def simulate(self, dt: float) -> None:
        k = dt / (self.LAG + dt)
        self.speed += (self._forward * self.MAX_SPEED - self.speed) * k
        self.turn_rate += (self._turn * self.MAX_TURN - self.turn_rate) * k
        self.heading = _wrap_degrees(self.heading + self.turn_rate * dt)
        self.x += self.speed * math.cos(math.radians(self.heading)) * dt
        self.y += self.speed * math.sin(math.radians(self.heading)) * dt

    def __repr__(self) -> str:
        return "drivetrain"


class Arm:
    """An arm angle in degrees (0 stowed, 110 straight up), moved at up to 150 deg/s."""

    name = "arm"
    MAX_RATE = 150.0

    def __init__(self) -> None:
        self.angle = 0.0
        self.power = 0.0

    def move_toward(self, target: float) -> bool:
        """Proportional control toward ``target``; True once there (within 1.5 degrees)."""
        error = target - self.angle
        self.power = _clamp(error / 20.0)
        return abs(error) < 1.5

    def simulate(self, dt: float) -> None:
        self.angle = _clamp(self.angle + self.power * self.MAX_RATE * dt, 0.0, 110.0)

    def __repr__(self) -> str:
        return "arm"


class Shooter:
    """A flywheel that spins up toward its target speed, and counts the notes it fires."""

    name = "shooter"
    SPIN_UP = 0.25  # s

    def __init__(self) -> None:
        self.rpm = 0.0
        self.target_rpm = 0.0
        self.notes = 0

    @property
    def ready(self) -> bool:
        return self.target_rpm > 0 and abs(self.rpm - self.target_rpm) < 0.03 * self.target_rpm

    def simulate(self, dt: float) -> None:
        self.rpm += (self.target_rpm - self.rpm) * dt / (self.SPIN_UP + dt)

    def __repr__(self) -> str:
        return "shooter"


class CameraError(RuntimeError):
    """The vision camera stopped answering."""


class Camera:
    """A vision camera that can be unplugged (by the script) mid-match."""

    def __init__(self) -> None:
        self.connected = True

    def target_bearing(self, heading: float) -> float:
        if not self.connected:
            raise CameraError("camera disconnected (no frame for 100 ms)")
        return _wrap_degrees(75.0 - heading)


class Robot:
    """The whole simulated robot."""

    def __init__(self) -> None:
        self.drivetrain = Drivetrain()
        self.arm = Arm()
        self.shooter = Shooter()
        self.camera = Camera()

    def simulate(self, dt: float) -> None:
        self.drivetrain.simulate(dt)
        self.arm.simulate(dt)
        self.shooter.simulate(dt)

    def status(self) -> str:
        d = self.drivetrain
        return (
            f"robot at ({d.x:4.1f}, {d.y:4.1f}) m heading {d.heading:6.1f} deg, "
            f"arm {self.arm.angle:5.1f} deg, shooter {self.shooter.rpm:6.0f} rpm, "
            f"notes scored: {self.shooter.notes}"
        )


# -- the commands ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Commands:
    """The robot's commands, built once and bound to gamepad buttons."""

    driver_control: Command
    auto_align: Command
    raise_arm: Command
    lower_arm: Command
    shoot: Command
    stow_arm: Command
    vision_align: Command


def build_commands(robot: Robot, pad: Gamepad) -> Commands:
    """The drivetrain's commands and the arm's and shooter's, together."""
    return Commands(**_drivetrain_commands(robot, pad), **_arm_and_shooter_commands(robot))


def _drivetrain_commands(robot: Robot, pad: Gamepad) -> dict[str, Command]:
    drivetrain, camera = robot.drivetrain, robot.camera

    async def driver_control(ctx: Context) -> None:
        while True:
            drivetrain.drive(-pad.value("left_y"), pad.value("right_x"))
            await ctx.tick()

    async def auto_align(ctx: Context) -> None:
        goal = 75.0  # the speaker is at a bearing of 75 degrees from here
        while True:
            error = _wrap_degrees(goal - drivetrain.heading)
            if abs(error) < 1.5 and abs(drivetrain.turn_rate) < 15.0:
                return
            drivetrain.drive(0.0, error / 60.0)
            await ctx.tick()

    async def vision_align(ctx: Context) -> None:
        while True:
            error = camera.target_bearing(drivetrain.heading)  # raises once unplugged
            drivetrain.drive(0.0, error / 60.0)
            await ctx.tick()

    def stop_drive(condition: EndCondition) -> None:
        drivetrain.stop()

    return {
        "driver_control": Command(
            driver_control,
            name="driver control",
            requires=(drivetrain,),
            priority=0,
            interrupted=InterruptedBehavior.SUSPEND,
            on_end=stop_drive,
        ),
        "auto_align": Command(
            auto_align, name="auto-align", requires=(drivetrain,), priority=2, on_end=stop_drive
        ),
        "vision_align": Command(
            vision_align,
            name="vision align",
            requires=(drivetrain,),
            priority=2,
            on_end=stop_drive,
        ),
    }


def _arm_and_shooter_commands(robot: Robot) -> dict[str, Command]:
    arm, shooter = robot.arm, robot.shooter

    def arm_to(target: float) -> Callable[[Context], Any]:
        async def move(ctx: Context) -> None:
            while not arm.move_toward(target):
                await ctx.tick()

        return move

    async def spin_up(ctx: Context) -> None:
        shooter.target_rpm = 4000.0
        await ctx.wait_until(lambda: shooter.ready)

    async def feed(ctx: Context) -> None:
        await ctx.sleep(0.2)  # the feeder pushes the note through the flywheel
        shooter.notes += 1

    def hold_arm(condition: EndCondition) -> None:
        arm.power = 0.0

    def stop_shooter(condition: EndCondition) -> None:
        shooter.target_rpm = 0.0
        arm.power = 0.0

    return {
        "raise_arm": Command(
            arm_to(100.0), name="raise arm", requires=(arm,), priority=1, on_end=hold_arm
        ),
        "lower_arm": Command(
            arm_to(0.0), name="lower arm", requires=(arm,), priority=1, on_end=hold_arm
        ),
        # A composition: spin up and aim at once, then feed. It needs the arm and the shooter
        # (its children's), and waits in line rather than interrupt whoever moves the arm.
        "shoot": sequential(
            parallel(
                Command(spin_up, name="spin up", requires=(shooter,), priority=1),
                Command(arm_to(45.0), name="aim arm", requires=(arm,), priority=1, on_end=hold_arm),
            ),
            Command(feed, name="feed", requires=(shooter,), priority=1),
        )
        .named("shoot")
        .set_conflict_behavior(ConflictBehavior.QUEUE)
        .set_end(stop_shooter),
        "stow_arm": Command(arm_to(0.0), name="stow arm", requires=(arm,), on_end=hold_arm),
    }


# -- the match script --------------------------------------------------------------------------

SCRIPT: tuple[tuple[float, str, dict[str, bool | float]], ...] = (
    (0.00, "driver pushes the left stick forward", {"left_y": -0.6}),
    (0.60, "driver turns right", {"right_x": 0.35}),
    (1.00, "A pressed: auto-align", {"a": True, "right_x": 0.0}),
    (1.10, "", {"a": False}),
    (2.60, "Y pressed: raise the arm", {"y": True}),
    (2.70, "", {"y": False}),
    (3.10, "B pressed: lower the arm instead", {"b": True}),
    (3.20, "", {"b": False}),
    (3.30, "X pressed: shoot", {"x": True}),
    (3.40, "", {"x": False}),
    (4.40, "D-pad down pressed: stow the arm", {"dpad_down": True}),
    (4.50, "", {"dpad_down": False}),
    (5.50, "right bumper pressed: vision align", {"right_bumper": True}),
    (5.60, "", {"right_bumper": False}),
    (6.50, "Y pressed: raise the arm", {"y": True}),
    (6.60, "", {"y": False}),
    (7.80, "driver lets go of the sticks", {"left_y": 0.0}),
)
CAMERA_UNPLUGGED_AT = 5.80


def bind_gamepad(sched: Scheduler, pad: Gamepad, robot: Robot, cmds: Commands) -> None:
    """What a team writes once at start-up: defaults and button bindings."""
    sched.set_default(robot.drivetrain, cmds.driver_control)
    sched.bind(pad.button("a")).rise(cmds.auto_align)
    sched.bind(pad.button("y")).rise(cmds.raise_arm)
    sched.bind(pad.button("b")).rise(cmds.lower_arm)
    sched.bind(pad.button("x")).rise(cmds.shoot)
    sched.bind(pad.button("dpad_down")).rise(cmds.stow_arm)
    sched.bind(pad.button("right_bumper")).rise(cmds.vision_align)


# -- the event log -----------------------------------------------------------------------------


class EventLog:
    """Formats events (and the script's narration) as readable lines, as they happen."""

    def __init__(self, start: float, echo: Callable[[str], object]) -> None:
        self._start = start
        self._echo = echo
        self.lines: list[str] = []

    def say(self, time: float, text: str) -> None:
        line = f"{time - self._start:6.2f} s  {text}"
        self.lines.append(line)
        self._echo(line)

    def __call__(self, event: Event) -> None:
        if isinstance(event, (Tick, Scheduled)):
            return  # every scheduled run gets its verdict on the next line
        if isinstance(event, Ended) and event.state.name == "FAILED":
            return  # the Failed line says it all
        if isinstance(event, Failed):
            exc = event.exception
            self.say(
                event.time,
                f"{event.name} FAILED: {type(exc).__name__}: {exc} "
                f"(command created at {_short(event.origin)}); the rest of the robot carries on",
            )
            return
        if isinstance(event, Queued):
            self.say(event.time, f"{event} (it needs the arm, which is busy)")
            return
        self.say(event.time, str(event))


def _short(where: str) -> str:
    path, _, line = where.rpartition(":")
    return f"{Path(path).name}:{line}" if path else where


# -- running it --------------------------------------------------------------------------------


@dataclass
class DemoResult:
    """What the demo produced, for the CLI to report and for tests to check."""

    trace_path: Path
    timeline_path: Path | None
    rows: tuple[str, ...]
    lines: list[str]
    snapshot: Snapshot
    robot: Robot
    timeline_error: str | None = None
    events: list[Event] = field(default_factory=list)


async def run_demo(
    *,
    out_dir: str | Path = ".",
    realtime: bool = False,
    live: bool = False,
    echo: Callable[[str], object] = print,
    console: Any = None,
    match_length: float = MATCH_LENGTH,
) -> DemoResult:
    """Play the scripted match and write the trace and the timeline into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    robot = Robot()
    pad = Gamepad()
    cmds = build_commands(robot, pad)
    clock: VirtualClock | MonotonicClock = MonotonicClock() if realtime else VirtualClock()
    events: list[Event] = []
    view_cm: Any = nullcontext(None)
    if live:
        from ivy_async.live import LiveView

        view_cm = LiveView(console=console, footer=robot.status)
        echo = view_cm.print
    with _quiet_failures(), view_cm as view:
        async with Scheduler(period=None, clock=clock) as sched:
            log = EventLog(sched.time, echo)
            if view is not None:
                view.time_origin = sched.time  # show match time, whatever the clock
            recorder = TraceRecorder(sched)
            sched.events.subscribe(events.append)
            sched.events.subscribe(log)
            bind_gamepad(sched, pad, robot, cmds)
            await _play(sched, clock, robot, pad, log, view, match_length)
            snapshot = sched.snapshot()
            if view is not None:
                view.update(snapshot)
            log.say(sched.time, "match over: leaving the scheduler ends every command")
        recorder.close()
    trace_path = recorder.save(out / TRACE_FILE)
    timeline_path: Path | None = None
    rows: tuple[str, ...] = ()
    error: str | None = None
    try:
        timeline = recorder.render(
            out / TIMELINE_FILE, title="ivy_async demo: who held each subsystem"
        )
    except ImportError as exc:  # pragma: no cover - the plot extra is part of dev
        error = str(exc)
    else:
        timeline_path, rows = timeline.path, timeline.rows
    return DemoResult(
        trace_path=trace_path,
        timeline_path=timeline_path,
        rows=rows,
        lines=log.lines,
        snapshot=snapshot,
        robot=robot,
        timeline_error=error,
        events=events,
    )


async def _play(
    sched: Scheduler,
    clock: VirtualClock | MonotonicClock,
    robot: Robot,
    pad: Gamepad,
    log: EventLog,
    view: Any,
    match_length: float,
) -> None:
    """The robot loop: feed the gamepad, step the physics, tick, wait for the next period."""
    start = deadline = sched.time
    script = list(SCRIPT)
    unplugged = False
    tick = 0
    while (now := sched.time - start) < match_length - 1e-9:
        if tick and tick % 50 == 0:
            log.say(sched.time, robot.status())
        while script and script[0][0] <= now + 1e-9:
            _, what, values = script.pop(0)
            pad.update(values)  # what a team's code reads from the real gamepad
            if what:
                log.say(sched.time, f"gamepad: {what}")
        if not unplugged and now >= CAMERA_UNPLUGGED_AT - 1e-9:
            unplugged = True
            robot.camera.connected = False
            log.say(sched.time, "(the vision camera's cable comes loose)")
        robot.simulate(PERIOD)
        await sched.tick()
        tick += 1
        if view is not None and tick % 5 == 0:
            view.update(sched.snapshot())
        deadline += PERIOD
        await clock.sleep_until(deadline)


@contextmanager
def _quiet_failures() -> Iterator[None]:
    """The event log already reports the demo's (deliberate) failure; skip the traceback."""
    import logging

    ivy_logger = logging.getLogger("ivy_async")
    if ivy_logger.handlers or logging.getLogger().handlers:
        yield  # logging is configured by the caller (--log): leave it alone
        return
    handler = logging.NullHandler()
    ivy_logger.addHandler(handler)
    propagate, ivy_logger.propagate = ivy_logger.propagate, False
    try:
        yield
    finally:
        ivy_logger.propagate = propagate
        ivy_logger.removeHandler(handler)
