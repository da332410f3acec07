"""The world model shipped with the package and the planner parameters tuned for it.

``vae.pt`` and ``mdrnn.pt`` (the MDRNN with its value head), ``rhea.toml`` / ``rmhc.toml`` (planner
parameters tuned with NTBEA), ``CARD.md`` (data, training, tests, benchmark) and ``card.json``
(the model's name and numbers). ``play``, ``benchmark``, ``test-model``, ``test-planner`` and
``tune`` use it when no ``--model`` is given. ``benchmarks/recipes/world_model.toml`` trains a
new model from nothing on a 2-core CPU and drives it on 100 random tracks; ``worldplan ship``
puts it here only if it drove better than the model shipped before, which it keeps in
``benchmarks/models/<name>/`` (model1, the first, was made by ``benchmarks/model1/``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

FOLDER = Path(__file__).resolve().parent
VAE = FOLDER / "vae.pt"
MDRNN = FOLDER / "mdrnn.pt"
JOURNAL = ".ship-journal.json"  # written once a ship's new files are all staged: they replace the old ones
INCOMING = ".ship-incoming"  # where a ship stages the new files


def finish_interrupted_ship(folder: Path = FOLDER, clean_staging: bool = False) -> list[str]:
    """Complete a ship that a kill interrupted, so the folder holds one model, never half of two:
    with a journal (every new file was staged), move the staged files still waiting into place and
    check each file against the journal's sha256 (an OSError where one differs: the ship must run
    again). Without a journal the old files stand; ``clean_staging`` (the ship itself, under its
    lock) drops what a staging cut short. Returns the names of the ship it completed ([] where none
    was interrupted). Idempotent, and safe beside a ship that is moving the same files."""
    folder = Path(folder)
    journal, incoming = folder / JOURNAL, folder / INCOMING
    if not journal.is_file():
        if clean_staging and incoming.exists():
            shutil.rmtree(incoming)
        return []
    files = json.loads(journal.read_text())["files"]
    for name in files:
        try:
            os.replace(incoming / name, folder / name)
        except FileNotFoundError:  # moved already (by the ship, or by an earlier finish)
            pass
    wrong = [name for name, digest in files.items()
             if not (folder / name).is_file() or hashlib.sha256((folder / name).read_bytes()).hexdigest() != digest]
    if wrong:
        raise OSError(f"{folder}: an interrupted ship left {wrong[0]} unlike its journal ({JOURNAL}); run the same "
                      f"worldplan ship command again")
    journal.unlink()
    shutil.rmtree(incoming, ignore_errors=True)
    return list(files)


def available() -> bool:
    finish_interrupted_ship()
    return VAE.is_file() and MDRNN.is_file()


def tuned_planner(planner: str) -> Path | None:
    """The tuned parameters of ``planner`` for the shipped model, if it was tuned."""
    path = FOLDER / f"{planner}.toml"
    return path if path.is_file() else None
