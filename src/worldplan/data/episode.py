"""One episode on disk: a compressed, self-checking, byte-reproducible file.

The file is a zip archive (readable by ``numpy.load`` too) holding ``frames.npy``,
``actions.npy``, ``rewards.npy``, ``terminated.npy``, ``truncated.npy``, ``meta.json`` and, from
format version 2 on, optionally ``labels.npy``: privileged measurements of every frame (true speed,
wheels on the grass, ...; their names in ``meta["label_names"]``) for probes of what the models
know. No trainer reads them. Version 1 files (no labels) stay readable. Members
carry a fixed timestamp, so the same episode always gives the same bytes; zip's CRC-32 per member
catches corruption, the central directory at the end catches truncation, and ``meta.json``'s
``format`` tag tells a foreign file from ours. Files are written under a temporary name, fsynced
and renamed into place, so a file with the final name is always complete.

Layout: ``frames[0]`` is the first settled frame; ``frames[t + 1]`` is what the game showed after
``actions[t]``, which earned ``rewards[t]`` and set ``terminated[t]`` / ``truncated[t]``.
"""

from __future__ import annotations

import contextlib
import io
import json
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from worldplan.files import write_atomic

FORMAT = "worldplan-episode"
VERSION = 2
READABLE_VERSIONS = (1, 2)
FRAME_SIZES = (64, 96)  # env.frame_size: resized or raw
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_ARRAYS = {  # name -> (dtype, trailing shape given the frame size)
    "frames": (np.uint8, lambda s: (s, s, 3)),
    "actions": (np.float32, lambda s: (3,)),
    "rewards": (np.float32, lambda s: ()),
    "terminated": (np.bool_, lambda s: ()),
    "truncated": (np.bool_, lambda s: ()),
}


def episode_file(index: int) -> str:
    """The file name of episode ``index`` in a dataset directory."""
    return f"ep_{index:06d}.npz"


def episode_index(name: str) -> int | None:
    """``'ep_000012.npz'`` -> 12; None for any other name."""
    if name.startswith("ep_") and name.endswith(".npz") and name[3:-4].isdigit():
        return int(name[3:-4])
    return None


class EpisodeFileError(ValueError):
    """An episode file that cannot be used; the message names the file and what is wrong."""

    def __init__(self, path: Path | str, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = Path(path)
        self.reason = reason


@dataclass
class Episode:
    """One recorded episode; T is the number of steps."""

    frames: np.ndarray  # (T + 1, S, S, 3) uint8
    actions: np.ndarray  # (T, 3) float32: steer, gas, brake
    rewards: np.ndarray  # (T,) float32
    terminated: np.ndarray  # (T,) bool
    truncated: np.ndarray  # (T,) bool
    meta: dict[str, Any] = field(default_factory=dict)  # seed, policy, start_tile, score, length, ...
    labels: np.ndarray | None = None  # (T + 1, K) float32 privileged labels of each frame, for probes only

    def __len__(self) -> int:
        return len(self.actions)

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: getattr(self, name) for name in _ARRAYS}


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()


def episode_bytes(episode: Episode) -> bytes:
    """The file content of ``episode``; identical episodes give identical bytes."""
    meta = dict(episode.meta, format=FORMAT, version=VERSION, length=len(episode))
    arrays = episode.arrays()
    if episode.labels is not None:
        arrays["labels"] = episode.labels
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, array in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            archive.writestr(info, _npy_bytes(array))
        info = zipfile.ZipInfo("meta.json", date_time=_ZIP_TIME)
        archive.writestr(info, json.dumps(meta, sort_keys=True, indent=1))
    return buffer.getvalue()


def save_episode(episode: Episode, path: Path) -> None:
    validate(episode, path)
    write_atomic(path, episode_bytes(episode))


def _open(path: Path) -> zipfile.ZipFile:
    try:
        archive = zipfile.ZipFile(path)
    except FileNotFoundError:
        raise EpisodeFileError(path, "file does not exist") from None
    except (zipfile.BadZipFile, OSError) as err:
        raise EpisodeFileError(path, f"not a complete episode file (truncated, corrupt or foreign: {err})") from None
    names = set(archive.namelist())
    if "meta.json" not in names:
        archive.close()
        raise EpisodeFileError(path, "not a worldplan episode (no meta.json)")
    return archive


@contextlib.contextmanager
def _member_errors(path: Path, name: str) -> Iterator[None]:
    """Raise a missing or unreadable zip member ``name`` as EpisodeFileError naming it."""
    try:
        yield
    except KeyError:
        raise EpisodeFileError(path, f"member {name} is missing") from None
    except (zipfile.BadZipFile, zlib.error, OSError) as err:
        raise EpisodeFileError(path, f"member {name} is corrupt ({err})") from None


def _read_member(archive: zipfile.ZipFile, path: Path, name: str) -> bytes:
    with _member_errors(path, name):
        try:
            return archive.read(name)
        except (EOFError, ValueError) as err:
            raise EpisodeFileError(path, f"member {name} is corrupt ({err})") from None


def _read_array(archive: zipfile.ZipFile, path: Path, name: str) -> np.ndarray:
    """Member ``name``.npy as an array; EpisodeFileError where it is missing, corrupt or no array."""
    raw = _read_member(archive, path, f"{name}.npy")
    try:
        return np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, EOFError) as err:
        raise EpisodeFileError(path, f"member {name}.npy is not a valid array ({err})") from None


def _parse_meta(archive: zipfile.ZipFile, path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(_read_member(archive, path, "meta.json"))
    except json.JSONDecodeError as err:
        raise EpisodeFileError(path, f"meta.json is not valid JSON ({err})") from None
    tag = meta.get("format") if isinstance(meta, dict) else None
    if tag != FORMAT:
        raise EpisodeFileError(path, f"not a worldplan episode (format tag {tag!r})")
    if meta.get("version") not in READABLE_VERSIONS:
        raise EpisodeFileError(path, f"episode format version {meta.get('version')!r}, this reader knows "
                                     f"{', '.join(map(str, READABLE_VERSIONS))}")
    if not isinstance(meta.get("length"), int) or meta["length"] < 1:
        raise EpisodeFileError(path, f"meta.json has a bad length {meta.get('length')!r}")
    return meta


def read_meta(path: Path | str) -> dict[str, Any]:
    """The metadata of an episode file, checking the archive's directory and the format tag
    (cheap: the frames are not decompressed)."""
    path = Path(path)
    with _open(path) as archive:
        return _parse_meta(archive, path)


END_KINDS = ("time limit", "lap finished", "left the playfield", "cut short")
_PLAYFIELD_REWARD = -100.0  # the game's reward for the step that leaves the map (it replaces the time penalty)


def episode_end(terminated: bool, truncated: bool, last_reward: float) -> str:
    """How an episode ended, one of :data:`END_KINDS`: the game's time limit (truncated), the
    lap finished or the map left (terminated; the game gives exactly -100 for the step that
    leaves it), or neither (a collection's ``max_steps`` below the time limit)."""
    if terminated:
        return "left the playfield" if last_reward <= _PLAYFIELD_REWARD else "lap finished"
    return "time limit" if truncated else "cut short"


def read_end(path: Path | str) -> str:
    """How the episode in ``path`` ended (:func:`episode_end`), reading only its rewards and end
    flags: cheap, the frames are not decompressed. Raises EpisodeFileError."""
    path = Path(path)
    with _open(path) as archive:
        last = {}
        for name in ("rewards", "terminated", "truncated"):
            array = _read_array(archive, path, name)
            if array.ndim != 1 or not len(array):
                raise EpisodeFileError(path, f"{name} has shape {list(array.shape)}, expected one value a step")
            last[name] = array[-1]
    return episode_end(bool(last["terminated"]), bool(last["truncated"]), float(last["rewards"]))


def validate(episode: Episode, path: Path | str) -> None:
    """Check dtypes and shapes against each other and the metadata, frame size, finite actions and
    rewards, an end only at the last step; raise EpisodeFileError."""
    length = len(episode.actions)
    if episode.frames.ndim != 4:
        raise EpisodeFileError(path, f"frames have shape {episode.frames.shape}, expected (T+1, S, S, 3)")
    size = episode.frames.shape[1]
    for name, (dtype, trailing) in _ARRAYS.items():
        array = getattr(episode, name)
        expected = (length + (name == "frames"),) + trailing(size)
        if array.dtype != dtype or array.shape != expected:
            raise EpisodeFileError(path, f"{name} is {array.dtype}{list(array.shape)}, expected "
                                         f"{np.dtype(dtype)}{list(expected)}")
    if size not in FRAME_SIZES:
        raise EpisodeFileError(path, f"frames are {size}x{size} pixels, expected {' or '.join(map(str, FRAME_SIZES))}")
    for name in ("actions", "rewards"):
        bad = ~np.isfinite(getattr(episode, name))
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            raise EpisodeFileError(path, f"{name} hold {int(bad.sum())} NaN or infinite values (the first at step "
                                         f"{step})")
    if episode.terminated[:-1].any() or episode.truncated[:-1].any():
        raise EpisodeFileError(path, "the episode ends (terminated or truncated) before its last step")
    if "length" in episode.meta and episode.meta["length"] != length:
        raise EpisodeFileError(path, f"meta.json says {episode.meta['length']} steps, the arrays hold {length}")
    if "frame_size" in episode.meta and episode.meta["frame_size"] != size:
        raise EpisodeFileError(path, f"meta.json says frames of {episode.meta['frame_size']} pixels, the file holds "
                                     f"{size}")
    if episode.labels is None and "label_names" in episode.meta:
        raise EpisodeFileError(path, "meta.json names probe labels but the file holds none (member labels.npy is "
                                     "missing)")
    if episode.labels is not None:
        names = episode.meta.get("label_names")
        if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
            raise EpisodeFileError(path, f"labels without a list of their names in meta.json (label_names {names!r})")
        expected = (length + 1, len(names))
        if episode.labels.dtype != np.float32 or episode.labels.shape != expected:
            raise EpisodeFileError(path, f"labels are {episode.labels.dtype}{list(episode.labels.shape)}, expected "
                                         f"float32{list(expected)}")
        if not np.isfinite(episode.labels).all():
            raise EpisodeFileError(path, "labels hold NaN or infinite values")


def _read_labels(archive: zipfile.ZipFile, path: Path) -> np.ndarray | None:
    return _read_array(archive, path, "labels") if "labels.npy" in archive.namelist() else None


def read_labels(path: Path | str) -> np.ndarray | None:
    """The privileged labels (T + 1, K) of an episode file, or None where it has none, reading only
    them (cheap: the frames are not decompressed). For measuring; raises EpisodeFileError."""
    path = Path(path)
    with _open(path) as archive:
        return _read_labels(archive, path)


def _read_frames_header(archive: zipfile.ZipFile, path: Path) -> np.ndarray:
    """A zero-strided stand-in of the frames with their shape and dtype, read from the header alone."""
    with _member_errors(path, "frames.npy"), archive.open("frames.npy") as stream:
        try:
            major, _ = np.lib.format.read_magic(stream)
            read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            shape, _, dtype = read_header(stream)
        except (ValueError, EOFError) as err:
            raise EpisodeFileError(path, f"member frames.npy is not a valid array ({err})") from None
    return np.lib.stride_tricks.as_strided(np.zeros(1, dtype), shape, [0] * len(shape))


def check_episode_file(path: Path | str) -> dict[str, Any]:
    """Every check of :func:`load_episode` but the frames' CRC, cheaply: the small arrays are
    read whole, of the frames only their header (shape, dtype). Returns the metadata."""
    path = Path(path)
    with _open(path) as archive:
        meta = _parse_meta(archive, path)
        arrays = {name: _read_frames_header(archive, path) if name == "frames" else _read_array(archive, path, name)
                  for name in _ARRAYS}
        labels = _read_labels(archive, path)
    validate(Episode(meta=meta, labels=labels, **arrays), path)
    return meta


def load_episode(path: Path | str) -> Episode:
    """Read and fully check one episode file (CRCs, format, shapes); raise EpisodeFileError."""
    path = Path(path)
    with _open(path) as archive:
        meta = _parse_meta(archive, path)
        arrays = {name: _read_array(archive, path, name) for name in _ARRAYS}
        labels = _read_labels(archive, path)
    episode = Episode(meta=meta, labels=labels, **arrays)
    validate(episode, path)
    return episode
