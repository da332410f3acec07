"""Writing files so that a crash or a kill never leaves a partial one under the final name, and
one writer per run directory.

JSON-lines files (trials, manifests, tuner evaluations, rounds) follow one rule: a line counts
once its newline is written. A kill mid-write leaves a last line without one: readers skip it,
and the next writer sets it aside in ``NAME.torn`` (kept, not lost) before it appends.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import sys
import time
from pathlib import Path

TMP_PREFIX = ".tmp-"
LOCK = ".worldplan.lock"  # in a run directory while a command writes into it
TORN_SUFFIX = ".torn"


class RunDirectoryBusy(RuntimeError):
    """A second command asked to write into a run directory that another one holds."""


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
    except OSError as err:  # a full disk: no partial temporary file left, and the error names the file
        tmp.unlink(missing_ok=True)
        if err.filename is None:
            raise OSError(err.errno, err.strerror, str(path)) from err
        raise
    except BaseException:  # an interrupt: leave no partial temporary file behind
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


def write_json_atomic(path: Path, record: dict | list, indent: int = 2) -> None:
    """``record`` as indented JSON, written with :func:`write_atomic`."""
    write_atomic(path, (json.dumps(record, indent=indent) + "\n").encode())


def read_json_lines(path: Path) -> list[dict]:
    """The records (dicts) of a JSON-lines file written one line at a time; a last line without its
    newline (cut short by a kill, or still being written) and any line that is not a JSON object
    are skipped. A missing file has no records."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text(errors="replace").split("\n")[:-1]:  # the part after the last newline is torn
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(record, dict):  # anything else is not one of ours
            out.append(record)
    return out


def set_aside_torn_tail(path: Path) -> Path | None:
    """If ``path`` ends in a line without its newline (a write cut short by a kill), move that
    fragment to ``path.torn`` (appended there, one fragment a line) and cut ``path`` back to its
    last newline, so the next record starts a line of its own; returns the ``.torn`` file, or None
    where the file is whole (or absent)."""
    path = Path(path)
    if not path.is_file():
        return None
    data = path.read_bytes()
    if not data or data.endswith(b"\n"):
        return None
    keep = data.rfind(b"\n") + 1  # 0 where the only line is torn
    torn = path.with_name(path.name + TORN_SUFFIX)
    with open(torn, "ab") as handle:
        handle.write(data[keep:] + b"\n")
        handle.flush()
        os.fsync(handle.fileno())
    with open(path, "r+b") as handle:
        handle.truncate(keep)
        os.fsync(handle.fileno())
    return torn


class JsonLinesWriter:
    """Appends one JSON record per line, flushed and fsynced before the next, so a kill loses at
    most the line being written (which :func:`read_json_lines` then skips). A torn last line left
    by an earlier kill is set aside first (:func:`set_aside_torn_tail`) and reported on stderr."""

    def __init__(self, path: Path):
        torn = set_aside_torn_tail(path)
        if torn is not None:
            print(f"warning: {path} ended in a line cut short (a killed run); it is not counted and was moved to "
                  f"{torn}", file=sys.stderr)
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


class RunLock:
    """One writer per run directory: an exclusive OS lock (``flock``) on ``DIR/.worldplan.lock``,
    released when the holder closes it or dies (a kill -9 included), so a stale lock never blocks.
    The file names its holder (pid, host, command, start time) for the refusal message."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.path = self.directory / LOCK
        self._handle = None

    def acquire(self) -> RunLock:
        import fcntl

        self.directory.mkdir(parents=True, exist_ok=True)
        handle = open(self.path, "a+")
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise RunDirectoryBusy(f"{self.directory} is in use by {holder}; wait for it to finish, or use "
                                   f"another --out") from None
        handle.seek(0)
        handle.truncate()
        command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:2]])
        handle.write(f"pid {os.getpid()} on {socket.gethostname()} ({command}, since "
                     f"{time.strftime('%Y-%m-%d %H:%M:%S')})\n")
        handle.flush()
        self._handle = handle
        return self

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing the file drops the flock
            self._handle = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


_held: dict[Path, RunLock] = {}


def hold_run_directory(directory: Path) -> None:
    """Make this process the one writer of ``directory`` until :func:`release_run_directories`
    (or its exit); holding it again from the same process is a no-op. Raises
    :class:`RunDirectoryBusy` naming the holder where another process writes into it."""
    key = Path(directory).resolve()
    if key not in _held:
        _held[key] = RunLock(directory).acquire()


def held_run_directories() -> frozenset[Path]:
    """The run directories this process holds now."""
    return frozenset(_held)


def release_run_directories(keep: frozenset[Path] = frozenset()) -> None:
    """Release every run directory this process holds but those in ``keep`` (the CLI releases,
    at the end of a command, those it took: a command run inside another keeps the outer's)."""
    for key in [k for k in _held if k not in keep]:
        _held.pop(key).release()
