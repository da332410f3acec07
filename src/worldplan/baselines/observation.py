"""What the PPO baseline sees and how often it acts: the one definition that training and driving
share, so a checkpoint is driven on exactly the observations it learned from.

rl-baselines3-zoo's CarRacing-v3 recipe: the action held for ``frame_skip`` game frames (the
rewards summed), each observation the last of them in grayscale, and the last ``frame_stack``
observations stacked, oldest first, zeros before the first. Here the frames are the project's own
(:class:`~worldplan.env.car_racing.CarRacingEnv`: zoom frames run in ``reset``, ``env.frame_size``
pixels, the fast renderer), and a step reports in ``info["frames"]`` how many game frames it played
(fewer than ``frame_skip`` when the game ends inside the hold), so frames are counted as the game's.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from worldplan.env.car_racing import CarRacingEnv

GRAY_WEIGHTS = np.array([0.2125, 0.7154, 0.0721])  # gymnasium's GrayscaleObservation


def to_gray(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (1, H, W) uint8, channel first (luma as gymnasium's grayscale wrapper)."""
    return (frame @ GRAY_WEIGHTS).astype(np.uint8)[None]


class SkipGray(gym.Wrapper):
    """The game as PPO trains on it: one step holds the action for ``skip`` frames (stopping where
    the game ends) and returns the last frame as a (1, H, W) uint8 image; ``info["frames"]`` is the
    number of game frames the step played."""

    def __init__(self, env: CarRacingEnv, skip: int):
        super().__init__(env)
        self.skip = skip
        size = env.cfg.frame_size
        self.observation_space = gym.spaces.Box(0, 255, (1, size, size), np.uint8)

    def reset(self, **kwargs) -> tuple[np.ndarray, dict]:
        frame, info = self.env.reset(**kwargs)
        return to_gray(frame), info

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict]:
        total, played = 0.0, 0
        for _ in range(self.skip):
            frame, reward, terminated, truncated, info = self.env.step(action)
            total += reward
            played += 1
            if terminated or truncated:
                break
        return to_gray(frame), total, terminated, truncated, info | {"frames": played}


class FrameStack:
    """The last ``depth`` observations (1, H, W) as one (depth, H, W) uint8 array, the newest last
    and zeros before the first: stable-baselines3's VecFrameStack for one game, while driving."""

    def __init__(self, depth: int, size: int):
        self.stack = np.zeros((depth, size, size), np.uint8)

    def reset(self, observation: np.ndarray) -> np.ndarray:
        self.stack[:] = 0
        self.stack[-1:] = observation
        return self.stack.copy()

    def push(self, observation: np.ndarray) -> np.ndarray:
        self.stack = np.roll(self.stack, -1, axis=0)
        self.stack[-1:] = observation
        return self.stack.copy()
