"""Training the MDRNN's value head V(z, h) on real episodes: TD(lambda) with a target network.

The world model itself is frozen. Every real episode is encoded by the VAE (posterior means, as
the agent sees its frames) and followed by the MDRNN's LSTM with its real actions (``MDRNN.follow``,
the agent's own sync), which gives the state s_t = (z_t, h_t) the agent plans from at each step. The head is fitted to
lambda-returns of the real rewards,

    G_t = r_t + gamma (1 - d_t) ((1 - lambda) V'(s_{t+1}) + lambda G_{t+1}),

bootstrapped with V' at the end of an episode the game did not end (the time limit), where V' is
the head as it was at the start of the epoch (the target network: targets stay fixed while an
epoch fits them). It is judged on held-out episodes against discounted Monte Carlo returns, on the
steps whose return the episode records to within 1% of its weight, beside the baseline that
predicts the training episodes' mean return everywhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import Config, ValueConfig
from worldplan.files import write_json_atomic
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import ModelFiles
from worldplan.training.data import policy_weights
from worldplan.training.figures import loss_curves, save_figure
from worldplan.training.head import fit_head, frozen_states
from worldplan.training.loop import model_device
from worldplan.training.states import EpisodeStates

EVAL_FILE = "eval.json"
FIGURE_FILE = "value_along_episodes.png"


@torch.no_grad()
def values(mdrnn: MDRNN, states: EpisodeStates, chunk: int = 65536) -> torch.Tensor:
    """V(s_t) of every state (E, T + 1), in chunks."""
    device = model_device(mdrnn)
    z, h = states.z.flatten(0, 1), states.h.flatten(0, 1)
    out = torch.cat([mdrnn.value(z[i:i + chunk].to(device), h[i:i + chunk].to(device)).cpu()
                     for i in range(0, len(z), chunk)])
    return out.view(states.z.shape[:2])


def lambda_returns(states: EpisodeStates, value: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """G_t (E, T) from the rewards and the bootstrap values ``value`` (E, T + 1)."""
    length = states.rewards.shape[1]
    ends = states.lengths
    # past its end an episode's "return" is the value of its last state (0 if the game ended it)
    last = value[torch.arange(len(ends)), ends] * states.bootstrap
    beyond = torch.arange(length + 1)[None] >= ends[:, None]
    value = torch.where(beyond, last[:, None], value)
    returns = torch.empty_like(states.rewards)
    following = value[:, length]
    for t in range(length - 1, -1, -1):
        target = states.rewards[:, t] + gamma * states.continues[:, t] * ((1 - lam) * value[:, t + 1] + lam * following)
        following = torch.where(t < ends, target, value[:, t])
        returns[:, t] = following
    return returns


def discounted_returns(rewards: torch.Tensor, gamma: float, continues: torch.Tensor | None = None) -> torch.Tensor:
    """(E, T) rewards -> (E, T) sum_j gamma^j r_{t+j} from each step to the end (or to the first
    step whose ``continues`` is 0, a terminal)."""
    returns = torch.zeros_like(rewards)
    following = torch.zeros(len(rewards))
    for t in range(rewards.shape[1] - 1, -1, -1):
        following = rewards[:, t] + gamma * (1.0 if continues is None else continues[:, t]) * following
        returns[:, t] = following
    return returns


def monte_carlo_returns(states: EpisodeStates, gamma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Discounted returns of the recorded rewards (E, T), and the mask of the steps where they are
    complete to within 1% of their weight: the game ended the episode, or it went on long enough."""
    length = states.rewards.shape[1]
    returns = discounted_returns(states.rewards, gamma, states.continues)
    reach = math.ceil(math.log(0.01) / math.log(gamma)) if gamma < 1 else length
    t = torch.arange(length)[None]
    complete = states.steps() & ((states.bootstrap[:, None] == 0) | (t + reach <= states.lengths[:, None]))
    return returns, complete


@dataclass
class ValueBatch:
    z: torch.Tensor  # (B, N_z)
    h: torch.Tensor  # (B, hidden)
    target: torch.Tensor  # (B,)


class ValueObjective:
    """The trainer's view of value fitting: batches of states with their lambda-return targets,
    recomputed with the current head at the start of every epoch."""

    def __init__(self, model: MDRNN, train: EpisodeStates, test: EpisodeStates, cfg: ValueConfig, batch_size: int,
                 baseline: float, weights: dict[str, float] | None = None):
        self.model, self.train, self.test, self.cfg, self.batch_size = model, train, test, cfg, batch_size
        self.index = train.steps().nonzero()  # (S, 2): episode, step
        by_episode = policy_weights(train.policies, weights, "train_value")
        self.step_weights = by_episode[self.index[:, 0].numpy()]  # (S,) draws of each step an epoch
        self.baseline = baseline
        self.test_returns, self.test_complete = monte_carlo_returns(test, cfg.gamma)

    def n_batches(self) -> int:
        return math.ceil(self.step_weights.sum() / self.batch_size)

    def mix(self) -> dict[str, float]:
        """Expected steps an epoch per policy."""
        out: dict[str, float] = {}
        for e, weight in zip(self.index[:, 0].tolist(), self.step_weights, strict=True):
            out[self.train.policies[e]] = out.get(self.train.policies[e], 0.0) + float(weight)
        return out

    def _order(self, rng: np.random.Generator) -> torch.Tensor:
        """This epoch's steps (rows of ``index``), shuffled: each step once, or its weight's draws
        (a fraction by chance) where any weight is not 1."""
        if (self.step_weights == 1.0).all():  # unweighted: exactly the order drawn before weights
            return torch.from_numpy(rng.permutation(len(self.index)))
        whole = np.floor(self.step_weights)
        copies = whole.astype(int) + (rng.random(len(whole)) < self.step_weights - whole)
        picked = np.repeat(np.arange(len(whole)), copies)
        return torch.from_numpy(picked[rng.permutation(len(picked))])

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator[ValueBatch]:
        targets = lambda_returns(self.train, values(self.model, self.train), self.cfg.gamma, self.cfg.lam)
        order = self._order(rng)
        for b in range(min(self.n_batches(), math.ceil(len(order) / self.batch_size))):
            e, t = self.index[order[b * self.batch_size:(b + 1) * self.batch_size]].T
            yield ValueBatch(self.train.z[e, t], self.train.h[e, t], targets[e, t])

    def frames(self, batch: ValueBatch) -> int:
        return len(batch.target)

    def loss(self, model: MDRNN, batch: ValueBatch) -> dict[str, torch.Tensor]:
        return {"loss": torch.nn.functional.mse_loss(model.value(batch.z, batch.h), batch.target)}

    @torch.no_grad()
    def evaluate(self, model: MDRNN) -> dict[str, float]:
        """Held-out MSE against the Monte Carlo returns (``loss``), the baseline's, and their
        correlation."""
        predicted = values(model, self.test)[:, :-1][self.test_complete]
        real = self.test_returns[self.test_complete]
        mse = float((predicted - real).pow(2).mean())
        corr = float(torch.corrcoef(torch.stack([predicted, real]))[0, 1]) if real.std() > 0 else 0.0
        return {"loss": mse, "value_mse": mse, "mean_return_mse": float((real - self.baseline).pow(2).mean()),
                "value_corr": corr}


def value_figure(mdrnn: MDRNN, states: EpisodeStates, gamma: float, path: Path) -> Path:
    """Predicted value against the real discounted return along up to three held-out episodes: an
    expert's, a noisy expert's (drifting out and back), and the one that stands still longest."""
    predicted = values(mdrnn, states)
    real, complete = monte_carlo_returns(states, gamma)
    picks: list[tuple[str, int]] = []
    for policy, label in (("expert", "expert"), ("noisy_expert", "noisy expert: drift-outs and recoveries")):
        if policy in states.policies:
            picks.append((label, states.policies.index(policy)))
    moving = (states.z[:, 1:] - states.z[:, :-1]).norm(dim=-1)  # latent change per step: ~0 when standing still
    still = ((moving < 0.05) & states.steps()).sum(1)
    picks.append((f"the longest standstill ({int(still.max())} still steps)", int(still.argmax())))
    fig = Figure(figsize=(11, 2.6 * len(picks)))
    for row, (label, i) in enumerate(picks, 1):
        ax = fig.add_subplot(len(picks), 1, row)
        n = int(states.lengths[i])
        steps = np.arange(n)
        ax.plot(steps, real[i, :n].numpy(), label="real discounted return", color="black", lw=1)
        ax.plot(steps, predicted[i, :n].numpy(), label="predicted V(z, h)", color="tab:orange", lw=1)
        incomplete = ~complete[i, :n].numpy()
        if incomplete.any():
            ax.axvspan(int(np.argmax(incomplete)), n, color="0.9", label="return cut by the episode's end")
        ax.set_title(f"held-out episode {i} ({states.policies[i]}): {label}", fontsize=9)
        ax.set_ylabel("return")
        ax.legend(fontsize=7, loc="upper right")
    fig.axes[-1].set_xlabel("step")
    return save_figure(fig, path)


def train_value(cfg: Config, data_dirs: list[Path], model: ModelFiles, out: Path,
                skip_bad: bool = False, progress: bool = True, log=print, random_only: bool = False) -> dict:
    """Fit a value head to the frozen world ``model`` on the episodes
    of ``data_dirs``; ``out/model.pt`` is the MDRNN with its value head. Resumable."""
    out = Path(out)
    world = frozen_states(cfg, ("value", "train_value"), data_dirs, model, out, skip_bad,
                          random_only=random_only, log=log)
    train, test = world.train, world.test
    log(f"value: {len(train)} training and {len(test)} test episodes, gamma {cfg.value.gamma}, "
        f"lambda {cfg.value.lam}, world model {model.mdrnn}")
    torch.manual_seed(cfg.train_value.seed)
    fitted = world.mdrnn.with_value_head(cfg.value.hidden)
    train_returns, train_complete = monte_carlo_returns(train, cfg.value.gamma)
    baseline = float(train_returns[train_complete].mean()) if train_complete.any() else 0.0
    task = ValueObjective(fitted, train, test, cfg.value, cfg.train_value.batch_size, baseline,
                          cfg.train_value.policy_weights)
    if cfg.train_value.policy_weights:
        log("value: steps an epoch by policy, weighted " + ", ".join(
            f"{policy} {n:.0f}" for policy, n in sorted(task.mix().items())))
    best, history = fit_head(fitted, fitted.value_head, task, world, cfg, cfg.train_value, model, out, progress, log)
    result = task.evaluate(best) | {"gamma": cfg.value.gamma, "lam": cfg.value.lam, "baseline_mean_return": baseline,
                                    "test_episodes": len(test), "test_steps": int(task.test_complete.sum()),
                                    "train_steps": len(task.index), "epochs": len(history)}
    result["mse_ratio_to_mean_return"] = result["value_mse"] / result["mean_return_mse"] \
        if result["mean_return_mse"] > 0 else None
    loss_curves(history, out / "loss_curves.png", "value head")
    value_figure(best, test, cfg.value.gamma, out / FIGURE_FILE)
    result["lineage"] = world.lineage
    write_json_atomic(out / EVAL_FILE, result)
    return result
