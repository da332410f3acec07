"""The commands of tuning, the iterative trainer, recipes and the config: each one's arguments, run and report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from worldplan.commands.common import (
    EXECUTOR_FLAGS,
    Command,
    executor_arguments,
    given_model,
    model_arguments,
    positive,
    retired_pair_arguments,
)
from worldplan.config import PLANNERS, Config, ConfigError, describe, preset_names


def _tune_arguments(p: argparse.ArgumentParser) -> None:
    executor_arguments(p)
    p.add_argument("--compare", nargs="+", type=Path, metavar="DIR",
                   help="print and plot the best-so-far curves of finished tuning runs (no tuning)")
    model_arguments(p)
    p.add_argument("--planner", choices=PLANNERS, help="sets planner.name (rhea or rmhc)")
    p.add_argument("--evals", type=int, help="sets tune.evals")
    p.add_argument("--tuner", choices=("ntbea", "optuna"), help="sets tune.tuner")
    p.add_argument("--workers", type=positive, default=2, help="processes running the planner test cases or drives")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="default: runs/tune-<tuner>-<planner>; resumed if it exists (with --compare: the PNG file)")
    p.add_argument("--no-progress", action="store_true")


def _tune(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.tuning.tune import compare, tune

    if args.compare:
        path = args.out or Path("tuner_comparison.png")
        for line in compare(args.compare, path):
            print(line)
        print(f"wrote {path}")
        return 0
    out = args.out or Path("runs") / f"tune-{cfg.tune.tuner}-{cfg.planner.name}"
    result = tune(cfg, args.model, out, args.workers, progress=not args.no_progress)
    print(f"{cfg.tune.tuner}: {result['evals']} evaluations, best seen {result['best_fitness_seen']:.1f}")
    print("recommended: " + ", ".join(f"{k}={v}" for k, v in result["best"].items()))
    print(f"wrote {result['best_toml']} (use it with --config), {result['curve']}, {result['marginals']}, "
          f"{out}/evals.jsonl")
    return 0


def _iterate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--iterations", type=int, help="sets iterate.iterations")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: runs/iterate-<preset>; resumed if it exists")
    p.add_argument("--model", type=Path, metavar="DIR", help="refine this trained model instead of starting from "
                   "random data (with --data): the planner's own driving, a round kept only if it drives better; its "
                   "value head is fitted again each round")
    retired_pair_arguments(p)
    p.add_argument("--data", type=Path, nargs="+", metavar="DIR", help="the episodes the model was trained on")
    p.add_argument("--baseline", type=Path, metavar="RECORD", help="with --model: round 0's check tracks from "
                   "this benchmark record of the given model (run directory or compact record of the same planner "
                   "settings) instead of driving them again")
    p.add_argument("--no-progress", action="store_true")


def _iterate(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.iterate import iterate
    from worldplan.models.world_model import ModelFiles

    model = given_model(args, "the model to refine") if args.model is not None else None
    given = bool(model or args.data)
    out = args.out or Path("runs") / ("refine" if given else f"iterate-{args.preset or 'default'}")
    rounds = iterate(cfg, out, model, args.data or (), progress=not args.no_progress, baseline=args.baseline)
    print(f"  {'round':<7}{'frames':>9}{'score':>17}{'against best':>15}  kept{'model tests':>13}")
    for r in rounds:
        gain = f"{r['gain_over_best']:+.1f} ({r['best_before']})" if "gain_over_best" in r else ""
        tests = f"{r['model_tests_kept']} of {r['model_tests_of']}" if "model_tests_kept" in r else ""
        spread = f"{r['score_mean']:.1f} +-{r['score_std']:>6.1f}" if "score_std" in r else f"{r['score_mean']:.1f}"
        print(f"  {r['round']:<7}{r.get('frames', 0):>9}{spread:>17}{gain:>15}  {'yes' if r['kept'] else 'no ':<4}"
              f"{tests:>13}")
    best = [r for r in rounds if r["kept"]][-1]
    kept = ModelFiles.of_record(best, model.vae if model else None)
    print(f"best: round {best['round']}, VAE {kept.vae} with MDRNN {kept.mdrnn}; wrote {out}/rounds.jsonl and "
          f"TensorBoard scalars in {out}/tb")
    return 0


def _recipe_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recipe", type=Path, metavar="FILE", help="the recipe (TOML): its stages, vars, selection and gate")
    p.add_argument("--var", action="append", default=[], metavar="NAME=VALUE", help="set one of its vars (repeatable)")
    p.add_argument("--stages", nargs="+", metavar="NAME",
                   help="only these stages (default: all but the optional ones, in order)")
    p.add_argument("--dry-run", action="store_true", help="print what would run, run nothing")


def _recipe(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.recipe import StageFailed, load_recipe, run_recipe

    overrides = {}
    for item in args.var:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ConfigError(f"--var {item!r}: expected NAME=VALUE")
        overrides[name] = value
    recipe = load_recipe(args.recipe, overrides, args.cli.names)
    try:
        ran = run_recipe(recipe, args.cli.main, args.stages, args.dry_run, check=args.cli.check)
    except StageFailed as err:
        print(f"worldplan recipe: {err}; run the same command to go on from there", file=sys.stderr)
        return err.code
    finished = sum(1 for r in ran if r.get("exit") is not None or r.get("skipped") == "finished")
    print(f"{recipe.name}: {finished} of {len(ran)} stages finished" + ("" if args.dry_run else f"; record in "
                                                                       f"{recipe.work}/recipe.jsonl"))
    return 0


def _config_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--docs", action="store_true", help="list every key with its type and doc")


def _config(args: argparse.Namespace, cfg: Config) -> int:
    if not args.docs:
        print(cfg.to_toml(), end="")
        return 0
    print(f"presets: {', '.join(preset_names())}")
    for section, values in cfg.to_dict().items():
        print(f"\n[{section}]")
        for name, kind, _default, doc in describe(type(getattr(cfg, section))):
            print(f"  {name} ({kind}) = {values[name]!r}\n      {doc}")
    return 0


def _carry_run_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="carry", required=True, metavar="save|restore")
    s = sub.add_parser("save", help="a run's records and kept models")
    s.add_argument("run_dir", type=Path, metavar="RUN", help="the iterate run directory")
    s.add_argument("records", type=Path, help="where its records go")
    s.add_argument("--models", required=True, help="prefix of the kept rounds' model folders (PREFIX-roundN)")
    r = sub.add_parser("restore", help="rebuild a run directory from what save wrote")
    r.add_argument("records", type=Path, help="where save wrote the run's records")
    r.add_argument("run_dir", type=Path, metavar="RUN", help="the run directory to rebuild")


def _carry_run(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.carry import CarryError, restore_run, save
    from worldplan.evaluation.records import RecordError

    try:
        if args.carry == "save":
            save(args.run_dir, args.records, args.models)
        else:
            restore_run(args.records, args.run_dir)
    except (CarryError, RecordError) as err:
        print(f"worldplan carry-run: error: {err}", file=sys.stderr)
        return 1
    return 0


COMMANDS = [
    Command("tune", "tune RHEA / RMHC with NTBEA (or Optuna) on the planner test cases or on whole drives",
            _tune_arguments, _tune,
            {"planner": "planner.name", "evals": "tune.evals", "tuner": "tune.tuner", **EXECUTOR_FLAGS},
            uses_model=True),
    Command("iterate", "from random data alone (or from a trained model, --model/--data): plan with the "
                       "model, collect, retrain, repeat", _iterate_arguments,
            _iterate, {"iterations": "iterate.iterations"}),
    Command("carry-run", "carry an iterate run to another session without its data (save), and rebuild it there "
                         "(restore)", _carry_run_arguments, _carry_run),
    Command("recipe", "run an experiment's stages from a recipe file, resumably, with a record of each",
            _recipe_arguments, _recipe),
    Command("config", "print the resolved configuration (or every key with --docs)", _config_arguments, _config),
]
