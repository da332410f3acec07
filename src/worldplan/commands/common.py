"""What the commands share: the Command record, argument types and the model and executor flags."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from worldplan import pretrained
from worldplan.config import PLANNERS, Config, ConfigError, PlannerConfig

if TYPE_CHECKING:
    from worldplan.models.world_model import ModelFiles


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace, Config], int]
    flags: dict[str, str] = field(default_factory=dict)  # argument name -> the config key it sets
    uses_model: bool = False  # takes --model DIR, defaulting to the shipped model


def non_negative(text: str) -> int:
    """An argparse type: an integer >= 0 (a track seed)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def positive(text: str) -> int:
    """An argparse type: an integer >= 1 (a count of steps or workers)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {value}")
    return value


def report_missing(messages: list[str], what: str) -> int:
    """Print one error line per failed task and how many are missing; exit status 1 if any."""
    for message in messages:
        print(f"error: {message}", file=sys.stderr)
    if messages:
        print(f"error: {len(messages)} {what} missing; run the same command again to retry them", file=sys.stderr)
    return 1 if messages else 0


def data_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("data", nargs="+", type=Path, metavar="DATA", help="dataset directories")
    p.add_argument("--skip-bad", action="store_true", help="warn about bad episode files and go on without them")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--random-only", action="store_true",
                   help="refuse any episode driven by a policy that reads the simulator (expert, noisy_expert) and "
                        "any model that learned from one")


def lineage_line(result: dict) -> str:
    """One line of what the model learned from (its lineage's totals)."""
    t = result["lineage"]["totals"]
    kind = {True: "random data only", False: "data of a policy that reads the simulator",
            None: "not known whether random-only (a model it was built on predates lineages)"}[t["random_only"]]
    parts = ", ".join(f"{p} {c['episodes']} episodes / {c['frames']:,} frames" for p, c in t["by_policy"].items())
    return f"  learned from {t['frames']:,} real frames ({parts}): {kind}"


def print_world_model_report(result: dict) -> None:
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


def executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", choices=("local", "ray"), help="sets executor.name: local processes (default) or Ray")
    p.add_argument("--address", help="sets executor.address: the Ray cluster to join ('auto' or host:port)")


EXECUTOR_FLAGS = {"executor": "executor.name", "address": "executor.address"}


class RetiredFlag(argparse.Action):
    """A flag that is no more: its use is refused in one line that names its successor."""

    def __init__(self, option_strings, dest, successor: str, **kwargs):
        super().__init__(option_strings, dest, nargs="?", help=argparse.SUPPRESS, **kwargs)
        self.successor = successor

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is retired: {self.successor}")


PAIR_SUCCESSOR = ("a world model is one directory: give --model DIR (a trainer's --out, or any folder that holds "
                  "vae.pt and mdrnn.pt)")


def retired_pair_arguments(p: argparse.ArgumentParser) -> None:
    """--vae and --mdrnn, once a model given as two files: refused in one line naming --model."""
    for flag in ("--vae", "--mdrnn"):
        p.add_argument(flag, action=RetiredFlag, successor=PAIR_SUCCESSOR, dest=f"retired_{flag[2:]}")


def model_arguments(p: argparse.ArgumentParser) -> None:
    """--model DIR, optional: without it, the shipped model is used."""
    p.add_argument("--model", type=Path, metavar="DIR",
                   help="a model directory (model.json; default: the shipped model, src/worldplan/pretrained); its "
                        "tuned planner file, where it has one, goes under --preset, --config and --set")
    retired_pair_arguments(p)


def agent_arguments(p: argparse.ArgumentParser) -> None:
    model_arguments(p)
    p.add_argument("--planner", choices=PLANNERS, help="sets planner.name")


def planning_precision_line(planner: PlannerConfig) -> str:
    """Which matmul precision planning uses here, and why (the CPU and its flags)."""
    from worldplan.planning.precision import cpu_summary, describe_choice

    return f"planning precision: {planner.precision} -> {describe_choice(planner.precision)} on {cpu_summary()}"


def is_shipped(args: argparse.Namespace) -> bool:
    """Whether the command's model (``args.model``, chosen by the CLI) is the shipped one."""
    from worldplan.models.world_model import model_files

    return pretrained.available() and args.model.same_parts(model_files(pretrained.FOLDER))


@dataclass(frozen=True)
class CommandLine:
    """What a command that runs other commands (``recipe``) is handed by the CLI: its entry point,
    its check of a command line, and the command names."""

    main: Callable[[list[str]], int]
    check: Callable[[list[str]], None]
    names: tuple[str, ...]


def given_model(args: argparse.Namespace, what: str) -> ModelFiles:
    """The one model of a command that must be given it as --model DIR (``ship``'s candidate);
    ConfigError where it is not."""
    from worldplan.models.world_model import model_files

    if args.model is None:
        raise ConfigError(f"give {what} as --model DIR")
    return model_files(args.model)
