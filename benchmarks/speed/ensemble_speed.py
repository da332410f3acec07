"""What the ensemble costs a decision: the shipped planner in the shipped model, and in the same
model with an ensemble whose disagreement it pays for, timed interleaved in one run.

    python benchmarks/speed/ensemble_speed.py --ensemble runs/ensemble/shipped/model
    python benchmarks/speed/ensemble_speed.py --ensemble ... --out benchmarks/results/ensemble/speed-DATE-CPU.json

Both plan from the same real-looking state (a frame of track 9300's start encoded by the shipped
VAE) at the precision ``auto`` picks, one thread, as a benchmark worker does; blocks of 5 decisions
alternate between the two so that the machine's drift falls on both. The ensemble's members are
rows of the same fused head product, so the difference is what those rows and their spreads cost.
With ``--members M`` and no ``--ensemble`` a fresh ensemble of M members (random weights: the cost
does not depend on them) is timed instead.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from worldplan import pretrained
from worldplan.config import load_config
from worldplan.env import make_env
from worldplan.files import shown_path
from worldplan.models.world_model import model_files
from worldplan.planning.agent import planning_model
from worldplan.planning.factory import make_planner
from worldplan.planning.precision import cpu_summary, describe_choice


def decision_ms(planner, state, decisions: int) -> list[float]:
    times = []
    for _ in range(decisions):
        began = time.perf_counter()
        planner.act(state)
        times.append(1000 * (time.perf_counter() - began))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ensemble", type=Path, metavar="DIR",
                        help="a model whose MDRNN has an ensemble (train-ensemble's --out)")
    parser.add_argument("--members", type=int, default=5, help="without --ensemble: a fresh one of this many")
    parser.add_argument("--pessimism", type=float, default=1.0, help="planner.pessimism of the ensemble's planner")
    parser.add_argument("--decisions", type=int, default=60, help="decisions timed of each")
    parser.add_argument("--out", type=Path, help="also write the result here as JSON")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(config_file=pretrained.tuned_planner("rhea"))
    world = model_files(pretrained.FOLDER).load()
    shipped, vae = world.mdrnn, world.vae
    ensembled = model_files(args.ensemble).load().mdrnn if args.ensemble else shipped.with_ensemble(args.members)
    frame, _ = make_env(cfg.env).reset(seed=9300)
    z = vae.encode_frame(frame)
    runs = {"shipped": (shipped, cfg.planner),
            f"ensemble of {ensembled.ensemble}, pessimism {args.pessimism:g}":
                (ensembled, replace(cfg.planner, pessimism=args.pessimism))}
    models, times = {}, {name: [] for name in runs}
    for name, (mdrnn, planner_cfg) in runs.items():
        model = planning_model(mdrnn, planner_cfg)
        state = model.observe(model.initial_state(z), torch.zeros(1, 3))
        models[name] = (make_planner(planner_cfg, model, np.random.default_rng(0)), state)
        decision_ms(*models[name], 3)  # warm-up: the TorchScript kernel, the packed weights
    for _ in range(args.decisions // 5):
        for name, (planner, state) in models.items():
            times[name] += decision_ms(planner, state, 5)
    base = float(np.median(times["shipped"]))
    rows = {name: {"median_ms": round(float(np.median(t)), 2), "p95_ms": round(float(np.percentile(t, 95)), 2),
                   "x_shipped": round(float(np.median(t)) / base, 3), "decisions": len(t)} for name, t in times.items()}
    head = f"cpu: {cpu_summary()}; {describe_choice(cfg.planner.precision)}; torch {torch.__version__}, 1 thread"
    print(head)
    for name, row in rows.items():
        print(f"  {name}: {row['median_ms']:.1f} ms a decision (p95 {row['p95_ms']:.1f}), x{row['x_shipped']:.3f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        record = {"cpu": cpu_summary(), "precision": describe_choice(cfg.planner.precision),
                  "torch": torch.__version__, "ensemble": shown_path(args.ensemble) if args.ensemble else None,
                  "rows": rows}
        args.out.write_text(json.dumps(record, indent=1) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
