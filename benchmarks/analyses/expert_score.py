"""Score of the expert driver on random tracks (issue bar: mean >= 800 over 20 tracks).

    python benchmarks/analyses/expert_score.py                  # tracks of seeds 0..19, the game's start
    python benchmarks/analyses/expert_score.py --tracks 50 --seed 1000 --policy noisy_expert

Runs the same code path as ``worldplan collect`` (episodes are written to a temporary
directory and thrown away), with the game's full 1000-frame limit, and prints one line per
track and the mean +- std.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
from pathlib import Path

import numpy as np

from worldplan.config import load_config
from worldplan.data.collector import MANIFEST, collect


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tracks", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0, help="first track seed")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--policy", default="expert", choices=("expert", "noisy_expert"))
    parser.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE")
    args = parser.parse_args()
    cfg = load_config(overrides=[f"collect.policy='{args.policy}'", f"collect.episodes={args.tracks}",
                                 f"collect.seed={args.seed}", f"collect.workers={args.workers}",
                                 "collect.max_steps=1000", "collect.start='default'", *args.overrides])
    with tempfile.TemporaryDirectory() as tmp:
        report = collect(cfg, Path(tmp), progress=True)
        entries = [json.loads(line) for line in (Path(tmp) / MANIFEST).read_text().splitlines()]
    entries.sort(key=lambda e: e["index"])
    for e in entries:
        print(f"track seed {e['seed']:>5}: score {e['score']:7.1f} in {e['length']} steps")
    scores = np.array([e["score"] for e in entries])
    print(f"{args.policy} on {len(scores)} tracks (seeds {args.seed}..{args.seed + args.tracks - 1}): "
          f"mean {scores.mean():.1f} +- {scores.std():.1f} (min {scores.min():.1f}, max {scores.max():.1f}); "
          f"{report.steps / report.seconds:.0f} env steps/s on {platform.machine()} with {args.workers} workers")
    if report.failures:
        raise SystemExit(f"{len(report.failures)} tracks failed: {report.failures}")


if __name__ == "__main__":
    main()
