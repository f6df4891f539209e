"""Run every benchmark, print the table and write ``benchmarks/results/latest.json``.

python -m benchmarks                    # the full table, a few minutes
python -m benchmarks --smoke            # tiny sizes, one round (seconds; CI runs this)
python -m benchmarks --full-periodic    # the periodic loop for 10,000 ticks (100 s more)
python -m benchmarks --only handover,memory   # a few groups (a group's name, or its start)
python -m benchmarks --plot docs/img/benchmarks.png
python -m benchmarks --docs             # also redraw the plot and the table in docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from ._suite import GROUPS, Config, environment, header, run_suite, select_groups
from .peers._timing import clock_name, use_wall_clock

RESULTS = Path(__file__).resolve().parent / "results" / "latest.json"
DOCS = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
PLOT = DOCS.parent / "img" / "benchmarks.png"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--smoke", action="store_true", help="tiny sizes, one round")
    parser.add_argument(
        "--only",
        metavar="GROUP[,GROUP]",
        help="run only these groups (a group's name or its start, any case): "
        + "; ".join(GROUPS).replace("%", "%%"),  # argparse formats help with %
    )
    parser.add_argument("--rounds", type=int, help="rounds per row (default 5)")
    parser.add_argument("--ticks", type=int, help="timed ticks per round (default 200)")
    parser.add_argument(
        "--full-periodic", action="store_true", help="run the periodic loop for 10,000 ticks"
    )
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"JSON file (default {RESULTS})")
    parser.add_argument("--plot", type=Path, help="also draw µs per tick against N (matplotlib)")
    parser.add_argument(
        "--docs",
        action="store_true",
        help=f"also write the plot to {PLOT} and the table into {DOCS} (a full run only)",
    )
    parser.add_argument(
        "--wall", action="store_true", help="time with perf_counter (default: thread CPU time)"
    )
    args = parser.parse_args(argv)
    use_wall_clock(args.wall)
    try:
        groups = select_groups(args.only)
    except ValueError as exc:
        parser.error(str(exc))
    if args.docs and (args.only or args.smoke):
        parser.error("--docs writes the docs' table from a full run: not with --only or --smoke")

    cfg = Config.smoke_run() if args.smoke else Config()
    if args.rounds:
        cfg = dataclasses.replace(cfg, rounds=args.rounds)
    if args.ticks:
        cfg = dataclasses.replace(cfg, ticks=args.ticks)
    if args.full_periodic:
        cfg = dataclasses.replace(cfg, periodic_ticks=10_000)

    started = time.perf_counter()
    print(header())
    rows = run_suite(cfg, progress=lambda line: print(line, flush=True), groups=groups)
    elapsed = time.perf_counter() - started
    print(
        f"\n{len(rows)} rows in {elapsed:.0f} s; medians over {cfg.rounds} round(s);"
        f" clock: {clock_name()}"
    )
    missed = [row for row in rows if row.met is False]
    for row in missed:
        print(f"target missed: {row.group} / {row.name} / {row.backend}: {row.target}")

    report = {
        "config": {**dataclasses.asdict(cfg), "groups": groups},
        "environment": {**environment(), "clock": clock_name()},
        "seconds": elapsed,
        "rows": [row.as_json() for row in rows],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {args.out}")
    if args.plot or args.docs:
        from .plot import plot

        for out in [p for p in (args.plot, PLOT if args.docs else None) if p is not None]:
            plot(report, out)
            print(f"wrote {out}")
    if args.docs:
        from .plot import update_docs

        update_docs(report, DOCS)
        print(f"wrote the table into {DOCS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
