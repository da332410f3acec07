"""Run one policy for one episode in the real game and record it."""

from __future__ import annotations

import numpy as np

from worldplan.data.episode import Episode
from worldplan.env.car_racing import CarRacingEnv
from worldplan.policies.base import Policy


def rollout(env: CarRacingEnv, policy: Policy, seed: int, start: str | int, max_steps: int,
            rng: np.random.Generator) -> Episode:
    """Play one episode on the track of ``seed`` from ``start``, at most ``max_steps`` steps.

    Reaching ``max_steps`` marks the last step truncated. ``meta["score"]`` is the game's score
    of the whole episode (zoom frames included); ``rewards`` hold only the recorded steps.
    """
    frame, info = env.reset(seed=seed, options={"start": start})
    policy.reset(rng)
    frames, actions, rewards, terminated, truncated = [frame], [], [], [], []
    for step in range(max_steps):
        action = policy.act(frame)
        frame, reward, term, trunc, _ = env.step(action)
        trunc = trunc or (step == max_steps - 1 and not term)
        frames.append(frame)
        actions.append(np.clip(action, env.action_space.low, env.action_space.high))
        rewards.append(reward)
        terminated.append(term)
        truncated.append(trunc)
        if term or trunc:
            break
    visited, total = env.tiles
    meta = {"seed": seed, "policy": policy.name, "start": start, "start_tile": info["start_tile"],
            "score": round(env.score, 4), "tiles_visited": visited, "track_tiles": total,
            "frame_size": int(frame.shape[0])}
    return Episode(
        frames=np.stack(frames),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float32),
        terminated=np.asarray(terminated, dtype=bool),
        truncated=np.asarray(truncated, dtype=bool),
        meta=meta,
    )
