"""Run one policy for one episode in the real game and record it."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from worldplan.data.episode import Episode
from worldplan.env.car_racing import CarRacingEnv
from worldplan.policies.base import Policy


class Labeller(Protocol):
    """Measures each frame for the record (e.g. :class:`worldplan.env.privileged.DriveLabels`)."""

    names: tuple[str, ...]

    def reset(self) -> None: ...

    def __call__(self) -> np.ndarray: ...  # (K,) float32 for the current frame


def rollout(env: CarRacingEnv, policy: Policy, seed: int, start: str | int, max_steps: int,
            rng: np.random.Generator, labeller: Labeller | None = None) -> Episode:
    """Play one episode on the track of ``seed`` from ``start``, at most ``max_steps`` steps.

    Reaching ``max_steps`` marks the last step truncated. ``meta["score"]`` is the game's score
    of the whole episode (zoom frames included); ``rewards`` hold only the recorded steps. With a
    ``labeller``, ``labels`` hold its measurement of every frame.
    """
    frame, info = env.reset(seed=seed, options={"start": start})
    policy.reset(rng)
    if labeller is not None:
        labeller.reset()
    labels = [labeller()] if labeller is not None else None
    frames, actions, rewards, terminated, truncated = [frame], [], [], [], []
    for step in range(max_steps):
        action = policy.act(frame)
        frame, reward, term, trunc, _ = env.step(action)
        trunc = trunc or (step == max_steps - 1 and not term)
        if labels is not None:
            labels.append(labeller())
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
    if labels is not None:
        meta["label_names"] = list(labeller.names)
    return Episode(
        frames=np.stack(frames),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float32),
        terminated=np.asarray(terminated, dtype=bool),
        truncated=np.asarray(truncated, dtype=bool),
        meta=meta,
        labels=np.stack(labels).astype(np.float32) if labels is not None else None,
    )
