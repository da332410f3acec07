"""The commands of what the model knows and predicts: each one's arguments, run and report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from worldplan.commands.common import (
    Command,
    data_arguments,
    is_shipped,
    model_arguments,
    positive,
    print_world_model_report,
)
from worldplan.config import Config
from worldplan.files import write_json_atomic


def _probe_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    model_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR", help="where probe.json and probe.png go (default: "
                   "runs/probe-pretrained for the shipped model, else probe/ beside the MDRNN)")


def _probe(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.probe import FIGURE_FILE, RESULT_FILE, run_probe, table

    out = args.out or (Path("runs/probe-pretrained") if is_shipped(args) else args.model.mdrnn.parent / "probe")
    results = run_probe(cfg, args.data, args.model, out, skip_bad=args.skip_bad)
    print(table(results))
    print(f"wrote {out}/{RESULT_FILE}, {out}/{FIGURE_FILE}")
    return 0


def _eval_model_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    model_arguments(p)
    p.add_argument("--out", type=Path, metavar="FILE", help="write the evaluation JSON here")


def _eval_model(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.mdrnn import evaluate_world_model

    world = args.model.load()
    result = evaluate_world_model(world, cfg, args.data, skip_bad=args.skip_bad)
    if args.out:
        write_json_atomic(args.out, result)
        print(f"wrote {args.out}")
    print_world_model_report(result)
    return 0


def _dream_arguments(p: argparse.ArgumentParser) -> None:
    model_arguments(p)
    p.add_argument("--actions", default="straight",
                   help="straight, left, right, slalom, brake, or a JSON file of [steer, gas, brake] triples")
    p.add_argument("--keyboard", action="store_true",
                   help="drive with the keyboard in a window (needs a display); --steps caps the length")
    p.add_argument("--steps", type=positive, default=100, help="dream length in steps")
    p.add_argument("--seed", type=int, default=0, help="track whose first settled frame starts the dream")
    p.add_argument("--out", type=Path, default=Path("dream.gif"), metavar="FILE", help=".gif or .mp4")


def _dream(args: argparse.Namespace, cfg: Config) -> int:
    import torch

    from worldplan.env import make_env
    from worldplan.evaluation.dream import KEY_HELP, annotate, dream, has_display, keyboard_dream, scripted_actions
    from worldplan.evaluation.video import write_video

    world = args.model.load()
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
        frames, rewards, actions = keyboard_dream(world, first, cfg.mdrnn.temperature, generator, args.steps)
        if len(frames) == 0:
            print("no step driven; nothing written")
            return 0
    else:
        actions = scripted_actions(args.actions, args.steps)
        frames, rewards = dream(world, first, actions, cfg.mdrnn.temperature, generator)
    write_video(annotate(frames, rewards, actions), args.out)
    print(f"{args.out}: {len(frames)} dreamed steps, predicted return {rewards.sum():+.2f} "
          f"(temperature {cfg.mdrnn.temperature})")
    return 0


def _test_model_arguments(p: argparse.ArgumentParser) -> None:
    model_arguments(p)
    p.add_argument("--steps", type=positive, default=150, help="steps per scenario")
    p.add_argument("--out", type=Path, metavar="DIR", help="default: the MDRNN checkpoint's directory/model_test "
                   "(runs/model_test-pretrained for the shipped model)")


def _test_model(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.model_test import run_model_tests

    world = args.model.load()
    out = args.out or (Path("runs/model_test-pretrained") if is_shipped(args)
                       else args.model.mdrnn.parent / "model_test")
    result = run_model_tests(cfg, world, out, args.steps)
    members = "members_kept" in result
    print("  predicted: imagined from the first frame; seen: with the real frames (the reward read from real states)")
    print(f"  {'scenario':<18}{'real':>9}{'predicted':>11}{'seen':>9}" + (f"{'members':>10}{'seen':>9}" if members
                                                                          else ""))
    for name, r in result["scenarios"].items():
        print(f"  {name:<18}{r['real']:>9.1f}{r['predicted']:>11.2f}{r['teacher_forced']:>9.2f}"
              + (f"{r['members']:>10.2f}{r['members_teacher_forced']:>9.2f}" if members else ""))
    for line in result["rank_orders"]:
        print(f"  {line}")
    print(f"kept {result['kept']} of {result['of']} rank orders; wrote {out}/model_test.json, {out}/model_test.png")
    print(f"costs ({'all kept' if result['costs_kept'] else 'not all kept'}): {'; '.join(result['costs'])}")
    print(f"with the real frames seen, the reward head keeps {result['teacher_forced_kept']} of {result['of']} rank "
          f"orders; costs: {'; '.join(result['teacher_forced_costs'])}")
    if members:
        print(f"the ensemble members' mean reward keeps {result['members_kept']} of {result['of']} rank orders; costs: "
              f"{'; '.join(result['members_costs'])}")
    if not result["real_rank_orders_hold"]:
        print("warning: the real rewards themselves break a rank order; the scenarios need attention", file=sys.stderr)
    return 0 if result["passed"] else 1


def _open_loop_arguments(p: argparse.ArgumentParser, name: str) -> None:
    """The windows imagined open-loop from real driving (``horizon`` and ``steering``) and where the
    report ``name``.json / .png goes."""
    p.add_argument("--horizon", type=positive, help="steps imagined open-loop (default: the planner's, "
                   "planner.horizon x planner.action_repeat)")
    p.add_argument("--stride", type=positive, default=5, help="steps between two start steps of an episode")
    p.add_argument("--context", type=int, default=20, help="real steps synced before the first start")
    p.add_argument("--out", type=Path, metavar="DIR", help=f"where {name}.json and {name}.png go (default: "
                   f"runs/{name}-pretrained for the shipped model, else {name}/ beside the MDRNN)")


def _horizon_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    model_arguments(p)
    _open_loop_arguments(p, "horizon")


def _horizon(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.horizon import FIGURE_FILE, RESULT_FILE, horizon_figure, run_horizon, table
    from worldplan.files import sha256_file
    from worldplan.planning.precision import resolve

    horizon = args.horizon or cfg.planner.horizon * cfg.planner.action_repeat
    world = args.model.load()
    out = args.out or (Path("runs/horizon-pretrained") if is_shipped(args) else args.model.mdrnn.parent / "horizon")
    report, episodes = run_horizon(world, args.data, horizon, args.stride, args.context,
                                   cfg.planner.precision, cfg.value.gamma, skip_bad=args.skip_bad,
                                   latent=cfg.planner.imagined_latent)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / RESULT_FILE, {
        **{part: str(path) for part, path in args.model.paths().items()},
        "mdrnn_sha256": sha256_file(args.model.mdrnn),
        "data": [str(d) for d in args.data], "episodes": episodes, "horizon": horizon, "stride": args.stride,
        "context": args.context, "precision": resolve(cfg.planner.precision), "gamma": cfg.value.gamma,
        "imagined_latent": cfg.planner.imagined_latent,
        "groups": report})
    name = "the shipped model" if is_shipped(args) else f"model {args.model.name}"
    horizon_figure(report, out / FIGURE_FILE, f"{name}: {episodes} episodes, {horizon} steps open-loop from every "
                   f"{args.stride}th step")
    print(table(report))
    print(f"wrote {out}/{RESULT_FILE}, {out}/{FIGURE_FILE}")
    return 0


def _steering_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    model_arguments(p)
    p.add_argument("--probe-data", type=Path, nargs="+", required=True, metavar="DIR",
                   help="labelled episodes the probes are fitted on (none of them measured)")
    _open_loop_arguments(p, "steering")


def _steering(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.evaluation.steering import run_steering, table, write_steering
    from worldplan.files import sha256_file
    from worldplan.planning.precision import resolve

    horizon = args.horizon or cfg.planner.horizon * cfg.planner.action_repeat
    out = args.out or (Path("runs/steering-pretrained") if is_shipped(args) else args.model.mdrnn.parent / "steering")
    result = run_steering(cfg, args.model.load(), args.probe_data, args.data, horizon, args.stride, args.context,
                          skip_bad=args.skip_bad)
    result = {**{part: str(path) for part, path in args.model.paths().items()},
              "mdrnn_sha256": sha256_file(args.model.mdrnn), "data": [str(d) for d in args.data],
              "probe_data": [str(d) for d in args.probe_data], "precision": resolve(cfg.planner.precision), **result}
    name = "the shipped model" if is_shipped(args) else f"model {args.model.name}"
    paths = write_steering(out, result, f"{name}: {result['episodes']} episodes, {horizon} steps open-loop "
                                        f"from every {args.stride}th step")
    print("probe on the measured real frames: " + ", ".join(
        f"{k} {v.get('r2', v.get('balanced_accuracy')):.3f}" for k, v in result["probe_scores"].items()))
    print(table(result["groups"]))
    print("wrote " + ", ".join(map(str, paths)))
    return 0


COMMANDS = [
    Command("probe", "what the model knows: probes from z and (z, h) to true speed, grass, angle, offset",
            _probe_arguments, _probe, uses_model=True),
    Command("eval-model", "evaluate a VAE + MDRNN on held-out episodes against two baselines",
            _eval_model_arguments, _eval_model, uses_model=True),
    Command("dream", "drive inside the learned model only and write a video", _dream_arguments, _dream,
            uses_model=True),
    Command("test-model", "the 13 scripted scenarios and a spin at speed, in the real game and in the model; "
                          "rank-order checks",
            _test_model_arguments, _test_model, uses_model=True),
    Command("horizon", "the model's error over the planning horizon, open-loop from real held-out driving",
            _horizon_arguments, _horizon, uses_model=True),
    Command("steering", "does the dream follow the steering: probed offset, angle and grass, imagined against real",
            _steering_arguments, _steering, uses_model=True),
]
