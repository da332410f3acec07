"""Training the MDRNN's ensemble: M heads on the frozen LSTM's states that know where the model is unsure.

Every real episode is run through the frozen world model (:mod:`worldplan.training.states`); after
step t the LSTM state h_{t+1} is what the model predicts from. Each member is one linear map of it
(all M in one layer) to the step's reward r_t and the next latent z_{t+1} (a point: the posterior
mean of the next frame), fitted by squared error, the latent's per dimension and weighed by
``ensemble.latent_weight``. With ``ensemble.bootstrap`` each member sees its own draw of the
training episodes (each episode weighed by a Poisson(1) count, fixed by ``train_ensemble.seed``),
so the members agree where the data is plentiful and differ where it is thin. Each training
episode's weight is also multiplied by ``train_ensemble.policy_weights`` of the policy that drove it
(the agent's own driving can count more than the data it is mixed with) and, with
``train_ensemble.error_weight`` (alpha), by ``(1 - alpha) + alpha e / mean(e)``, e the frozen
model's own open-loop reward error on it over the planner's horizon
(:mod:`worldplan.training.error_weights`): the members learn most where the model they sit on is
wrong. The held-out report says how well the members' mean predicts, how much they disagree, and
whether they disagree more on the steps where their mean is wrong (the rank correlation of the two).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from worldplan.config import Config, EnsembleConfig
from worldplan.files import write_json_atomic
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import ModelFiles
from worldplan.training.data import policy_weights
from worldplan.training.error_weights import error_factors
from worldplan.training.figures import loss_curves
from worldplan.training.head import fit_head, frozen_states
from worldplan.training.states import EpisodeStates

EVAL_FILE = "eval.json"


@dataclass
class EnsembleBatch:
    h: torch.Tensor  # (B, hidden) the LSTM state after the step
    z_next: torch.Tensor  # (B, N_z) the next frame's latent
    reward: torch.Tensor  # (B,) the step's reward
    weight: torch.Tensor  # (B, M) how often each member counts the step's episode


def disagreement(rewards: torch.Tensor, latents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The members' spread: rewards (..., M), latents (..., M, N_z) -> the standard deviation of the
    reward (...,) and the RMS over dimensions of the latent's (...,)."""
    return rewards.std(-1, unbiased=False), latents.var(-2, unbiased=False).mean(-1).sqrt()


def rank_correlation(a: torch.Tensor, b: torch.Tensor) -> float:
    """Spearman correlation of two (S,) tensors (ties broken by order; continuous values seldom tie)."""
    ra, rb = (x.argsort().argsort().double() for x in (a, b))
    ra, rb = ra - ra.mean(), rb - rb.mean()
    denominator = float((ra.pow(2).sum() * rb.pow(2).sum()).sqrt())
    return float((ra * rb).sum()) / denominator if denominator > 0 else 0.0


class EnsembleObjective:
    """The trainer's view of fitting the ensemble: batches of (h_{t+1}, z_{t+1}, r_t) of the training
    episodes' steps, each with the members' bootstrap weights of its episode."""

    def __init__(self, train: EpisodeStates, test: EpisodeStates, cfg: EnsembleConfig, batch_size: int, seed: int,
                 episode_factors: np.ndarray | None = None):
        self.train, self.test, self.cfg, self.batch_size = train, test, cfg, batch_size
        self.index = train.steps().nonzero()  # (S, 2): episode, step
        draws = np.random.default_rng([seed, 1]).poisson(1.0, (len(train), cfg.members)) if cfg.bootstrap \
            else np.ones((len(train), cfg.members))
        if episode_factors is not None:  # (E,): how much more each episode counts (the model's error on it)
            draws = draws * episode_factors[:, None]
        self.episode_weights = torch.from_numpy(draws).float()  # (E, M)

    def n_batches(self) -> int:
        return math.ceil(len(self.index) / self.batch_size)

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator[EnsembleBatch]:
        order = torch.from_numpy(rng.permutation(len(self.index)))
        for b in range(self.n_batches()):
            e, t = self.index[order[b * self.batch_size:(b + 1) * self.batch_size]].T
            yield EnsembleBatch(self.train.h[e, t + 1], self.train.z[e, t + 1], self.train.rewards[e, t],
                                self.episode_weights[e])

    def frames(self, batch: EnsembleBatch) -> int:
        return len(batch.reward)

    def _errors(self, model: MDRNN, h: torch.Tensor, z_next: torch.Tensor,
                reward: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Each member's squared errors (B, M): the reward's, the latent's (mean over dimensions)."""
        rewards, latents = model.members(h)
        return (rewards - reward[:, None]).pow(2), (latents - z_next[:, None]).pow(2).mean(-1)

    def loss(self, model: MDRNN, batch: EnsembleBatch) -> dict[str, torch.Tensor]:
        reward_error, latent_error = self._errors(model, batch.h, batch.z_next, batch.reward)
        weights = batch.weight
        total = weights.sum().clamp_min(1.0)
        reward_part, latent_part = (reward_error * weights).sum() / total, (latent_error * weights).sum() / total
        return {"loss": reward_part + self.cfg.latent_weight * latent_part, "reward": reward_part,
                "latent": latent_part}

    @torch.no_grad()
    def evaluate(self, model: MDRNN) -> dict[str, float]:
        """On the held-out episodes' steps: the loss of every member alike (``loss``), the members'
        mean's reward and latent MSE, the mean disagreement, and the rank correlation of each
        disagreement with the error of the members' mean (above 0: they disagree where they are wrong)."""
        steps = self.test.steps()
        h = self.test.h[:, 1:][steps]
        z_next, reward = self.test.z[:, 1:][steps], self.test.rewards[steps]
        reward_error, latent_error = self._errors(model, h, z_next, reward)
        rewards, latents = model.members(h)
        mean_reward_error = (rewards.mean(-1) - reward).pow(2)
        mean_latent_error = (latents.mean(-2) - z_next).pow(2).mean(-1)
        spread_reward, spread_latent = disagreement(rewards, latents)
        return {"loss": float((reward_error + self.cfg.latent_weight * latent_error).mean()),
                "reward_mse": float(mean_reward_error.mean()), "latent_mse": float(mean_latent_error.mean()),
                "reward_disagreement": float(spread_reward.mean()), "latent_disagreement": float(spread_latent.mean()),
                "reward_disagreement_vs_error": rank_correlation(spread_reward, mean_reward_error),
                "latent_disagreement_vs_error": rank_correlation(spread_latent, mean_latent_error),
                "test_steps": int(steps.sum())}


def train_ensemble(cfg: Config, data_dirs: list[Path], model: ModelFiles, out: Path, skip_bad: bool = False,
                   progress: bool = True, log=print, random_only: bool = False) -> dict:
    """Fit an ensemble of ``ensemble.members`` heads to the frozen world ``model`` on the episodes of
    ``data_dirs``; ``out/model.pt`` is the MDRNN with it (and with the value and policy heads it
    had). Resumable."""
    out = Path(out)
    world = frozen_states(cfg, ("ensemble", "train_ensemble"), data_dirs, model, out, skip_bad,
                          random_only=random_only, log=log, weighs_errors=True)
    train, test = world.train, world.test
    log(f"ensemble: {cfg.ensemble.members} members on {len(train)} training and {len(test)} test episodes"
        f"{' (bootstrap draws)' if cfg.ensemble.bootstrap else ''}, world model {model.mdrnn}")
    tc = cfg.train_ensemble
    factors = policy_weights(train.policies, tc.policy_weights, "train_ensemble")  # (E,)
    if tc.policy_weights:
        log("ensemble: episodes weighted by the policy that drove them, " + ", ".join(
            f"{policy} {factors[[p == policy for p in train.policies]].sum():.0f}"
            for policy in sorted(set(train.policies))))
    if tc.error_weight > 0:
        by_error, errors = error_factors(world.mdrnn, [train.episode(i) for i in range(len(train))],
                                         tc.error_horizon, tc.error_weight)
        factors = factors * by_error
        log(f"ensemble: episodes weighted by {model.mdrnn}'s open-loop reward error over {tc.error_horizon} steps "
            f"(alpha {tc.error_weight:g}): error {errors.min():.2f} to {errors.max():.2f}, mean {errors.mean():.2f}; "
            f"weights {by_error.min():.2f} to {by_error.max():.2f}")
    torch.manual_seed(cfg.train_ensemble.seed)
    fitted = world.mdrnn.with_ensemble(cfg.ensemble.members)
    task = EnsembleObjective(train, test, cfg.ensemble, tc.batch_size, tc.seed, factors)
    best, history = fit_head(fitted, fitted.ensemble_head, task, world, cfg, cfg.train_ensemble, model, out,
                             progress, log)
    result = task.evaluate(best) | {"members": cfg.ensemble.members, "test_episodes": len(test),
                                    "train_steps": len(task.index), "epochs": len(history)}
    loss_curves(history, out / "loss_curves.png", "ensemble")
    result["lineage"] = world.lineage
    write_json_atomic(out / EVAL_FILE, result)
    return result
