"""Does the value head know that the road is about to be lost, past the planner's horizon?

    python benchmarks/analyses/value_foresight.py data/model2 --model benchmarks/models/model2 \
        --out benchmarks/results/model2/value_foresight.json

The planner imagines ``horizon x action_repeat`` frames (30 with the shipped rhea.toml) and adds
the value V(z, h) of the last imagined state; a corner that a too-fast car cannot take is lost
only later, so only the value can warn of it. On the held-out labelled episodes of a dataset
(the split the trainers use; ``--split all`` adds the training episodes, ``--policies`` keeps
those some policies drove), every frame with all four wheels on the road and none on the grass
for the next ``--horizon`` frames is a case; it is *doomed* if all four wheels (``--wheels``) leave the road
within the ``--beyond`` frames after that, *safe* if they stay on. Reported, per speed band (the
true speed's terciles over the cases) and over all:

- the AUROC of -V for doomed against safe (0.5: the value cannot tell them apart),
- the AUROC of the true speed itself (what a value that knew only the speed could reach),
- the mean V of each group, and its rank correlation with the speed;

and the same over all speeds per policy that drove the episode: the clean expert leaves the road
only in its reckless stretches (full gas into corners, ``expert.overspeed_prob``), a speed the
value could know to be too high; the noisy expert's drift-outs and Brownian's departures are the
policy's dice, which no value of the state can foresee.

The labels (true speed, wheels on the grass) are privileged and read here only, for measuring.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from worldplan import pretrained
from worldplan.data.dataset import Dataset
from worldplan.evaluation.records import spearman
from worldplan.models.world_model import model_files
from worldplan.training.data import load_split
from worldplan.training.states import states_of
from worldplan.training.value import values


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a positive's score > a negative's), ties counted half (Mann-Whitney); nan if a side is empty."""
    if not len(positive) or not len(negative):
        return float("nan")
    scores = np.concatenate([positive, negative])
    _, inverse, counts = np.unique(scores, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2)[inverse]  # 1-based, ties at their mean rank
    return float((ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2)
                 / (len(positive) * len(negative)))


def cases(grass_wheels: np.ndarray, horizon: int, beyond: int, wheels: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices (of an episode's T + 1 frames) of the doomed and the safe cases; off the road
    means at least ``wheels`` wheels on the grass."""
    off = grass_wheels >= wheels
    touching = grass_wheels > 0
    doomed, safe = [], []
    for t in range(len(off) - horizon - beyond):
        if touching[t] or off[t + 1: t + horizon + 1].any():
            continue
        (doomed if off[t + horizon + 1: t + horizon + beyond + 1].any() else safe).append(t)
    return np.array(doomed, int), np.array(safe, int)


def group(v: np.ndarray, speed: np.ndarray) -> dict:
    return {"cases": int(len(v)), "mean_value": float(v.mean()) if len(v) else float("nan"),
            "mean_speed": float(speed.mean()) if len(v) else float("nan"),
            "value_speed_spearman": float(spearman(v, speed)) if len(v) > 2 else float("nan")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("data", type=Path, nargs="+", help="labelled dataset directories (episode format 2)")
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="a model directory whose MDRNN has a value head (default: the shipped model)")
    parser.add_argument("--horizon", type=int, default=30, help="frames the planner imagines (default 30)")
    parser.add_argument("--beyond", type=int, default=60, help="frames past the horizon that a departure counts")
    parser.add_argument("--wheels", type=int, default=4, choices=range(1, 5),
                        help="wheels on the grass that count as off the road (default 4: all)")
    parser.add_argument("--test-fraction", type=float, default=0.08, help="the trainers' held-out share")
    parser.add_argument("--seed", type=int, default=0, help="the trainers' split seed")
    parser.add_argument("--split", choices=("test", "all"), default="test",
                        help="the held-out episodes, or all (the value's training episodes too: in-sample)")
    parser.add_argument("--policies", nargs="+", help="only the episodes these policies drove (default: all)")
    parser.add_argument("--out", type=Path, help="write the result as JSON here")
    args = parser.parse_args()

    train, test = load_split(Dataset(args.data), args.test_fraction, args.seed)
    test = [e for e in (test if args.split == "test" else train + test) if e.labels is not None
            and (not args.policies or e.meta.get("policy") in args.policies)]
    if not test:
        raise SystemExit("no chosen episode has probe labels: collect with episode format 2")
    world = model_files(args.model).load()
    world.vae.eval(), world.mdrnn.eval()
    with torch.no_grad():
        v = values(world.mdrnn, states_of(world, test)).numpy()
    doomed_v, safe_v, doomed_s, safe_s, doomed_p, safe_p = [], [], [], [], [], []
    for i, e in enumerate(test):
        names = e.meta["label_names"]
        grass, speed = e.labels[:, names.index("grass_wheels")], e.labels[:, names.index("speed")]
        doomed, safe = cases(grass, args.horizon, args.beyond, args.wheels)
        doomed_v.append(v[i, doomed]), safe_v.append(v[i, safe])
        doomed_s.append(speed[doomed]), safe_s.append(speed[safe])
        policy = e.meta.get("policy", "")
        doomed_p.append(np.full(len(doomed), policy, object)), safe_p.append(np.full(len(safe), policy, object))
    doomed_v, safe_v, doomed_s, safe_s, doomed_p, safe_p = map(
        np.concatenate, (doomed_v, safe_v, doomed_s, safe_s, doomed_p, safe_p))

    def compare(in_d: np.ndarray | slice, in_s: np.ndarray | slice) -> dict:
        """The AUROCs and the groups of the doomed cases ``in_d`` against the safe ones ``in_s``."""
        return {"auroc_value": auroc(-doomed_v[in_d], -safe_v[in_s]),
                "auroc_speed": auroc(doomed_s[in_d], safe_s[in_s]),
                "doomed": group(doomed_v[in_d], doomed_s[in_d]), "safe": group(safe_v[in_s], safe_s[in_s])}

    edges = np.quantile(np.concatenate([doomed_s, safe_s]), [0, 1 / 3, 2 / 3, 1])
    bands = []
    for k, (low, high) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        in_d = (doomed_s >= low) & ((doomed_s < high) | (k == 2))
        in_s = (safe_s >= low) & ((safe_s < high) | (k == 2))
        bands.append({"speed": [float(low), float(high)]} | compare(in_d, in_s))
    policies = {policy: compare(doomed_p == policy, safe_p == policy) for policy in sorted(set(doomed_p) | set(safe_p))}
    result = {"data": [str(d) for d in args.data], "model": str(args.model),
              "split": args.split, "policies": args.policies, "episodes": len(test),
              "horizon": args.horizon, "beyond": args.beyond, "wheels": args.wheels,
              "all": compare(slice(None), slice(None)),
              "speed_bands": bands, "by_policy": policies}
    chosen = "held-out" if args.split == "test" else "training and held-out"
    print(f"{len(test)} {chosen} episodes; cases on the road for the next {args.horizon} frames, doomed if "
          f"{args.wheels} or more wheels leave it within {args.beyond} frames after")
    print(f"{'cases':>14} {'doomed':>7} {'safe':>7} {'AUROC -V':>9} {'AUROC speed':>12} {'V doomed':>9} "
          f"{'V safe':>8} {'rho(V,speed) safe':>18}")
    rows = [("all", result["all"])] + [(f"speed {b['speed'][0]:.0f}-{b['speed'][1]:.0f}", b) for b in bands]
    for name, row in rows + list(policies.items()):
        print(f"{name:>14} {row['doomed']['cases']:>7} {row['safe']['cases']:>7} {row['auroc_value']:>9.3f} "
              f"{row['auroc_speed']:>12.3f} {row['doomed']['mean_value']:>9.1f} {row['safe']['mean_value']:>8.1f} "
              f"{row['safe']['value_speed_spearman']:>18.3f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
