"""What runs in one loop of an ``IvyRobot``, and when: recorded in WPILib's simulation, drawn.

    python examples/ivy_robot_loop.py [DIR]          # writes DIR/ivy-robot-loop.png (docs/img)

A small robot with a bit of everything (a commands2 subsystem and command, an ivy_async
``Subsystem``, a binding, an ivy_async default command, your ``teleopPeriodic`` and
``robotPeriodic``) notes the FPGA time of each call; one teleop loop of that record is drawn as
the docs' picture of the loop's order. Needs the ``robotpy`` and ``plot`` extras. The project's
test ``tests/test_demo.py`` runs it, so the picture cannot drift from what ``IvyRobot`` does.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Sequence
from pathlib import Path

import commands2
import wpilib
from matplotlib.figure import Figure
from wpilib.simulation import (
    DriverStationSim,
    pauseTiming,
    restartTiming,
    resumeTiming,
    stepTiming,
)

from ivy_async import Command, Context, Subsystem
from ivy_async.robotpy import IvyRobot

LOOP_SHOWN = 5
"""Which robot loop (counted from 0, the first teleop loop) the picture shows."""


def record_loops(loops: int = LOOP_SHOWN + 3) -> list[tuple[int, float, str]]:
    """Run the instrumented robot through ``loops`` teleop loops in simulation; return
    ``(loop, FPGA time, what ran)`` in the order things ran."""
    seen: list[tuple[int, float, str]] = []
    loop = [-1]

    def note(what: str) -> None:
        seen.append((loop[0], float(wpilib.Timer.getFPGATimestamp()), what))

    class Intake(commands2.Subsystem):  # still commands2
        def periodic(self) -> None:
            note("commands2 subsystem periodic()")

    class Feed(commands2.Command):
        def __init__(self, intake: Intake) -> None:
            super().__init__()  # type: ignore[no-untyped-call]  # (commands2 has no annotations)
            self.addRequirements(intake)

        def execute(self) -> None:
            note("commands2 command execute()")

    class Arm(Subsystem):  # already ivy_async
        def periodic(self) -> None:
            note("ivy_async Subsystem periodic()")

    class Robot(IvyRobot):
        def robotInit(self) -> None:
            self.intake, self.arm = Intake(), Arm()
            self.arm.register(self.scheduler)

            def pressed() -> bool:
                note("ivy_async binding polled")
                return False

            async def hold(ctx: Context) -> None:
                while True:
                    note("ivy_async command body (slice)")
                    await ctx.tick()

            self.scheduler.bind(pressed)
            self.scheduler.set_default(self.arm, Command(hold, name="hold", requires=self.arm))
            commands2.CommandScheduler.getInstance().schedule(Feed(self.intake))

        def teleopPeriodic(self) -> None:  # WPILib calls the mode's periodic first
            loop[0] += 1
            note("your teleopPeriodic()")

        def robotPeriodic(self) -> None:
            note("your robotPeriodic()")

    commands2.CommandScheduler.resetInstance()
    pauseTiming()
    restartTiming()
    DriverStationSim.setAutonomous(False)
    DriverStationSim.setEnabled(True)
    DriverStationSim.notifyNewData()
    robot = Robot()
    match = threading.Thread(target=robot.startCompetition, name="robot loop", daemon=True)
    match.start()
    try:
        for _ in range(loops):
            stepTiming(0.02)
    finally:
        robot.endCompetition()
        stepTiming(0.04)
        match.join(timeout=10)
        resumeTiming()
        DriverStationSim.setEnabled(False)
        DriverStationSim.notifyNewData()
        commands2.CommandScheduler.resetInstance()
    return seen


def draw(folder: Path) -> Path:
    """Record the loops and draw loop ``LOOP_SHOWN`` to ``folder/ivy-robot-loop.png``."""
    steps = [(time, what) for loop, time, what in record_loops() if loop == LOOP_SHOWN]
    start = steps[0][0]
    fig = Figure(figsize=(9, 0.8 + 0.42 * len(steps)), layout="constrained")
    ax = fig.add_subplot()
    colours = {"your": "tab:grey", "commands2": "tab:orange", "ivy_async": "tab:green"}
    for row, (time, what) in enumerate(steps):
        y = len(steps) - 1 - row
        offset = (time - start) * 1e3
        ax.plot([offset], [y], marker="o", markersize=8, color=colours[what.split()[0]])
        ax.text(offset + 0.35, y, f"{row + 1}. {what}", va="center", fontsize=11)
    ax.set_yticks([])
    ax.set_xlim(-0.5, 20)
    ax.set_ylim(-0.7, len(steps) - 0.3)
    ax.set_xlabel("ms into the 20 ms robot loop (FPGA time, in WPILib's simulation)", fontsize=10)
    ax.tick_params(axis="x", labelsize=10)
    ax.set_title(
        "One IvyRobot loop, as it ran: your code, then commands2, then ivy_async", fontsize=11
    )
    ax.grid(axis="x", linestyle=":", linewidth=0.4)
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / "ivy-robot-loop.png"
    fig.savefig(target, dpi=110)
    return target.resolve()


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    print(draw(Path(args[0] if args else "docs/img")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
