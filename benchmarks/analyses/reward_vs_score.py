"""Reward MSE against planning score across trained world models (thesis figure 5.19).

    python benchmarks/analyses/reward_vs_score.py                      # the models of this repo's runs
    python benchmarks/analyses/reward_vs_score.py --trials 5 --out runs/headline/reward_vs_score.png

For each model (a ``train-mdrnn`` run directory, whose model.json names its VAE): the reward MSE
and NLL on the held-out episodes of model1's first dataset (one split, which none of the models
trained on; sequences of 500 steps, so the numbers compare), and the
mean score of the same planner (the tuned RHEA of model1) on the same first
``--trials`` random tracks, from a ``worldplan benchmark`` run it makes (resumable) or reuses.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import load_config
from worldplan.files import read_json_lines
from worldplan.models.world_model import model_files
from worldplan.training.figures import save_figure
from worldplan.training.mdrnn import held_out_metrics

ROOT = Path(__file__).resolve().parents[2]
MODELS = [  # label, model directory, benchmark directory (made if missing)
    ("shipped: + 32 episodes of the planner's own driving", "runs/pretrained/mdrnn-agent1",
     "runs/headline/rhea-tuned-random"),
    ("+ a second round of 32 planner episodes", "runs/pretrained/mdrnn-agent2",
     "runs/agent-eval/agent2-rhea-tuned-random"),
    ("model L fine-tuned on both datasets (shipped before)", "runs/pretrained/mdrnn-speed",
     "runs/headline-speed/rhea-tuned-random"),
    ("fine-tuned on 72 of the 168 varied-speed episodes", "runs/pretrained/mdrnn-speed72",
     "runs/models/speed72"),
    ("model L, first dataset only", "runs/pretrained/mdrnn", "runs/models/stage1"),
    ("512 units, seq 64, first dataset", "runs/variants/seq64", "runs/models/seq64"),
    ("512 units, seq 64, reward weight 10", "runs/variants/seq64-rw10", "runs/models/seq64-rw10"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--data", type=Path, default=ROOT / "data/pretrained")
    parser.add_argument("--out", type=Path, default=ROOT / "runs/headline/reward_vs_score.png")
    args = parser.parse_args()
    cfg = load_config(config_file=ROOT / "benchmarks/configs/model1-pretrained.toml")
    rows = []
    for label, model, bench in MODELS:
        bench = ROOT / bench
        trials_file = bench / "trials.jsonl"
        have = read_json_lines(trials_file) if trials_file.is_file() else []
        if len(have) < args.trials:
            subprocess.run([sys.executable, "-m", "worldplan", "benchmark", "--model", str(ROOT / model),
                            "--config", str(ROOT / "benchmarks/models/model1/rhea.toml"),
                            "--trials", str(args.trials), "--out", str(bench), "--no-progress"], check=True)
            have = read_json_lines(trials_file)
        scores = np.array([t["score"] for t in sorted(have, key=lambda t: t["trial"])[: args.trials]])
        with torch.no_grad():
            metrics = held_out_metrics(model_files(ROOT / model).load(), cfg, [args.data])
        rows.append({"model": label, "reward_mse": float(metrics["reward_mse"]), "nll_per_dim": float(metrics["gmm"]),
                     "score_mean": float(scores.mean()), "score_std": float(scores.std()), "trials": len(scores)})
        print(json.dumps(rows[-1]))
    print("\n| model | held-out reward MSE | NLL / dim | mean score (tracks) |\n| --- | ---: | ---: | --- |")
    for r in rows:
        print(f"| {r['model']} | {r['reward_mse']:.4f} | {r['nll_per_dim']:.3f} | "
              f"{r['score_mean']:.0f} +- {r['score_std']:.0f} ({r['trials']}) |")
    fig = Figure(figsize=(5, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    for r in rows:
        ax.errorbar(r["reward_mse"], r["score_mean"], yerr=r["score_std"], marker="o", capsize=3, label=r["model"])
    ax.set_xlabel("held-out reward MSE")
    ax.set_ylabel(f"mean score, tuned RHEA, {args.trials} random tracks")
    ax.legend(fontsize=6)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, args.out, dpi=110)
    args.out.with_suffix(".json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
