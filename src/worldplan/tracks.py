"""The three sets of tracks every score is measured on, and the one rule that keeps them apart.

A track is a seed of ``CarRacing-v3``: the same seed lays the same road.

- ``SELECTION`` (8000-8019): where candidates are chosen (a recipe's ``select`` stage,
  ``iterate``'s rounds kept or dropped, a tuner's comparison of settings).
- ``VALIDATION`` (0-99): the gate (``worldplan compare --min-tracks/--min-se``, ``worldplan ship``)
  and the figures the docs compare models by.
- ``TEST`` (9,000,000-9,000,099): only to report. No data is collected on it, no tuner drives it,
  no selection, gate or ship reads it, so no number on it was ever chosen by its score there.

:func:`refuse_test_tracks` is that rule: every path that learns, tunes, selects or gates calls it
with the seeds it is about to use and raises :class:`TestTrackError` (a one-line refusal) when
any of them is a test track. Benchmarking and comparing without a gate may drive and read them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


@dataclass(frozen=True)
class TrackSet:
    name: str
    first: int  # the first seed
    count: int  # seeds first .. first + count - 1

    @property
    def last(self) -> int:
        return self.first + self.count - 1

    def __contains__(self, seed: object) -> bool:
        return isinstance(seed, int) and not isinstance(seed, bool) and self.first <= seed <= self.last

    def seeds(self) -> range:
        return range(self.first, self.first + self.count)

    def describe(self) -> str:
        return f"the {self.name} tracks ({self.first:,}-{self.last:,})"


SELECTION = TrackSet("selection", 8000, 20)
VALIDATION = TrackSet("validation", 0, 100)
TEST = TrackSet("test", 9_000_000, 100)


class TestTrackError(ValueError):
    """A use of a test track that only reporting may make."""

    __test__ = False  # not a pytest test class


def on_test_set(seeds: Iterable[int]) -> list[int]:
    """The seeds of ``seeds`` that are test tracks, ascending."""
    return sorted({s for s in seeds if s in TEST})


def overlaps_test(first: int, count: int) -> bool:
    """Whether the seeds ``first .. first + count - 1`` include a test track (no loop over them)."""
    return count > 0 and first <= TEST.last and first + count - 1 >= TEST.first


def refuse_test_tracks(seeds: Iterable[int], use: str) -> None:
    """Raise :class:`TestTrackError` when any of ``seeds`` is a test track; ``use`` says what they
    were to be used for ("collecting data", "the gate", ...)."""
    hits = on_test_set(seeds)
    if hits:
        raise TestTrackError(f"{len(hits)} of the tracks for {use} (seed {hits[0]:,} first) are {TEST.describe()}, "
                             f"which only report: choose other seeds")


def refuse_test_range(first: int, count: int, use: str) -> None:
    """:func:`refuse_test_tracks` for the seeds ``first .. first + count - 1``."""
    if overlaps_test(first, count):
        refuse_test_tracks(range(max(first, TEST.first), min(first + count, TEST.last + 1)), use)
