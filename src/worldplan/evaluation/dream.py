"""Driving inside the learned model only: a scripted action sequence, decoded to a video."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from worldplan.models.gmm import gmm_sample
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE, to_input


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
def dream(vae: ConvVAE, mdrnn: MDRNN, first_frame: np.ndarray, actions: np.ndarray, temperature: float,
          generator: torch.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Encode one real frame, then step the MDRNN on its own samples with ``actions`` (T, 3).

    Returns decoded frames (T, 64, 64, 3) uint8 and predicted rewards (T,)."""
    z = vae.encode(to_input(torch.from_numpy(first_frame[None])))[0]
    state = mdrnn.initial_state(1)
    latents, rewards = [], []
    for action in torch.from_numpy(actions):
        pred, state = mdrnn.step(z, action[None], state)
        z = gmm_sample(pred.mu, pred.log_sigma, pred.log_pi, temperature, generator)
        latents.append(z)
        rewards.append(float(pred.reward))
    frames = vae.decode(torch.cat(latents)).permute(0, 2, 3, 1).clamp(0, 1).mul(255).round().byte().numpy()
    return frames, np.array(rewards)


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


def write_video(frames: list[np.ndarray], path: Path, fps: int = 25) -> Path:
    """``.gif`` (Pillow) or ``.mp4`` (imageio's ffmpeg)."""
    path = Path(path)
    if path.suffix == ".gif":
        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    elif path.suffix == ".mp4":
        import imageio.v2 as imageio

        with imageio.get_writer(path, fps=fps, codec="libx264", quality=7, macro_block_size=16) as writer:
            for frame in frames:
                writer.append_data(frame)
    else:
        raise ValueError(f"{path}: choose a .gif or .mp4 file name")
    return path
