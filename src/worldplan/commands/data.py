"""The commands of collecting and checking datasets: each one's arguments, run and report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from worldplan.commands.common import EXECUTOR_FLAGS, Command, executor_arguments, report_missing
from worldplan.config import POLICY_NAMES, START_MODES, Config


def _collect_arguments(p: argparse.ArgumentParser) -> None:
    executor_arguments(p)
    p.add_argument("--policy", choices=POLICY_NAMES + ("mixed",), help="sets collect.policy")
    p.add_argument("--start", choices=START_MODES + ("mixed",), help="sets collect.start")
    p.add_argument("--episodes", type=int, metavar="N", help="sets collect.episodes")
    p.add_argument("--workers", type=int, metavar="K", help="sets collect.workers")
    p.add_argument("--seed", type=int, help="sets collect.seed")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="dataset directory (default: data/<preset>-<policy>-seed<seed>); "
                        "an existing one is resumed")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _collect(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.data.collector import collect
    from worldplan.data.dataset import Dataset, summary

    out = args.out or Path("data") / f"{args.preset or 'default'}-{cfg.collect.policy}-seed{cfg.collect.seed}"
    report = collect(cfg, out, progress=not args.no_progress)
    for name in report.set_aside:
        print(f"warning: {out / name} was damaged; kept as {name}.bad and collected again", file=sys.stderr)
    rate = f", {report.steps / report.seconds:.0f} steps/s" if report.seconds else ""
    print(f"{out}: {report.written} episodes written now ({report.steps} steps in {report.seconds:.1f} s"
          f"{rate}), {report.present_before} were already there")
    print(summary(Dataset([out])))
    report_missing([f"episode {task.index} (seed {task.seed}, {task.policy}, start {task.start}): {message}"
                     for task, message in report.failures], "episodes")
    return 0 if report.complete else 1


def _inspect_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dirs", nargs="+", type=Path, metavar="DIR", help="dataset directories")
    p.add_argument("--skip-bad", action="store_true", help="warn about bad files and go on without them")


def _inspect(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.data.dataset import Dataset, summary
    from worldplan.evaluation.dataset_drive import drive_summary

    dataset = Dataset(args.dirs, skip_bad=args.skip_bad)
    bad = dataset.verify()
    print(summary(dataset))
    if drive := drive_summary(dataset):
        print(drive)
    if dataset.skipped:
        print(f"{len(dataset.skipped)} bad files skipped", file=sys.stderr)
    return 0 if not bad else 1


COMMANDS = [
    Command("collect", "collect driving episodes from the real game", _collect_arguments, _collect,
            {"policy": "collect.policy", "start": "collect.start", "episodes": "collect.episodes",
             "workers": "collect.workers", "seed": "collect.seed", **EXECUTOR_FLAGS}),
    Command("inspect", "check a dataset file by file and print what it holds", _inspect_arguments, _inspect),
]
