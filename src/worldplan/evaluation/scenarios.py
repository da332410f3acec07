"""Scripted scenarios on fixed tracks (thesis 5.1): where they start and what is played.

Start positions are found on the tracks of fixed seeds by reading the track geometry (privileged
state, allowed here: scenarios are evaluation code, the agent never sees it): a long straight, a
left turn, a right turn, a U-turn and an S-turn. The search is deterministic, so every run uses
the same starts. Action sequences are fixed scripts; a "perfect" turn replays what the expert
driver does from that start, which is itself deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worldplan.config import Config, EnvConfig
from worldplan.data.rollout import Scripted, drive
from worldplan.env.car_racing import CarRacingEnv, make_env
from worldplan.env.privileged import PrivilegedView
from worldplan.policies.expert import ExpertDriver

SEARCH_SEEDS = range(100, 160)  # tracks searched, in order, for each kind of start
LEAD = 8  # a turn start puts the car this many tiles before the turn begins


def _turn(heading: np.ndarray, start: int, span: int) -> float:
    """Signed heading change (radians, > 0 = left) from tile ``start`` over ``span`` tiles."""
    n = len(heading)
    steps = np.angle(np.exp(1j * np.diff(heading[(start + np.arange(span + 1)) % n])))
    return float(steps.sum())


def _find(heading: np.ndarray, kind: str) -> int | None:
    """First tile (at least 5 tiles in) that starts ``kind``, or None."""
    n = len(heading)
    for k in range(5, n):
        if kind == "straight" and max(abs(_turn(heading, k + j, 1)) for j in range(30)) < 0.03:
            return k
        first, second = _turn(heading, k, 10), _turn(heading, k + 10, 10)
        before = abs(_turn(heading, k - LEAD, LEAD))
        if before > 0.1:
            continue
        if kind == "left" and 0.8 < _turn(heading, k, 14) < 2.0 and abs(_turn(heading, k + 14, 12)) < 0.2:
            return k
        if kind == "right" and -2.0 < _turn(heading, k, 14) < -0.8 and abs(_turn(heading, k + 14, 12)) < 0.2:
            return k
        if kind == "u" and abs(_turn(heading, k, 22)) > 2.6:
            return k
        if kind == "s" and ((first > 0.6 and second < -0.6) or (first < -0.6 and second > 0.6)):
            return k
    return None


@dataclass(frozen=True)
class Start:
    kind: str  # straight, left, right, u, s
    seed: int
    tile: int  # start tile (LEAD tiles before a turn)


def find_starts(env_cfg: EnvConfig) -> dict[str, Start]:
    """The start of each kind on the first searched track that has one."""
    env = make_env(EnvConfig(zoom_frames=0, corner_turn=env_cfg.corner_turn))
    view = PrivilegedView(env)
    starts: dict[str, Start] = {}
    for seed in SEARCH_SEEDS:
        env.reset(seed=seed)
        heading = view.track().heading
        for kind in ("straight", "left", "right", "u", "s"):
            if kind not in starts and (tile := _find(heading, kind)) is not None:
                offset = 0 if kind == "straight" else LEAD
                starts[kind] = Start(kind, seed, (tile - offset) % len(heading))
        if len(starts) == 5:
            break
    env.close()
    missing = {"straight", "left", "right", "u", "s"} - set(starts)
    if missing:
        raise RuntimeError(f"no start found for {sorted(missing)} on tracks {SEARCH_SEEDS}")
    return starts


def scripted(kind: str, steps: int) -> np.ndarray:
    """Fixed action sequences (steps, 3): forward at three speeds, standing, driving onto grass, and
    a spin at speed (full gas for 30 steps, then full right lock at full gas for 15: the car turns
    round about twice and leaves the road; then gas 0.15)."""
    actions = np.zeros((steps, 3), np.float32)
    if kind == "spin":
        actions[:45, 1] = 1.0
        actions[30:45, 0] = 1.0
        actions[45:, 1] = 0.15
    elif kind in ("slow", "medium", "fast", "failed"):
        actions[:, 1] = {"slow": 0.05, "medium": 0.15, "fast": 0.5, "failed": 0.3}[kind]
    elif kind == "grass":
        actions[:, 1] = 0.15
        actions[:30, 0] = 1.0  # turn right off the road, then straight on across the grass
    elif kind != "still":
        raise ValueError(kind)
    return actions


def expert_actions(cfg: Config, start: Start, steps: int) -> np.ndarray:
    """What the (noise-free) expert plays from ``start`` for ``steps`` steps: (steps, 3)."""
    env = make_env(cfg.env)
    expert = ExpertDriver(PrivilegedView(env), cfg.expert)
    frame, _ = env.reset(seed=start.seed, options={"start": start.tile})
    expert.reset(np.random.default_rng(0))
    actions = []
    for _ in range(steps):
        action = expert.act(frame)
        actions.append(action)
        frame, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    env.close()
    out = np.zeros((steps, 3), np.float32)
    out[: len(actions)] = actions
    return out


def play_actions(env: CarRacingEnv, start: Start, actions: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Play ``actions`` in the real game from ``start``: (total reward, first frame, frames (T, 64, 64, 3))."""
    frames = []
    played = drive(env, Scripted(actions), start.seed, start.tile, len(actions),
                   on_step=lambda frame, *_: frames.append(frame))
    return played.reward, played.first, np.array(frames)
