"""Real episodes as a frozen world model sees them: the states (z, h) a head of the MDRNN learns from.

Every episode is encoded by the VAE (posterior means, as the agent sees its frames) and followed by
the MDRNN's LSTM with its real actions (``MDRNN.follow``, the agent's own sync). The value and the
policy prior trainers both read these (:mod:`worldplan.training.head`), and so do the probes.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from worldplan.data.episode import Episode
from worldplan.models.mdrnn import MDRNN
from worldplan.models.world_model import WorldModel
from worldplan.training.data import EncodedEpisode, encode_episodes


@dataclass
class EpisodeStates:
    """E episodes as the frozen MDRNN sees them, padded to the longest (T steps)."""

    z: torch.Tensor  # (E, T + 1, N_z) posterior means of every frame
    h: torch.Tensor  # (E, T + 1, hidden) LSTM state before each step (zero at the start; past the end: padding's)
    actions: torch.Tensor  # (E, T, 3) the real action of each step, 0 past an episode's end
    rewards: torch.Tensor  # (E, T), 0 past an episode's end
    continues: torch.Tensor  # (E, T) 1 - terminal
    lengths: torch.Tensor  # (E,) steps of each episode
    bootstrap: torch.Tensor  # (E,) 1 where the game did not end the episode (its last state has a value)
    policies: list[str]  # the policy that drove each episode (for the figure)

    def __len__(self) -> int:
        return len(self.lengths)

    def steps(self) -> torch.Tensor:
        """(E, T) true on the real steps."""
        return torch.arange(self.rewards.shape[1])[None] < self.lengths[:, None]

    def episode(self, i: int) -> EncodedEpisode:
        """Episode ``i`` unpadded, as the MDRNN's trainer sees one (its latents the posterior means:
        ``logvar`` is 0's, no spread to sample)."""
        t = int(self.lengths[i])
        return EncodedEpisode(self.z[i, :t + 1], torch.zeros_like(self.z[i, :t + 1]), self.actions[i, :t],
                              self.rewards[i, :t], 1 - self.continues[i, :t], self.policies[i])


@torch.no_grad()
def episode_states(mdrnn: MDRNN, encoded: list[EncodedEpisode], policies: list[str], chunk: int = 64) -> EpisodeStates:
    """Follow each episode with its real latents and actions (``MDRNN.follow``: the states the
    agent has), ``chunk`` episodes at a time."""
    longest = max(len(e) for e in encoded)
    n, hid, n_z = len(encoded), mdrnn.hidden, mdrnn.n_z
    z, h = torch.zeros(n, longest + 1, n_z), torch.zeros(n, longest + 1, hid)
    actions = torch.zeros(n, longest, encoded[0].actions.shape[-1])
    rewards, continues = torch.zeros(n, longest), torch.ones(n, longest)
    bootstrap = torch.ones(n)
    for i, e in enumerate(encoded):
        t = len(e)
        z[i, : t + 1], actions[i, :t] = e.mu, e.actions
        rewards[i, :t], continues[i, :t] = e.rewards, 1 - e.terminals
        bootstrap[i] = float(e.terminals[-1] == 0)
    for first in range(0, n, chunk):  # past an episode's end its states follow the padding: never read
        h[first:first + chunk] = mdrnn.follow(z[first:first + chunk], actions[first:first + chunk])[0]
    lengths = torch.tensor([len(e) for e in encoded])
    return EpisodeStates(z, h, actions, rewards, continues, lengths, bootstrap, policies)


@torch.no_grad()
def seen_rewards(mdrnn: MDRNN, z: torch.Tensor, actions: torch.Tensor,
                 state: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[float, float | None]:
    """The total reward the model reads along real steps with their real latents seen (the LSTM
    following them as the agent does): z (T, N_z) the latent before each step, actions (T, 3), the
    state (h, c) before the first, each (1, hidden) (default zero) -> (the reward head's total, the
    ensemble members' mean total, or None without an ensemble)."""
    h = mdrnn.follow(z[None], actions[None], state)[0][0, 1:]  # (T, hidden) after each step
    members = float(mdrnn.members(h)[0].mean(-1).sum()) if mdrnn.ensemble_head is not None else None
    return float(mdrnn.predict(h).reward.sum()), members


def states_of(world: WorldModel, episodes: list[Episode]) -> EpisodeStates:
    """Real episodes as the frozen model sees them: encoded by its VAE (posterior means) and
    followed by its MDRNN, each with the policy that drove it."""
    policies = [str(e.meta.get("policy", "?")) for e in episodes]
    return episode_states(world.mdrnn, encode_episodes(world.vae, episodes), policies)
