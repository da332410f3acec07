"""Learning where the model was wrong: each training episode weighed by the starting model's
open-loop reward error on it (``train_mdrnn.error_weight``).

The planner is fooled where the model's imagined return over its horizon is far from what the game
pays (``worldplan fooled``). So, before a fine-tuning round, the starting model imagines each
training episode open-loop, as a planner would: from every ``horizon``-th step, the teacher-forced
LSTM state there, then ``horizon`` steps of the real actions fed its own likeliest latent; the
episode's error is the mean over those starts of |imagined return - real return|. An epoch then
draws an episode's windows in proportion to ``(1 - alpha) + alpha e / mean(e)``: the mean weight
stays 1, so an epoch is as long as before, but the spins and the grass where the model was wrong
are seen more often.
"""

from __future__ import annotations

import numpy as np
import torch

from worldplan.models.mdrnn import MDRNN, open_loop_starts
from worldplan.training.data import EncodedEpisode


@torch.no_grad()
def open_loop_errors(mdrnn: MDRNN, episode: EncodedEpisode, horizon: int) -> np.ndarray:
    """(S,) imagined minus real return over ``horizon`` steps from each start 0, horizon, 2 horizon,
    ... of ``episode`` (the posterior means as the latents; a short episode: one start, all of it)."""
    steps = min(horizon, len(episode))
    z, actions = episode.mu[:-1][None].float(), episode.actions[None].float()
    _, imagined = mdrnn.forward_open_loop(z, actions, steps, steps)
    starts = open_loop_starts(len(episode), steps, steps)
    real = torch.stack([episode.rewards[s:s + steps].float().sum() for s in starts])
    return (imagined.reward[0].sum(-1) - real).numpy()


def error_factors(mdrnn: MDRNN, episodes: list[EncodedEpisode], horizon: int, alpha: float) -> tuple[np.ndarray,
                                                                                                     np.ndarray]:
    """(factors (E,) with mean 1, errors (E,): each episode's mean absolute open-loop reward error)."""
    mdrnn = mdrnn.eval()
    errors = np.array([np.abs(open_loop_errors(mdrnn, e, horizon)).mean() for e in episodes])
    mean = errors.mean()
    relative = errors / mean if mean > 0 else np.ones_like(errors)
    return (1.0 - alpha) + alpha * relative, errors
