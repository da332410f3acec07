"""Training and evaluating the MDRNN on VAE-encoded episodes, against two baselines."""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import fields
from pathlib import Path

import numpy as np
import torch

from worldplan.config import Config, ConfigError, MdrnnConfig
from worldplan.data.dataset import Dataset, data_id
from worldplan.data.episode import Episode
from worldplan.data.lineage import training_lineage
from worldplan.files import sha256_file, write_json_atomic
from worldplan.models.checkpoint import load_model
from worldplan.models.mdrnn import MDRNN, MDRNNOutput, mdrnn_loss, open_loop_targets, tile_constants
from worldplan.models.vae import ConvVAE, to_input
from worldplan.models.world_model import WorldModel, write_manifest
from worldplan.runs import check_and_write_run_config
from worldplan.training.data import (
    EncodedEpisode,
    SequenceBatch,
    SequenceSampler,
    encode_episodes,
    load_split,
    stack_frames,
)
from worldplan.training.error_weights import error_factors
from worldplan.training.figures import image_rows, loss_curves
from worldplan.training.logging import open_writer
from worldplan.training.loop import MODEL_FILE, Trainer, model_device, to_device
from worldplan.training.vae import evaluate_vae

EVAL_SEED = 12345  # fixed windows and latent samples for every evaluation


def _weights(cfg: MdrnnConfig) -> dict:
    return {"gmm_weight": cfg.gmm_weight, "reward_weight": cfg.reward_weight, "terminal_weight": cfg.terminal_weight,
            "reward_head": cfg.reward_head, "reward_clip": cfg.reward_clip}


class MdrnnObjective:
    def __init__(self, train: SequenceSampler, test: SequenceSampler, batch_size: int, cfg: MdrnnConfig,
                 batches_per_epoch: int = 0):
        self.train, self.test, self.batch_size, self.cfg, self.cap = train, test, batch_size, cfg, batches_per_epoch
        self._n = math.ceil(sum(train.mix().values()) / batch_size)

    def n_batches(self) -> int:
        return min(self._n, self.cap) if self.cap else self._n

    def batches(self, rng: np.random.Generator, generator: torch.Generator) -> Iterator[SequenceBatch]:
        windows = self.train.windows(rng)  # weighted: about as many as expected, one draw to the next
        for b in range(min(self.n_batches(), math.ceil(len(windows) / self.batch_size))):
            yield self.train.batch(windows[b * self.batch_size:(b + 1) * self.batch_size], generator)

    def frames(self, batch: SequenceBatch) -> int:
        return batch.actions.shape[0] * batch.actions.shape[1]

    def loss(self, model: MDRNN, batch: SequenceBatch) -> dict[str, torch.Tensor]:
        steps, every = self.cfg.overshoot, self.cfg.overshoot_every
        if not steps:
            pred, _ = model(batch.z, batch.actions)
            return mdrnn_loss(pred, batch.z_next, batch.rewards, batch.terminals, **_weights(self.cfg))
        pred, open_loop = model.forward_open_loop(batch.z, batch.actions, steps, every)
        losses = mdrnn_loss(pred, batch.z_next, batch.rewards, batch.terminals, **_weights(self.cfg))
        # the open-loop steps after the first (which is the teacher-forced prediction of its start)
        ahead = MDRNNOutput(*(getattr(open_loop, f.name)[:, :, 1:] for f in fields(MDRNNOutput)))
        targets = [open_loop_targets(x, steps, every)[:, :, 1:] for x in (batch.z_next, batch.rewards,
                                                                          batch.terminals)]
        parts = mdrnn_loss(ahead, *targets, **_weights(self.cfg))
        losses["loss"] = losses["loss"] + self.cfg.overshoot_weight * parts["loss"]
        return losses | {f"open_loop_{name}": value for name, value in parts.items() if name != "loss"}

    @torch.no_grad()
    def evaluate(self, model: MDRNN) -> dict[str, float]:
        return evaluate_mdrnn(model, self.test, self.cfg, self.batch_size)


def _eval_batches(sampler: SequenceSampler, batch_size: int) -> Iterator[SequenceBatch]:
    rng, generator = np.random.default_rng(EVAL_SEED), torch.Generator().manual_seed(EVAL_SEED)
    windows = sampler.windows(rng)
    for b in range(0, len(windows), batch_size):
        yield sampler.batch(windows[b:b + batch_size], generator)


@torch.no_grad()
def evaluate_mdrnn(model: MDRNN, sampler: SequenceSampler, cfg: MdrnnConfig, batch_size: int = 16) -> dict:
    """Loss parts, the expected reward's MSE and correlation, terminal accuracy on fixed windows
    of ``sampler``."""
    sums: dict[str, float] = {}
    count = 0
    rewards, predicted, terminal_hits, steps = [], [], 0, 0
    device = model_device(model)
    for batch in _eval_batches(sampler, batch_size):
        batch = to_device(batch, device)
        pred, _ = model(batch.z, batch.actions)
        losses = mdrnn_loss(pred, batch.z_next, batch.rewards, batch.terminals,
                            **_weights(cfg) | {"reward_head": model.reward_head})  # the model's own kind
        n = len(batch.z)
        for key, value in losses.items():
            sums[key] = sums.get(key, 0.0) + float(value) * n
        count += n
        rewards.append(batch.rewards.flatten().cpu())
        predicted.append(pred.reward.flatten().cpu())
        terminal_hits += int(((pred.terminal_logit > 0).float() == batch.terminals).sum())
        steps += batch.terminals.numel()
    out = {key: value / count for key, value in sums.items()}
    real, guess = torch.cat(rewards), torch.cat(predicted)
    out["reward_mse"] = float((real - guess).pow(2).mean())  # whatever the head's loss: comparable across heads
    out["reward_corr"] = _corr(real, guess)
    out["terminal_accuracy"] = terminal_hits / steps
    return out


def _corr(a: torch.Tensor, b: torch.Tensor) -> float:
    if a.std() == 0 or b.std() == 0:
        return 0.0
    return float(torch.corrcoef(torch.stack([a, b]))[0, 1])


@torch.no_grad()
def baselines(train: SequenceSampler, test: SequenceSampler, batch_size: int = 16) -> dict:
    """Two models a learned MDRNN must beat, fitted on the training side only.

    ``copy_z``: z_{t+1} ~ N(z_t, sigma^2) per dimension, sigma fitted to the training steps; its NLL
    per latent dimension. ``mean_reward``: the training mean reward, its test MSE; plus the test
    accuracy of always predicting the more common terminal value."""
    deltas, train_rewards, train_terminals = [], [], []
    for batch in _eval_batches(train, batch_size):
        deltas.append((batch.z_next - batch.z).reshape(-1, batch.z.shape[-1]))
        train_rewards.append(batch.rewards.flatten())
        train_terminals.append(batch.terminals.flatten())
    sigma = torch.cat(deltas).pow(2).mean(0).sqrt().clamp_min(1e-6)  # (N_z,)
    mean_reward = float(torch.cat(train_rewards).mean())
    majority = float(torch.cat(train_terminals).mean() > 0.5)
    nll, mse, hits, steps = 0.0, 0.0, 0, 0
    for batch in _eval_batches(test, batch_size):
        diff = (batch.z_next - batch.z) / sigma
        nll += float((0.5 * diff.pow(2) + sigma.log() + 0.5 * math.log(2 * math.pi)).mean()) * batch.z.numel()
        mse += float((batch.rewards - mean_reward).pow(2).sum())
        hits += int((batch.terminals == majority).sum())
        steps += batch.rewards.numel()
    n_z = test.episodes[0].mu.shape[-1]
    return {"copy_z": {"gmm": nll / (steps * n_z)},
            "mean_reward": {"reward": mse / steps, "reward_corr": 0.0, "value": mean_reward},
            "majority_terminal": {"terminal_accuracy": hits / steps}}


@torch.no_grad()
def imagine(world: WorldModel, episode: Episode, context: int, horizon: int, temperature: float,
            generator: torch.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sync the MDRNN on the first ``context`` real frames, then dream ``horizon`` steps with the
    episode's own actions. Returns (real future frames, imagined frames (H, 64, 64, 3) uint8,
    real rewards (H,), predicted rewards (H,))."""
    from worldplan.planning.simulated_env import LatentState, SimulatedEnv

    vae, mdrnn = world.vae, world.mdrnn
    frames = torch.from_numpy(episode.frames)
    actions = torch.from_numpy(episode.actions)
    mu, _ = vae.encode(to_input(frames[: context + 1]))
    model = SimulatedEnv(mdrnn, temperature, "float32", generator)
    h, c = mdrnn.follow(mu[None, :context], actions[None, :context])
    state = LatentState(mu[context:context + 1], h[:, -1], c[:, -1])
    imagined = model.imagine(actions[None, context:context + horizon], state)
    real = episode.frames[context + 1: context + 1 + horizon]
    return real, vae.decode_frames(imagined.z[1:, 0]), episode.rewards[context:context + horizon], \
        imagined.reward[:, 0].numpy()


def imagination_figure(world: WorldModel, episode: Episode, path: Path, temperature: float,
                       context: int = 10, horizon: int = 12) -> Path:
    context = min(context, max(1, len(episode) // 3))
    horizon = max(1, min(horizon, len(episode) - context))
    real, dreamed, real_r, pred_r = imagine(world, episode, context, horizon, temperature,
                                            torch.Generator().manual_seed(EVAL_SEED))
    titles = [f"t+{i + 1}\nr {a:+.2f} / {b:+.2f}" for i, (a, b) in enumerate(zip(real_r, pred_r, strict=True))]
    return image_rows([real, dreamed], ["real", "imagined"], path, titles=titles,
                      suptitle=f"held-out episode (seed {episode.meta.get('seed')}): {context} real steps, "
                               f"then imagined with the real actions (reward real / predicted)")


def _samplers(vae: ConvVAE, train_eps: list[Episode], test_eps: list[Episode], seq_len: int,
              log, weights: dict[str, float] | None = None) -> tuple[SequenceSampler, SequenceSampler,
                                                                     list[EncodedEpisode]]:
    """Training windows weighted by ``weights`` (policy -> w); the held-out ones never are."""
    encoded_train, encoded_test = encode_episodes(vae, train_eps), encode_episodes(vae, test_eps)
    train, test = SequenceSampler(encoded_train, seq_len, weights), SequenceSampler(encoded_test, seq_len)
    if train.dropped or test.dropped:
        log(f"warning: {train.dropped + test.dropped} episodes shorter than seq_len={seq_len} are not used")
    return train, test, encoded_test


def evaluate_world_model(world: WorldModel, cfg: Config, data_dirs: list[Path], skip_bad: bool = False,
                         log=print) -> dict:
    """``worldplan eval-model``: the report of :func:`world_model_report` on the held-out episodes of
    ``data_dirs`` (the split the MDRNN trainer makes with the same config)."""
    dataset = Dataset(data_dirs, skip_bad=skip_bad)
    train_eps, test_eps = load_split(dataset, cfg.train_mdrnn.test_fraction, cfg.train_mdrnn.seed)
    train, test, _ = _samplers(world.vae, train_eps, test_eps, cfg.train_mdrnn.seq_len, log)
    return world_model_report(world, cfg, train, test, test_eps)


def held_out_metrics(world: WorldModel, cfg: Config, data_dirs: list[Path]) -> dict[str, float]:
    """MDRNN test metrics on the held-out episodes alone (no baselines, so no training data is
    encoded): the quick comparison of several models on one split and one ``seq_len``."""
    _, test_eps = load_split(Dataset(data_dirs), cfg.train_mdrnn.test_fraction, cfg.train_mdrnn.seed)
    sampler = SequenceSampler(encode_episodes(world.vae, test_eps), cfg.train_mdrnn.seq_len)
    return evaluate_mdrnn(world.mdrnn, sampler, cfg.mdrnn, cfg.train_mdrnn.batch_size)


def world_model_report(world: WorldModel, cfg: Config, train: SequenceSampler, test: SequenceSampler,
                       test_eps: list[Episode]) -> dict:
    """The evaluation JSON: VAE test MSE, MDRNN test metrics, the baselines and the margins."""
    model = evaluate_mdrnn(world.mdrnn, test, cfg.mdrnn, cfg.train_mdrnn.batch_size)
    base = baselines(train, test, cfg.train_mdrnn.batch_size)
    return {
        "vae": {"test_mse": evaluate_vae(world.vae, stack_frames(test_eps), cfg.vae)["mse"]},
        "mdrnn": {"nll_per_dim": model["gmm"], "reward_mse": model["reward_mse"], "reward_corr": model["reward_corr"],
                  "terminal_accuracy": model["terminal_accuracy"], "terminal_bce": model["terminal"]},
        "baselines": {"next_z_equals_z": {"nll_per_dim": base["copy_z"]["gmm"]},
                      "reward_equals_training_mean": {"reward_mse": base["mean_reward"]["reward"],
                                                      "reward_corr": 0.0, "mean": base["mean_reward"]["value"]},
                      "majority_terminal": base["majority_terminal"]},
        "margins": {"nll_per_dim_below_copy_z": base["copy_z"]["gmm"] - model["gmm"],
                    "reward_mse_ratio_to_mean": model["reward_mse"] / base["mean_reward"]["reward"]
                    if base["mean_reward"]["reward"] > 0 else None},
        "test_episodes": len(test_eps), "test_windows": len(test.windows(np.random.default_rng(EVAL_SEED))),
        "seq_len": cfg.train_mdrnn.seq_len,
    }


def train_mdrnn(cfg: Config, data_dirs: list[Path], vae_path: Path, out: Path, skip_bad: bool = False,
                progress: bool = True, log=print, init: Path | None = None, random_only: bool = False) -> dict:
    """Train (or resume) an MDRNN on ``data_dirs`` encoded by the VAE at ``vae_path``; write the
    figures and ``eval.json`` into ``out`` and return the evaluation. ``init``: an MDRNN
    checkpoint of the same architecture to start from (fine-tuning); with ``random_only``, episodes,
    a VAE or an ``init`` of a policy that reads the simulator are refused."""
    if cfg.mdrnn.overshoot == 1 or cfg.mdrnn.overshoot > cfg.train_mdrnn.seq_len:
        raise ConfigError(f"mdrnn.overshoot is {cfg.mdrnn.overshoot}: 0 (off) or 2 to train_mdrnn.seq_len "
                          f"({cfg.train_mdrnn.seq_len}) open-loop steps (the first is the one-step prediction)")
    if cfg.train_mdrnn.error_weight > 0 and init is None:
        raise ConfigError("train_mdrnn.error_weight weighs the episodes by a starting model's error: it needs one "
                          "to fine-tune (iterate's rounds after the first, or --init)")
    out = Path(out)
    dataset = Dataset(data_dirs, skip_bad=skip_bad)  # what it learns from is checked before anything is written
    lineage = training_lineage(dataset, [vae_path] + ([init] if init is not None else []), random_only,
                               "the MDRNN's training", log)
    out.mkdir(parents=True, exist_ok=True)
    check_and_write_run_config(out, cfg, ("mdrnn", "train_mdrnn"), growable=("train_mdrnn.epochs",),
                               inputs={"vae": vae_path} | ({"init": init} if init is not None else {}))
    vae = load_model(vae_path, "vae")
    train_eps, test_eps = load_split(dataset, cfg.train_mdrnn.test_fraction, cfg.train_mdrnn.seed)
    train, test, _ = _samplers(vae, train_eps, test_eps, cfg.train_mdrnn.seq_len, log, cfg.train_mdrnn.policy_weights)
    if cfg.train_mdrnn.policy_weights:
        log("MDRNN: windows an epoch by policy, weighted " + ", ".join(
            f"{policy} {n:.0f}" for policy, n in sorted(train.mix().items())))
    log(f"MDRNN: {len(train.episodes)} training and {len(test.episodes)} test episodes, "
        f"sequences of {cfg.train_mdrnn.seq_len} steps, z resampled from the posterior of {vae_path}")
    torch.manual_seed(cfg.train_mdrnn.seed)
    m = cfg.mdrnn
    constants = tile_constants(torch.cat([e.rewards for e in train.episodes])) if m.reward_head == "tile_event" else {}
    if m.reward_head == "tile_event" and m.reward_clip > 0:
        raise ConfigError("mdrnn.reward_clip clips the targets of the 'expected' reward head; a tile_event head "
                          "learns the tile event itself: set one or the other")
    model = MDRNN(vae.n_z, m.hidden, m.gaussians, m.log_sigma_min, m.log_sigma_max, reward_head=m.reward_head,
                  **constants)
    if constants:
        log(f"reward head: tile events, a tile {constants['tile_reward']:+.3f}, a step {constants['step_reward']:+.3f}")
    if init is not None:
        start = load_model(init, "mdrnn", n_z=vae.n_z, hidden=m.hidden, gaussians=m.gaussians)
        if start.reward_head != m.reward_head:
            raise ConfigError(f"{init} has a reward head of kind {start.reward_head!r}, not mdrnn.reward_head = "
                              f"{m.reward_head!r}: fine-tune it with its own kind")
        for head, fits in (("value", "train-value"), ("policy", "train-prior"), ("ensemble", "train-ensemble")):
            if getattr(start, f"{head}_head") is not None:
                log(f"{init}: its {head} head is left behind (fitted to the old dynamics; {fits} fits a new one)")
        model.load_state_dict({k: v for k, v in start.state_dict().items()
                               if not k.startswith(("value_head.", "policy_head.", "ensemble_head."))})
    if cfg.train_mdrnn.error_weight > 0:
        factors, errors = error_factors(start, train.episodes, cfg.train_mdrnn.error_horizon,
                                        cfg.train_mdrnn.error_weight)
        train.scale(factors)
        log(f"MDRNN: episodes weighted by {init}'s open-loop reward error over {cfg.train_mdrnn.error_horizon} steps "
            f"(alpha {cfg.train_mdrnn.error_weight:g}): error {errors.min():.2f} to {errors.max():.2f}, mean "
            f"{errors.mean():.2f}; weights {factors.min():.2f} to {factors.max():.2f}")
    task = MdrnnObjective(train, test, cfg.train_mdrnn.batch_size, m, cfg.train_mdrnn.batches_per_epoch)
    ident = data_id(dataset) + [str(Path(vae_path).resolve())]
    with open_writer(out) as writer:
        history = Trainer(model, task, cfg.train_mdrnn, out, cfg.to_dict(), writer=writer, progress=progress,
                          log=log, data_id=ident, meta={"vae_sha256": sha256_file(vae_path), "lineage": lineage}).run()
        best = WorldModel(vae, load_model(out / MODEL_FILE, "mdrnn", n_z=vae.n_z))
        result = world_model_report(best, cfg, train, test, test_eps) | {"lineage": lineage}
        for key, value in result["mdrnn"].items():
            writer.add_scalar(f"eval/final_{key}", value, len(history))
    loss_curves(history, out / "loss_curves.png", "MDRNN")
    longest = max(test_eps, key=len)
    imagination_figure(best, longest, out / "imagined.png", m.temperature)
    write_json_atomic(out / "eval.json", result)
    write_manifest(out, Path(vae_path), out / MODEL_FILE)  # the run is a model directory: --model out
    return result
