"""The commands of reading runs (losses, comparisons, the gate and ship, the headline, the index of
the records): each one's arguments, run and report."""

from __future__ import annotations

import argparse
import sys
from dataclasses import fields
from pathlib import Path

from worldplan import pretrained
from worldplan.commands.common import Command, given_model, positive, retired_pair_arguments
from worldplan.config import Config, ConfigError


def _losses_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("record", type=Path, metavar="RECORD",
                   help="a benchmark record (benchmarks/results/**/*.json) or a worldplan benchmark directory")
    p.add_argument("--expert", type=Path, metavar="FILE",
                   help="the expert's record of the same tracks; the tracks it lacks are driven (expert.*) and "
                        "added first (default: OUT/expert.json)")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: runs/losses-<record name>")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _losses(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.expert_tracks import loss_accounting
    from worldplan.evaluation.losses import describe
    from worldplan.evaluation.records import RecordError

    out = args.out or Path("runs") / f"losses-{args.record.stem}"
    try:
        result, paths = loss_accounting(args.record, args.expert or out / "expert.json", cfg.expert, out,
                                        progress=not args.no_progress)
    except RecordError as err:
        print(f"worldplan losses: error: {err}", file=sys.stderr)
        return 2
    print(describe(result))
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", type=Path, help="the reference run: a benchmark directory or a compact record")
    p.add_argument("b", type=Path, help="the run compared with it, on the same tracks")
    p.add_argument("--save", type=Path, metavar="DIR", help="write both runs' compact records and A-vs-B.json here")
    p.add_argument("--markdown", type=Path, metavar="FILE", help="also write the table here")
    p.add_argument("--min-tracks", type=positive, metavar="N",
                   help="with --min-se: the gate; exit 1 unless b beats a by min-se standard errors over N tracks")
    p.add_argument("--min-se", type=float, metavar="K", help="the gate's standard errors (with --min-tracks)")
    p.add_argument("--allow-different", action="store_true",
                   help="compare runs driven with other env settings or in another precision (refused otherwise); "
                        "the comparison records what differs")
    p.add_argument("--allow-identical", action="store_true",
                   help="compare runs that scored the same on every track (a check that a run repeats; refused "
                        "otherwise, as the same agent twice; the gate never passes them)")


def _compare(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.compare import compare, gate_refusal
    from worldplan.evaluation.records import RecordError

    if (args.min_tracks is None) != (args.min_se is None):
        raise ConfigError("give both --min-tracks and --min-se for the gate, or neither")
    try:
        result, text = compare(args.a, args.b, args.save, args.markdown, args.allow_different, args.allow_identical)
    except RecordError as err:
        print(f"worldplan compare: error: {err}", file=sys.stderr)
        return 2
    print(text)
    if args.save:
        print(f"wrote {args.save}")
    if args.min_tracks is not None:
        refusal = gate_refusal(result, args.min_tracks, args.min_se)
        print(f"gate: {refusal or 'passed'}", file=sys.stderr if refusal else sys.stdout)
        return 1 if refusal else 0
    return 0


def _headline_arguments(p: argparse.ArgumentParser) -> None:
    from worldplan.evaluation.headline import KEPT_MODELS, MANIFEST

    p.add_argument("--manifest", type=Path, default=MANIFEST, help="the rows, in order, and the runs each may come "
                                                                   f"from (default: {MANIFEST})")
    p.add_argument("--runs", type=Path, default=Path("runs"),
                   help="where the rows' runs or compact records are (headline/..., value/...; benchmarks/results "
                        "holds the committed ones)")
    p.add_argument("--out", type=Path, help="where the table and figures go (default: RUNS/headline)")
    p.add_argument("--save", type=Path, metavar="DIR",
                   help="write each row's compact record to DIR/<run>.json (commit them: benchmarks/results)")
    p.add_argument("--previous", type=Path, metavar="DIR", help="runs of an earlier shipped model (the headline "
                   "recipe with --var OUT=DIR, or a --save directory): its mean per row in a column of its own")
    p.add_argument("--previous-label", default="previous model", help="the heading of that column")
    p.add_argument("--models", type=Path, default=KEPT_MODELS, help="the kept models, which name the rows' models")
    p.add_argument("--partial", action="store_true",
                   help="leave out the rows and points whose runs hold no record yet, and name them (an error "
                        "otherwise)")
    p.add_argument("--readme", type=Path, metavar="FILE",
                   help="write the rows marked readme = true into FILE between its headline markers (README.md)")


def _headline(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.headline import headline, load_manifest

    text, written, missing = headline(load_manifest(args.manifest), args.runs, args.out or args.runs / "headline",
                                      args.save, args.previous, args.previous_label, args.models, args.partial,
                                      args.readme)
    print(text)
    saved = f"; the rows' records under {args.save}" if args.save else ""
    print(f"wrote {', '.join(str(p) for p in written)}{saved}")
    if missing:
        print(f"left out, no record yet: {'; '.join(missing)}", file=sys.stderr)
    return 0


def _ship_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, metavar="DIR", required=True,
                   help="the candidate's model directory (its MDRNN with the value head it plans with)")
    retired_pair_arguments(p)
    p.add_argument("--evidence", type=Path, required=True,
                   help="worldplan compare --save's A-vs-B.json (a: the shipped model, b: the candidate)")
    p.add_argument("--card", type=Path, help="the recipe's card (Markdown; not read where only the planner changes)")
    p.add_argument("--retire", type=Path, required=True, help="where the model shipped before goes")
    p.add_argument("--name", help="the model's name in card.json, which tables label its runs with "
                                  "(default: the folder of --card)")
    p.add_argument("--rhea", type=Path, help="the RHEA parameters the evidence used, shipped as rhea.toml "
                                             "(default: the shipped rhea.toml, unchanged)")
    p.add_argument("--folder", type=Path, default=pretrained.FOLDER, help="the shipped folder")
    p.add_argument("--min-tracks", type=positive, default=100, help="the gate: at least this many paired tracks")
    p.add_argument("--min-se", type=float, default=2.0, help="the gate: a gain of this many standard errors")
    p.add_argument("--max-mb", type=float, default=30.0, help="the most the two weight files may weigh")


def _ship(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.shipping import ShipRequest, ship_command

    args.candidate = given_model(args, "the candidate")
    refusal = ship_command(ShipRequest(**{f.name: getattr(args, f.name) for f in fields(ShipRequest)}))
    if refusal:
        print(f"worldplan ship: not shipped: {refusal}", file=sys.stderr)
        return 1
    return 0


def _restore_model_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("names", nargs="*", metavar="NAME", help="kept models: folders under --models")
    p.add_argument("--all", action="store_true", help="every kept model")
    p.add_argument("--list", action="store_true", help="print what each weights.json names, restore nothing")
    p.add_argument("--models", type=Path, default=Path("benchmarks/models"), metavar="DIR",
                   help="where the kept models are (default benchmarks/models, run in a clone's root)")


def _restore_model(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.kept import RestoreError, describe, kept_models, restore

    names = kept_models(args.models) if args.all or args.list else args.names
    if not names:
        raise ConfigError(f"name a kept model ({', '.join(kept_models(args.models)) or f'none in {args.models}'}), "
                          f"or --all")
    try:
        for name in names:
            for line in describe(args.models / name) if args.list else []:
                print(line)
            if not args.list:
                restore(args.models / name)
    except RestoreError as err:
        print(f"worldplan restore-model: error: {err}", file=sys.stderr)
        return 1
    return 0


def _index_results_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=Path, default=Path("benchmarks/results"),
                   help="the committed records (default: benchmarks/results); the index is RUNS/index.json")
    p.add_argument("--check", action="store_true",
                   help="write nothing; exit 1 with a line per problem where RUNS/index.json is not current")


def _index_results(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.results_index import INDEX, ResultsIndexError, check_index, write_index

    if not args.runs.is_dir():
        raise ConfigError(f"--runs {args.runs} is no directory of records")
    if args.check:
        problems = check_index(args.runs)
        for problem in problems:  # one line each, and nothing else: what a check in CI prints
            print(f"worldplan index-results: {problem}", file=sys.stderr)
        if not problems:
            print(f"{args.runs / INDEX}: current")
        return 1 if problems else 0
    try:
        index = write_index(args.runs)
    except ResultsIndexError as err:
        for problem in err.problems:
            print(f"worldplan index-results: error: {problem}", file=sys.stderr)
        print(f"worldplan index-results: error: {len(err.problems)} problem(s); {args.runs / INDEX} not written",
              file=sys.stderr)
        return 1
    carried = sum(len(entry["carried"]) for entry in index["runs"].values())
    print(f"wrote {args.runs / INDEX}: {len(index['runs'])} runs ({carried} carried copies), "
          f"{len(index['comparisons'])} comparisons")
    return 0


COMMANDS = [
    Command("losses", "split each track's 1000 - score into tiles missed and frames spent, beside the expert",
            _losses_arguments, _losses),
    Command("compare", "two benchmark runs on the same tracks, paired track by track; compact records, the gate",
            _compare_arguments, _compare),
    Command("ship", "make a candidate the shipped model (or a planner the shipped one), only through the gate",
            _ship_arguments, _ship),
    Command("headline", "the headline table (thesis table 5.6) and its plots from the runs a manifest names",
            _headline_arguments, _headline),
    Command("index-results", "the index of the committed records (RUNS/index.json): each run once, the "
                             "comparisons' records; --check: exit 1 unless current", _index_results_arguments,
            _index_results),
    Command("restore-model", "a kept model's weights back into benchmarks/models/NAME from git history, sha256 "
                             "checked", _restore_model_arguments, _restore_model),
]
