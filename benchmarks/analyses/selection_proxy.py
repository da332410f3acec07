"""How well a few tracks rank models and planners: 100-track runs against subsets of their own tracks.

    python benchmarks/analyses/selection_proxy.py benchmarks/results/value/*-seed0.json \\
        benchmarks/results/headline/r*-preliminary-random.json \\
        --save benchmarks/results/selection/proxy.json --plot docs/img/selection_proxy.png

Every argument is a run on the same tracks (a ``worldplan benchmark`` directory or a compact
record); only the tracks all of them finished count. For each subset size n the script draws
``--draws`` random sets of n of those tracks (one set for every run at once, as a fixed proxy set
would be) and reports, over the draws:

- the Spearman rank correlation between the runs' means on the set and their means on all tracks
  (mean and 10th percentile): how well n fixed tracks rank all the runs;
- for each pair of runs whose full difference is at least 2 standard errors (a difference the full
  benchmark resolves), how often the set's paired difference has the same sign: how often n
  tracks pick the better of two.

A proxy on tracks outside the benchmark behaves like a random set of the same size, so this tells
what a selection check on n tracks can resolve before anyone drives it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from worldplan.evaluation.records import RecordError, load_run, score_matrix, subset_agreement


def plot(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["rows"]
    n = [r["tracks"] for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.plot(n, [r["spearman_mean"] for r in rows], "o-", label="mean")
    left.plot(n, [r["spearman_p10"] for r in rows], "s--", label="10th percentile")
    left.set(xlabel="tracks in the proxy set", ylabel="Spearman with the full mean",
             title=f"ranking {len(result['runs'])} runs", ylim=(-0.05, 1.05))
    left.legend()
    right.plot(n, [r["pair_sign_agreement"] for r in rows], "o-", label="mean over pairs")
    right.plot(n, [r["closest_pair_sign_agreement"] for r in rows], "s--", label="closest pair")
    right.set(xlabel="tracks in the proxy set", ylabel="picks the better run", ylim=(0.45, 1.02),
              title=f"{result['resolved_pairs']} pairs the full run resolves (>= 2 SE)")
    right.legend()
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.suptitle(f"subsets of {result['tracks']} benchmark tracks, {result['draws']} draws each")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="runs on the same tracks (directories or records)")
    parser.add_argument("--sizes", nargs="+", type=int, default=[5, 10, 20, 30, 50])
    parser.add_argument("--draws", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", type=Path, metavar="FILE", help="write the result as JSON")
    parser.add_argument("--plot", type=Path, metavar="PNG")
    args = parser.parse_args()
    if len(args.runs) < 3:
        parser.error("rank correlation needs at least 3 runs")
    try:
        runs = [load_run(p) for p in args.runs]
        scores, seeds = score_matrix(runs)
        result = subset_agreement(scores, args.sizes, args.draws, args.seed)
    except RecordError as err:
        raise SystemExit(str(err)) from None
    result = {"runs": {r["name"]: round(float(m), 2) for r, m in zip(runs, scores.mean(1), strict=True)},
              "tracks": len(seeds), "draws": args.draws, "seed": args.seed} | result
    for name, mean in sorted(result["runs"].items(), key=lambda kv: -kv[1]):
        print(f"{mean:7.1f}  {name}")
    print(f"{result['resolved_pairs']} of {result['pairs']} pairs differ by >= 2 SE over {len(seeds)} tracks")
    print("| tracks | Spearman (mean) | Spearman (10th pct) | picks the better (mean) | closest pair |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for r in result["rows"]:
        agree = "-" if r["pair_sign_agreement"] is None else f"{r['pair_sign_agreement']:.2f}"
        worst = "-" if r["closest_pair_sign_agreement"] is None else f"{r['closest_pair_sign_agreement']:.2f}"
        print(f"| {r['tracks']} | {r['spearman_mean']:.2f} | {r['spearman_p10']:.2f} | {agree} | {worst} |")
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps(result, indent=1) + "\n")
    if args.plot:
        plot(result, args.plot)


if __name__ == "__main__":
    main()
