"""The commands of training the world model and its heads: each one's arguments, run and report."""

from __future__ import annotations

import argparse
from pathlib import Path

from worldplan.commands.common import Command, data_arguments, lineage_line, model_arguments, print_world_model_report
from worldplan.config import Config


def _train_vae_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run directory (default: runs/vae-<preset>-seed<seed>); an existing one is resumed")


def _train_vae(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.vae import train_vae

    out = args.out or Path("runs") / f"vae-{args.preset or 'default'}-seed{cfg.train_vae.seed}"
    result = train_vae(cfg, args.data, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                       random_only=args.random_only)
    print(f"{out}/model.pt: VAE test MSE {result['vae']['test_mse']:.5f} per pixel; figures "
          f"{out}/reconstructions.png, {out}/loss_curves.png; metrics {out}/eval.json")
    print(lineage_line(result))
    return 0


def _train_mdrnn_arguments(p: argparse.ArgumentParser) -> None:
    data_arguments(p)
    p.add_argument("--vae", type=Path, required=True, metavar="PATH", help="VAE checkpoint (model.pt)")
    p.add_argument("--init", type=Path, metavar="PATH",
                   help="fine-tune: start from this MDRNN checkpoint (same architecture) instead of random weights")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="run directory (default: runs/mdrnn-<preset>-seed<seed>); an existing one is resumed")


def _train_mdrnn(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.mdrnn import train_mdrnn

    out = args.out or Path("runs") / f"mdrnn-{args.preset or 'default'}-seed{cfg.train_mdrnn.seed}"
    result = train_mdrnn(cfg, args.data, args.vae, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                         init=args.init, random_only=args.random_only)
    print(f"{out}/model.pt trained; figures {out}/imagined.png, {out}/loss_curves.png; metrics {out}/eval.json")
    print_world_model_report(result)
    print(lineage_line(result))
    return 0


def _head_arguments(head: str):
    """The arguments of a trainer that fits one head of a frozen world model (``value``, ``prior``)."""
    def add(p: argparse.ArgumentParser) -> None:
        data_arguments(p)
        model_arguments(p)
        p.add_argument("--out", type=Path, metavar="DIR",
                       help=f"run directory (default: runs/{head}-seed<seed>); an existing one is resumed")
    return add


def _train_value(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.value import EVAL_FILE, FIGURE_FILE, train_value

    out = args.out or Path("runs") / f"value-seed{cfg.train_value.seed}"
    r = train_value(cfg, args.data, args.model, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                    random_only=args.random_only)
    print(f"{out}/model.pt: the MDRNN with its value head (plan with it: --model {out} "
          f"--set planner.value_weight=1 --set planner.gamma={cfg.value.gamma})")
    print(f"  held-out value MSE {r['value_mse']:.2f} against the discounted returns (the mean-return baseline: "
          f"{r['mean_return_mse']:.2f}), correlation {r['value_corr']:.3f} over {r['test_steps']} steps")
    print(lineage_line(r))
    print(f"wrote {out}/{EVAL_FILE}, {out}/{FIGURE_FILE}, {out}/loss_curves.png")
    return 0


def _train_prior(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.prior import EVAL_FILE, FIGURE_FILE, train_prior

    out = args.out or Path("runs") / f"prior-seed{cfg.train_prior.seed}"
    r = train_prior(cfg, args.data, args.model, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                    random_only=args.random_only)
    print(f"{out}/model.pt: the MDRNN with its policy prior (plan with it: --model {out} "
          f"--set planner.prior_plans=4)")
    print(f"  held-out loss {r['loss']:.3f} (the mean action's: {r['mean_action_loss']:.3f}) over {r['test_steps']} "
          f"steps; correlation with the planner's steer {r['steer_corr']:.3f}, gas {r['gas_corr']:.3f}, "
          f"brake {r['brake_corr']:.3f}")
    print(f"wrote {out}/{EVAL_FILE}, {out}/{FIGURE_FILE}, {out}/loss_curves.png")
    return 0


def _train_ensemble(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.training.ensemble import EVAL_FILE, train_ensemble

    out = args.out or Path("runs") / f"ensemble-seed{cfg.train_ensemble.seed}"
    r = train_ensemble(cfg, args.data, args.model, out, skip_bad=args.skip_bad, progress=not args.no_progress,
                       random_only=args.random_only)
    print(f"{out}/model.pt: the MDRNN with an ensemble of {r['members']} heads (plan with it: --model {out} "
          f"--set planner.pessimism=1)")
    print(f"  held-out, the members' mean: reward MSE {r['reward_mse']:.3f}, latent MSE {r['latent_mse']:.4f} over "
          f"{r['test_steps']} steps; disagreement on the reward {r['reward_disagreement']:.3f} (rank correlation "
          f"with its error {r['reward_disagreement_vs_error']:+.3f}), on the latent {r['latent_disagreement']:.4f} "
          f"({r['latent_disagreement_vs_error']:+.3f})")
    print(lineage_line(r))
    print(f"wrote {out}/{EVAL_FILE}, {out}/loss_curves.png")
    return 0


def _frames_list(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated frame counts, e.g. 250000,500000,1e6."""
    try:
        values = tuple(int(float(part)) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"give frame counts separated by commas, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"give positive frame counts, got {text!r}")
    return values


def _train_ppo_arguments(p: argparse.ArgumentParser) -> None:
    from worldplan.baselines.ppo import DEFAULT_MILESTONES

    p.add_argument("--frames", type=lambda t: int(float(t)), default=DEFAULT_MILESTONES[-1],
                   help=f"train until this many real frames, skipped ones included (default {DEFAULT_MILESTONES[-1]:,}"
                        "; a larger one goes on from the last run)")
    p.add_argument("--checkpoints", type=_frames_list, default=DEFAULT_MILESTONES, metavar="F,F,...",
                   help="keep the model at these real frames (default 250000,500000,1000000,2000000; those past "
                        "--frames are refused)")
    p.add_argument("--out", type=Path, metavar="DIR", default=Path("runs/ppo"),
                   help="run directory (default runs/ppo); an existing one is resumed")
    p.add_argument("--in-process", action="store_true", help="step the games in this process (no worker processes)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _train_ppo(args: argparse.Namespace, cfg: Config) -> int:
    from worldplan.baselines.ppo import train_ppo

    checkpoints = train_ppo(cfg, args.out, args.frames, tuple(m for m in args.checkpoints if m <= args.frames),
                            progress=not args.no_progress, processes=not args.in_process)
    for c in checkpoints:
        print(f"{args.out}/{c['file']}: {c['frames']:,} real frames ({c['episodes']} episodes) after "
              f"{c['hours']:.2f} h of training; drive it: worldplan benchmark --ppo {args.out}/{c['file']}")
    print(f"wrote {args.out}/latest.zip, {args.out}/progress.jsonl, {args.out}/training.png")
    return 0


COMMANDS = [
    Command("train-vae", "train the ConvVAE on collected episodes", _train_vae_arguments, _train_vae),
    Command("train-mdrnn", "train the MDRNN on episodes encoded by a trained VAE", _train_mdrnn_arguments,
            _train_mdrnn),
    Command("train-value", "fit the MDRNN's value head V(z, h) to real returns (TD(lambda), frozen world model)",
            _head_arguments("value"), _train_value, uses_model=True),
    Command("train-prior", "distil a planning agent's episodes into the MDRNN's policy head pi(z, h), a planning prior",
            _head_arguments("prior"), _train_prior, uses_model=True),
    Command("train-ensemble", "fit an ensemble of reward and next-latent heads on the frozen model's states: where "
                              "they disagree the model does not know", _head_arguments("ensemble"), _train_ensemble,
            uses_model=True),
    Command("train-ppo", "train the model-free baseline: PPO (stable-baselines3, the zoo's CarRacing-v3 recipe) on "
                         "the same game, checkpointed by real frames", _train_ppo_arguments, _train_ppo),
]
