"""Distilling a planning agent into the MDRNN's policy head pi(z, h): the planner's policy prior.

The world model is frozen. Every episode a planning agent drove (collection policy ``agent``) is
encoded and run through the LSTM with its real actions (:func:`worldplan.training.value.episode_states`),
which gives the state s_t = (z_t, h_t) the agent planned from at each step; the head learns the
action it played there by mean squared error, each of steer, gas and brake divided by its spread
over the training steps (at least 0.05), so that the small pedals weigh as much as the steering. Collected with
``collect.agent_noise = 0``, the played actions are the planner's own choices. A planner seeds
part of its population with the plan this policy drives in the model (``planner.prior_plans``),
as TD-MPC2 seeds its planner with samples of its policy. Judged on held-out episodes against
the baseline that plays the training episodes' mean action everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import Config, ConfigError
from worldplan.files import write_json_atomic
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import ModelFiles
from worldplan.training.figures import loss_curves, save_figure
from worldplan.training.head import fit_head, frozen_states
from worldplan.training.states import EpisodeStates

EVAL_FILE = "eval.json"
FIGURE_FILE = "prior_along_episode.png"
DISTILLED = ("agent",)  # the collection policies a prior learns from: planning agents, never a privileged driver
ACTION_NAMES = ("steer", "gas", "brake")
SPREAD_FLOOR = 0.05  # the least spread an action part is divided by (a planner that never brakes has none)


@dataclass
class PriorBatch:
    z: torch.Tensor  # (B, N_z)
    h: torch.Tensor  # (B, hidden)
    action: torch.Tensor  # (B, 3)


class PriorObjective:
    """The trainer's view of distillation: batches of (state, played action) of the training
    episodes; the loss is the MSE of each action part over its spread ``scale`` (3,)."""

    def __init__(self, train: EpisodeStates, test: EpisodeStates, batch_size: int):
        self.train, self.test, self.batch_size = train, test, batch_size
        self.index = train.steps().nonzero()  # (S, 2): episode, step
        played = train.actions[train.steps()]
        self.mean_action = played.mean(0)
        self.scale = played.std(0).clamp_min(SPREAD_FLOOR)

    def n_batches(self) -> int:
        return math.ceil(len(self.index) / self.batch_size)

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator[PriorBatch]:
        order = torch.from_numpy(rng.permutation(len(self.index)))
        for b in range(self.n_batches()):
            e, t = self.index[order[b * self.batch_size:(b + 1) * self.batch_size]].T
            yield PriorBatch(self.train.z[e, t], self.train.h[e, t], self.train.actions[e, t])

    def frames(self, batch: PriorBatch) -> int:
        return len(batch.action)

    def _error(self, predicted: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(B, 3) squared errors in units of each part's spread."""
        return ((predicted - action) / self.scale).pow(2)

    def loss(self, model: MDRNN, batch: PriorBatch) -> dict[str, torch.Tensor]:
        return {"loss": self._error(model.policy(batch.z, batch.h), batch.action).mean()}

    @torch.no_grad()
    def evaluate(self, model: MDRNN) -> dict[str, float]:
        """Held-out scaled MSE (``loss``), the mean-action baseline's, and per action part the
        MSE and the correlation of predicted with played."""
        steps = self.test.steps()
        played = self.test.actions[steps]
        predicted = model.policy(self.test.z[:, :-1][steps], self.test.h[:, :-1][steps])
        result = {"loss": float(self._error(predicted, played).mean()),
                  "mean_action_loss": float(self._error(self.mean_action.expand_as(played), played).mean())}
        for i, name in enumerate(ACTION_NAMES):
            result[f"{name}_mse"] = float((predicted[:, i] - played[:, i]).pow(2).mean())
            both = torch.stack([predicted[:, i], played[:, i]])
            result[f"{name}_corr"] = float(torch.corrcoef(both)[0, 1]) if both.std(1).min() > 0 else 0.0
        return result


def prior_figure(mdrnn: MDRNN, states: EpisodeStates, path: Path) -> Path:
    """The played and the predicted steer, gas and brake along the longest held-out episode."""
    i = int(states.lengths.argmax())
    n = int(states.lengths[i])
    with torch.no_grad():
        predicted = mdrnn.policy(states.z[i, :n], states.h[i, :n]).numpy()
    played = states.actions[i, :n].numpy()
    fig = Figure(figsize=(11, 6))
    for row, name in enumerate(ACTION_NAMES):
        ax = fig.add_subplot(3, 1, row + 1)
        ax.plot(np.arange(n), played[:, row], color="black", lw=0.8, label="played by the planner")
        ax.plot(np.arange(n), predicted[:, row], color="tab:orange", lw=0.8, label="policy prior pi(z, h)")
        ax.set_ylabel(name)
        if row == 0:
            ax.set_title(f"held-out episode {i} ({n} steps)", fontsize=9)
            ax.legend(fontsize=7, loc="upper right")
    fig.axes[-1].set_xlabel("step")
    return save_figure(fig, path)


def train_prior(cfg: Config, data_dirs: list[Path], model: ModelFiles, out: Path,
                skip_bad: bool = False, progress: bool = True, log=print, random_only: bool = False) -> dict:
    """Fit a policy head to the frozen world ``model`` on the
    planning agent's episodes of ``data_dirs``; ``out/model.pt`` is the MDRNN with it (and with
    the value head it had). Resumable."""
    if cfg.train_prior.policy_weights:
        raise ConfigError("train_prior.policy_weights: the prior learns from the planning agent's episodes "
                          "only; nothing to weigh")
    out = Path(out)
    world = frozen_states(cfg, ("prior", "train_prior"), data_dirs, model, out, skip_bad, DISTILLED,
                          "a planning agent (collect.policy = 'agent')", random_only, log)
    train, test = world.train, world.test
    log(f"prior: {len(train)} training and {len(test)} test episodes of the agent"
        + (f" ({world.left_out} of other policies left out)" if world.left_out else "")
        + f", world model {model.mdrnn}")
    torch.manual_seed(cfg.train_prior.seed)
    fitted = world.mdrnn.with_policy_head(cfg.prior.hidden)
    task = PriorObjective(train, test, cfg.train_prior.batch_size)
    best, history = fit_head(fitted, fitted.policy_head, task, world, cfg, cfg.train_prior, model, out, progress, log)
    result = task.evaluate(best) | {"test_episodes": len(test), "test_steps": int(test.steps().sum()),
                                    "train_steps": len(task.index), "epochs": len(history)}
    loss_curves(history, out / "loss_curves.png", "policy prior")
    prior_figure(best, test, out / FIGURE_FILE)
    result["lineage"] = world.lineage
    write_json_atomic(out / EVAL_FILE, result)
    return result
