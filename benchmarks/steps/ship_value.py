"""Add a value head to model1 (after ``worldplan recipe benchmarks/recipes/model1_value.toml``).

    python benchmarks/steps/ship_value.py --value runs/value/train --weight 0.1 --gamma 0.99 \
        --evidence benchmarks/results/value/rhea-value0-seed0-vs-rhea-value0.1-seed0.json

Checks that the value run's MDRNN is model1's (every LSTM and head weight equal to the file's
in ``--folder``, benchmarks/models/model1), then writes its ``mdrnn.pt`` with the value head (all
weights in float32: the LSTM and heads hold the float16 values of the file before, so planning
with the file is planning with the benchmarked model, bit for bit), sets ``planner.value_weight``
and ``planner.gamma`` in its ``rhea.toml`` (the only planner the value was measured with), and
adds the value's section to ``CARD.md`` and ``card.json``. Rerunning replaces the section.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import torch

from worldplan.evaluation.records import load_run
from worldplan.models.checkpoint import load_model, read_checkpoint, save_model

SECTION = "## Value head"
FOLDER = Path(__file__).resolve().parents[2] / "benchmarks" / "models" / "model1"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--value", type=Path, default=Path("runs/value/train"), help="the train-value run")
    parser.add_argument("--weight", type=float, required=True, help="planner.value_weight the evidence used")
    parser.add_argument("--gamma", type=float, required=True, help="planner.gamma the evidence used")
    parser.add_argument("--evidence", type=Path, required=True,
                        help="worldplan compare --save's comparison (JSON) to quote")
    parser.add_argument("--folder", type=Path, default=FOLDER, help="the model's folder (vae.pt, mdrnn.pt, rhea.toml)")
    args = parser.parse_args()
    folder = args.folder
    shipped, trained = read_checkpoint(folder / "mdrnn.pt"), read_checkpoint(args.value / "model.pt")
    if not trained["arch"].get("value_hidden"):
        raise SystemExit(f"{args.value}/model.pt has no value head (run worldplan train-value first)")
    for name, tensor in shipped["state_dict"].items():
        theirs = trained["state_dict"].get(name)
        if theirs is None or not torch.equal(tensor.float(), theirs.float()):
            raise SystemExit(f"{args.value}/model.pt is not {folder / 'mdrnn.pt'} with a value head: {name} differs")
    result = json.loads(args.evidence.read_text())
    measured = load_run(args.evidence.parent / f"{result['b']}.json")
    planner = measured["config"]["planner"]
    if (planner["value_weight"], planner["gamma"]) != (args.weight, args.gamma):
        raise SystemExit(f"the evidence's run {result['b']} planned with value_weight {planner['value_weight']}, "
                         f"gamma {planner['gamma']}, not {args.weight}, {args.gamma}")
    seeds = [t["seed"] for t in measured["trials"]]
    value_cfg = json.loads((args.value / "eval.json").read_text())
    model = load_model(args.value / "model.pt", "mdrnn")
    config = shipped["config"] | {k: trained["config"][k] for k in ("value", "train_value")}
    save_model(folder / "mdrnn.pt", model, config, shipped["meta"] | {"stored": "float32", "value": trained["meta"]})

    rhea = folder / "rhea.toml"
    text = rhea.read_text()
    for key, value in (("value_weight", args.weight), ("gamma", args.gamma)):
        line = f"{key} = {value}"
        text, n = re.subn(rf"^{key} = .*$", line, text, flags=re.M)
        if not n:
            text = text.replace("[planner]\n", f"[planner]\n{line}\n", 1)
    rhea.write_text(text)

    a, b = result["a_summary"], result["b_summary"]
    section = f"""{SECTION}

`mdrnn.pt` holds a value head V(z, h) ({trained['arch']['value_hidden']} hidden units) fitted by
`worldplan train-value` (`worldplan recipe benchmarks/recipes/model1_value.toml`, stages collect-speed,
collect-agent and train) to TD(lambda)
returns (gamma {value_cfg['gamma']}, lambda {value_cfg['lam']}) of {value_cfg['train_steps']:,} real steps
(the data of `benchmarks/recipes/model1_value.toml`: mixed driving at many speeds and the tuned RHEA's own,
on tracks outside every benchmark), the LSTM and heads frozen. Held-out value MSE
{value_cfg['value_mse']:.0f} against the discounted returns (the mean return: {value_cfg['mean_return_mse']:.0f}),
correlation {value_cfg['value_corr']:.3f}. All of `mdrnn.pt` is stored in float32 since the head was
added (the LSTM and heads hold the float16 values they had).

`rhea.toml` plans with it: `value_weight = {args.weight}`, `gamma = {args.gamma}`. On the same
{result['tracks']} random tracks (seeds {min(seeds)}..{max(seeds)}) the tuned RHEA scored
{a['mean']:.1f} +- {a['std']:.1f} without the value and {b['mean']:.1f} +- {b['std']:.1f} with it (paired difference
{result['difference_mean']:+.1f} +- {result['difference_se']:.1f}, median {result['difference_median']:+.1f});
tracks below 0: {a['below_0']} -> {b['below_0']}; tracks where the car stood still for over 100
steps: {a['still_over_100']} -> {b['still_over_100']}; ms per decision x{result['ms_ratio']:.2f}.
Records: `benchmarks/results/value/`.
"""
    card = folder / "CARD.md"
    body = card.read_text().split(f"\n{SECTION}\n")[0].rstrip("\n")
    sizes = ", ".join(f"{p.name} {p.stat().st_size / 1e6:.1f} MB" for p in sorted(folder.glob("*.pt")))
    body = re.sub(r"^Files: .*$", f"Files: {sizes} (the VAE's weights in float16; the MDRNN's in float32 since its "
                  f"value head, below, the LSTM and heads holding their float16 values).", body, flags=re.M)
    card.write_text(body + "\n\n" + section)
    facts = folder / "card.json"
    data = json.loads(facts.read_text())
    data["value"] = {"eval": value_cfg, "planner": {"value_weight": args.weight, "gamma": args.gamma},
                     "evidence": {k: result[k] for k in ("tracks", "difference_mean", "difference_se")}}
    data["sizes"] = {p.name: p.stat().st_size for p in sorted(folder.glob("*.pt"))}
    facts.write_text(json.dumps(data, indent=2))
    print(section)


if __name__ == "__main__":
    main()
