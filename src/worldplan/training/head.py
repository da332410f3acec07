"""Fitting one head of the MDRNN (the value, the policy prior) on a frozen world model: what the
value and the prior trainers share.

:func:`frozen_states` checks and records the run's config, loads the world model, reads the
episodes (optionally only those of some collection policies), splits them and runs them through
the frozen model (:func:`worldplan.training.states.states_of`); :func:`fit_head` trains the head with
every other part frozen, resumably, and returns the best epoch's model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from worldplan.config import Config, ConfigError, TrainConfig
from worldplan.data.dataset import Dataset, data_id
from worldplan.data.lineage import training_lineage
from worldplan.files import sha256_file
from worldplan.models.checkpoint import load_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import ModelFiles, write_manifest
from worldplan.runs import check_and_write_run_config
from worldplan.training.data import load_split
from worldplan.training.logging import open_writer
from worldplan.training.loop import MODEL_FILE, Trainer
from worldplan.training.states import EpisodeStates, states_of


@dataclass
class FrozenStates:
    """The frozen world model and the episodes it was run on, split."""

    vae: torch.nn.Module
    mdrnn: MDRNN
    dataset: Dataset
    train: EpisodeStates
    test: EpisodeStates
    left_out: int  # episodes of other collection policies than those asked for
    lineage: dict  # what the head learns from: these episodes and the world model's lineage


def frozen_states(cfg: Config, sections: tuple[str, str], data_dirs: list[Path], model: ModelFiles, out: Path,
                  skip_bad: bool = False, policies: tuple[str, ...] | None = None, drivers: str = "",
                  random_only: bool = False, log: Callable[[str], None] = print,
                  weighs_errors: bool = False) -> FrozenStates:
    """The run ``out`` of the head whose config ``sections`` are (head, trainer), e.g. ("value",
    "train_value"): its config checked against an earlier run's and written, then the world model
    ``model`` and the episodes of ``data_dirs`` (only those ``policies``
    drove, where given: at least 2; ``drivers`` names them in the refusal) split by the trainer's
    seed and followed by the model; with ``random_only``, episodes or a world model of a policy
    that reads the simulator are refused; a trainer's ``error_weight`` is refused unless the head
    ``weighs_errors`` (the ensemble)."""
    if getattr(cfg, sections[1]).error_weight > 0 and not weighs_errors:
        raise ConfigError(f"{sections[1]}.error_weight: only the MDRNN's and the ensemble's episodes are weighed by "
                          "the model's error")
    dataset = Dataset(data_dirs, skip_bad=skip_bad)  # what it learns from is checked before anything is written
    left_out = dataset.only_policies(policies) if policies else 0
    if policies and len(dataset) < 2:
        raise ConfigError(f"{len(dataset)} of the {len(dataset) + left_out} episodes were driven by "
                          f"{drivers or ' or '.join(policies)}; a {sections[0]} needs at least 2 of them")
    lineage = training_lineage(dataset, list(model.paths().values()), random_only, f"the {sections[0]}'s training",
                               log)
    out.mkdir(parents=True, exist_ok=True)
    train_cfg: TrainConfig = getattr(cfg, sections[1])
    check_and_write_run_config(out, cfg, sections, growable=(f"{sections[1]}.epochs",),
                               inputs=model.paths())
    world = model.load()
    vae, frozen = world.vae, world.mdrnn
    train_eps, test_eps = load_split(dataset, train_cfg.test_fraction, train_cfg.seed)
    return FrozenStates(vae, frozen, dataset, states_of(world, train_eps), states_of(world, test_eps),
                        left_out, lineage)


def fit_head(model: MDRNN, head: torch.nn.Module, task, world: FrozenStates, cfg: Config, train_cfg: TrainConfig,
             files: ModelFiles, out: Path, progress: bool, log: Callable[[str], None]) -> tuple[MDRNN, list]:
    """Train ``head`` of ``model`` (every other parameter frozen) on ``task``'s batches, resumably
    in ``out``: (the best epoch's model, the history of epochs). ``files``: the frozen model's;
    ``out`` becomes a model directory (``model.json``: its VAE and ``model.pt``), so ``--model out``
    plans with it."""
    for part in model.children():
        if part is not head:
            part.requires_grad_(False)
    ident = data_id(world.dataset) + [str(path.resolve()) for path in files.paths().values()]
    with open_writer(out) as writer:
        history = Trainer(model, task, train_cfg, out, cfg.to_dict(), writer=writer, progress=progress, log=log,
                          data_id=ident, meta={"vae_sha256": sha256_file(files.vae), "lineage": world.lineage}).run()
    write_manifest(out, files.vae, out / MODEL_FILE)
    return load_model(out / MODEL_FILE, "mdrnn", n_z=world.vae.n_z), history
