"""The one episode loop (:func:`drive`), and one policy's episode recorded with it (:func:`rollout`).

Every real episode the project plays goes through :func:`drive`: collection (a policy, recorded
frame by frame), the agent's tracks (``evaluation.episode.run_episode``) and the scripted model
tests (``evaluation.scenarios.play_actions``). A driver is anything with ``reset(rng)`` and
``act(frame) -> action``: a collection policy, a planning agent, a fixed list of actions.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from worldplan.data.episode import Episode
from worldplan.env.car_racing import CarRacingEnv
from worldplan.policies.base import Policy


class Driver(Protocol):
    """What :func:`drive` drives with: ``reset(rng)`` after every ``env.reset`` (all its
    randomness from ``rng``, or its own seed where it is None), then ``act(frame)`` each step."""

    def reset(self, rng: np.random.Generator | None) -> None: ...

    def act(self, frame: np.ndarray) -> np.ndarray: ...  # (H, W, 3) uint8 -> (3,) steer, gas, brake


class Scripted:
    """A fixed sequence of actions (T, 3) as a driver: the scripted model tests' plays."""

    def __init__(self, actions: np.ndarray):
        self.actions, self.step = actions, 0

    def reset(self, rng: np.random.Generator | None) -> None:
        self.step = 0

    def act(self, frame: np.ndarray) -> np.ndarray:
        self.step += 1
        return self.actions[self.step - 1]


class Labeller(Protocol):
    """Measures each frame for the record (e.g. :class:`worldplan.env.privileged.DriveLabels`)."""

    names: tuple[str, ...]

    def reset(self) -> None: ...

    def __call__(self) -> np.ndarray: ...  # (K,) float32 for the current frame


@dataclass
class Drive:
    """One episode as :func:`drive` played it."""

    first: np.ndarray  # the frame the episode started from (after the reset)
    info: dict  # the reset's info (the start tile)
    steps: int
    reward: float  # the rewards of the driven steps (not the zoom frames before them)
    game_seconds: float  # in the game itself: the reset and every step


def drive(env: CarRacingEnv, driver: Driver, seed: int, start: str | int = "default", max_steps: int | None = None,
          rng: np.random.Generator | None = None,
          on_action: Callable[[int, np.ndarray, np.ndarray], None] | None = None,
          on_step: Callable[[np.ndarray, np.ndarray, float, bool, bool], None] | None = None) -> Drive:
    """Play the track of ``seed`` from ``start`` until the game ends the episode or ``max_steps``
    have been played (that last step is then marked truncated). ``on_action(t, frame, action)``
    sees each decision before the game steps (the game's state is still the frame's);
    ``on_step(frame, action, reward, terminated, truncated)`` each step's outcome, ``frame`` the new one."""
    began = time.perf_counter()
    frame, info = env.reset(seed=seed, options={"start": start})
    game = time.perf_counter() - began
    driver.reset(rng)
    first, steps, total = frame, 0, 0.0
    while max_steps is None or steps < max_steps:
        action = driver.act(frame)
        if on_action is not None:
            on_action(steps, frame, action)
        stepped = time.perf_counter()
        frame, reward, terminated, truncated, _ = env.step(action)
        game += time.perf_counter() - stepped
        steps += 1
        total += reward
        truncated = truncated or (steps == max_steps and not terminated)
        if on_step is not None:
            on_step(frame, action, reward, terminated, truncated)
        if terminated or truncated:
            break
    return Drive(first, info, steps, total, game)


def rollout(env: CarRacingEnv, policy: Policy, seed: int, start: str | int, max_steps: int,
            rng: np.random.Generator, labeller: Labeller | None = None) -> Episode:
    """Play one episode on the track of ``seed`` from ``start``, at most ``max_steps`` steps, and
    record it.

    Reaching ``max_steps`` marks the last step truncated. ``meta["score"]`` is the game's score
    of the whole episode (zoom frames included); ``rewards`` hold only the recorded steps. With a
    ``labeller``, ``labels`` hold its measurement of every frame.
    """
    frames, actions, rewards, terminated, truncated, labels = [], [], [], [], [], []

    class Recorded:  # the policy, with the labeller measuring the start frame after the reset
        def reset(self, rng):
            policy.reset(rng)
            if labeller is not None:
                labeller.reset()
                labels.append(labeller())

        def act(self, frame):
            return policy.act(frame)

    def record(frame, action, reward, term, trunc) -> None:
        if labeller is not None:
            labels.append(labeller())
        frames.append(frame)
        actions.append(np.clip(action, env.action_space.low, env.action_space.high))
        rewards.append(reward)
        terminated.append(term)
        truncated.append(trunc)

    played = drive(env, Recorded(), seed, start, max_steps, rng, on_step=record)
    visited, total = env.tiles
    meta = {"seed": seed, "policy": policy.name, "start": start, "start_tile": played.info["start_tile"],
            "score": round(env.score, 4), "tiles_visited": visited, "track_tiles": total,
            "frame_size": int(played.first.shape[0])}
    if labeller is not None:
        meta["label_names"] = list(labeller.names)
    meta |= getattr(policy, "episode_meta", dict)()  # a policy's own account of the episode, where it keeps one
    return Episode(
        frames=np.stack([played.first, *frames]),
        actions=np.asarray(actions, dtype=np.float32),
        rewards=np.asarray(rewards, dtype=np.float32),
        terminated=np.asarray(terminated, dtype=bool),
        truncated=np.asarray(truncated, dtype=bool),
        meta=meta,
        labels=np.stack(labels).astype(np.float32) if labeller is not None else None,
    )
