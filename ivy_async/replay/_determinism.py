"""`check_deterministic`: run a scenario several ways and prove it decides the same each time.

A scenario is an async function that takes a recording [`Log`][ivy_async.replay.Log] and runs a
program on ``log.clock`` (a virtual clock underneath), attaching its scheduler. It is run once
per backend in this process and, for each hash seed asked for, in a fresh Python process with
that ``PYTHONHASHSEED``; every run's decisions and outputs are compared with the first's. A
requirement set iterated in hash order, a dict keyed by ``id()``, a wall-clock read or a
thread's timing leaking into a decision shows up as a divergence, named.

``python -m ivy_async.replay._determinism MODULE:FUNCTION BACKEND OUT`` is the child process.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import tempfile
from collections.abc import Awaitable, Callable, Sequence
from pathlib import Path

import anyio

from ivy_async._errors import IvyTypeError, IvyValueError
from ivy_async.testing import VirtualClock

from ._compare import Comparison, compare
from ._log import Log, record

__all__ = ["check_deterministic"]

Scenario = Callable[[Log], Awaitable[None]]


def _record(scenario: Scenario, backend: str, path: Path) -> None:
    async def main() -> None:
        with record(path, clock=VirtualClock()) as log:
            await scenario(log)

    anyio.run(main, backend=backend)


def _target(scenario: Scenario) -> str:
    module = getattr(scenario, "__module__", None)
    name = getattr(scenario, "__qualname__", "")
    if not module or "<" in name or module == "__main__":
        raise IvyValueError(
            f"check_deterministic: hash_seeds needs a scenario importable in another process "
            f"(a module-level function), got {scenario!r}"
        )
    return f"{module}:{name}"


def check_deterministic(
    scenario: Scenario,
    *,
    backends: Sequence[str] = ("asyncio", "trio"),
    hash_seeds: Sequence[int] = (),
    timeout: float = 120.0,
) -> list[Comparison]:
    """Run ``scenario`` on each backend (and in a fresh process per hash seed) and assert that
    every run made the same decisions and outputs as the first; returns the comparisons.

    Raises ``AssertionError`` with the comparison's report at the first divergence, so it reads
    well in pytest:

        async def scenario(log: replay.Log) -> None:
            async with Scheduler(period=None, clock=log.clock) as sched:
                log.attach(sched)
                ...

        def test_the_climb_is_deterministic() -> None:
            replay.check_deterministic(scenario, hash_seeds=(0, 1, 2))

    Call it from a plain (synchronous) test: it runs its own event loops.
    """
    if not callable(scenario):
        raise IvyTypeError(f"check_deterministic: scenario must be callable, got {scenario!r}")
    if not backends:
        raise IvyValueError("check_deterministic: give at least one backend")
    target = _target(scenario) if hash_seeds else ""
    comparisons: list[Comparison] = []
    with tempfile.TemporaryDirectory(prefix="ivy_async-determinism-") as tmp:
        logs: list[tuple[str, Path]] = []
        for backend in backends:
            path = Path(tmp) / f"{backend}.wpilog"
            _record(scenario, backend, path)
            logs.append((f"{backend} run", path))
        for seed in hash_seeds:
            path = Path(tmp) / f"seed-{seed}.wpilog"
            env = {**os.environ, "PYTHONHASHSEED": str(seed)}
            done = subprocess.run(
                [sys.executable, "-m", "ivy_async.replay._determinism", target, backends[0], path],
                env=env,
                capture_output=True,
                text=True,
                timeout=timeout,
                check=False,
            )
            if done.returncode != 0:
                raise AssertionError(
                    f"check_deterministic: the run with PYTHONHASHSEED={seed} failed:\n"
                    f"{done.stderr.strip()}"
                )
            logs.append((f"PYTHONHASHSEED={seed} run", path))
        first_name, first = logs[0]
        for name, path in logs[1:]:
            comparison = compare(first, path)
            comparisons.append(comparison)
            if comparison.divergence is not None:
                raise AssertionError(
                    f"{scenario.__qualname__} is not deterministic: the {first_name} and the "
                    f"{name} differ.\n{comparison}"
                )
    return comparisons


def _main(argv: Sequence[str]) -> int:
    target, backend, out = argv
    module, _, name = target.partition(":")
    obj: object = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    _record(obj, backend, Path(out))  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":  # pragma: no cover - run in a child process
    sys.exit(_main(sys.argv[1:]))
