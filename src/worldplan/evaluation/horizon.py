"""How long the world model stays right over the planning horizon, on real held-out driving.

A planner syncs the model on the real latents up to now and then rolls it open-loop for H steps
(30 for the shipped RHEA: 15 actions, each held 2 frames), feeding it its own predictions. Here
the same is done from many start steps ``t0`` of held-out real episodes, with the episode's own
actions: the model is synced on the real latents up to ``t0`` (``MDRNN.follow``, as the agent is),
then imagines ``H`` steps (``SimulatedEnv.imagine`` at temperature 0 and the planner's
precision, as a plan is scored).
At every k = 1..H it measures

- ``latent_mse``: the mean over latent dimensions of (imagined z_{t0+k} - real mu_{t0+k})^2, and
  ``copy_mse``, the same for a model that predicts no motion (z_{t0} held); their ratio is below 1
  while the model knows more than standing still;
- ``reward_mae``: |predicted - real reward| of step t0+k-1;
- ``return_mae``, ``return_bias`` and ``return_corr``: the k-step sum of predicted rewards against
  the real sum, its mean absolute error, its mean signed error and its correlation across starts
  (what ranks plans);

and, where the model has a value head, ``value_bias`` and ``value_mae``: V(z, h) at ``t0`` against
the real discounted return from there (``gamma``; only starts with at least ``VALUE_TAIL`` steps of
the episode left, so the time limit's cut weighs under 5%). All over every start, by the true
speed at ``t0`` and, for the turn-round after a spin, split into starts on the road heading the
track's way and those heading against it (driven road, which pays nothing): privileged labels
recorded beside the episode, for measuring only; episodes without labels count in ``all`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from worldplan.config import ConfigError
from worldplan.data.dataset import Dataset
from worldplan.data.episode import Episode
from worldplan.env.privileged import PROBE_LABELS, all_on_grass, wrong_way
from worldplan.models.world_model import WorldModel
from worldplan.planning.simulated_env import Imagined, LatentState, SimulatedEnv
from worldplan.training.data import encode_episodes
from worldplan.training.figures import save_figure
from worldplan.training.value import discounted_returns

RESULT_FILE = "horizon.json"
FIGURE_FILE = "horizon.png"
REPORTED = (1, 5, 10, 15, 30)  # the steps the table shows (30: the shipped RHEA, 15 actions repeated twice)
SPEED_BINS = {"slow": (0.0, 20.0), "medium": (20.0, 45.0), "fast": (45.0, math.inf)}  # true speed at t0
VALUE_TAIL = 300  # steps left that a start needs for its real discounted return (0.99^300 < 0.05)


@dataclass
class HorizonSamples:
    """S open-loop windows of H steps: the squared errors and rewards of every step."""

    latent_se: np.ndarray  # (S, H) mean over latent dimensions of the model's squared error
    copy_se: np.ndarray  # (S, H) the same for z_{t0} held
    reward_pred: np.ndarray  # (S, H)
    reward_real: np.ndarray  # (S, H)
    speed: np.ndarray  # (S,) true speed at t0; NaN where the episode has no labels
    heading: np.ndarray  # (S,) int8 at t0: 1 on the road the track's way, -1 against it, 0 on the grass or unknown
    value: np.ndarray  # (S,) V(z, h) at t0; NaN without a value head
    real_return: np.ndarray  # (S,) the real discounted return from t0; NaN within VALUE_TAIL of the end

    FIELDS = ("latent_se", "copy_se", "reward_pred", "reward_real", "speed", "heading", "value", "real_return")

    def __len__(self) -> int:
        return len(self.speed)

    def select(self, rows: np.ndarray) -> HorizonSamples:
        return HorizonSamples(*(getattr(self, name)[rows] for name in self.FIELDS))

    @staticmethod
    def concat(parts: list[HorizonSamples], horizon: int) -> HorizonSamples:
        if not parts:
            empty, none = np.zeros((0, horizon), np.float32), np.zeros(0, np.float32)
            return HorizonSamples(empty, empty, empty, empty, none, none.astype(np.int8), none, none)
        return HorizonSamples(*(np.concatenate([getattr(p, name) for p in parts]) for name in HorizonSamples.FIELDS))


def _labels(episode: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(T + 1,) true speed of every frame (NaN without labels) and its heading (as ``HorizonSamples``)."""
    names = episode.meta.get("label_names", list(PROBE_LABELS))
    frames = len(episode) + 1
    if episode.labels is None or not {"speed", "angle", "grass_wheels"} <= set(names):
        return np.full(frames, np.nan, np.float32), np.zeros(frames, np.int8)
    column = {name: episode.labels[:, names.index(name)] for name in ("speed", "angle", "grass_wheels")}
    on_grass = all_on_grass(column["grass_wheels"])
    heading = np.where(on_grass, 0, np.where(wrong_way(column["angle"], on_grass), -1, 1)).astype(np.int8)
    return column["speed"], heading


@torch.no_grad()
def open_loop(model: SimulatedEnv, mu: torch.Tensor, actions: torch.Tensor, starts: np.ndarray,
              horizon: int) -> tuple[LatentState, torch.Tensor, Imagined]:
    """The model synced on the real latents up to each start (``MDRNN.follow``, as the agent is), then
    ``horizon`` steps imagined with the episode's actions: mu (T + 1, N_z), actions (T, 3), starts (S,)
    with starts + horizon <= T. Returns the S roots, the (S, H) step indices t0 .. t0 + H - 1 and the
    imagined rollout (its z: (H + 1, S, N_z), the root first)."""
    last = int(starts[-1])
    h, c = model.mdrnn.follow(mu[None, :last], actions[None, :last])  # the agent's sync, (1, last + 1, hidden)
    index = torch.from_numpy(starts)
    root = LatentState(mu[index], h[0, index], c[0, index])
    windows = index[:, None] + torch.arange(horizon)[None]
    return root, windows, model.imagine(actions[windows], root)


@torch.no_grad()
def episode_horizon(model: SimulatedEnv, mu: torch.Tensor, actions: torch.Tensor, rewards: torch.Tensor,
                    speeds: np.ndarray, horizon: int, stride: int, context: int, headings: np.ndarray | None = None,
                    gamma: float = 0.99) -> HorizonSamples | None:
    """The windows of one episode: mu (T + 1, N_z) real latents, actions (T, 3), rewards (T,),
    speeds and headings (T + 1,); starts t0 = context, context + stride, ... while t0 + horizon <= T."""
    length = len(actions)
    starts = np.arange(context, length - horizon + 1, stride)
    if len(starts) == 0:
        return None
    root, windows, imagined = open_loop(model, mu, actions, starts, horizon)
    index = torch.from_numpy(starts)
    predicted = imagined.z[1:].transpose(0, 1)  # (S, H, N_z): z after steps t0 .. t0 + H - 1
    real = mu[windows + 1]
    returns = discounted_returns(rewards[None], gamma)[0, torch.from_numpy(starts)].numpy()
    returns[starts > length - VALUE_TAIL] = np.nan
    return HorizonSamples(
        latent_se=(predicted - real).pow(2).mean(-1).numpy(),
        copy_se=(mu[index][:, None] - real).pow(2).mean(-1).numpy(),
        reward_pred=imagined.reward.transpose(0, 1).numpy(),
        reward_real=rewards[windows].numpy(),
        speed=speeds[starts].astype(np.float32),
        heading=(np.zeros(len(starts), np.int8) if headings is None else headings[starts].astype(np.int8)),
        value=model.value(root).numpy() if model.has_value else np.full(len(starts), np.nan, np.float32),
        real_return=returns)


def horizon_samples(world: WorldModel, episodes: list[Episode], horizon: int = 15, stride: int = 5,
                    context: int = 20, precision: str = "auto", gamma: float = 0.99,
                    latent: str = "likeliest") -> HorizonSamples:
    """Every window of every episode (see the module docstring); ``latent`` as the planner imagines."""
    if horizon < 1 or stride < 1 or context < 0:
        raise ConfigError(f"horizon ({horizon}) and stride ({stride}) must be >= 1 and context ({context}) >= 0")
    model = SimulatedEnv(world.mdrnn, 0.0, precision, latent=latent)
    parts = []
    for episode, encoded in zip(episodes, encode_episodes(world.vae, episodes), strict=True):
        speeds, headings = _labels(episode)
        part = episode_horizon(model, encoded.mu, encoded.actions, encoded.rewards, speeds, horizon, stride, context,
                               headings, gamma)
        if part is not None:
            parts.append(part)
    samples = HorizonSamples.concat(parts, horizon)
    if not len(samples):
        raise ConfigError(f"no episode is longer than context + horizon = {context + horizon} steps")
    return samples


def correlation(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson's r of a and b; None for fewer than 3 values or a constant one."""
    if len(a) < 3 or a.std() == 0 or b.std() == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def summarize(samples: HorizonSamples) -> dict:
    """Per step k = 1..H (lists of H): latent_mse, copy_mse, ratio, reward_mae, return_mae, return_bias,
    return_real (the real k-step return's mean), return_corr; and value_bias, value_mae, value_real (the
    real discounted return's mean), value_windows (None where no start has both)."""
    latent, copy = samples.latent_se.mean(0), samples.copy_se.mean(0)
    pred_sum, real_sum = samples.reward_pred.cumsum(1), samples.reward_real.cumsum(1)
    horizon = samples.latent_se.shape[1]
    valued = np.isfinite(samples.value - samples.real_return)
    value_error = (samples.value - samples.real_return)[valued]
    return {
        "windows": len(samples),
        "latent_mse": latent.tolist(), "copy_mse": copy.tolist(),
        "ratio": (latent / np.maximum(copy, 1e-12)).tolist(),
        "reward_mae": np.abs(samples.reward_pred - samples.reward_real).mean(0).tolist(),
        "return_mae": np.abs(pred_sum - real_sum).mean(0).tolist(),
        "return_bias": (pred_sum - real_sum).mean(0).tolist(),
        "return_real": real_sum.mean(0).tolist(),
        "return_corr": [correlation(pred_sum[:, k], real_sum[:, k]) for k in range(horizon)],
        "value_windows": len(value_error),
        "value_bias": float(value_error.mean()) if len(value_error) else None,
        "value_mae": float(np.abs(value_error).mean()) if len(value_error) else None,
        "value_real": float(samples.real_return[valued].mean()) if len(value_error) else None,
    }


def horizon_report(samples: HorizonSamples) -> dict:
    """``summarize`` over all windows, for each speed bin and each heading that has any."""
    groups = {"all": summarize(samples)}
    rows_of = {name: (samples.speed >= low) & (samples.speed < high) for name, (low, high) in SPEED_BINS.items()}
    rows_of |= {"the track's way": samples.heading == 1, "wrong way": samples.heading == -1}
    for name, rows in rows_of.items():
        if rows.any():
            groups[name] = summarize(samples.select(np.flatnonzero(rows)))
    return groups


def table(report: dict, steps: tuple[int, ...] = REPORTED) -> str:
    """A markdown table, one row per group: the latent MSE (and its ratio to z held) and the k-step
    return's correlation at ``steps``, the return's bias over the whole horizon, the value's bias."""
    horizon = len(report["all"]["latent_mse"])
    steps = tuple(k for k in steps if k <= horizon)
    header = ["windows", *(f"z MSE k={k} (x held)" for k in steps), *(f"return corr k={k}" for k in steps),
              f"return bias k={horizon}", "V - G"]
    lines = ["| group | " + " | ".join(header) + " |", "| --- |" + " ---: |" * len(header)]

    def number(value, digits=2):
        return "-" if value is None else f"{value:+.{digits}f}" if digits == 1 else f"{value:.{digits}f}"

    for name, group in report.items():
        cells = [str(group["windows"])]
        cells += [f"{group['latent_mse'][k - 1]:.3f} ({group['ratio'][k - 1]:.2f})" for k in steps]
        cells += [number(group["return_corr"][k - 1]) for k in steps]
        cells += [number(group["return_bias"][-1], 1), number(group["value_bias"], 1)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def horizon_figure(report: dict, path: Path, title: str = "") -> Path:
    """Latent error (model solid, copy-z dashed) and the k-step return's correlation against k."""
    fig = Figure(figsize=(10, 3.8))
    error, corr = fig.subplots(1, 2)
    for name, group in report.items():
        steps = np.arange(1, len(group["latent_mse"]) + 1)
        line, = error.plot(steps, group["latent_mse"], marker="o", ms=3, label=f"{name} ({group['windows']})")
        error.plot(steps, group["copy_mse"], ls="--", color=line.get_color(), alpha=0.6)
        corr.plot(steps, [np.nan if c is None else c for c in group["return_corr"]], marker="o", ms=3,
                  color=line.get_color(), label=name)
    error.set_xlabel("steps imagined open-loop (k)")
    error.set_ylabel("latent MSE (dashed: z held)")
    error.legend(fontsize=8, title="starts (windows)", title_fontsize=8)
    corr.set_xlabel("steps imagined open-loop (k)")
    corr.set_ylabel("corr(imagined, real k-step return)")
    corr.set_ylim(-0.1, 1.0)
    corr.axhline(0, color="grey", lw=0.5)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def run_horizon(world: WorldModel, data_dirs: list[Path], horizon: int, stride: int, context: int,
                precision: str, gamma: float = 0.99, skip_bad: bool = False,
                latent: str = "likeliest") -> tuple[dict, int]:
    """The report on every episode of ``data_dirs`` and how many episodes it read."""
    dataset = Dataset(data_dirs, skip_bad=skip_bad)
    episodes = [dataset.load(i) for i in range(len(dataset))]
    samples = horizon_samples(world, episodes, horizon, stride, context, precision, gamma, latent)
    return horizon_report(samples), len(episodes)
