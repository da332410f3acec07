"""Writing frames to a video file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image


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
