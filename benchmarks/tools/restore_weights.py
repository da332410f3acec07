"""Put a retired or candidate model's weights back into benchmarks/models/NAME, from git history.

    python benchmarks/tools/restore_weights.py road8-round1      # benchmarks/models/road8-round1/mdrnn.pt
    python benchmarks/tools/restore_weights.py --all             # every model's
    python benchmarks/tools/restore_weights.py --list            # what each folder's weights.json names

Only the shipped model's weights live in the tree (``src/worldplan/pretrained/``). Every other
model keeps its card and planner files in ``benchmarks/models/NAME/`` and, instead of the weights,
``weights.json``: each file's sha256, size, and a commit whose tree holds it (with the path there).
This reads each file from that commit (``git show COMMIT:PATH``), checks its sha256 and writes it
into the folder atomically, where the commands of the docs and cards name it; a file already there
with the right bytes is left as it is. It needs a clone with its history (not ``--depth 1``).
Restored weights are ignored by git (``.gitignore``), so they never go back into the tree.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

from worldplan.files import sha256_file, shown_path

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "benchmarks" / "models"
WEIGHTS = "weights.json"


class RestoreError(Exception):
    """A file could not be restored: nothing of it was written."""


def read_weights(folder: Path) -> dict[str, dict]:
    """``folder/weights.json``: file name -> {sha256, bytes, commit, path}."""
    path = folder / WEIGHTS
    if not path.is_file():
        raise RestoreError(f"{path} does not exist: {folder.name} is not a kept model "
                           f"(those with one: {', '.join(kept_models()) or 'none'})")
    try:
        files = json.loads(path.read_text())["files"]
    except (json.JSONDecodeError, KeyError, UnicodeDecodeError) as err:
        raise RestoreError(f"{path} is not a weights record ({err})") from None
    return files


def kept_models() -> list[str]:
    return sorted(p.parent.name for p in MODELS.glob(f"*/{WEIGHTS}"))


def git_bytes(commit: str, path: str) -> bytes:
    """The bytes of ``path`` in ``commit``'s tree."""
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{path}"], capture_output=True, timeout=300)
    except FileNotFoundError:
        raise RestoreError("git is not installed: the weights come from this clone's history") from None
    if done.returncode != 0:
        why = done.stderr.decode(errors="replace").strip().splitlines()
        raise RestoreError(f"git show {commit}:{path} failed ({why[-1] if why else done.returncode}); "
                           f"a clone with its history is needed (git fetch --unshallow)")
    return done.stdout


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def restore(folder: Path, log=print) -> list[Path]:
    """Every file ``folder/weights.json`` names, from its commit into ``folder``; returns the paths."""
    out = []
    for name, entry in read_weights(folder).items():
        target = folder / name
        if target.is_file() and sha256_file(target) == entry["sha256"]:
            log(f"{shown_path(target)}: already there")
            out.append(target)
            continue
        if entry.get("commit") is None:
            raise RestoreError(f"{folder / WEIGHTS} names no commit for {name}: it was never committed")
        data = git_bytes(entry["commit"], entry["path"])
        if sha256(data) != entry["sha256"] or len(data) != entry["bytes"]:
            raise RestoreError(f"{entry['path']} in {entry['commit']} is not the recorded {name} "
                               f"(sha256 {sha256(data)[:12]}..., recorded {entry['sha256'][:12]}...)")
        partial = folder / f".{name}.partial"
        partial.write_bytes(data)
        os.replace(partial, target)
        log(f"{shown_path(target)}: restored from {entry['commit']} ({len(data) / 1e6:.1f} MB, sha256 checked)")
        out.append(target)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="model folders under benchmarks/models")
    parser.add_argument("--all", action="store_true", help="every kept model")
    parser.add_argument("--list", action="store_true", help="print what each weights.json names, restore nothing")
    args = parser.parse_args(argv)
    names = kept_models() if args.all or args.list else args.names
    if not names:
        parser.error(f"name a model ({', '.join(kept_models())}), or --all")
    try:
        for name in names:
            if args.list:
                for file, entry in read_weights(MODELS / name).items():
                    there = "here" if (MODELS / name / file).is_file() else "not restored"
                    print(f"{name}/{file}: {entry['bytes'] / 1e6:.1f} MB, sha256 {entry['sha256'][:12]}..., "
                          f"commit {entry.get('commit')} ({there})")
            else:
                restore(MODELS / name)
    except RestoreError as err:
        print(f"restore_weights: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
