"""The ``worldplan`` command line: one entry point; the commands live in :mod:`worldplan.commands`.

To add a subcommand, write ``_name_arguments(parser)`` and ``_name(args, cfg) -> exit code`` in the
module of :mod:`worldplan.commands` that drives the same part and append a
:class:`~worldplan.commands.common.Command` to its ``COMMANDS``. Every subcommand gets
``--preset``, ``--config`` and ``--set`` and receives the resolved :class:`~worldplan.config.Config`;
one that takes a model gets it chosen here (``--model``, or the shipped one).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from worldplan import __version__, pretrained
from worldplan.baselines import MissingBaselines
from worldplan.commands import COMMANDS
from worldplan.commands.common import CommandLine, is_shipped
from worldplan.config import Config, ConfigError, load_config, preset_names
from worldplan.data.episode import EpisodeFileError
from worldplan.data.lineage import NotRandomOnly
from worldplan.files import RunDirectoryBusy, held_run_directories, release_run_directories
from worldplan.models.checkpoint import CheckpointError
from worldplan.planning.base import NonFiniteFitness
from worldplan.tracks import TestTrackError
from worldplan.training.loop import TrainingError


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


def _choose_model(args: argparse.Namespace, cfg: Config, flags: list[str]) -> Config:
    """The command's world model: --model DIR, or else the shipped model. A model directory's tuned
    planner file (the shipped model's rhea.toml / rmhc.toml) goes between the defaults and the
    user's own preset, config file and --set."""
    from worldplan.models.world_model import model_files

    folder = args.model
    if folder is None or Path(folder).resolve() == pretrained.FOLDER:
        if not pretrained.available():
            raise FileNotFoundError(f"no shipped model in {pretrained.FOLDER} (`worldplan recipe "
                                    f"benchmarks/recipes/world_model.toml` trains one) and no --model given")
        folder = folder or pretrained.FOLDER
    args.model = model_files(folder)
    tuned = args.model.planner_file(cfg.planner.name)
    which = "the shipped model" if is_shipped(args) else f"model {args.model.name}"
    print(f"using {which} in {args.model.folder}" + (f" with its tuned {cfg.planner.name} parameters "
                                                     f"({tuned.name})" if tuned else ""), file=sys.stderr)
    if tuned is None:
        return cfg
    return load_config(args.preset, args.config, [*args.overrides, *flags], base_file=tuned)


def _check_partners(args: argparse.Namespace, cfg: Config) -> None:
    """Every model a command uses (its --model, and the collecting agent's) must hold the VAE its
    MDRNN's data was encoded with, unless --accept-vae: a warning line before any work."""
    from worldplan.models.world_model import ModelFiles, model_files

    models = [args.model] if isinstance(getattr(args, "model", None), ModelFiles) else []
    if cfg.collect.agent_model and args.command == "collect":
        models.append(model_files(Path(cfg.collect.agent_model)))
    for model in models:
        warning = None if args.accept_vae else model.partner_warning()
        if warning:
            print(f"warning: {warning}", file=sys.stderr)


class Terminated(KeyboardInterrupt):
    """SIGTERM: ends a command the way Ctrl-C does (finished work kept, workers stopped, one line)."""


def _terminate(signum, frame) -> None:
    _ignore_signals()  # at once: a second signal must not interrupt the clean-up this one starts
    raise Terminated()


def _interrupt(signum, frame) -> None:
    _ignore_signals()
    raise KeyboardInterrupt()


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
        signal.signal(signal.SIGINT, _interrupt)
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
        if args.uses_model and not any(getattr(args, flag, None) for flag in ("replay", "compare", "ppo")):
            cfg = _choose_model(args, cfg, flags)
        _check_partners(args, cfg)
        args.cli = CommandLine(main, check_command, tuple(command.name for command in COMMANDS))
        return args.run(args, cfg)
    except ConfigError as err:
        print(f"worldplan {args.command}: config error: {err}", file=sys.stderr)
        return 2
    except (FileNotFoundError, EpisodeFileError, CheckpointError, TrainingError, RunDirectoryBusy,
            TestTrackError, NotRandomOnly, NonFiniteFitness, MissingBaselines) as err:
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
