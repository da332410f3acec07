"""Does the tuning fitness rank planners as the 100 random tracks do?

    python benchmarks/analyses/case_proxy.py benchmarks/results/value/rhea-value0-seed0.json ... \\
        --model rhea-preliminary-random=/tmp/m1 --save benchmarks/results/selection/cases.json

For each benchmark record (a ``worldplan benchmark`` directory or a compact record), the planner
test cases that NTBEA tunes with (``worldplan test-planner``: the forward, left, right, U- and
S-turn starts, ``--steps`` real steps each) are driven with the record's own planner parameters
and world model, here; then the Spearman correlation between the cases' summed reward and the
records' mean scores says whether the cheap fitness ranks them. ``--model NAME=DIR`` gives
the model directory a record drove when it is not model1 (``benchmarks/models/model1``, which the committed
records of these runs drove, whose weights ``worldplan restore-model model1`` brings
back from git history). Planning runs at the
precision ``auto`` picks on this CPU, whatever the record's machine used.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import tomli_w

from worldplan.config import load_config
from worldplan.evaluation.planner_test import run_planner_tests
from worldplan.evaluation.records import RecordError, load_run, score_matrix, spearman
from worldplan.files import shown_path
from worldplan.models.checkpoint import CheckpointError
from worldplan.models.world_model import model_files
from worldplan.planning.precision import cpu_summary, resolve

MODEL1 = Path(__file__).resolve().parents[1] / "models" / "model1"  # what the records compared here drove


def planner_config(record: dict, folder: Path):
    """The Config of this machine with the record's planner section (precision: auto here)."""
    planner = dict(record["config"]["planner"]) | {"precision": "auto"}
    path = folder / f"{record['name']}.toml"
    path.write_text(tomli_w.dumps({"planner": planner}))
    return load_config(config_file=path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="benchmark records on the same tracks")
    parser.add_argument("--model", action="append", default=[], metavar="NAME=DIR",
                        help="the model directory the record NAME drove (default: model1's, benchmarks/models/model1, "
                             "restored by worldplan restore-model model1)")
    parser.add_argument("--steps", type=int, default=100, help="real steps per case (tune.steps)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--save", type=Path, metavar="FILE")
    args = parser.parse_args()
    try:
        runs = [load_run(p) for p in args.runs]
        scores, seeds = score_matrix(runs)
    except RecordError as err:
        raise SystemExit(str(err)) from None
    models = {}
    for item in args.model:
        name, _, folder = item.partition("=")
        if not (name and folder):
            parser.error(f"--model {item!r}: expected NAME=DIR")
        models[name] = Path(folder)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for run, mean in zip(runs, scores.mean(1), strict=True):
            cfg = planner_config(run, Path(tmp))
            try:
                model = model_files(models.get(run["name"], MODEL1))
            except CheckpointError as err:
                raise SystemExit(f"{run['name']}: {err}; or give --model {run['name']}=DIR") from None
            result = run_planner_tests(cfg, model, args.steps, args.workers)
            if result["failures"]:
                raise SystemExit(f"{run['name']}: {'; '.join(result['failures'])}")
            rows.append({"run": run["name"], "mean_score": round(float(mean), 2), "cases_total": result["total"],
                         "cases": {c["case"]: round(c["reward"], 1) for c in result["cases"]},
                         "model": shown_path(model.folder)})
            print(f"{run['name']:<28} 100-track mean {mean:7.1f}  cases {result['total']:7.1f}  {rows[-1]['cases']}",
                  flush=True)
    rho = float(spearman(np.array([r["cases_total"] for r in rows]), np.array([r["mean_score"] for r in rows])))
    print(f"Spearman between the cases' sum ({args.steps} steps each) and the mean over {len(seeds)} tracks: "
          f"{rho:.2f} over {len(rows)} runs")
    if args.save:
        args.save.parent.mkdir(parents=True, exist_ok=True)
        args.save.write_text(json.dumps({"steps": args.steps, "tracks": len(seeds), "spearman": rho,
                                         "precision": resolve("auto"), "cpu": cpu_summary(), "rows": rows},
                                        indent=1) + "\n")


if __name__ == "__main__":
    main()
