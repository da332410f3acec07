"""Compact records of benchmark runs: what the docs cite, small enough to commit.

A record is one JSON object: the run's name, its config once, the git revision and model paths,
and per track only what a table needs (seed, score, tiles, steps, ms per decision, the longest
standstill, the steps on the grass, where the time went). ``load_run`` reads a ``worldplan
benchmark`` output directory or a record file alike, so every table regenerates from committed
records without driving.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from worldplan.files import read_json_lines

TRIAL_FIELDS = ("trial", "seed", "score", "tiles_visited", "track_tiles", "steps", "ms_per_decision_p50",
                "longest_still_steps", "grass_steps", "seconds")
REQUIRED = ("trial", "seed", "score", "ms_per_decision_p50")  # what every table reads
TIME_PARTS = ("encode", "plan", "sync", "game", "episode")


def _complete(trial) -> bool:
    return isinstance(trial, dict) and all(isinstance(trial.get(k), (int, float)) for k in REQUIRED)


class RecordError(ValueError):
    """A run directory or record that holds no usable trials."""


def load_run(path: Path | str, name: str | None = None) -> dict:
    """{"name", "config", "git", "vae", "mdrnn", "trials": [compact trial, ...]} from a run
    directory (its ``trials.jsonl``) or a compact record file; trials sorted by index."""
    path = Path(path)
    if path.is_file():
        try:
            record = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise RecordError(f"{path}: not a benchmark record ({err})") from None
        if not isinstance(record, dict) or not isinstance(record.get("trials"), list) or not record["trials"]:
            raise RecordError(f"{path}: not a benchmark record (no trials)")
        if not all(_complete(t) for t in record["trials"]):
            raise RecordError(f"{path}: a trial lacks one of {', '.join(REQUIRED)}")
        return record | {"name": name} if name else record
    lines = [t for t in read_json_lines(path / "trials.jsonl") if _complete(t)]
    if not lines:
        raise RecordError(f"{path}: no finished trials")
    trials = sorted(({k: t[k] for k in TRIAL_FIELDS if k in t} for t in lines), key=lambda t: t["trial"])
    first = lines[0]
    return {"name": name or path.name, "config": first.get("config", {}), "git": first.get("git"),
            "vae": first.get("vae"), "mdrnn": first.get("mdrnn"), "trials": trials}


def save_record(run: dict, path: Path) -> Path:
    """Write ``run`` (as :func:`load_run` returns it) as one compact JSON line."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(run, separators=(",", ":")) + "\n")
    return path


def seconds_per_track(trials: list[dict]) -> dict[str, float]:
    """Mean seconds per track of each part of an episode ({} for runs that did not time them)."""
    timed = [t["seconds"] for t in trials if "seconds" in t]
    return {p: float(np.mean([s.get(p, 0.0) for s in timed])) for p in TIME_PARTS} if timed else {}


def summarise(trials: list[dict]) -> dict:
    """Mean +- std, median, extremes, tracks below 0 and 100 and at 900 or more, tracks with a
    standstill over 100 steps (None if not recorded), median ms per decision, time per track."""
    scores = np.array([t["score"] for t in trials], dtype=float)
    still = [t.get("longest_still_steps") for t in trials]
    return {"tracks": len(scores), "mean": float(scores.mean()), "std": float(scores.std()),
            "median": float(np.median(scores)), "min": float(scores.min()), "max": float(scores.max()),
            "below_0": int((scores < 0).sum()), "below_100": int((scores < 100).sum()),
            "solved": int((scores >= 900).sum()),
            "still_over_100": None if None in still else int(sum(s > 100 for s in still)),
            "ms_per_decision": float(np.median([t["ms_per_decision_p50"] for t in trials])),
            "seconds_per_track": seconds_per_track(trials)}


def paired(a: dict, b: dict) -> dict:
    """``b`` against ``a`` on the tracks both finished: each side's summary on those tracks, the
    mean difference per track +- its standard error, the median difference, how often b won."""
    by_seed = {t["seed"]: t for t in a["trials"]}
    pairs = [(by_seed[t["seed"]], t) for t in b["trials"] if t["seed"] in by_seed]
    if not pairs:
        raise RecordError(f"{a['name']} and {b['name']} share no finished track")
    diff = np.array([y["score"] - x["score"] for x, y in pairs])
    first, second = summarise([x for x, _ in pairs]), summarise([y for _, y in pairs])
    return {"a": a["name"], "b": b["name"], "tracks": len(pairs), "a_summary": first, "b_summary": second,
            "difference_mean": float(diff.mean()),
            "difference_se": float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan"),
            "difference_median": float(np.median(diff)), "b_higher": int((diff > 0).sum()),
            "ms_ratio": second["ms_per_decision"] / first["ms_per_decision"]}
