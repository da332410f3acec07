"""Writing files so that a crash or a kill never leaves a partial one under the final name."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

TMP_PREFIX = ".tmp-"


def shown_path(path: Path | str) -> str:
    """``path`` as a record names it: relative to the working directory where it lies inside it (a
    run made in a checkout names ``src/worldplan/pretrained/vae.pt``, not the machine's absolute
    path), else as given."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def sha256_file(path: Path) -> str:
    """The hex sha256 of a file's bytes: which weights a record drove, whatever the file is called."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path``: under a temporary name, fsynced, then renamed into place, so
    ``path`` is either absent, its old content, or complete."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:  # a full disk, an interrupt: leave no partial temporary file behind
        tmp.unlink(missing_ok=True)
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def remove_stale_temporaries(directory: Path, name: str) -> list[Path]:
    """Delete the temporary files a killed :func:`write_atomic` of ``directory/name`` left behind
    (a process killed mid-write cannot clean up after itself); returns what was removed."""
    stale = sorted(Path(directory).glob(f"{TMP_PREFIX}{name}.*"))
    for path in stale:
        path.unlink(missing_ok=True)
    return stale


def write_json_atomic(path: Path, record: dict) -> None:
    """``record`` as indented JSON, written with :func:`write_atomic`."""
    write_atomic(path, (json.dumps(record, indent=2) + "\n").encode())


def read_json_lines(path: Path) -> list[dict]:
    """The records (dicts) of a JSON-lines file written one line at a time; a line cut short by a
    kill, or any line that is not a JSON object, is skipped. A missing file has no records."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):  # anything else is not one of ours
            out.append(record)
    return out


class JsonLinesWriter:
    """Appends one JSON record per line, flushed and fsynced before the next, so a kill loses at
    most the line being written (which :func:`read_json_lines` then skips)."""

    def __init__(self, path: Path):
        self._handle = open(path, "a")

    def add(self, record: dict) -> None:
        self._handle.write(json.dumps(record) + "\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())

    def close(self) -> None:
        self._handle.close()

    def __enter__(self) -> JsonLinesWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
