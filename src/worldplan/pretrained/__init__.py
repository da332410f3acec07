"""The world model shipped with the package and the planner parameters tuned for it.

``vae.pt`` and ``mdrnn.pt`` (the MDRNN with its value head), ``rhea.toml`` / ``rmhc.toml`` (planner
parameters tuned with NTBEA), ``CARD.md`` (data, training, tests, benchmark) and ``card.json``
(the model's name and numbers). ``play``, ``benchmark``, ``test-model``, ``test-planner`` and
``tune`` use it when no ``--vae/--mdrnn`` is given. ``benchmarks/recipes/world_model.toml`` trains a
new model from nothing on a 2-core CPU and drives it on 100 random tracks; ``worldplan ship``
puts it here only if it drove better than the model shipped before, which it keeps in
``benchmarks/models/<name>/`` (model1, the first, was made by ``benchmarks/model1/``).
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
