"""``python -m ivy_async.replay ROBOT LOG [-o OUT]``: replay a match log through the robot's code.

ROBOT is a ``robot.py`` with an ``IvyRobot`` subclass, or ``pkg.module:Robot``; or, for a
program that is not an ``IvyRobot``, ``pkg.module:function`` (or ``file.py:function``) naming an
``async def function(log)``. The log LOG is replayed through it, the replay is written to OUT
(default: beside LOG, ``<name>-replay.wpilog``), and the comparison of the two is printed.

Exit status: 0 when the replay matches the log, 1 at a divergence, 2 for a bad log or robot.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import inspect
import logging
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

import anyio

from ivy_async._errors import IvyError
from ivy_async.replay._compare import compare
from ivy_async.replay._format import ReplayError
from ivy_async.replay._log import Log, replay

__all__ = ["main"]

MATCH, DIVERGED, BAD = 0, 1, 2


class BadRobot(Exception):
    """ROBOT does not name a robot this command can replay."""


def _parser() -> argparse.ArgumentParser:
    doc = __doc__ or ""
    parser = argparse.ArgumentParser(
        prog="python -m ivy_async.replay",
        description=doc.split("\n\n", 1)[1] if "\n\n" in doc else doc,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("robot", metavar="ROBOT", help="robot.py, pkg.module:Robot, or :function")
    parser.add_argument("log", metavar="LOG", help="the .wpilog recorded by ivy_async.replay")
    parser.add_argument(
        "-o", "--output", metavar="OUT", help="where to write the replay (default: beside LOG)"
    )
    parser.add_argument(
        "--partial",
        action="store_true",
        help="replay a truncated log up to its last whole cycle (instead of refusing it)",
    )
    parser.add_argument(
        "--backend",
        choices=("asyncio", "trio"),
        default="asyncio",
        help="the event loop for an async program (default: asyncio)",
    )
    parser.add_argument(
        "--timeline", metavar="PNG", help="also draw the match, first divergence marked"
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (shown on long logs)"
    )
    parser.add_argument(
        "--log",
        dest="log_level",
        metavar="LEVEL",
        default="critical",
        help="also show ivy_async's logging from LEVEL up (default: none; the replay "
        "reproduces the match's failures, and the comparison already reports them)",
    )
    return parser


def _load_module(spec: str) -> Any:
    path = Path(spec)
    if spec.endswith(".py") or path.is_file():
        if not path.is_file():
            raise BadRobot(f"{spec}: no such file")
        sys.path.insert(0, str(path.resolve().parent))  # a robot imports its own modules
        module_spec = importlib.util.spec_from_file_location(path.stem, path)
        if module_spec is None or module_spec.loader is None:
            raise BadRobot(f"{spec}: not a Python module")
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[path.stem] = module
        module_spec.loader.exec_module(module)
        return module
    try:
        return importlib.import_module(spec)
    except ImportError as exc:
        raise BadRobot(f"{spec}: cannot import it: {exc}") from exc


def _ivy_robot() -> type | None:
    """``IvyRobot``, if the robot's code imported it (a robot module that subclasses it has);
    this package sits below ``ivy_async.robotpy`` and does not import it itself."""
    robotpy = sys.modules.get("ivy_async.robotpy")
    found = getattr(robotpy, "IvyRobot", None)
    return found if isinstance(found, type) else None


def _robot_classes(module: Any) -> list[type]:
    IvyRobot = _ivy_robot()
    if IvyRobot is None:
        return []
    return [
        obj
        for obj in vars(module).values()
        if isinstance(obj, type)
        and issubclass(obj, IvyRobot)
        and obj is not IvyRobot
        and obj.__module__ == module.__name__
    ]


def resolve(target: str) -> Callable[[Log], None]:
    """What ROBOT names, as a function that runs it through a replaying log."""
    spec, sep, name = target.rpartition(":")
    if not sep or not name.replace(".", "").replace("_", "").isalnum():
        spec, name = target, ""  # no ":NAME" (a colon in a path, say)
    module = _load_module(spec)
    if name:
        obj: Any = module
        for part in name.split("."):
            if not hasattr(obj, part):
                raise BadRobot(f"{target}: {spec} has no {name!r}")
            obj = getattr(obj, part)
    else:
        found = _robot_classes(module)
        if len(found) != 1:
            what = "no IvyRobot subclass" if not found else "several IvyRobot subclasses"
            raise BadRobot(
                f"{target}: {what} defined there; name one with {spec}:NAME (an IvyRobot "
                "subclass, or an async function that takes the log)"
            )
        obj = found[0]
    if inspect.iscoroutinefunction(obj):
        program = obj
        return lambda log: _run_program(program, log)
    ivy_robot = _ivy_robot()
    if isinstance(obj, type) and ivy_robot is not None and issubclass(obj, ivy_robot):
        robot_class = obj
        return lambda log: _run_robot(robot_class, log)
    raise BadRobot(
        f"{target}: {obj!r} is neither an IvyRobot subclass nor an async function taking the log"
    )


_BACKEND = ["asyncio"]


def _run_program(program: Callable[[Log], Any], log: Log) -> None:
    async def main() -> None:
        await program(log)

    anyio.run(main, backend=_BACKEND[0])


def _run_robot(robot_class: type, log: Log) -> None:
    from ivy_async.replay._robot import replaying_with  # RobotPy is there: the robot uses it

    with replaying_with(log):
        robot = robot_class()
    robot.startCompetition()


class Progress:
    """A text progress bar on stderr, redrawn every percent of the log's cycles."""

    def __init__(self, total: int, stream: TextIO) -> None:
        self._total = total
        self._stream = stream
        self._step = max(1, total // 100)

    def __call__(self, cycle: int) -> None:
        if cycle % self._step and cycle != self._total:
            return
        done = cycle / self._total if self._total else 1.0
        bar = "#" * int(done * 30)
        self._stream.write(f"\rreplaying [{bar:<30}] {done:4.0%} {cycle}/{self._total} cycles")
        if cycle >= self._total:
            self._stream.write("\n")
        self._stream.flush()


LONG_LOG = 1000
"""A log of more cycles than this gets a progress bar (20 s of a 50 Hz match)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = _parser().parse_args(argv)
    _BACKEND[0] = args.backend
    level = logging.getLevelName(args.log_level.upper())
    if not isinstance(level, int):
        print(f"error: --log {args.log_level!r} is not a logging level", file=sys.stderr)
        return BAD
    ivy_logger = logging.getLogger("ivy_async")
    was = ivy_logger.level
    ivy_logger.setLevel(level)
    try:
        return _replay_and_compare(args)
    finally:
        ivy_logger.setLevel(was)


def _replay_and_compare(args: argparse.Namespace) -> int:
    log_path = Path(args.log)
    out = Path(args.output) if args.output else log_path.with_name(f"{log_path.stem}-replay.wpilog")
    try:
        run = resolve(args.robot)
    except BadRobot as exc:
        print(f"error: {exc}", file=sys.stderr)
        return BAD
    except Exception:
        print(f"error: cannot load the robot {args.robot!r}:", file=sys.stderr)
        traceback.print_exc()
        return BAD
    try:
        log = replay(log_path, output=out, partial=args.partial)
    except IvyError as exc:  # ReplayError among them
        print(f"error: {exc}", file=sys.stderr)
        return BAD
    if not args.no_progress and log.cycles > LONG_LOG:
        log.report_progress(Progress(log.cycles, sys.stderr))
    try:
        with log:
            run(log)
    except ReplayError as exc:
        print(f"error: the log does not fit the robot: {exc}", file=sys.stderr)
        return BAD
    except Exception:
        print(f"error: the robot raised while replaying {str(log_path)!r}:", file=sys.stderr)
        traceback.print_exc()
        return BAD
    comparison = compare(log_path, out)
    print(comparison)
    print(f"replay written to {out}")
    if log.truncated:
        print(f"note: {log_path} is truncated; only its whole cycles were replayed")
    if args.timeline:
        from ivy_async.replay._plot import draw_timeline

        print(f"timeline drawn to {draw_timeline(None, args.timeline, comparison=comparison)}")
    return MATCH if comparison.divergence is None else DIVERGED


if __name__ == "__main__":  # pragma: no cover - exercised through subprocesses in the tests
    logging.basicConfig(format="%(levelname)s %(name)s: %(message)s")
    sys.exit(main())
