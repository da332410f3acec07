"""One real episode driven by an agent, and the tracks benchmarks use."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from worldplan.data.rollout import drive
from worldplan.env.car_racing import CarRacingEnv
from worldplan.planning.agent import Agent

# The "simple" track: of the tracks of seeds 0-59, the one whose sharpest turn is the mildest
# (largest heading change over 12 tiles: 1.52 rad; the median track has about 2.4).
SIMPLE_TRACK_SEED = 10


@dataclass
class EpisodeResult:
    seed: int
    score: float  # the game's score, zoom frames included
    reward: float  # the rewards of the agent's own steps only
    steps: int
    tiles_visited: int
    track_tiles: int
    decision_ms: list[float] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)  # encode, plan, sync, game: where the time went

    def summary(self) -> dict:
        ms = np.array(self.decision_ms) if self.decision_ms else np.zeros(1)
        return {"seed": self.seed, "score": round(self.score, 3), "reward": round(self.reward, 3), "steps": self.steps,
                "tiles_visited": self.tiles_visited, "track_tiles": self.track_tiles,
                "ms_per_decision_p50": round(float(np.median(ms)), 3),
                "ms_per_decision_p95": round(float(np.percentile(ms, 95)), 3),
                "seconds": {k: round(v, 3) for k, v in self.seconds.items()}}


class PolicyAgent:
    """A collection policy (``reset(rng)``, ``act(frame)``: e.g. the expert driver) behind the
    agent interface of :func:`run_episode`: each episode's ``reset`` hands it a generator seeded by
    ``seed`` (an int or a list of them); the milliseconds of each decision, no planning seconds."""

    def __init__(self, policy, seed):
        self.policy, self.seed = policy, seed
        self.decision_ms: list[float] = []
        self.seconds: dict[str, float] = {}

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """A new episode, from a generator of its own seed (``rng`` unused, as for a planning agent)."""
        self.policy.reset(np.random.default_rng(self.seed))
        self.decision_ms = []

    def act(self, frame: np.ndarray) -> np.ndarray:
        began = time.perf_counter()
        action = self.policy.act(frame)
        self.decision_ms.append(1000 * (time.perf_counter() - began))
        return action


def run_episode(env: CarRacingEnv, agent: Agent, seed: int, max_steps: int | None = None, start: str | int = "default",
                on_step: Callable[[int, np.ndarray, np.ndarray], None] | None = None) -> EpisodeResult:
    """Drive the track of ``seed`` until the game ends it (or ``max_steps``); ``on_step(t, frame,
    action)`` sees every decision before the game steps, e.g. to record a video."""
    began = time.perf_counter()
    played = drive(env, agent, seed, start, max_steps, on_action=on_step)
    visited, n_tiles = env.tiles
    seconds = dict(agent.seconds) | {"game": played.game_seconds, "episode": time.perf_counter() - began}
    return EpisodeResult(seed, env.score, played.reward, played.steps, visited, n_tiles, list(agent.decision_ms),
                         seconds)
