"""A PPO checkpoint driving the real game like any agent (``worldplan benchmark --ppo FILE``):
the same tracks, episode loop, meter and records as a planning agent.

:class:`PPOCheckpoint` is the file (its bytes travel to the workers once and are hashed into
every trial); :class:`PPODriver` turns each frame into an action as the checkpoint was trained
(:mod:`worldplan.baselines.observation`): it decides on every ``frame_skip``-th frame from the
stack of its last decision frames, in grayscale, and holds the action in between. It acts
deterministically (the mean of gSDE's Gaussian, clipped to the action bounds), so a track and a
checkpoint always give the same drive.
"""

from __future__ import annotations

import hashlib
import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from worldplan.baselines.observation import FrameStack, to_gray
from worldplan.config import ConfigError, EnvConfig
from worldplan.files import shown_path
from worldplan.models.checkpoint import CheckpointError


@dataclass(frozen=True)
class PPOPayload:
    """A checkpoint's bytes, read once in the parent."""

    name: str
    data: bytes

    def hashes(self) -> dict[str, str]:
        return {"ppo_sha256": hashlib.sha256(self.data).hexdigest()}

    def load(self):
        """The saved ZooPPO (CPU), or a one-line CheckpointError."""
        from worldplan.baselines.ppo import require_sb3, zoo_ppo_class

        require_sb3()
        try:
            return zoo_ppo_class().load(io.BytesIO(self.data), device="cpu")
        except Exception as err:  # a zip that is not a PPO checkpoint fails in many ways inside SB3
            raise CheckpointError(f"{self.name} is not a PPO checkpoint of worldplan train-ppo "
                                  f"({type(err).__name__}: {err})") from None


@dataclass(frozen=True)
class PPOCheckpoint:
    """One saved PPO model (``checkpoints/ppo-<frames>.zip`` of ``worldplan train-ppo``)."""

    path: Path

    def paths(self) -> dict[str, Path]:
        return {"ppo": Path(self.path)}

    def shown(self) -> dict[str, str]:
        """{"ppo": path} as records write it (relative where it can be), as a model's parts are."""
        return {"ppo": shown_path(Path(self.path))}

    def read(self) -> PPOPayload:
        path = Path(self.path)
        if not path.is_file():
            raise FileNotFoundError(f"no PPO checkpoint at {path}")
        return PPOPayload(str(path), path.read_bytes())


def describe_checkpoint(model) -> dict:
    """What a record says of the checkpoint it drove: its real frames, decisions and training hours."""
    return {"ppo_frames": int(model.game_frames), "ppo_decisions": int(model.num_timesteps),
            "ppo_train_hours": round(float(model.train_seconds) / 3600, 3)}


def check_fits(model, env: EnvConfig, name: str) -> None:
    """Refuse a checkpoint that saw frames of another size than ``env.frame_size``."""
    shape = tuple(model.observation_space.shape)
    if shape[1:] != (env.frame_size, env.frame_size):
        raise ConfigError(f"{name} saw {shape[1]}x{shape[2]} frames; env.frame_size is {env.frame_size}")


class PPODriver:
    """The agent interface of :func:`~worldplan.evaluation.episode.run_episode` over a loaded PPO:
    ``reset``, ``act(frame) -> action``, ``decision_ms`` (one entry per decision, not per held
    frame) and ``seconds`` (``plan``: the policy's forward passes)."""

    precision = "float32"

    def __init__(self, model):
        self.model = model
        self.skip, depth = int(model.frame_skip), int(model.frame_stack)
        self.stack = FrameStack(depth, model.observation_space.shape[-1])
        self.reset()

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """A new episode (``rng`` unused: the policy acts deterministically)."""
        self.frame = 0
        self.action = np.zeros(3, np.float32)
        self.decision_ms: list[float] = []
        self.seconds = {"plan": 0.0}

    def act(self, frame: np.ndarray) -> np.ndarray:
        if self.frame % self.skip == 0:
            began = time.perf_counter()
            gray = to_gray(frame)
            observation = self.stack.reset(gray) if self.frame == 0 else self.stack.push(gray)
            action, _ = self.model.predict(observation[None], deterministic=True)
            self.action = np.asarray(action[0], dtype=np.float32)
            spent = time.perf_counter() - began
            self.decision_ms.append(1000 * spent)
            self.seconds["plan"] += spent
        self.frame += 1
        return self.action.copy()
