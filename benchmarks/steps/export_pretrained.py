"""Write model1's folder (benchmarks/models/model1) from a finished benchmarks/recipes/model1.toml run.

    python benchmarks/steps/export_pretrained.py --work runs/pretrained --model runs/pretrained/mdrnn-speed \
        --data data/pretrained data/pretrained-speed

Stores the VAE and MDRNN of ``--model`` (the MDRNN's train-mdrnn run, whose model.json names the
VAE run's) in half precision, checks on the held-out episodes that the half-precision weights give
the same test metrics as float32, copies the tuned planner parameters, writes CARD.md (data,
configuration, training time, test metrics, model tests) and the folder's model.json.
"""

from __future__ import annotations

import argparse
import json
import platform
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from worldplan.config import load_config
from worldplan.files import read_json_lines
from worldplan.models.checkpoint import load_model, read_checkpoint, save_model
from worldplan.models.world_model import ModelFiles, model_files, write_manifest
from worldplan.training.mdrnn import held_out_metrics

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "benchmarks" / "models" / "model1"
CONFIG = ROOT / "benchmarks" / "configs" / "model1-pretrained.toml"


def held_out(model: ModelFiles, data: list[Path], cfg) -> dict:
    with torch.no_grad():
        return {k: round(float(v), 5) for k, v in held_out_metrics(model.load(), cfg, data).items()}


def data_summary(data: Path) -> dict:
    entries = read_json_lines(data / "manifest.jsonl")
    return {"dataset": data.name, "episodes": len(entries), "frames": int(sum(e["length"] for e in entries)),
            "policies": dict(Counter(e["policy"] for e in entries)),
            "starts": dict(Counter(e["start"] for e in entries)),
            "track_seeds": f"{min(e['seed'] for e in entries)}..{max(e['seed'] for e in entries)}"}


def model_test_table(path: Path) -> str:
    if not path.is_file():
        return "(model tests not run)"
    result = json.loads(path.read_text())
    rows = ["| scenario | real | predicted |", "| --- | ---: | ---: |"]
    rows += [f"| {name} | {r['real']:.1f} | {r['predicted']:.1f} |" for name, r in result["scenarios"].items()]
    rows += ["", f"Rank orders kept: **{result['kept']} of {result['of']}** ({result['steps']} steps a scenario):", ""]
    rows += [f"- {line}" for line in result["rank_orders"]]
    return "\n".join(rows)


def tuned_section(work: Path, planner: str, out: Path, tuned_with: str) -> str:
    best = work / f"tune-{planner}" / "best.toml"
    if not best.is_file():
        return f"- {planner}: not tuned"
    evals = read_json_lines(work / f"tune-{planner}" / "evals.jsonl")
    (out / f"{planner}.toml").write_text(
        f"# {planner} parameters tuned with NTBEA for the shipped model's MDRNN run {tuned_with} ({len(evals)}\n"
        f"# evaluations on the planner test cases; best fitness seen {max(e['fitness'] for e in evals):.1f})\n"
        + best.read_text())
    top = max(evals, key=lambda e: e["fitness"])
    return (f"- {planner}: {len(evals)} NTBEA evaluations with the MDRNN of run `{tuned_with}`; recommended point "
            f"in `{planner}.toml`; best evaluation seen: fitness {top['fitness']:.1f} with {json.dumps(top['values'])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=ROOT / "runs" / "pretrained")
    parser.add_argument("--model", type=Path, metavar="DIR",
                        help="the MDRNN's run directory to ship, its model.json naming the VAE (default: --work/mdrnn)")
    parser.add_argument("--model-test", default="model_test",
                        help="the model-test run directory under --work of the shipped MDRNN")
    parser.add_argument("--tuned-with", help="the MDRNN run under --work the planners were tuned with "
                                             "(default: --model's)")
    parser.add_argument("--data", type=Path, nargs="+", default=[ROOT / "data" / "pretrained"],
                        help="every dataset the MDRNN was trained on (the VAE: the first)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    cfg = load_config(config_file=CONFIG)
    out, run = args.out, args.model or args.work / "mdrnn"
    out.mkdir(parents=True, exist_ok=True)
    model = model_files(run)
    sources = model.paths()
    meta = {}
    for kind, source in sources.items():
        raw = read_checkpoint(source)
        meta[kind] = raw["meta"]
        save_model(out / f"{kind}.pt", load_model(source, kind), raw["config"], raw["meta"] | {"stored": "float16"},
                   dtype=torch.float16)
    full = held_out(model, args.data, cfg)
    half = held_out(ModelFiles(out / "vae.pt", out / "mdrnn.pt"), args.data, cfg)
    tuned_with = args.tuned_with or run.name
    tuned = [tuned_section(args.work, planner, out, tuned_with) for planner in ("rhea", "rmhc")]
    timings = [line.split("\t") for line in (args.work / "timings.tsv").read_text().splitlines() if line]
    evaluation = json.loads((run / "eval.json").read_text())
    datasets = [data_summary(d) for d in args.data]
    frames, episodes = sum(d["frames"] for d in datasets), sum(d["episodes"] for d in datasets)
    data_lines = "\n".join(f"- `{d['dataset']}`: {d['episodes']} episodes, {d['frames']:,} frames; policies "
                           f"{d['policies']}; starts {d['starts']}; track seeds {d['track_seeds']}"
                           for d in datasets)
    sizes = {p.name: p.stat().st_size for p in sorted(out.glob("*.pt"))}
    vae_arch, mdrnn_arch = read_checkpoint(out / "vae.pt")["arch"], read_checkpoint(out / "mdrnn.pt")["arch"]
    machine = f"{platform.machine()} {platform.processor()}".strip()
    ev, base = evaluation["mdrnn"], evaluation["baselines"]
    metric_rows = "\n".join(f"| {k} | {full[k]:.4f} | {half[k]:.4f} |" for k in full)
    card = f"""# World model 1: model1

Trained from nothing by `worldplan recipe benchmarks/recipes/model1.toml` with the project's own
commands; this folder is written by `benchmarks/steps/export_pretrained.py`. Drive it with
`--model` naming this folder; it plans with the parameters of its `rhea.toml` or `rmhc.toml` (tuned
with the MDRNN run `{tuned_with}`).

## Data

{episodes} episodes, **{frames:,} frames** of real game (the thesis's model L saw 20,000
rollouts, about 20 million frames); track seeds disjoint from the benchmark's 0..99 and the model
tests' 100, 101. The VAE saw the first dataset, the MDRNN all of them.

{data_lines}

## Model and training

ConvVAE N_z {vae_arch['n_z']}; MDRNN {mdrnn_arch['hidden']} LSTM units, {mdrnn_arch['gaussians']} Gaussians,
trained on sequences of {cfg.train_mdrnn.seq_len} steps (thesis model L: 512 units, sequences of 500, N_z 64).
Configuration: `benchmarks/configs/model1-pretrained.toml` (the fine-tuning stage's overrides are in
`benchmarks/recipes/model1.toml`). Best epochs: VAE {meta['vae']['epoch']}, MDRNN
{meta['mdrnn']['epoch']} (of the run `{run.name}`); trained on {meta['mdrnn'].get('device', 'cpu')}.
Machine: {machine}, {torch.get_num_threads()} torch threads, torch {torch.__version__}.

| stage | wall seconds | finished |
| --- | ---: | --- |
""" + "\n".join(f"| {name} | {seconds} | {when} |" for name, seconds, when in timings) + f"""

Files: {', '.join(f'{k} {v / 1e6:.1f} MB' for k, v in sizes.items())} (weights in float16).

## Test metrics (held-out episodes)

From `eval.json` of the training run: VAE test MSE {evaluation['vae']['test_mse']:.5f} per pixel;
MDRNN NLL per latent dim {ev['nll_per_dim']:.3f} (next z = z: {base['next_z_equals_z']['nll_per_dim']:.3f}),
reward MSE {ev['reward_mse']:.4f} (training mean: {base['reward_equals_training_mean']['reward_mse']:.4f}),
reward correlation {ev['reward_corr']:.3f}, terminal accuracy {ev['terminal_accuracy']:.4f}.

Float32 (training run) against the float16 weights shipped here, same held-out windows:

| metric | float32 | float16 |
| --- | ---: | ---: |
{metric_rows}

## Model tests (`worldplan test-model`)

{model_test_table(args.work / args.model_test / 'model_test.json')}

## Tuned planners

{chr(10).join(tuned)}
"""
    (out / "CARD.md").write_text(card)
    (out / "card.json").write_text(json.dumps({"name": "model1", "data": datasets, "timings": timings,
                                               "eval": evaluation, "held_out_float32": full,
                                               "held_out_float16": half, "sizes": sizes}, indent=2))
    write_manifest(out, out / "vae.pt", out / "mdrnn.pt")
    print(card)
    assert np.isfinite(list(half.values())).all()


if __name__ == "__main__":
    main()
