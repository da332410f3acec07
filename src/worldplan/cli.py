"""The ``worldplan`` command line: one entry point, one thin function per subcommand.

To add a subcommand, write ``_name_arguments(parser)`` and ``_name(args, cfg) -> exit code`` and
append a :class:`Command` to :data:`COMMANDS`. Every subcommand gets ``--preset``, ``--config``
and ``--set`` and receives the resolved :class:`~worldplan.config.Config`.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

from worldplan import __version__, pretrained
from worldplan.config import (
    PLANNERS,
    POLICY_NAMES,
    START_MODES,
    Config,
    ConfigError,
    PlannerConfig,
    describe,
    load_config,
    preset_names,
)
from worldplan.data.episode import EpisodeFileError
from worldplan.data.lineage import NotRandomOnly
from worldplan.files import RunDirectoryBusy, held_run_directories, release_run_directories, write_json_atomic
from worldplan.models.checkpoint import CheckpointError
from worldplan.planning.base import NonFiniteFitness
from worldplan.tracks import TestTrackError
from worldplan.training.loop import TrainingError


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Config], int]
    flags: dict[str, str] = field(default_factory=dict)  # argument name -> the config key it sets
    uses_model: bool = False  # takes --model DIR (or --vae/--mdrnn), defaulting to the shipped model


def _non_negative(text: str) -> int:
    """An argparse type: an integer >= 0 (a track seed)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def _positive(text: str) -> int:
    """An argparse type: an integer >= 1 (a count of steps or workers)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def _report_missing(messages: list[str], what: str) -> int:
    """Print one error line per failed task and how many are missing; exit status 1 if any."""
    for message in messages:
        print(f"error: {message}", file=sys.stderr)
    if messages:
        print(f"error: {len(messages)} {what} missing; run the same command again to retry them", file=sys.stderr)
    return 1 if messages else 0


# ---------------------------------------------------------------------------------------------- collect


def _collect_arguments(p: argparse.ArgumentParser) -> None:
    _executor_arguments(p)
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
    _report_missing([f"episode {task.index} (seed {task.seed}, {task.policy}, start {task.start}): {message}"
                     for task, message in report.failures], "episodes")
    return 0 if report.complete else 1


# ---------------------------------------------------------------------------------------------- inspect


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


# ---------------------------------------------------------------------------------------------- training


def _data_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", nargs="+", type=Path, metavar="DATA", help="dataset directories")
    p.add_argument("--skip-bad", action="store_true", help="warn about bad episode files and go on without them")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--random-only", action="store_true",
                   help="refuse any episode driven by a policy that reads the simulator (expert, noisy_expert) and "
                        "any model that learned from one")


def _lineage_line(result: dict) -> str:
    """One line of what the model learned from (its lineage's totals)."""
    t = result["lineage"]["totals"]
    kind = {True: "random data only", False: "data of a policy that reads the simulator",
            None: "not known whether random-only (a model it was built on predates lineages)"}[t["random_only"]]
    parts = ", ".join(f"{p} {c['episodes']} episodes / {c['frames']:,} frames" for p, c in t["by_policy"].items())
    return f"  learned from {t['frames']:,} real frames ({parts}): {kind}"


def _train_vae_arguments(p: argparse.ArgumentParser) -> None:
    _data_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run directory (default: runs/vae-<preset>-seed<seed>); an existing one is resumed")


def _train_vae(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.vae import train_vae

    out = args.out or Path("runs") / f"vae-{args.preset or 'default'}-seed{cfg.train_vae.seed}"
    result = train_vae(cfg, args.data, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                       random_only=args.random_only)
    print(f"{out}/model.pt: VAE test MSE {result['vae']['test_mse']:.5f} per pixel; figures "
          f"{out}/reconstructions.png, {out}/loss_curves.png; metrics {out}/eval.json")
    print(_lineage_line(result))
    return 0


def _train_mdrnn_arguments(p: argparse.ArgumentParser) -> None:
    _data_arguments(p)
    p.add_argument("--vae", type=Path, required=True, metavar="PATH", help="VAE checkpoint (model.pt)")
    p.add_argument("--init", type=Path, metavar="PATH",
                   help="fine-tune: start from this MDRNN checkpoint (same architecture) instead of random weights")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run directory (default: runs/mdrnn-<preset>-seed<seed>); an existing one is resumed")


def _print_world_model_report(result: dict) -> None:
    m, b = result["mdrnn"], result["baselines"]
    print(f"  {'test metric':<22}{'MDRNN':>10}{'baseline':>10}  baseline")
    print(f"  {'NLL per latent dim':<22}{m['nll_per_dim']:>10.4f}{b['next_z_equals_z']['nll_per_dim']:>10.4f}"
          f"  next z = current z")
    print(f"  {'reward MSE':<22}{m['reward_mse']:>10.4f}{b['reward_equals_training_mean']['reward_mse']:>10.4f}"
          f"  reward = training mean")
    print(f"  {'reward correlation':<22}{m['reward_corr']:>10.3f}{0.0:>10.3f}  reward = training mean")
    print(f"  {'terminal accuracy':<22}{m['terminal_accuracy']:>10.4f}"
          f"{b['majority_terminal']['terminal_accuracy']:>10.4f}  majority class")
    print(f"  VAE test MSE per pixel {result['vae']['test_mse']:.5f}")


def _train_mdrnn(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.mdrnn import train_mdrnn

    out = args.out or Path("runs") / f"mdrnn-{args.preset or 'default'}-seed{cfg.train_mdrnn.seed}"
    result = train_mdrnn(cfg, args.data, args.vae, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                         init=args.init, random_only=args.random_only)
    print(f"{out}/model.pt trained; figures {out}/imagined.png, {out}/loss_curves.png; metrics {out}/eval.json")
    _print_world_model_report(result)
    print(_lineage_line(result))
    return 0


def _head_arguments(head: str):
    """The arguments of a trainer that fits one head of a frozen world model (``value``, ``prior``)."""
    def add(p: argparse.ArgumentParser) -> None:
        _data_arguments(p)
        _model_arguments(p)
        p.add_argument("--out", type=Path, metavar="DIR",
                       help=f"run directory (default: runs/{head}-seed<seed>); an existing one is resumed")
    return add


def _train_value(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.value import EVAL_FILE, FIGURE_FILE, train_value

    out = args.out or Path("runs") / f"value-seed{cfg.train_value.seed}"
    r = train_value(cfg, args.data, args.model, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                    random_only=args.random_only)
    print(f"{out}/model.pt: the MDRNN with its value head (plan with it: --mdrnn {out}/model.pt "
          f"--set planner.value_weight=1 --set planner.gamma={cfg.value.gamma})")
    print(f"  held-out value MSE {r['value_mse']:.2f} against the discounted returns (the mean-return baseline: "
          f"{r['mean_return_mse']:.2f}), correlation {r['value_corr']:.3f} over {r['test_steps']} steps")
    print(_lineage_line(r))
    print(f"wrote {out}/{EVAL_FILE}, {out}/{FIGURE_FILE}, {out}/loss_curves.png")
    return 0


def _train_prior(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.prior import EVAL_FILE, FIGURE_FILE, train_prior

    out = args.out or Path("runs") / f"prior-seed{cfg.train_prior.seed}"
    r = train_prior(cfg, args.data, args.model, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                    random_only=args.random_only)
    print(f"{out}/model.pt: the MDRNN with its policy prior (plan with it: --mdrnn {out}/model.pt "
          f"--set planner.prior_plans=4)")
    print(f"  held-out loss {r['loss']:.3f} (the mean action's: {r['mean_action_loss']:.3f}) over {r['test_steps']} "
          f"steps; correlation with the planner's steer {r['steer_corr']:.3f}, gas {r['gas_corr']:.3f}, "
          f"brake {r['brake_corr']:.3f}")
    print(f"wrote {out}/{EVAL_FILE}, {out}/{FIGURE_FILE}, {out}/loss_curves.png")
    return 0


def _probe_arguments(p: argparse.ArgumentParser) -> None:
    _data_arguments(p)
    _model_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR", help="where probe.json and probe.png go (default: "
                   "runs/probe-pretrained for the shipped model, else probe/ beside the MDRNN)")


def _probe(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.probe import FIGURE_FILE, RESULT_FILE, run_probe, table

    out = args.out or (Path("runs/probe-pretrained") if _is_shipped(args) else args.model.mdrnn.parent / "probe")
    results = run_probe(cfg, args.data, args.model, out, skip_bad=args.skip_bad)
    print(table(results))
    print(f"wrote {out}/{RESULT_FILE}, {out}/{FIGURE_FILE}")
    return 0


def _eval_model_arguments(p: argparse.ArgumentParser) -> None:
    _data_arguments(p)
    _model_arguments(p)
    p.add_argument("--out", type=Path, metavar="FILE", help="write the evaluation JSON here")


def _eval_model(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.mdrnn import evaluate_world_model

    world = args.model.load()
    vae, mdrnn = world.vae, world.mdrnn
    result = evaluate_world_model(vae, mdrnn, cfg, args.data, skip_bad=args.skip_bad)
    if args.out:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    _print_world_model_report(result)
    return 0


def _dream_arguments(p: argparse.ArgumentParser) -> None:
    _model_arguments(p)
    p.add_argument("--actions", default="straight",
                   help="straight, left, right, slalom, brake, or a JSON file of [steer, gas, brake] triples")
    p.add_argument("--keyboard", action="store_true",
                   help="drive with the keyboard in a window (needs a display); --steps caps the length")
    p.add_argument("--steps", type=_positive, default=100, help="dream length in steps")
    p.add_argument("--seed", type=int, default=0, help="track whose first settled frame starts the dream")
    p.add_argument("--out", type=Path, default=Path("dream.gif"), metavar="FILE", help=".gif or .mp4")


def _dream(args: argparse.Namespace, cfg: Config) -> int:
    import torch

    from worldplan.env import make_env
    from worldplan.evaluation.dream import KEY_HELP, annotate, dream, has_display, keyboard_dream, scripted_actions
    from worldplan.evaluation.video import write_video

    world = args.model.load()
    vae, mdrnn = world.vae, world.mdrnn
    env = make_env(cfg.env)
    first, _ = env.reset(seed=args.seed)
    env.close()
    generator = torch.Generator().manual_seed(args.seed)
    if args.keyboard:
        if not has_display():
            print("worldplan dream: error: --keyboard needs a display (DISPLAY is not set); use --actions",
                  file=sys.stderr)
            return 2
        print(KEY_HELP)
        frames, rewards, actions = keyboard_dream(vae, mdrnn, first, cfg.mdrnn.temperature, generator, args.steps)
        if len(frames) == 0:
            print("no step driven; nothing written")
            return 0
    else:
        actions = scripted_actions(args.actions, args.steps)
        frames, rewards = dream(vae, mdrnn, first, actions, cfg.mdrnn.temperature, generator)
    write_video(annotate(frames, rewards, actions), args.out)
    print(f"{args.out}: {len(frames)} dreamed steps, predicted return {rewards.sum():+.2f} "
          f"(temperature {cfg.mdrnn.temperature})")
    return 0


# ---------------------------------------------------------------------------------------------- planning


def _executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "ray"), help="sets executor.name: local processes (default) or Ray")
    p.add_argument("--address", help="sets executor.address: the Ray cluster to join ('auto' or host:port)")


EXECUTOR_FLAGS = {"executor": "executor.name", "address": "executor.address"}


def _model_arguments(p: argparse.ArgumentParser) -> None:
    """--model DIR (or the pair --vae/--mdrnn), optional: without them, the shipped model is used."""
    p.add_argument("--model", type=Path, metavar="DIR",
                   help="a model directory (model.json; default: the shipped model, src/worldplan/pretrained); its "
                        "tuned planner file, where it has one, goes under --preset, --config and --set")
    p.add_argument("--vae", type=Path, metavar="PATH", help="with --mdrnn: a VAE checkpoint instead of --model")
    p.add_argument("--mdrnn", type=Path, metavar="PATH", help="with --vae: an MDRNN checkpoint instead of --model")


def _agent_arguments(p: argparse.ArgumentParser) -> None:
    _model_arguments(p)
    p.add_argument("--planner", choices=PLANNERS, help="sets planner.name")


def planning_precision_line(planner: PlannerConfig) -> str:
    """Which matmul precision planning uses here, and why (the CPU and its flags)."""
    from worldplan.planning.precision import cpu_summary, describe_choice

    return f"planning precision: {planner.precision} -> {describe_choice(planner.precision)} on {cpu_summary()}"


def _play_arguments(p: argparse.ArgumentParser) -> None:
    _agent_arguments(p)
    p.add_argument("--seed", type=_non_negative, help="track seed (default: a random track; the seed is printed)")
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
    _executor_arguments(p)
    p.add_argument("--replay", type=Path, metavar="FILE", help="reprint and replot a saved trials.jsonl")
    _agent_arguments(p)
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
    out = args.out or Path("runs") / f"benchmark-{cfg.planner.name}-{run.tracks}"
    print(planning_precision_line(cfg.planner))
    results, failures = benchmark(cfg, args.model, out, run.trials, run.tracks, run.workers,
                                  run.first_seed, progress=not args.no_progress)
    if results:
        print(describe(results))
        if (out / TIMING).exists():
            print(describe_time(json.loads((out / TIMING).read_text())))
        print(f"wrote {out}/trials.jsonl, {out}/scores.png, {out}/{TIMING}")
    return _report_missing(failures, f"of {run.trials} trials")


# ---------------------------------------------------------------------------------------------- fooled


def _fooled_arguments(p: argparse.ArgumentParser) -> None:
    _executor_arguments(p)
    _agent_arguments(p)
    p.add_argument("--setting", action="append", default=[], metavar="NAME[:planner.key=value,...]",
                   help="a planner setting to measure (repeatable), e.g. gas0.5:planner.gas_cap=0.5; a bare name "
                        "is the planner as configured (default: one setting, 'base')")
    p.add_argument("--trials", type=_positive, default=10, help="tracks per setting (default 10)")
    p.add_argument("--first-seed", type=_non_negative, default=8000,
                   help="the first track's seed (default 8000: the selection tracks)")
    p.add_argument("--steps", type=_positive, default=950, help="frames of each drive sampled (default 950)")
    p.add_argument("--every", type=_positive, default=50, help="measure every n-th decision (default 50)")
    p.add_argument("--workers", type=_positive, default=2, help="tracks driven at once (default 2)")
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
    return _report_missing(failures, f"of {args.trials * len(settings)} tracks")


# ---------------------------------------------------------------------------------------------- losses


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
    p.add_argument("--min-tracks", type=_positive, metavar="N",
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
    p.add_argument("--vae", type=Path, required=True, help="the candidate's VAE")
    p.add_argument("--mdrnn", type=Path, required=True, help="the candidate's MDRNN, with its value head")
    p.add_argument("--evidence", type=Path, required=True,
                   help="worldplan compare --save's A-vs-B.json (a: the shipped model, b: the candidate)")
    p.add_argument("--card", type=Path, help="the recipe's card (Markdown; not read where only the planner changes)")
    p.add_argument("--retire", type=Path, required=True, help="where the model shipped before goes")
    p.add_argument("--name", help="the model's name in card.json, which tables label its runs with "
                                  "(default: the folder of --card)")
    p.add_argument("--rhea", type=Path, help="the RHEA parameters the evidence used, shipped as rhea.toml "
                                             "(default: the shipped rhea.toml, unchanged)")
    p.add_argument("--folder", type=Path, default=pretrained.FOLDER, help="the shipped folder")
    p.add_argument("--min-tracks", type=_positive, default=100, help="the gate: at least this many paired tracks")
    p.add_argument("--min-se", type=float, default=2.0, help="the gate: a gain of this many standard errors")
    p.add_argument("--max-mb", type=float, default=30.0, help="the most the two weight files may weigh")


def _ship(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.shipping import ShipRequest, ship_command

    refusal = ship_command(ShipRequest(**{f.name: getattr(args, f.name) for f in fields(ShipRequest)}))
    if refusal:
        print(f"worldplan ship: not shipped: {refusal}", file=sys.stderr)
        return 1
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
    recipe = load_recipe(args.recipe, overrides, tuple(command.name for command in COMMANDS))
    try:
        ran = run_recipe(recipe, main, args.stages, args.dry_run, check=check_command)
    except StageFailed as err:
        print(f"worldplan recipe: {err}; run the same command to go on from there", file=sys.stderr)
        return err.code
    finished = sum(1 for r in ran if r.get("exit") is not None or r.get("skipped") == "finished")
    print(f"{recipe.name}: {finished} of {len(ran)} stages finished" + ("" if args.dry_run else f"; record in "
                                                                       f"{recipe.work}/recipe.jsonl"))
    return 0


# ---------------------------------------------------------------------------------------------- model tests


def _test_model_arguments(p: argparse.ArgumentParser) -> None:
    _model_arguments(p)
    p.add_argument("--steps", type=_positive, default=150, help="steps per scenario")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: the MDRNN checkpoint's directory/model_test "
                   "(runs/model_test-pretrained for the shipped model)")


def _test_model(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.model_test import run_model_tests

    world = args.model.load()
    vae, mdrnn = world.vae, world.mdrnn
    out = args.out or (Path("runs/model_test-pretrained") if _is_shipped(args)
                       else args.model.mdrnn.parent / "model_test")
    result = run_model_tests(cfg, vae, mdrnn, out, args.steps)
    print(f"  {'scenario':<18}{'real':>9}{'predicted':>11}")
    for name, r in result["scenarios"].items():
        print(f"  {name:<18}{r['real']:>9.1f}{r['predicted']:>11.2f}")
    for line in result["rank_orders"]:
        print(f"  {line}")
    print(f"kept {result['kept']} of {result['of']} rank orders; wrote {out}/model_test.json, {out}/model_test.png")
    print(f"costs ({'all kept' if result['costs_kept'] else 'not all kept'}): {'; '.join(result['costs'])}")
    if not result["real_rank_orders_hold"]:
        print("warning: the real rewards themselves break a rank order; the scenarios need attention", file=sys.stderr)
    return 0 if result["passed"] else 1


def _horizon_arguments(p: argparse.ArgumentParser) -> None:
    _data_arguments(p)
    _model_arguments(p)
    p.add_argument("--horizon", type=_positive, help="steps imagined open-loop (default: the planner's, "
                   "planner.horizon x planner.action_repeat)")
    p.add_argument("--stride", type=_positive, default=5, help="steps between two start steps of an episode")
    p.add_argument("--context", type=int, default=20, help="real steps synced before the first start")
    p.add_argument("--out", type=Path, metavar="DIR", help="where horizon.json and horizon.png go (default: "
                   "runs/horizon-pretrained for the shipped model, else horizon/ beside the MDRNN)")


def _horizon(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.horizon import FIGURE_FILE, RESULT_FILE, horizon_figure, run_horizon, table
    from worldplan.files import sha256_file
    from worldplan.planning.precision import resolve

    horizon = args.horizon or cfg.planner.horizon * cfg.planner.action_repeat
    world = args.model.load()
    vae, mdrnn = world.vae, world.mdrnn
    out = args.out or (Path("runs/horizon-pretrained") if _is_shipped(args) else args.model.mdrnn.parent / "horizon")
    report, episodes = run_horizon(vae, mdrnn, args.data, horizon, args.stride, args.context,
                                   cfg.planner.precision, cfg.value.gamma, skip_bad=args.skip_bad)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / RESULT_FILE, {
        **{part: str(path) for part, path in args.model.paths().items()},
        "mdrnn_sha256": sha256_file(args.model.mdrnn),
        "data": [str(d) for d in args.data], "episodes": episodes, "horizon": horizon, "stride": args.stride,
        "context": args.context, "precision": resolve(cfg.planner.precision), "gamma": cfg.value.gamma,
        "groups": report})
    name = "the shipped model" if _is_shipped(args) else str(args.model.mdrnn)
    horizon_figure(report, out / FIGURE_FILE, f"{name}: {episodes} episodes, {horizon} steps open-loop from every "
                   f"{args.stride}th step")
    print(table(report))
    print(f"wrote {out}/{RESULT_FILE}, {out}/{FIGURE_FILE}")
    return 0


def _test_planner_arguments(p: argparse.ArgumentParser) -> None:
    _executor_arguments(p)
    _agent_arguments(p)
    p.add_argument("--steps", type=_positive, default=100, help="real steps per case")
    p.add_argument("--workers", type=_positive, default=2)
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
    return _report_missing([f"{message}; the sum leaves this case out" for message in result["failures"]],
                           f"of {len(result['cases']) + len(result['failures'])} planner cases")


def _tune_arguments(p: argparse.ArgumentParser) -> None:
    _executor_arguments(p)
    p.add_argument("--compare", nargs="+", type=Path, metavar="DIR",
                   help="print and plot the best-so-far curves of finished tuning runs (no tuning)")
    _model_arguments(p)
    p.add_argument("--planner", choices=PLANNERS, help="sets planner.name (rhea or rmhc)")
    p.add_argument("--evals", type=int, help="sets tune.evals")
    p.add_argument("--tuner", choices=("ntbea", "optuna"), help="sets tune.tuner")
    p.add_argument("--workers", type=_positive, default=2, help="processes running the planner test cases or drives")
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
    p.add_argument("--vae", type=Path, metavar="PATH", help="refine this trained model instead of starting from "
                   "random data (with --mdrnn and --data): the planner's own driving, a round kept only if it "
                   "drives better")
    p.add_argument("--mdrnn", type=Path, metavar="PATH", help="the MDRNN to refine (its value head is fitted again "
                   "each round)")
    p.add_argument("--data", type=Path, nargs="+", metavar="DIR", help="the episodes the model was trained on")
    p.add_argument("--baseline", type=Path, metavar="RECORD", help="with --vae/--mdrnn: round 0's check tracks from "
                   "this benchmark record of the given model (run directory or compact record of the same planner "
                   "settings) instead of driving them again")
    p.add_argument("--no-progress", action="store_true")


def _iterate(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.iterate import iterate

    given = bool(args.vae or args.mdrnn or args.data)
    out = args.out or Path("runs") / ("refine" if given else f"iterate-{args.preset or 'default'}")
    rounds = iterate(cfg, out, args.vae, args.mdrnn, args.data or (), progress=not args.no_progress,
                     baseline=args.baseline)
    print(f"  {'round':<7}{'frames':>9}{'score':>17}{'against best':>15}  kept{'model tests':>13}")
    for r in rounds:
        gain = f"{r['gain_over_best']:+.1f} ({r['best_before']})" if "gain_over_best" in r else ""
        tests = f"{r['model_tests_kept']} of {r['model_tests_of']}" if "model_tests_kept" in r else ""
        spread = f"{r['score_mean']:.1f} +-{r['score_std']:>6.1f}" if "score_std" in r else f"{r['score_mean']:.1f}"
        print(f"  {r['round']:<7}{r.get('frames', 0):>9}{spread:>17}{gain:>15}  {'yes' if r['kept'] else 'no ':<4}"
              f"{tests:>13}")
    best = [r for r in rounds if r["kept"]][-1]
    print(f"best: round {best['round']}, {best.get('vae', args.vae)} with {best['mdrnn']}; wrote {out}/rounds.jsonl "
          f"and TensorBoard scalars in {out}/tb")
    return 0


# ---------------------------------------------------------------------------------------------- config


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


COMMANDS = [
    Command("collect", "collect driving episodes from the real game", _collect_arguments, _collect,
            {"policy": "collect.policy", "start": "collect.start", "episodes": "collect.episodes",
             "workers": "collect.workers", "seed": "collect.seed", **EXECUTOR_FLAGS}),
    Command("inspect", "check a dataset file by file and print what it holds", _inspect_arguments, _inspect),
    Command("train-vae", "train the ConvVAE on collected episodes", _train_vae_arguments, _train_vae),
    Command("train-mdrnn", "train the MDRNN on episodes encoded by a trained VAE", _train_mdrnn_arguments,
            _train_mdrnn),
    Command("train-value", "fit the MDRNN's value head V(z, h) to real returns (TD(lambda), frozen world model)",
            _head_arguments("value"), _train_value, uses_model=True),
    Command("train-prior", "distil a planning agent's episodes into the MDRNN's policy head pi(z, h), a planning prior",
            _head_arguments("prior"), _train_prior, uses_model=True),
    Command("probe", "what the model knows: probes from z and (z, h) to true speed, grass, angle, offset",
            _probe_arguments, _probe, uses_model=True),
    Command("eval-model", "evaluate a VAE + MDRNN on held-out episodes against two baselines",
            _eval_model_arguments, _eval_model, uses_model=True),
    Command("dream", "drive inside the learned model only and write a video", _dream_arguments, _dream,
            uses_model=True),
    Command("play", "drive one real track with a planning agent; video and track map", _play_arguments, _play,
            {"planner": "planner.name", "steps": "play.steps"}, uses_model=True),
    Command("benchmark", "drive many real tracks in parallel; JSON lines, plots, mean +- std", _benchmark_arguments,
            _benchmark, {"planner": "planner.name", "trials": "benchmark.trials", "tracks": "benchmark.tracks",
                         "first_seed": "benchmark.first_seed", "workers": "benchmark.workers", **EXECUTOR_FLAGS},
            uses_model=True),
    Command("fooled", "how far imagination is from the real game: optimism, rank correlation and selection gain of "
                      "the planner's plans, replayed from real states", _fooled_arguments, _fooled,
            {"planner": "planner.name", **EXECUTOR_FLAGS}, uses_model=True),
    Command("losses", "split each track's 1000 - score into tiles missed and frames spent, beside the expert",
            _losses_arguments, _losses),
    Command("compare", "two benchmark runs on the same tracks, paired track by track; compact records, the gate",
            _compare_arguments, _compare),
    Command("ship", "make a candidate the shipped model (or a planner the shipped one), only through the gate",
            _ship_arguments, _ship),
    Command("headline", "the headline table (thesis table 5.6) and its plots from the runs a manifest names",
            _headline_arguments, _headline),
    Command("test-model", "the 13 scripted scenarios in the real game and in the model; rank-order checks",
            _test_model_arguments, _test_model, uses_model=True),
    Command("horizon", "the model's error over the planning horizon, open-loop from real held-out driving",
            _horizon_arguments, _horizon, uses_model=True),
    Command("test-planner", "a planner from the forward, left, right, U- and S-turn starts; summed reward",
            _test_planner_arguments, _test_planner, {"planner": "planner.name", **EXECUTOR_FLAGS}, uses_model=True),
    Command("tune", "tune RHEA / RMHC with NTBEA (or Optuna) on the planner test cases or on whole drives",
            _tune_arguments, _tune,
            {"planner": "planner.name", "evals": "tune.evals", "tuner": "tune.tuner", **EXECUTOR_FLAGS},
            uses_model=True),
    Command("iterate", "from random data alone (or from a trained model, --vae/--mdrnn/--data): plan with the "
                       "model, collect, retrain, repeat", _iterate_arguments,
            _iterate, {"iterations": "iterate.iterations"}),
    Command("recipe", "run an experiment's stages from a recipe file, resumably, with a record of each",
            _recipe_arguments, _recipe),
    Command("config", "print the resolved configuration (or every key with --docs)", _config_arguments, _config),
]


class _CheckingParser(argparse.ArgumentParser):
    """A parser whose errors raise ConfigError instead of printing usage and exiting: what a recipe
    checks its stages' command lines with before the first stage runs."""

    def error(self, message: str):
        raise ConfigError(message)


def build_parser(parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser = parser_class(prog="worldplan", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"worldplan {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        p = sub.add_parser(command.name, help=command.help, description=command.help)
        p.add_argument("--preset", help=f"named preset: {', '.join(preset_names())}")
        p.add_argument("--config", type=Path, metavar="FILE", help="TOML file applied after the preset")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                       help="override one key, e.g. --set collect.max_steps=200 (repeatable)")
        p.add_argument("--accept-vae", action="store_true",
                       help="use an MDRNN with a VAE other than the one its data was encoded with (refused otherwise)")
        command.add_arguments(p)
        p.set_defaults(run=command.run, flags=command.flags, uses_model=command.uses_model)
    return parser




def _is_shipped(args: argparse.Namespace) -> bool:
    return args.model.mdrnn.resolve() == pretrained.MDRNN and args.model.vae.resolve() == pretrained.VAE


def _choose_model(args: argparse.Namespace, cfg: Config, flags: list[str]) -> Config:
    """The command's world model: --model DIR, the pair --vae/--mdrnn, or else the shipped model.
    A model directory's tuned planner file (the shipped model's rhea.toml / rmhc.toml) goes between
    the defaults and the user's own preset, config file and --set; a pair of files has none."""
    from worldplan.models.world_model import ModelFiles, model_files

    pair = args.vae is not None or args.mdrnn is not None
    if pair and args.model is not None:
        raise ConfigError("give --model DIR, or --vae and --mdrnn, not both")
    if (args.vae is None) != (args.mdrnn is None):
        raise ConfigError("give both --vae and --mdrnn (or --model DIR), or neither to use the shipped model")
    if pair:
        args.model = ModelFiles(args.vae, args.mdrnn)
        return cfg
    folder = args.model
    if folder is None or Path(folder).resolve() == pretrained.FOLDER:
        if not pretrained.available():
            raise FileNotFoundError(f"no shipped model in {pretrained.FOLDER} (`worldplan recipe "
                                    f"benchmarks/recipes/world_model.toml` trains one) and no --model given")
        folder = folder or pretrained.FOLDER
    args.model = model_files(folder)
    tuned = args.model.planner_file(cfg.planner.name)
    which = "the shipped model" if _is_shipped(args) else f"model {args.model.name}"
    print(f"using {which} in {args.model.folder}" + (f" with its tuned {cfg.planner.name} parameters "
                                                     f"({tuned.name})" if tuned else ""), file=sys.stderr)
    if tuned is None:
        return cfg
    return load_config(args.preset, args.config, [*args.overrides, *flags], base_file=tuned)


def _check_partners(args: argparse.Namespace, cfg: Config) -> None:
    """Every VAE and MDRNN a command pairs (--vae with --mdrnn, and the collecting agent's) must be
    the VAE that MDRNN's data was encoded with, unless --accept-vae; one line before any work."""
    from worldplan.models.checkpoint import check_partner
    from worldplan.models.world_model import ModelFiles

    model = getattr(args, "model", None)
    pairs = [(model.vae, model.mdrnn) if isinstance(model, ModelFiles) else
             (getattr(args, "vae", None), getattr(args, "mdrnn", None))]
    if cfg.collect.agent_vae and cfg.collect.agent_mdrnn and args.command == "collect":
        pairs.append((cfg.collect.agent_vae, cfg.collect.agent_mdrnn))
    for vae, mdrnn in pairs:
        if vae is None or mdrnn is None or args.accept_vae:
            continue
        warning = check_partner(vae, mdrnn)
        if warning:
            print(f"warning: {warning}", file=sys.stderr)


class Terminated(KeyboardInterrupt):
    """SIGTERM: ends a command the way Ctrl-C does (finished work kept, workers stopped, one line)."""


def _terminate(signum, frame) -> None:
    raise Terminated()


def _ignore_signals() -> None:
    """A second Ctrl-C or SIGTERM while a stopped command cleans up (the workers, the run locks)
    would end it in a traceback: from the first on, they are ignored."""
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)


def main(argv: list[str] | None = None) -> int:
    in_main_thread = threading.current_thread() is threading.main_thread()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if in_main_thread else {}
    if in_main_thread:
        signal.signal(signal.SIGTERM, _terminate)
    try:
        return _main(argv)
    finally:
        if argv is not None:  # called as a library (a recipe's stage, a test): leave the caller's handlers
            for signum, handler in handlers.items():
                signal.signal(signum, handler)


def _flag_overrides(args: argparse.Namespace) -> list[str]:
    """The command's own flags that set config keys (``--trials`` -> benchmark.trials), as --set items."""
    return [f"{key}={getattr(args, name)!r}" if isinstance(getattr(args, name), str) else f"{key}={getattr(args, name)}"
            for name, key in args.flags.items() if getattr(args, name, None) is not None]


def check_command(argv: list[str]) -> None:
    """Raise ConfigError (one line) where ``argv`` is no valid ``worldplan`` command line: its
    command, flags, preset and every ``--set`` key and value, and its ``--config`` file and how the
    keys go together where that file exists already (an earlier stage may write it). Runs nothing."""
    try:
        args = build_parser(_CheckingParser).parse_args(argv)
    except SystemExit:  # --help or --version: argparse prints and exits
        raise ConfigError("asks for help or the version, which runs nothing") from None
    written = args.config is None or Path(args.config).is_file()  # else an earlier stage writes it
    load_config(args.preset, args.config if written else None, [*args.overrides, *_flag_overrides(args)],
                cross_field=written)


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    outer = held_run_directories()  # a recipe's stage runs inside the recipe's command
    flags = _flag_overrides(args)
    try:
        cfg = load_config(args.preset, args.config, [*args.overrides, *flags])
        if args.uses_model and not getattr(args, "replay", None) and not getattr(args, "compare", None):
            cfg = _choose_model(args, cfg, flags)
        _check_partners(args, cfg)
        return args.run(args, cfg)
    except ConfigError as err:
        print(f"worldplan {args.command}: config error: {err}", file=sys.stderr)
        return 2
    except (FileNotFoundError, EpisodeFileError, CheckpointError, TrainingError, RunDirectoryBusy,
            TestTrackError, NotRandomOnly, NonFiniteFitness) as err:
        print(f"worldplan {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # --out is a file, a read-only directory, a full disk
        where = f" {err.filename}" if err.filename else ""
        print(f"worldplan {args.command}: error: {err.strerror or err}{where} (is --out a file, the directory "
              f"read-only or the disk full?)", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        if threading.current_thread() is threading.main_thread():
            _ignore_signals()
        how, code = ("terminated (SIGTERM)", 143) if isinstance(err, Terminated) else ("interrupted", 130)
        print(f"\nworldplan {args.command}: {how}; finished work is kept, run the same command to continue",
              file=sys.stderr)
        return code
    finally:
        release_run_directories(keep=outer)


if __name__ == "__main__":
    sys.exit(main())
