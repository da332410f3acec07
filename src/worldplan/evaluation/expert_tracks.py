"""The expert driver on a benchmark's tracks, and those tracks' corners: both read from the
simulator, for measuring only (nothing the agent learns from reads them).

:func:`expert_record` drives :class:`~worldplan.policies.expert.ExpertDriver` (the driver of
``worldplan collect --policy expert --start default``) on given track seeds with the benchmark's
own episode loop (:func:`~worldplan.evaluation.episode.run_episode`) and meter
(:class:`~worldplan.evaluation.benchmark.DriveMeter`), and keeps every finished track in a
compact record (:mod:`worldplan.evaluation.records`) written after each track: a rerun drives only
the tracks the record lacks. :func:`loss_accounting` is ``worldplan losses``: a benchmark record
and the expert on its tracks, split by :mod:`worldplan.evaluation.losses`.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from worldplan.config import Config, ConfigError, EnvConfig, ExpertConfig, apply_table, first_difference
from worldplan.env.car_racing import make_env
from worldplan.evaluation import losses
from worldplan.evaluation.records import TRIAL_FIELDS, RecordError, load_run
from worldplan.files import write_atomic

EXPERT_NAME = "expert"


def drive_expert_track(env, expert: ExpertConfig, seed: int) -> dict:
    """One track: the expert from the game's start until the game ends the episode (all tiles, a
    lap, or ``env.cfg.time_limit`` frames). Returns a compact trial (:data:`TRIAL_FIELDS`: seed,
    score, steps, tiles, the meter's grass, wrong-way steps and missed tiles, ...), its trial index
    being its seed. The driver draws from ``default_rng([0, seed, 1])``, as ``worldplan collect``
    with ``collect.seed`` 0 draws for episode ``seed``."""
    from worldplan.env.privileged import PrivilegedView
    from worldplan.evaluation.benchmark import DriveMeter
    from worldplan.evaluation.episode import PolicyAgent, run_episode
    from worldplan.planning.precision import cpu_summary
    from worldplan.policies.expert import ExpertDriver

    agent = PolicyAgent(ExpertDriver(PrivilegedView(env), expert), [0, seed, 1])
    meter = DriveMeter(env)
    result = run_episode(env, agent, seed, max_steps=env.cfg.time_limit, on_step=meter).summary()
    trial = {"trial": seed} | result | meter.stats() | {"cpu": cpu_summary()}
    return {key: trial[key] for key in TRIAL_FIELDS if key in trial}


def _record_config(env: EnvConfig, expert: ExpertConfig) -> dict:
    return {"env": dataclasses.asdict(env), "expert": dataclasses.asdict(expert)}


def env_config_of(record: dict, source: str) -> EnvConfig:
    """The env config a record's tracks were driven with (its ``config.env``; defaults where an
    older record lacks a key)."""
    cfg = Config()
    try:
        apply_table(cfg, {"env": record.get("config", {}).get("env", {})}, f"{source}: config")
    except ConfigError as err:
        raise RecordError(str(err)) from None
    return cfg.env


def _check_same_drive(record: dict, env: EnvConfig, expert: ExpertConfig, path: Path) -> None:
    """Refuse to add tracks driven under other settings (the renderer draws the same game either way)."""
    stored = Config()
    try:
        apply_table(stored, record.get("config", {}), str(path))
    except ConfigError as err:
        raise RecordError(f"{path}: not an expert record ({err})") from None
    differs = first_difference(stored, Config(env=env, expert=expert), ("env", "expert"), ignore=("env.renderer",))
    if differs:
        key, was, now = differs
        raise RecordError(f"{path} holds expert tracks driven with {key} = {was!r}, not {now!r}; use another "
                          f"--expert, or the same settings to add to it")


def _read_expert_record(path: Path, env: EnvConfig, expert: ExpertConfig) -> dict:
    if not path.exists():
        return {}
    if path.is_dir():
        raise RecordError(f"{path} is a directory, not an expert record file")
    record = load_run(path)
    _check_same_drive(record, env, expert, path)
    return record


def _save(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(record, separators=(",", ":")) + "\n").encode())


def expert_record(path: Path, seeds: list[int], env: EnvConfig, expert: ExpertConfig, progress: bool = True) -> dict:
    """The expert's compact record of the tracks ``seeds`` (and any others ``path`` holds): read
    from ``path``, the missing tracks driven one after another and the record rewritten
    (atomically) after each, so a killed run loses one track at most. A record of other settings
    (``env`` but its renderer, ``expert``) is refused with a :class:`RecordError`."""
    from worldplan.evaluation.benchmark import git_revision

    path = Path(path)
    record = _read_expert_record(path, env, expert) or {
        "name": EXPERT_NAME, "policy": EXPERT_NAME, "config": _record_config(env, expert), "git": git_revision(),
        "vae": None, "mdrnn": None, "vae_sha256": None, "mdrnn_sha256": None, "trials": []}
    done = {t["seed"] for t in record["trials"]}
    todo = [seed for seed in dict.fromkeys(seeds) if seed not in done]
    if not todo:
        return record
    game = make_env(env)
    bar = tqdm(todo, unit="track", desc=f"expert -> {path}", disable=not progress, dynamic_ncols=True)
    try:
        for seed in bar:
            trial = drive_expert_track(game, expert, seed)
            record["trials"] = sorted([*record["trials"], trial], key=lambda t: t["seed"])
            _save(path, record)
            scores = [t["score"] for t in record["trials"]]
            bar.set_postfix_str(f"track {seed}: {trial['score']:.0f}; mean {np.mean(scores):.1f} over {len(scores)}")
    finally:
        bar.close()
        game.close()
    return record


def track_corners(env: EnvConfig, seeds: list[int]) -> dict[int, np.ndarray]:
    """Per seed the (N,) bool corner tiles of its track (:func:`losses.corner_mask` with
    ``env.corner_turn`` and ``env.corner_span``), the track regenerated by resetting a
    :class:`CarRacingEnv` with that seed and the game's start, so index i is tile i of a record's
    ``missed_tiles`` (tile 0 the start tile). The zoom frames are skipped: the track is built
    before them."""
    from worldplan.env.privileged import PrivilegedView

    game = make_env(replace(env, zoom_frames=0))
    view, corners = PrivilegedView(game), {}
    try:
        for seed in dict.fromkeys(seeds):
            game.reset(seed=seed, options={"start": "default"})
            corners[seed] = losses.corner_mask(view.track().heading, env.corner_turn, env.corner_span)
    finally:
        game.close()
    return corners


def loss_accounting(record_path: Path, expert_path: Path, expert: ExpertConfig, out: Path,
                    progress: bool = True) -> tuple[dict, list[Path]]:
    """``worldplan losses``: the benchmark record at ``record_path`` split track by track beside
    the expert on the same tracks (its record at ``expert_path``, the tracks it lacks driven and
    added first, with the benchmark's env config); writes OUT/losses.json, losses.md, losses.png.
    Returns (:func:`losses.account`'s result, the paths written)."""
    run = load_run(record_path)
    env = env_config_of(run, str(record_path))
    seeds = [t["seed"] for t in run["trials"]]
    for trial in run["trials"]:
        losses.check_trial(trial, run["name"])
    expert_run = expert_record(Path(expert_path), seeds, env, expert, progress)
    placed = [t["seed"] for t in (*run["trials"], *expert_run["trials"]) if t.get("missed_tiles") is not None]
    account = losses.account(run, expert_run, env.zoom_frames, track_corners(env, placed))
    account["corner_rule"] = losses.corner_rule(env.corner_turn, env.corner_span)
    return account, losses.write_report(account, Path(out))
