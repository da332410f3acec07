"""Figures a person looks at after training: reconstructions, imagined futures, loss curves.

Uses matplotlib's object API with the Agg canvas directly, so importing this module changes no
global backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def save_figure(fig: Figure, path: Path, dpi: int = 100) -> Path:
    """Draw ``fig`` on an Agg canvas (no global backend) and write it to ``path``."""
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


def image_rows(rows: list[np.ndarray], labels: list[str], path: Path, titles: list[str] | None = None,
               suptitle: str = "") -> Path:
    """A grid of frames: ``rows`` of (n, 64, 64, 3) uint8 arrays, one label per row."""
    n = max(len(r) for r in rows)
    fig = Figure(figsize=(1.2 * n, 1.35 * len(rows) + 0.4))
    for r, (frames, label) in enumerate(zip(rows, labels, strict=True)):
        for c in range(n):
            ax = fig.add_subplot(len(rows), n, r * n + c + 1)
            ax.set_xticks([])
            ax.set_yticks([])
            if c < len(frames):
                ax.imshow(frames[c])
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
            if titles is not None and r == 0 and c < len(titles):
                ax.set_title(titles[c], fontsize=7)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    return save_figure(fig, path)


def loss_curves(history: list[dict], path: Path, title: str) -> Path:
    """Train and test loss per epoch (log scale when all positive)."""
    epochs = [h["epoch"] for h in history]
    fig = Figure(figsize=(5, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    train = [h["train"].get("loss", np.nan) for h in history]
    test = [h["test"]["loss"] for h in history]
    ax.plot(epochs, train, "o-", label="train")
    ax.plot(epochs, test, "s-", label="test")
    if all(v > 0 for v in train + test if np.isfinite(v)):
        ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3)
    return save_figure(fig, path)
