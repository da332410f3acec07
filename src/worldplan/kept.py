"""Kept models: a retired or candidate model's weights back into ``benchmarks/models/NAME``, from
git history (``worldplan restore-model``).

Only the shipped model's weights live in the tree (``src/worldplan/pretrained/``). Every other
model keeps its card and planner files in ``benchmarks/models/NAME/`` and, instead of the weights,
``weights.json``: each file's sha256, size, and a commit whose tree holds it (with the path there).
:func:`restore` reads each file from that commit (``git show COMMIT:PATH``), checks its sha256 and
writes it into the folder atomically, where the commands of the docs and cards name it; a file
already there with the right bytes is left as it is. It needs a clone with its history (not
``--depth 1``). Restored weights are ignored by git (``.gitignore``), so they never go back into
the tree.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

from worldplan.files import sha256_file, shown_path, write_atomic

MODELS = Path("benchmarks/models")  # under the clone's root, where the commands run
WEIGHTS = "weights.json"


class RestoreError(Exception):
    """A file could not be restored: nothing of it was written."""


def kept_models(models: Path = MODELS) -> list[str]:
    """The folders under ``models`` with a ``weights.json``."""
    return sorted(p.parent.name for p in Path(models).glob(f"*/{WEIGHTS}"))


def read_weights(folder: Path) -> dict[str, dict]:
    """``folder/weights.json``: file name -> {sha256, bytes, commit, path}."""
    path = Path(folder) / WEIGHTS
    if not path.is_file():
        raise RestoreError(f"{path} does not exist: {Path(folder).name} is not a kept model "
                           f"(those with one: {', '.join(kept_models(Path(folder).parent)) or 'none'})")
    try:
        files = json.loads(path.read_text())["files"]
    except (json.JSONDecodeError, KeyError, UnicodeDecodeError) as err:
        raise RestoreError(f"{path} is not a weights record ({err})") from None
    return files


def git_bytes(commit: str, path: str, where: Path) -> bytes:
    """The bytes of ``path`` in ``commit``'s tree, of the clone that holds ``where``."""
    try:
        done = subprocess.run(["git", "-C", str(where), "show", f"{commit}:{path}"], capture_output=True, timeout=300)
    except FileNotFoundError:
        raise RestoreError("git is not installed: the weights come from this clone's history") from None
    if done.returncode != 0:
        why = done.stderr.decode(errors="replace").strip().splitlines()
        raise RestoreError(f"git show {commit}:{path} failed ({why[-1] if why else done.returncode}); "
                           f"a clone with its history is needed (git fetch --unshallow)")
    return done.stdout


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def restore(folder: Path, log=print, clone: Path = Path(".")) -> list[Path]:
    """Every file ``folder/weights.json`` names, from its commit in ``clone``'s history into
    ``folder``; returns the paths."""
    folder, out = Path(folder), []
    for name, entry in read_weights(folder).items():
        target = folder / name
        if target.is_file() and sha256_file(target) == entry["sha256"]:
            log(f"{shown_path(target)}: already there")
            out.append(target)
            continue
        if entry.get("commit") is None:
            raise RestoreError(f"{folder / WEIGHTS} names no commit for {name}: it was never committed")
        data = git_bytes(entry["commit"], entry["path"], clone)
        if sha256(data) != entry["sha256"] or len(data) != entry["bytes"]:
            raise RestoreError(f"{entry['path']} in {entry['commit']} is not the recorded {name} "
                               f"(sha256 {sha256(data)[:12]}..., recorded {entry['sha256'][:12]}...)")
        write_atomic(target, data)
        log(f"{shown_path(target)}: restored from {entry['commit']} ({len(data) / 1e6:.1f} MB, sha256 checked)")
        out.append(target)
    return out


def describe(folder: Path) -> list[str]:
    """One line per file ``folder/weights.json`` names: size, sha256, commit, whether it is here."""
    folder = Path(folder)
    return [f"{folder.name}/{file}: {entry['bytes'] / 1e6:.1f} MB, sha256 {entry['sha256'][:12]}..., commit "
            f"{entry.get('commit')} ({'here' if (folder / file).is_file() else 'not restored'})"
            for file, entry in read_weights(folder).items()]
