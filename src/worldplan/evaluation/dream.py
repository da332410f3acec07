"""Driving inside the learned model only: a scripted action sequence or the keyboard, decoded
to a video. The real game provides only the first frame."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from worldplan.models.world_model import WorldModel
from worldplan.planning.simulated_env import SimulatedEnv


def scripted_actions(name: str, steps: int) -> np.ndarray:
    """(steps, 3) actions of a named script, or of a JSON file holding [[steer, gas, brake], ...]."""
    t = np.arange(steps)
    if name == "straight":
        actions = np.stack([np.zeros(steps), np.full(steps, 0.5), np.zeros(steps)], 1)
    elif name in ("left", "right"):
        sign = -1.0 if name == "left" else 1.0
        actions = np.stack([np.full(steps, 0.6 * sign), np.full(steps, 0.3), np.zeros(steps)], 1)
    elif name == "slalom":
        actions = np.stack([0.7 * np.sin(t / 8), np.full(steps, 0.4), np.zeros(steps)], 1)
    elif name == "brake":
        actions = np.stack([np.zeros(steps), (t < steps // 2) * 0.8, (t >= steps // 2) * 0.8], 1)
    else:
        path = Path(name)
        if not path.is_file():
            raise FileNotFoundError(f"--actions {name!r} is neither straight, left, right, slalom, brake nor a "
                                    f"JSON file")
        actions = np.asarray(json.loads(path.read_text()), dtype=np.float64)
        if actions.ndim != 2 or actions.shape[1] != 3:
            raise ValueError(f"{path}: expected a list of [steer, gas, brake] triples")
        actions = actions[:steps]
    return actions.astype(np.float32)


@torch.no_grad()
def dream(world: WorldModel, first_frame: np.ndarray, actions: np.ndarray, temperature: float,
          generator: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Encode one real frame, then step the MDRNN on its own samples with ``actions`` (T, 3).

    Returns decoded frames (T, 64, 64, 3) uint8 and predicted rewards (T,)."""
    vae = world.vae
    model = SimulatedEnv(world.mdrnn, temperature, "float32", generator)
    imagined = model.imagine(torch.from_numpy(actions)[None], model.initial_state(vae.encode_frame(first_frame)))
    return vae.decode_frames(imagined.z[1:, 0]), imagined.reward[:, 0].numpy()


def annotate(frames: np.ndarray, rewards: np.ndarray, actions: np.ndarray, scale: int = 4) -> list[np.ndarray]:
    """Upscaled frames with the step, action and predicted reward written on them."""
    out = []
    cumulative = np.cumsum(rewards)
    for t, frame in enumerate(frames):
        image = Image.fromarray(frame).resize((64 * scale, 64 * scale), Image.Resampling.NEAREST)
        draw = ImageDraw.Draw(image)
        s, g, b = actions[t]
        draw.text((4, 4), f"t {t + 1}  r {rewards[t]:+.2f}  sum {cumulative[t]:+.1f}", fill=(255, 255, 255))
        draw.text((4, 16), f"steer {s:+.2f} gas {g:.2f} brake {b:.2f}", fill=(255, 255, 255))
        out.append(np.asarray(image))
    return out


KEY_HELP = "arrows: steer left/right, up: gas, down: brake, Esc or closing the window: stop"


def has_display() -> bool:
    """True where a window can be opened (an X/Wayland display, or an SDL video driver set)."""
    return any(os.environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"))


@torch.no_grad()
def keyboard_dream(world: WorldModel, first_frame: np.ndarray, temperature: float,
                   generator: torch.Generator, max_steps: int, fps: int = 25, scale: int = 4
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drive inside the model with the keyboard in a pygame window (see KEY_HELP).

    Returns the decoded frames (T, 64, 64, 3) uint8, predicted rewards (T,) and actions (T, 3)."""
    import pygame

    pygame.init()
    try:
        screen = pygame.display.set_mode((64 * scale, 64 * scale))
        pygame.display.set_caption("worldplan dream: " + KEY_HELP)
        clock = pygame.time.Clock()
        keys = {pygame.K_LEFT: False, pygame.K_RIGHT: False, pygame.K_UP: False, pygame.K_DOWN: False}
        vae, model = world.vae, SimulatedEnv(world.mdrnn, temperature, "float32", generator)
        state = model.initial_state(vae.encode_frame(first_frame))
        frames, rewards, actions = [], [], []
        for _ in range(max_steps):
            stop = False
            for event in pygame.event.get():
                if event.type == pygame.QUIT or (event.type == pygame.KEYDOWN and event.key == pygame.K_ESCAPE):
                    stop = True
                elif event.type in (pygame.KEYDOWN, pygame.KEYUP) and event.key in keys:
                    keys[event.key] = event.type == pygame.KEYDOWN
            if stop:
                break
            action = np.array([keys[pygame.K_RIGHT] - keys[pygame.K_LEFT], 0.5 * keys[pygame.K_UP],
                               0.8 * keys[pygame.K_DOWN]], dtype=np.float32)
            state, reward, _ = model.step(torch.from_numpy(action)[None], state)
            frame = vae.decode_frames(state.z)[0]
            frames.append(frame)
            rewards.append(float(reward[0]))
            actions.append(action)
            shown = annotate(frame[None], np.array(rewards[-1:]), action[None], scale)[0]
            screen.blit(pygame.surfarray.make_surface(shown.swapaxes(0, 1)), (0, 0))
            pygame.display.flip()
            clock.tick(fps)
    finally:
        pygame.quit()
    return np.array(frames), np.array(rewards), np.array(actions)
