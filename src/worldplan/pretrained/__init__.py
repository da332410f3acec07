"""The world model shipped with the package and the planner parameters tuned for it.

``benchmarks/train_pretrained.sh`` trains it from nothing on a 2-core CPU and
``benchmarks/export_pretrained.py`` writes this folder: ``vae.pt`` and ``mdrnn.pt`` (half-precision
weights, loaded into float32 models), ``rhea.toml`` / ``rmhc.toml`` (the NTBEA-tuned planner
parameters) and ``CARD.md`` (data, configuration, training time, test metrics);
``benchmarks/ship_value.py`` then adds the value head to ``mdrnn.pt`` (stored in float32 since)
and the value's weight to ``rhea.toml``. ``play``,
``benchmark``, ``test-model``, ``test-planner`` and ``tune`` use it when no ``--vae/--mdrnn`` is given.
"""

from __future__ import annotations

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
VAE = FOLDER / "vae.pt"
MDRNN = FOLDER / "mdrnn.pt"


def available() -> bool:
    return VAE.is_file() and MDRNN.is_file()


def tuned_planner(planner: str) -> Path | None:
    """The tuned parameters of ``planner`` for the shipped model, if it was tuned."""
    path = FOLDER / f"{planner}.toml"
    return path if path.is_file() else None
