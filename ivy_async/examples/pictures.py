"""The pictures of the docs that show behaviour, drawn by running ivy_async itself.

``python -m ivy_async.examples.pictures [DIR]`` (default ``docs/img``) plays each scene below on
a real scheduler in virtual time, records it, and draws it with matplotlib (the ``plot`` extra):

- ``arm-override.png``, ``arm-queue.png``, ``arm-suspend.png``: "The arm, three ways" on the
  arbitration page. The arm is rising when the driver asks for it to go down; the lowering
  overrides the raise (same priority), queues behind it (``conflict=QUEUE``), or suspends it
  (the raise is ``SUSPEND`` and the lowering has priority 1). Drawn by
  [`render_timeline`][ivy_async.trace.render_timeline] from a
  [`TraceRecorder`][ivy_async.trace.TraceRecorder]'s recording.
- ``binding-actions.png``: one button pressed twice, and when the command bound to it runs for
  each binding action (``rise``, ``fall``, ``rise_to_fall``...), as sampled at every tick.

The picture of one ``IvyRobot`` loop needs RobotPy, which this package's examples do not import:
the source tree's ``examples/ivy_robot_loop.py`` records and draws it.

Nothing here is drawn by hand: change the scheduler's rules and the pictures change with them.
The docs tests run this module, so a picture cannot drift from the code that it shows.

>>> drawn = draw_all(Path("docs/img"))                       # doctest: +SKIP
>>> [p.name for p in drawn]                                  # doctest: +SKIP
['arm-override.png', 'arm-queue.png', 'arm-suspend.png', 'binding-actions.png']
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import anyio

from ivy_async import (
    Binding,
    Command,
    ConflictBehavior,
    Context,
    EndCondition,
    InterruptedBehavior,
    Scheduler,
)
from ivy_async.testing import VirtualClock
from ivy_async.trace import TraceRecorder, render_timeline

__all__ = ["ACTIONS", "draw_all", "draw_arm_scenes", "draw_binding_actions"]

STEP = 0.02
"""The robot loop's period, in seconds."""


# -- the arm, three ways ---------------------------------------------------------------------------


class Arm:
    """A simulated arm: the encoder moves 1000 ticks per second at full power."""

    name = "arm"

    def __init__(self) -> None:
        self.position = 0.0
        self.power = 0.0

    def simulate(self, dt: float) -> None:
        self.position += self.power * 1000 * dt


def move_arm(arm: Arm, name: str, target: float) -> Command:
    """Drive the arm to ``target`` with a proportional controller; stop the motor at the end."""

    async def move(ctx: Context) -> None:
        while abs(target - arm.position) >= 10:
            arm.power = max(-1.0, min(1.0, 0.008 * (target - arm.position)))
            await ctx.tick()

    def stop(condition: EndCondition) -> None:
        arm.power = 0.0

    return Command(move, name=name, requires=arm, on_end=stop)


@dataclass(frozen=True)
class ArmScene:
    """One way the lowering meets the raise: the file it is drawn to, its title, its commands."""

    file: str
    title: str
    raise_arm: Callable[[Command], Command]
    lower_arm: Callable[[Command], Command]


ARM_SCENES = (
    ArmScene(
        "arm-override.png",
        "1. Override: equal priority, the lowering interrupts the raise",
        lambda cmd: cmd,
        lambda cmd: cmd,
    ),
    ArmScene(
        "arm-queue.png",
        "2. Queue: the lowering (conflict=QUEUE) waits until the raise is done",
        lambda cmd: cmd,
        lambda cmd: cmd.set_conflict_behavior(ConflictBehavior.QUEUE),
    ),
    ArmScene(
        "arm-suspend.png",
        "3. Suspend: the lowering (priority 1) runs now, then the raise (SUSPEND) resumes",
        lambda cmd: cmd.set_interrupted_behavior(InterruptedBehavior.SUSPEND),
        lambda cmd: cmd.set_priority(1),
    ),
)


SCENE_LENGTH = 1.6
"""Seconds each arm scene is drawn for (the longest, the suspension, is over by 1.5 s)."""


async def _play_arm_scene(scene: ArmScene) -> dict[str, Any]:
    """Raise the arm at 0 s, ask for it down at 0.3 s, run until both are done."""
    arm = Arm()
    raise_arm = scene.raise_arm(move_arm(arm, "raise arm", 500.0))
    lower_arm = scene.lower_arm(move_arm(arm, "lower arm", 0.0))
    clock = VirtualClock()
    async with Scheduler(period=None, clock=clock) as sched:
        with TraceRecorder(sched, ticks=False) as recorder:
            raising = sched.schedule(raise_arm)
            await sched.settle()  # it starts at 0.0, where it was asked for
            lowering = None
            for step in range(400):
                if step == 15:
                    lowering = sched.schedule(lower_arm)
                    await sched.settle()
                clock.advance(STEP)
                arm.simulate(STEP)
                await sched.tick()
                if lowering is not None and raising.done and lowering.done:
                    break
            while sched.time < SCENE_LENGTH - 1e-9:  # the three pictures share one time axis
                clock.advance(STEP)
                await sched.tick()
            trace = recorder.to_dict()
    return trace


def draw_arm_scenes(folder: Path, *, backend: str = "asyncio") -> list[Path]:
    """Play and draw the three scenes of "The arm, three ways"; returns the files drawn."""
    drawn = []
    for scene in ARM_SCENES:
        trace = anyio.run(_play_arm_scene, scene, backend=backend)
        drawn.append(render_timeline(trace, folder / scene.file, title=scene.title).path)
    return drawn


# -- the binding actions ---------------------------------------------------------------------------

ACTIONS = ("rise", "fall", "rise_to_fall", "fall_to_rise", "toggle_rise", "toggle_fall")
"""The binding actions drawn, in the order of the picture's rows."""

PRESSES = ((0.2, 0.7), (1.0, 1.8))
"""When the button is held in the picture: (press, release) times in seconds."""

DURATION = 2.6
"""The length of the picture, in seconds."""

SHORT = 0.3
"""How long the command bound with ``rise`` and ``fall`` runs (the others run until ended)."""


def _held(time: float) -> bool:
    return any(press <= time + 1e-9 < release for press, release in PRESSES)


async def _play_binding(action: str) -> list[tuple[float, bool]]:
    """Bind a command to the scripted button with ``action``; sample, at every tick, whether the
    button is held and whether the command runs."""
    pressed = False

    async def runs_for_a_while(ctx: Context) -> None:
        await ctx.sleep(SHORT)

    async def runs_until_ended(ctx: Context) -> None:
        while True:
            await ctx.tick()

    short = action in ("rise", "fall")
    cmd = Command(runs_for_a_while if short else runs_until_ended, name=f"{action} command")
    clock = VirtualClock()
    samples: list[tuple[float, bool]] = []
    async with Scheduler(period=None, clock=clock) as sched:
        binding: Binding = sched.bind(lambda: pressed)
        getattr(binding, action)(cmd)
        for step in range(round(DURATION / STEP) + 1):
            time = step * STEP
            pressed = _held(time)
            await sched.tick()
            samples.append((time, sched.is_scheduled(cmd)))
            clock.advance(STEP)
    return samples


def _spans(samples: Sequence[tuple[float, bool]]) -> list[tuple[float, float]]:
    """The (start, length) of each stretch of ticks at which the sample is true."""
    spans: list[tuple[float, float]] = []
    start = None
    for time, on in [*samples, (samples[-1][0] + STEP, False)]:
        if on and start is None:
            start = time
        elif not on and start is not None:
            spans.append((start, time - start))
            start = None
    return spans


def draw_binding_actions(folder: Path, *, backend: str = "asyncio") -> Path:
    """Draw the button's waveform and, under it, when the command runs for each action."""
    from matplotlib.figure import Figure

    runs = {action: anyio.run(_play_binding, action, backend=backend) for action in ACTIONS}
    button = [(time, _held(time)) for time, _ in runs[ACTIONS[0]]]
    fig = Figure(figsize=(9, 4.9), layout="constrained")
    ax = fig.add_subplot()
    rows = ["button", *(f".{action}(cmd)" for action in ACTIONS)]
    top = len(rows) - 1
    times = [t for t, _ in button]
    ax.step(
        times,
        [top + (0.7 if held else 0.05) for _, held in button],
        where="post",
        color="black",
        linewidth=1.6,
    )
    for press, release in PRESSES:
        for edge in (press, release):
            ax.axvline(edge, color="grey", linestyle=":", linewidth=0.8, zorder=0)
    for row, action in enumerate(ACTIONS):
        y = top - 1 - row
        ax.broken_barh(
            _spans(runs[action]),
            (y + 0.1, 0.55),
            facecolors="tab:green" if action in ("rise", "fall") else "tab:blue",
            edgecolor="black",
            linewidth=0.5,
        )
    ax.set_yticks([top - i + 0.375 for i in range(len(rows))], labels=rows, fontsize=11)
    ax.set_ylim(-0.2, len(rows))
    ax.set_xlim(0, DURATION)
    ax.set_xlabel(
        "time (s): the button is held from 0.2 to 0.7 s and from 1.0 to 1.8 s", fontsize=10
    )
    ax.tick_params(axis="x", labelsize=10)
    ax.set_title(
        "When the command bound to the button runs\n(green: a 0.3 s command, blue: one that runs "
        "until it is ended)",
        fontsize=11,
    )
    ax.grid(axis="x", linestyle=":", linewidth=0.4)
    target = folder / "binding-actions.png"
    fig.savefig(target, dpi=110)
    return target.resolve()


# -- all of them -----------------------------------------------------------------------------------


def draw_all(folder: Path, *, backend: str = "asyncio") -> list[Path]:
    """Draw every picture into ``folder`` (made if missing); returns the files drawn."""
    folder.mkdir(parents=True, exist_ok=True)
    return [
        *draw_arm_scenes(folder, backend=backend),
        draw_binding_actions(folder, backend=backend),
    ]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ivy_async.examples.pictures [DIR]``: draw the pictures into DIR."""
    args = list(sys.argv[1:] if argv is None else argv)
    folder = Path(args[0] if args else "docs/img")
    for path in draw_all(folder):
        print(path)
    return 0


if __name__ == "__main__":  # pragma: no cover - the docs tests run main() in a subprocess
    sys.exit(main())
