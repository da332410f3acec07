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

import json
import os
import shutil
from pathlib import Path

FOLDER = Path(__file__).resolve().parent
VAE = FOLDER / "vae.pt"
MDRNN = FOLDER / "mdrnn.pt"
JOURNAL = ".ship-journal.json"  # written once a ship's new files are all staged: they replace the old ones
INCOMING = ".ship-incoming"  # where a ship stages the new files


def finish_interrupted_ship(folder: Path = FOLDER) -> list[str]:
    """Complete a ship that a kill interrupted, so the folder holds one model, never half of two:
    with a journal (every new file was staged), move the staged files still waiting into place;
    without one, drop what a staging cut short (the old files stand). Returns the names moved
    in; [] where nothing was interrupted. Idempotent: a kill while finishing is finished by the
    next call."""
    folder = Path(folder)
    journal, incoming = folder / JOURNAL, folder / INCOMING
    if not journal.is_file():
        if incoming.exists():
            shutil.rmtree(incoming)
        return []
    names = json.loads(journal.read_text())["files"]
    for name in names:
        if (incoming / name).exists():
            os.replace(incoming / name, folder / name)
    journal.unlink()
    shutil.rmtree(incoming, ignore_errors=True)
    return names


def available() -> bool:
    finish_interrupted_ship()
    return VAE.is_file() and MDRNN.is_file()


def tuned_planner(planner: str) -> Path | None:
    """The tuned parameters of ``planner`` for the shipped model, if it was tuned."""
    path = FOLDER / f"{planner}.toml"
    return path if path.is_file() else None
