"""Two benchmark runs on the same tracks, compared track by track (``worldplan compare``, as a script).

    python benchmarks/paired.py runs/value/rhea-value0-seed0 runs/value/rhea-value1-seed0
    python benchmarks/paired.py A B --save benchmarks/results/value --markdown docs/value-table.md

Each argument is a ``worldplan benchmark`` output directory (its ``trials.jsonl``) or a compact
record written by ``--save``. Only tracks both runs finished are compared. Per run: mean +- std,
median, tracks below 0 and below 100, tracks where the car stood still (speed < 1) for more than
100 steps in a row, median ms per decision, the planning precision (int8, bfloat16, float32: it
changes the plans, so compare runs of one precision); then B - A per track: the mean difference +- its
standard error, the median difference and how often B scored higher. ``--save DIR`` writes each
run as one compact JSON file (the config once; per track seed, score, tiles, steps, ms, the
longest standstill, the steps on the grass and the pedals), so the table regenerates without
driving. The driving table gives the tiles, the grass, the pace on the road and, where the
trials recorded them, the speed on the road, the gas, the braking and the steering reversals.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from worldplan.evaluation.compare import compare
from worldplan.evaluation.records import RecordError


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="the reference run (directory or compact record)")
    parser.add_argument("b", type=Path, help="the run compared with it")
    parser.add_argument("--save", type=Path, metavar="DIR", help="write both runs' compact records here")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="also write the table here")
    args = parser.parse_args()
    try:
        _, text = compare(args.a, args.b, args.save, args.markdown)
    except RecordError as err:
        raise SystemExit(str(err)) from None
    print(text)
    if args.save:
        print(f"wrote {args.save}")


if __name__ == "__main__":
    main()
