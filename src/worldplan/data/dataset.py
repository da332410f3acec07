"""Reading datasets: one or more collection directories, checked before they are used.

Opening a :class:`Dataset` checks every episode file's archive directory, format tag and
metadata (cheap); :meth:`Dataset.load` and :meth:`Dataset.verify` also check CRCs, dtypes and
shapes. A bad file raises :class:`~worldplan.data.episode.EpisodeFileError` naming it, or with
``skip_bad=True`` is reported through ``warn`` and left out, so training never meets it later.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from worldplan.config import ConfigError
from worldplan.data.episode import (
    END_KINDS,
    Episode,
    EpisodeFileError,
    episode_index,
    load_episode,
    read_end,
    read_meta,
)


def _stderr(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


@dataclass(frozen=True)
class EpisodeRef:
    path: Path
    meta: dict[str, Any]

    @property
    def length(self) -> int:
        return int(self.meta["length"])


class Dataset:
    """The episodes of one or more dataset directories, in directory then index order."""

    def __init__(self, dirs: Sequence[Path | str], skip_bad: bool = False,
                 warn: Callable[[str], None] = _stderr):
        if not dirs:
            raise ConfigError("no dataset directory given")
        self.skip_bad = skip_bad
        self._warn = warn
        self.skipped: list[EpisodeFileError] = []
        self.episodes: list[EpisodeRef] = []
        for directory in map(Path, dirs):
            if not directory.is_dir():
                raise FileNotFoundError(f"dataset directory {directory} does not exist")
            files = sorted(p for p in directory.glob("ep_*.npz") if episode_index(p.name) is not None)
            if not files:
                raise FileNotFoundError(f"{directory} holds no episode files (ep_*.npz)")
            for path in files:
                try:
                    self.episodes.append(EpisodeRef(path, read_meta(path)))
                except EpisodeFileError as err:
                    self._bad(err)

    def _bad(self, err: EpisodeFileError) -> None:
        if not self.skip_bad:
            raise err
        self.skipped.append(err)
        self._warn(f"skipping {err}")

    def __len__(self) -> int:
        return len(self.episodes)

    def only_policies(self, names: Sequence[str]) -> int:
        """Keep only the episodes that one of the collection policies ``names`` drove (their
        ``meta.policy``); returns how many were left out."""
        before = len(self.episodes)
        self.episodes = [ref for ref in self.episodes if ref.meta.get("policy") in names]
        return before - len(self.episodes)

    @property
    def total_steps(self) -> int:
        return sum(ref.length for ref in self.episodes)

    def load(self, i: int) -> Episode:
        """Episode ``i``, fully checked; raises EpisodeFileError for a bad file."""
        return load_episode(self.episodes[i].path)

    def _good(self, refs: list[EpisodeRef]) -> Iterator[Episode]:
        for ref in refs:
            try:
                yield load_episode(ref.path)
            except EpisodeFileError as err:
                self._bad(err)

    def __iter__(self) -> Iterator[Episode]:
        """Every good episode, one at a time; with ``skip_bad`` a bad one is reported and passed over."""
        return self._good(list(self.episodes))

    def load_many(self, indices: Sequence[int]) -> list[Episode]:
        """Episodes ``indices``, fully checked; with ``skip_bad`` a bad one is reported and left out."""
        return list(self._good([self.episodes[i] for i in indices]))

    def verify(self) -> list[EpisodeFileError]:
        """Fully read every file; drop the bad ones from the dataset (or raise without skip_bad)."""
        good, bad = [], []
        for ref in self.episodes:
            try:
                load_episode(ref.path)
                good.append(ref)
            except EpisodeFileError as err:
                self._bad(err)
                bad.append(err)
        self.episodes = good
        return bad


def summary(dataset: Dataset) -> str:
    """A few lines a person reads after collecting: counts, frames, scores and tiles driven by
    policy, disk size, starts and how the episodes ended."""
    by_policy: dict[str, list[EpisodeRef]] = {}
    for ref in dataset.episodes:
        by_policy.setdefault(str(ref.meta.get("policy")), []).append(ref)
    size = sum(ref.path.stat().st_size for ref in dataset.episodes)
    lines = [f"{len(dataset)} episodes, {dataset.total_steps} steps, {size / 2**20:.1f} MiB on disk"]
    lines.append(f"  {'policy':<14}{'episodes':>9}{'steps':>9}{'mean score':>12}{'min':>9}{'max':>9}"
                 f"{'tiles an episode':>18}")
    for policy in sorted(by_policy):
        refs = by_policy[policy]
        scores = [float(r.meta.get("score", 0.0)) for r in refs]
        tiles = [r.meta["tiles_visited"] for r in refs if "tiles_visited" in r.meta]  # the zoom's start tiles included
        lines.append(f"  {policy:<14}{len(refs):>9}{sum(r.length for r in refs):>9}"
                     f"{sum(scores) / len(scores):>12.1f}{min(scores):>9.1f}{max(scores):>9.1f}"
                     f"{sum(tiles) / len(tiles) if tiles else float('nan'):>18.1f}")
    starts: dict[str, int] = {}
    for ref in dataset.episodes:
        starts[str(ref.meta.get("start"))] = starts.get(str(ref.meta.get("start")), 0) + 1
    lines.append("  starts: " + ", ".join(f"{k} {v}" for k, v in sorted(starts.items())))
    ends = dict.fromkeys(END_KINDS, 0)
    for ref in dataset.episodes:
        ends[read_end(ref.path)] += 1
    lines.append("  ends: " + ", ".join(f"{kind} {n}" for kind, n in ends.items() if n or kind != "cut short"))
    labelled = sum("label_names" in ref.meta for ref in dataset.episodes)
    lines.append(f"  probe labels: {labelled} of {len(dataset)} episodes"
                 + (f" ({', '.join(next(r.meta['label_names'] for r in dataset.episodes if 'label_names' in r.meta))})"
                    if labelled else ""))
    return "\n".join(lines)


def data_id(dataset: Dataset) -> list:
    """What a run was trained on (its directories and episode count), so a resume with other
    data is refused."""
    return sorted({str(ref.path.parent.resolve()) for ref in dataset.episodes}) + [len(dataset)]
