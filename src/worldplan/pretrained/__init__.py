"""The world model shipped with the package and the planner parameters tuned for it.

``benchmarks/train_pretrained.sh`` trains it from nothing on a 2-core CPU, drives it on 100 random
tracks, and ``benchmarks/ship_model.py`` puts it here only if it drove better than the model
before (that one goes to ``benchmarks/models/``): ``vae.pt`` and ``mdrnn.pt`` (the training runs'
own weights, the MDRNN with its value head), ``rhea.toml`` / ``rmhc.toml`` (planner parameters
tuned with NTBEA on model1; the benchmark drove ``rhea.toml``), ``CARD.md`` (data, training,
tests, the benchmark) and ``card.json`` (its name, the files' sha256, the benchmark's numbers).
``play``, ``benchmark``, ``test-model``, ``test-planner`` and ``tune`` use it when no
``--vae/--mdrnn`` is given.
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
