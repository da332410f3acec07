"""Training data: episode-level train/test split, frames for the VAE, sequences for the MDRNN."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from worldplan.config import ConfigError
from worldplan.data.dataset import Dataset
from worldplan.data.episode import Episode
from worldplan.models.vae import ConvVAE
from worldplan.tracks import refuse_test_tracks


def split_episodes(n: int, test_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Indices of train and test episodes; whole episodes go to one side only. With two or more
    episodes and ``test_fraction > 0`` both sides are non-empty."""
    order = np.random.default_rng([seed, 7]).permutation(n)
    n_test = math.ceil(test_fraction * n) if test_fraction > 0 else 0
    if n >= 2:
        n_test = min(max(n_test, 1 if test_fraction > 0 else 0), n - 1)
    return sorted(order[n_test:].tolist()), sorted(order[:n_test].tolist())


def load_split(dataset: Dataset, test_fraction: float, seed: int) -> tuple[list[Episode], list[Episode]]:
    """Load every episode (fully checked) and split them by episode, each dataset directory of two
    or more episodes on its own: adding a directory (fine-tuning on more data) leaves the test
    episodes of the others on the test side. Single-episode directories train, unless that would
    leave nothing to test on, in which case all episodes are split together."""
    if len(dataset) < 2:
        raise ConfigError(f"need at least 2 episodes to hold some out for testing, the dataset has {len(dataset)}")
    refuse_test_tracks((ref.meta.get("seed") for ref in dataset.episodes), "learning from")
    groups: dict[Path, list[int]] = {}
    for i, ref in enumerate(dataset.episodes):
        groups.setdefault(ref.path.parent, []).append(i)
    train, test = [], []
    for members in groups.values():
        if len(members) == 1:
            train += members
            continue
        group_train, group_test = split_episodes(len(members), test_fraction, seed)
        train += [members[j] for j in group_train]
        test += [members[j] for j in group_test]
    if test_fraction > 0 and not test:
        train, test = split_episodes(len(dataset), test_fraction, seed)
    return dataset.load_many(sorted(train)), dataset.load_many(sorted(test))


def stack_frames(episodes: list[Episode]) -> torch.Tensor:
    """Every frame of ``episodes``: (F, 64, 64, 3) uint8."""
    return torch.from_numpy(np.concatenate([e.frames for e in episodes]))


@dataclass
class EncodedEpisode:
    """An episode as the MDRNN sees it: the VAE posterior of every frame and what happened."""

    mu: torch.Tensor  # (T + 1, N_z)
    logvar: torch.Tensor  # (T + 1, N_z)
    actions: torch.Tensor  # (T, 3)
    rewards: torch.Tensor  # (T,)
    terminals: torch.Tensor  # (T,) float: 1 where the game ended the episode
    policy: str = ""  # the collection policy that drove it (meta.policy)

    def __len__(self) -> int:
        return len(self.actions)


def encode_episodes(vae: ConvVAE, episodes: list[Episode]) -> list[EncodedEpisode]:
    out = []
    for episode in episodes:
        mu, logvar = vae.encode_frames(torch.from_numpy(episode.frames))
        out.append(EncodedEpisode(mu, logvar, torch.from_numpy(episode.actions),
                                  torch.from_numpy(episode.rewards), torch.from_numpy(episode.terminated).float(),
                                  str(episode.meta.get("policy", ""))))
    return out


@dataclass
class SequenceBatch:
    z: torch.Tensor  # (B, L, N_z) inputs, sampled from the posterior
    actions: torch.Tensor  # (B, L, 3)
    z_next: torch.Tensor  # (B, L, N_z) targets, sampled from the posterior
    rewards: torch.Tensor  # (B, L)
    terminals: torch.Tensor  # (B, L)


def policy_weights(policies: list[str], weights: dict[str, float] | None, section: str) -> np.ndarray:
    """(E,) the weight of each episode by the policy that drove it (1 where ``weights`` names none);
    ConfigError where every one is 0 (``section``: the trainer whose ``policy_weights`` they are)."""
    out = np.array([float((weights or {}).get(p, 1.0)) for p in policies])
    if not out.any():
        raise ConfigError(f"{section}.policy_weights {weights} weigh every training episode at 0 (policies: "
                          f"{', '.join(sorted(set(policies)))})")
    return out


class SequenceSampler:
    """Windows of ``seq_len`` steps drawn from episodes, with z re-sampled from the VAE posterior
    ``N(mu, sigma)`` for every batch, never a fixed encoding. ``weights`` (policy -> w, others 1)
    draw w times an episode's windows from the episodes that policy drove (a fraction by chance);
    :meth:`scale` multiplies each episode's weight (the model's error on it)."""

    def __init__(self, episodes: list[EncodedEpisode], seq_len: int, weights: dict[str, float] | None = None):
        self.seq_len = seq_len
        self.episodes = [e for e in episodes if len(e) >= seq_len]
        self.dropped = len(episodes) - len(self.episodes)
        if not self.episodes:
            longest = max((len(e) for e in episodes), default=0)
            raise ConfigError(f"no episode is as long as train_mdrnn.seq_len={seq_len} (longest: {longest} steps)")
        self.weights = policy_weights([e.policy for e in self.episodes], weights, "train_mdrnn").tolist()

    def scale(self, factors: np.ndarray) -> None:
        """Multiply each episode's weight by ``factors`` (E,), in the order of :attr:`episodes`."""
        if len(factors) != len(self.episodes):
            raise ValueError(f"{len(factors)} factors for {len(self.episodes)} episodes")
        self.weights = [float(w * f) for w, f in zip(self.weights, factors, strict=True)]

    def windows(self, rng: np.random.Generator) -> list[tuple[int, int]]:
        """(episode, start) pairs covering each episode about once (times its weight), at random
        offsets, shuffled."""
        pairs = []
        for i, (episode, weight) in enumerate(zip(self.episodes, self.weights, strict=True)):
            count = max(1, len(episode) // self.seq_len)
            if weight != 1.0:  # unweighted episodes draw exactly what they drew before weights
                expected = count * weight
                count = int(expected) + int(rng.random() < expected - int(expected))
            pairs += [(i, int(s)) for s in rng.integers(0, len(episode) - self.seq_len + 1, size=count)]
        return [pairs[j] for j in rng.permutation(len(pairs))]

    def mix(self) -> dict[str, float]:
        """Expected windows an epoch per policy."""
        out: dict[str, float] = {}
        for episode, weight in zip(self.episodes, self.weights, strict=True):
            out[episode.policy] = out.get(episode.policy, 0.0) + max(1, len(episode) // self.seq_len) * weight
        return out

    def batch(self, windows: list[tuple[int, int]], generator: torch.Generator) -> SequenceBatch:
        L = self.seq_len
        mus, logvars, acts, rews, terms = [], [], [], [], []
        for i, s in windows:
            e = self.episodes[i]
            mus.append(e.mu[s:s + L + 1])
            logvars.append(e.logvar[s:s + L + 1])
            acts.append(e.actions[s:s + L])
            rews.append(e.rewards[s:s + L])
            terms.append(e.terminals[s:s + L])
        mu, logvar = torch.stack(mus), torch.stack(logvars)
        z = mu + torch.randn(mu.shape, generator=generator) * torch.exp(0.5 * logvar)
        return SequenceBatch(z[:, :-1], torch.stack(acts), z[:, 1:], torch.stack(rews), torch.stack(terms))
