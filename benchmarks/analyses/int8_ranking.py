"""How faithfully each low precision ranks plans on this CPU, from real states of a real drive.

    python benchmarks/analyses/int8_ranking.py                        # the shipped agent, track 9300, 20 states
    python benchmarks/analyses/int8_ranking.py --out benchmarks/results/int8/ranking-DATE-CPU.json

The shipped agent (``--model`` and ``--config``: another) drives one track in float32
(``--track``, outside the benchmark's, the selection and the tuning tracks); at every
``--every``-th decision its model state is kept with two sets of plans from it: the plans its
planner scored for that decision (an evolved population, close in fitness: the hard case) and
``--plans`` random plans. Each set is scored again from that state at
float32 and at int8 with 8-bit and with 7-bit activations (fbgemm's ``reduce_range``), whatever
this CPU would choose (on a CPU without AVX-512 VNNI the 8-bit path is the saturating one that
``planner.precision`` never takes there; bfloat16 too where the CPU has AVX-512 BF16). Per
precision: the Spearman correlation of its fitness with float32's (mean and lowest over states),
how often its best plan is float32's best, and its best plan's regret, the float32 fitness lost
by playing it, in float32 fitness standard deviations of the set.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from worldplan import pretrained
from worldplan.config import EnvConfig, PlannerConfig, load_config
from worldplan.env.car_racing import make_env
from worldplan.evaluation.episode import run_episode
from worldplan.evaluation.records import spearman
from worldplan.files import shown_path
from worldplan.models.world_model import model_files
from worldplan.planning.agent import load_agent
from worldplan.planning.factory import make_planner
from worldplan.planning.operators import random_genomes
from worldplan.planning.precision import cpu_summary, supported
from worldplan.planning.simulated_env import SimulatedEnv

# name -> (precision, 7-bit activations); the activation width is set on the model's layers after it
# is built, since planner.precision never takes the saturating 8-bit path on a CPU without VNNI
VARIANTS = {"int8, 8-bit activations": ("int8", False), "int8, 7-bit activations": ("int8", True),
            "bfloat16": ("bfloat16", False)}


def model_in(mdrnn, precision: str, seven_bit: bool) -> SimulatedEnv:
    """The planning model at ``precision``; at int8 with activations of 7 bits or of 8."""
    model = SimulatedEnv(mdrnn, 0.0, precision)
    if precision == "int8":
        model._lstm.reduce_range = model._head.reduce_range = seven_bit
    return model


def drive_states(model: Path, cfg: PlannerConfig, env_cfg: EnvConfig, track: int, steps: int,
                 every: int) -> tuple[object, list[tuple[object, np.ndarray]]]:
    """Drive ``track`` in float32 for ``steps`` frames with the model in the directory ``model`` ->
    (its MDRNN, [(state, genomes the planner scored there (N, H, G))] at every ``every``-th decision)."""
    agent = load_agent(model_files(model), replace(cfg, precision="float32"))
    kept = []

    def keep(t: int, frame, action) -> None:
        if t % every == every - 1:
            kept.append((agent.planned_from, np.unique(np.concatenate(agent.planner.evaluate.scored), axis=0)))

    run_episode(make_env(env_cfg), agent, track, max_steps=steps, on_step=keep)
    return agent.mdrnn, kept


def agreement(reference: np.ndarray, fitness: np.ndarray) -> dict:
    """One state's plans scored at float32 (``reference``) and at another precision (``fitness``)."""
    best = int(np.argmax(fitness))
    spread = reference.std()
    return {"spearman": float(spearman(fitness, reference)), "same_best": best == int(np.argmax(reference)),
            "regret_sd": float((reference.max() - reference[best]) / spread) if spread > 0 else 0.0}


def measure(mdrnn, cfg: PlannerConfig, kept, plans: int, seed: int, variants: dict) -> dict:
    """name -> plan set -> the mean / lowest Spearman, share of the same best plan and mean regret."""
    rng = np.random.default_rng(seed)
    models = {name: model_in(mdrnn, *spec) for name, spec in {"float32": ("float32", False), **variants}.items()}
    found = {name: {"evolved": [], "random": []} for name in variants}
    for state, evolved in kept:
        sets = {"evolved": evolved,
                "random": random_genomes(rng, plans, cfg.horizon, evolved.shape[-1], cfg.gene_correlation)}
        for kind, genomes in sets.items():
            scores = {name: make_planner(replace(cfg, precision=model.precision), model).evaluate(genomes, state)
                      for name, model in models.items()}
            for name in variants:
                found[name][kind].append(agreement(scores["float32"], scores[name]))
    return {name: {kind: {"states": len(rows), "plans_mean": float(np.mean([len(g) for _, g in kept]))
                          if kind == "evolved" else plans,
                          "spearman_mean": float(np.mean([r["spearman"] for r in rows])),
                          "spearman_min": float(np.min([r["spearman"] for r in rows])),
                          "same_best": float(np.mean([r["same_best"] for r in rows])),
                          "regret_sd_mean": float(np.mean([r["regret_sd"] for r in rows]))}
                   for kind, rows in sets_of.items()}
            for name, sets_of in found.items()}


def table(result: dict) -> list[str]:
    lines = ["| precision | plans | states | Spearman mean | lowest | same best plan | regret (float32 SD) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for name, kinds in result.items():
        for kind, r in kinds.items():
            lines.append(f"| {name} | {kind} ({r['plans_mean']:.0f} a state) | {r['states']} | "
                         f"{r['spearman_mean']:.4f} | {r['spearman_min']:.4f} | {100 * r['same_best']:.0f}% | "
                         f"{r['regret_sd_mean']:.3f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=pretrained.FOLDER, metavar="DIR",
                        help="the model directory (default: the shipped model)")
    parser.add_argument("--config", default=str(pretrained.tuned_planner("rhea")), help="the planner")
    parser.add_argument("--track", type=int, default=9300, help="the track driven (its seed)")
    parser.add_argument("--steps", type=int, default=400, help="frames driven")
    parser.add_argument("--every", type=int, default=20, help="keep every n-th decision's state")
    parser.add_argument("--plans", type=int, default=64, help="random plans scored at each kept state")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random plans")
    parser.add_argument("--out", type=Path, help="also write the result here as JSON, the table beside it (.md)")
    args = parser.parse_args()
    if args.steps < args.every or args.every < 1 or args.plans < 2:
        parser.error("need --every >= 1, --steps >= --every and --plans >= 2")
    torch.set_num_threads(1)
    cfg = load_config(config_file=args.config)
    variants = {n: v for n, v in VARIANTS.items() if v[0] != "bfloat16" or supported("bfloat16")}
    mdrnn, kept = drive_states(args.model, cfg.planner, cfg.env, args.track, args.steps, args.every)
    result = measure(mdrnn, cfg.planner, kept, args.plans, args.seed, variants)
    head = [f"cpu: {cpu_summary()}; torch {torch.__version__}, 1 thread",
            f"model: {shown_path(args.model)}; planner: {shown_path(args.config)}; track {args.track}, "
            f"{len(kept)} states (every {args.every}th of {args.steps} frames, driven in float32)"]
    lines = [*head, "", *table(result)]
    print("\n".join(lines))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        given = {k: shown_path(v) if isinstance(v, (str, Path)) else v for k, v in vars(args).items()}
        record = {"cpu": cpu_summary(), "torch": torch.__version__, "args": given, "result": result}
        args.out.write_text(json.dumps(record, indent=1) + "\n")
        args.out.with_suffix(".md").write_text("\n".join(lines) + "\n")
        print(f"wrote {args.out} and {args.out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
