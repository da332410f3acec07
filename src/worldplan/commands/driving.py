"""The commands of driving real tracks with a planning agent: each one's arguments, run and report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from worldplan.commands.common import (
    EXECUTOR_FLAGS,
    Command,
    agent_arguments,
    executor_arguments,
    non_negative,
    planning_precision_line,
    positive,
    report_missing,
)
from worldplan.config import Config, ConfigError


def _play_arguments(p: argparse.ArgumentParser) -> None:
    agent_arguments(p)
    p.add_argument("--seed", type=non_negative, help="track seed (default: a random track; the seed is printed)")
    p.add_argument("--steps", type=int, help="sets play.steps: stop after this many steps (default: when the game "
                                             "ends)")
    p.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    p.add_argument("--live", action="store_true", help="show the drive in a window (needs a display)")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: runs/play-<planner>-seed<seed>")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _play(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.dream import has_display
    from worldplan.evaluation.play import play
    from worldplan.executors import threads_limited

    if args.live and not has_display():
        print("worldplan play: error: --live needs a display (DISPLAY is not set)", file=sys.stderr)
        return 2
    if args.seed is None:
        import secrets

        args.seed = secrets.randbelow(1_000_000)
        print(f"random track: seed {args.seed} (pass --seed {args.seed} to drive it again)")
    out = args.out or Path("runs") / f"play-{cfg.planner.name}-seed{args.seed}"
    print(planning_precision_line(cfg.planner))
    # as many threads as a benchmark worker plans with, so a decision costs what it costs there
    # (torch's default, one per core, slows it down many times when other work shares the cores)
    with threads_limited(cfg.executor.threads):
        result = play(cfg, args.model, args.seed, out, cfg.play.steps, video=not args.no_video,
                      live=args.live, progress=not args.no_progress)
    print(f"{cfg.planner.name} on track seed {args.seed}: score {result['score']:.1f} in {result['steps']} steps, "
          f"{result['tiles_visited']}/{result['track_tiles']} tiles, {result['ms_per_decision_p50']:.1f} ms per "
          f"decision (median)")
    print(f"wrote {', '.join(str(result[k]) for k in ('video', 'trajectory') if k in result)}, {out}/result.json")
    return 0


def _benchmark_arguments(p: argparse.ArgumentParser) -> None:
    executor_arguments(p)
    p.add_argument("--replay", type=Path, metavar="FILE", help="reprint and replot a saved trials.jsonl")
    agent_arguments(p)
    p.add_argument("--ppo", type=Path, metavar="FILE",
                   help="drive a PPO checkpoint of worldplan train-ppo instead of a planning agent (no model flags)")
    p.add_argument("--trials", type=int, help="sets benchmark.trials")
    p.add_argument("--tracks", choices=("random", "simple"), help="sets benchmark.tracks")
    p.add_argument("--first-seed", type=int, help="sets benchmark.first_seed")
    p.add_argument("--workers", type=int, help="sets benchmark.workers")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="default: runs/benchmark-<planner>-<tracks>; an existing one is resumed")
    p.add_argument("--no-progress", action="store_true")


def _benchmark(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.benchmark import TIMING, benchmark, describe, describe_time, plot, read_trials

    if args.replay:
        results = read_trials(args.replay)
        if not results:
            raise FileNotFoundError(f"{args.replay} holds no benchmark trials (a trials.jsonl of worldplan benchmark)")
        print(describe(results))
        print(f"wrote {plot(results, args.replay.with_name('scores.png'))}")
        return 0
    run = cfg.benchmark
    if args.ppo:
        from worldplan.baselines.ppo_driver import PPOCheckpoint

        if any(getattr(args, flag) is not None for flag in ("model", "planner")):
            raise ConfigError("--ppo drives a PPO checkpoint: give no --model or --planner with it")
        driver = PPOCheckpoint(args.ppo)
        out = args.out or Path("runs") / f"benchmark-ppo-{args.ppo.stem}-{run.tracks}"
    else:
        driver = args.model
        out = args.out or Path("runs") / f"benchmark-{cfg.planner.name}-{run.tracks}"
        print(planning_precision_line(cfg.planner))
    results, failures = benchmark(cfg, driver, out, run.trials, run.tracks, run.workers,
                                  run.first_seed, progress=not args.no_progress)
    if results:
        print(describe(results))
        if (out / TIMING).exists():
            print(describe_time(json.loads((out / TIMING).read_text())))
        print(f"wrote {out}/trials.jsonl, {out}/scores.png, {out}/{TIMING}")
    return report_missing(failures, f"of {run.trials} trials")


def _fooled_arguments(p: argparse.ArgumentParser) -> None:
    executor_arguments(p)
    agent_arguments(p)
    p.add_argument("--setting", action="append", default=[], metavar="NAME[:planner.key=value,...]",
                   help="a planner setting to measure (repeatable), e.g. gas0.5:planner.gas_cap=0.5; a bare name "
                        "is the planner as configured (default: one setting, 'base')")
    p.add_argument("--trials", type=positive, default=10, help="tracks per setting (default 10)")
    p.add_argument("--first-seed", type=non_negative, default=8000,
                   help="the first track's seed (default 8000: the selection tracks)")
    p.add_argument("--steps", type=positive, default=950, help="frames of each drive sampled (default 950)")
    p.add_argument("--every", type=positive, default=50, help="measure every n-th decision (default 50)")
    p.add_argument("--workers", type=positive, default=2, help="tracks driven at once (default 2)")
    p.add_argument("--out", type=Path, metavar="DIR", default=Path("runs/fooled"),
                   help="default: runs/fooled; an existing one is gone on with")
    p.add_argument("--no-progress", action="store_true")


def _fooled(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.fooled import ROWS, SUMMARY, Setting, fooled, table

    settings = [Setting.parse(text) for text in args.setting] or [Setting("base")]
    print(planning_precision_line(cfg.planner))
    summary, failures = fooled(cfg, args.model, args.out, settings, args.trials, args.first_seed,
                               args.steps, args.every, args.workers, progress=not args.no_progress)
    if summary:
        print("\n".join(table(summary)))
        print(f"wrote {args.out}/{ROWS}, {args.out}/{SUMMARY}, {args.out}/fooled.md, {args.out}/fooled.png")
    return report_missing(failures, f"of {args.trials * len(settings)} tracks")


def _test_planner_arguments(p: argparse.ArgumentParser) -> None:
    executor_arguments(p)
    agent_arguments(p)
    p.add_argument("--steps", type=positive, default=100, help="real steps per case")
    p.add_argument("--workers", type=positive, default=2)
    p.add_argument("--expert", action="store_true", help="also report the expert driver's sum on the same cases")


def _test_planner(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.planner_test import expert_reference, run_planner_tests
    from worldplan.evaluation.scenarios import find_starts

    result = run_planner_tests(cfg, args.model, args.steps, args.workers)
    for case in result["cases"]:
        print(f"  {case['case']:<9} reward {case['reward']:8.1f}  tiles {case['tiles']:4d}  "
              f"{case['ms_per_decision_p50']:.1f} ms/decision")
    line = (f"{cfg.planner.name}: summed reward {result['total']:.1f} over {len(result['cases'])} cases of "
            f"{args.steps} steps")
    if args.expert:
        line += f" (expert: {expert_reference(cfg, find_starts(cfg.env), args.steps):.1f})"
    print(line)
    return report_missing([f"{message}; the sum leaves this case out" for message in result["failures"]],
                           f"of {len(result['cases']) + len(result['failures'])} planner cases")


COMMANDS = [
    Command("play", "drive one real track with a planning agent; video and track map", _play_arguments, _play,
            {"planner": "planner.name", "steps": "play.steps"}, uses_model=True),
    Command("benchmark", "drive many real tracks in parallel; JSON lines, plots, mean +- std", _benchmark_arguments,
            _benchmark, {"planner": "planner.name", "trials": "benchmark.trials", "tracks": "benchmark.tracks",
                         "first_seed": "benchmark.first_seed", "workers": "benchmark.workers", **EXECUTOR_FLAGS},
            uses_model=True),
    Command("fooled", "how far imagination is from the real game: optimism, rank correlation and selection gain of "
                      "the planner's plans, replayed from real states", _fooled_arguments, _fooled,
            {"planner": "planner.name", **EXECUTOR_FLAGS}, uses_model=True),
    Command("test-planner", "a planner from the forward, left, right, U- and S-turn starts; summed reward",
            _test_planner_arguments, _test_planner, {"planner": "planner.name", **EXECUTOR_FLAGS}, uses_model=True),
]
