"""Compact records of benchmark runs: what the docs cite, small enough to commit.

A record is one JSON object: the run's name, its config once, the git revision, the model paths
and the sha256 of their bytes (where every trial recorded the same), and per track only what a
table needs (seed, score, tiles, steps, ms per decision, the longest standstill, the steps on the
grass, the speed on the road, the mean gas, the share of steps braking, the steering reversals,
the indices of the tiles it missed (since 2026-12-20),
where the time went). ``load_run`` reads a ``worldplan
benchmark`` output directory or a record file alike, so every table regenerates from committed
records without driving.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from worldplan.files import read_json_lines, write_atomic

TRIAL_FIELDS = ("trial", "seed", "score", "tiles_visited", "track_tiles", "steps", "ms_per_decision_p50",
                "longest_still_steps", "grass_steps", "backwards_steps", "road_speed", "mean_gas", "brake_pct",
                "reversals_per_100", "missed_tiles", "seconds", "precision", "cpu")
PEDALS = ("road_speed", "mean_gas", "brake_pct", "reversals_per_100")  # recorded since 2026-12-17
REQUIRED = ("trial", "seed", "score", "ms_per_decision_p50")  # what every table reads
MODEL_HASHES = ("vae_sha256", "mdrnn_sha256")
PPO_FIELDS = ("ppo", "ppo_frames", "ppo_decisions", "ppo_train_hours")  # a run of a PPO checkpoint (benchmark --ppo)
TIME_PARTS = ("encode", "plan", "sync", "game", "episode")


def complete_trial(trial) -> bool:
    """Whether a record is a finished trial: every reader of trials counts what this counts."""
    return isinstance(trial, dict) and isinstance(trial.get("trial"), int) and not isinstance(trial["trial"], bool) \
        and all(isinstance(trial.get(k), (int, float)) for k in REQUIRED)


def read_trials(path: Path) -> list[dict]:
    """The finished trials of a ``trials.jsonl``, one per trial index (the first, should a file
    made before run directories were locked hold one twice), in file order; lines that are no
    finished trial (torn, garbage, another tool's) are skipped."""
    seen, out = set(), []
    for trial in read_json_lines(path):
        if complete_trial(trial) and trial["trial"] not in seen:
            seen.add(trial["trial"])
            out.append(trial)
    return out


class RecordError(ValueError):
    """A run directory or record that holds no usable trials."""


def _run_hash(lines: list[dict], key: str, path: Path) -> str | None:
    """The model hash every trial recorded; None where some trials predate hashes; a run whose
    trials drove different bytes is no record."""
    values = {t.get(key) for t in lines}
    if len(values - {None}) > 1:
        raise RecordError(f"{path}: its trials drove {len(values - {None})} different files ({key})")
    return None if None in values else values.pop()


def load_run(path: Path | str, name: str | None = None) -> dict:
    """{"name", "config", "git", "vae", "mdrnn", "vae_sha256", "mdrnn_sha256", "trials": [compact
    trial, ...]} from a run directory (its ``trials.jsonl``) or a compact record file; trials
    sorted by index; a hash is None where the trials do not all carry it (older runs). A run of a
    PPO checkpoint also holds :data:`PPO_FIELDS` and ``ppo_sha256``."""
    path = Path(path)
    if path.is_file():
        try:
            record = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise RecordError(f"{path}: not a benchmark record ({err})") from None
        if not isinstance(record, dict) or not isinstance(record.get("trials"), list) or not record["trials"]:
            raise RecordError(f"{path}: not a benchmark record (no trials)")
        if not all(complete_trial(t) for t in record["trials"]):
            raise RecordError(f"{path}: a trial lacks one of {', '.join(REQUIRED)}")
        return record | {"name": name} if name else record
    lines = read_trials(path / "trials.jsonl")
    if not lines:
        raise RecordError(f"{path}: no finished trials")
    trials = sorted(({k: t[k] for k in TRIAL_FIELDS if k in t} for t in lines), key=lambda t: t["trial"])
    first = lines[0]
    ppo = {key: first[key] for key in PPO_FIELDS if key in first}
    if ppo:
        ppo["ppo_sha256"] = _run_hash(lines, "ppo_sha256", path)
    return {"name": name or path.name, "config": first.get("config", {}), "git": first.get("git"),
            "vae": first.get("vae"), "mdrnn": first.get("mdrnn"),
            **{key: _run_hash(lines, key, path) for key in MODEL_HASHES}, **ppo, "trials": trials}


def save_record(run: dict, path: Path) -> Path:
    """Write ``run`` (as :func:`load_run` returns it) as one compact JSON line, atomically: a record
    there before is replaced whole or left as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, (json.dumps(run, separators=(",", ":")) + "\n").encode())
    return path


def seconds_per_track(trials: list[dict]) -> dict[str, float]:
    """Mean seconds per track of each part of an episode ({} for runs that did not time them)."""
    timed = [t["seconds"] for t in trials if "seconds" in t]
    return {p: float(np.mean([s.get(p, 0.0) for s in timed])) for p in TIME_PARTS} if timed else {}


def driving(trials: list[dict]) -> dict:
    """Where the score went (None where the trials did not record it): the mean share of the
    track's tiles driven, the mean steps with all wheels on the grass, the tiles per step on the
    road (all tiles over all steps off the grass: the pace while on the road), the laps: tracks
    with over 95% of their tiles driven, as the game counts a lap; and the means of the trials'
    :data:`PEDALS` (the speed on the road, the gas, the share of steps braking, the steering
    reversals per 100 steps); the tracks with every tile driven (the only way an episode ends before
    its time limit), and the share of the road steps driven the wrong way (heading over 90 degrees
    against the track: driven tiles, which pay nothing), where the trials recorded it."""
    pedals = {key: float(np.mean([t[key] for t in trials])) if all(t.get(key) is not None for t in trials) else None
              for key in PEDALS}
    if not all({"tiles_visited", "track_tiles", "steps", "grass_steps"} <= t.keys() for t in trials):
        return {"tiles_pct": None, "grass_steps": None, "tiles_per_road_step": None, "laps": None,
                "all_tiles": None, "wrong_way_pct": None} | pedals
    tiles = np.array([t["tiles_visited"] for t in trials], dtype=float)
    share = tiles / np.array([t["track_tiles"] for t in trials], dtype=float)
    road = sum(t["steps"] - t["grass_steps"] for t in trials)
    backwards = [t.get("backwards_steps") for t in trials]
    return {"tiles_pct": float(100 * share.mean()), "grass_steps": float(np.mean([t["grass_steps"] for t in trials])),
            "tiles_per_road_step": float(tiles.sum() / road) if road > 0 else None,
            "laps": int((share > 0.95).sum()), "all_tiles": int((share >= 1).sum()),
            "wrong_way_pct": float(100 * sum(backwards) / road) if None not in backwards and road > 0 else None} \
        | pedals


def _pedal_cells(s: dict) -> str:
    """The :data:`PEDALS` cells of a summary, "-" for each it lacks."""
    formats = {"road_speed": "{:.1f}", "mean_gas": "{:.3f}", "brake_pct": "{:.1f}%", "reversals_per_100": "{:.1f}"}
    return " | ".join("-" if s.get(key) is None else formats[key].format(s[key]) for key in PEDALS)


def driving_table(named: list[tuple[str, dict]]) -> list[str]:
    """Markdown lines of :func:`driving`'s numbers, a row per (name, summary) that recorded them
    (none at all if no summary did); "-" where a run did not record its pedals."""
    drove = [(name, s) for name, s in named if s.get("tiles_per_road_step") is not None]
    if not drove:
        return []
    def wrong_way(s: dict) -> str:
        return "-" if s.get("wrong_way_pct") is None else f"{s['wrong_way_pct']:.1f}%"

    return ["| run | tiles driven | steps on the grass | tiles per step on the road | laps (> 95% tiles) "
            "| every tile | road steps the wrong way | speed on the road | mean gas | steps braking "
            "| steering reversals / 100 steps |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"] + [
        f"| {name} | {s['tiles_pct']:.1f}% | {s['grass_steps']:.0f} | {s['tiles_per_road_step']:.3f} | {s['laps']} "
        f"| {s.get('all_tiles', '-')} | {wrong_way(s)} | {_pedal_cells(s)} |" for name, s in drove]


def summarise(trials: list[dict]) -> dict:
    """Mean +- std, median, extremes, tracks below 0 and 100 and at 900 or more, tracks with a
    standstill over 100 steps (None if not recorded), median ms per decision, time per track, the
    planning precisions of the tracks (a run resumed on another CPU may mix them), and
    :func:`driving`'s means."""
    scores = np.array([t["score"] for t in trials], dtype=float)
    still = [t.get("longest_still_steps") for t in trials]
    return driving(trials) | {"tracks": len(scores), "mean": float(scores.mean()), "std": float(scores.std()),
            "median": float(np.median(scores)), "min": float(scores.min()), "max": float(scores.max()),
            "below_0": int((scores < 0).sum()), "below_100": int((scores < 100).sum()),
            "solved": int((scores >= 900).sum()),
            "still_over_100": None if None in still else int(sum(s > 100 for s in still)),
            "ms_per_decision": float(np.median([t["ms_per_decision_p50"] for t in trials])),
            "seconds_per_track": seconds_per_track(trials),
            "precisions": sorted({t.get("precision") or "not recorded" for t in trials})}


def spread(values) -> dict[str, float]:
    """{"mean", "se" (the standard error of the mean; NaN for one value), "median"} of (N,) values:
    the one place the standard error is computed."""
    array = np.asarray(values, dtype=float)
    se = float(array.std(ddof=1) / np.sqrt(len(array))) if len(array) > 1 else float("nan")
    return {"mean": float(array.mean()), "se": se, "median": float(np.median(array))}


def repeated_track(trials: list[dict]) -> int | None:
    """The first seed that ``trials`` list twice (None where each track is there once)."""
    seen: set[int] = set()
    for t in trials:
        if t["seed"] in seen:
            return t["seed"]
        seen.add(t["seed"])
    return None


def paired_trials(a: list[dict], b: list[dict]) -> list[tuple[dict, dict]]:
    """The (a, b) trials of the tracks both drove, in b's order; a ValueError where they share none
    (:func:`paired` refuses a run that lists a track twice)."""
    by_seed = {t["seed"]: t for t in a}
    pairs = [(by_seed[t["seed"]], t) for t in b if t["seed"] in by_seed]
    if not pairs:
        raise ValueError("the two runs share no finished track")
    return pairs


def paired(a: dict, b: dict) -> dict:
    """``b`` against ``a`` on the tracks both finished: each side's summary on those tracks, the
    mean difference per track +- its standard error, the median difference, how often b won,
    whether every track scored the same, and the seeds of the tracks paired (in b's order)."""
    for run in (a, b):
        twice = repeated_track(run["trials"])
        if twice is not None:
            raise RecordError(f"{run['name']} lists track {twice} twice: a pairing takes each track once")
    try:
        pairs = paired_trials(a["trials"], b["trials"])
    except ValueError:
        raise RecordError(f"{a['name']} and {b['name']} share no finished track") from None
    diff = np.array([y["score"] - x["score"] for x, y in pairs])
    first, second = summarise([x for x, _ in pairs]), summarise([y for _, y in pairs])
    gain = spread(diff)
    return {"a": a["name"], "b": b["name"], "tracks": len(pairs), "seeds": [y["seed"] for _, y in pairs],
            "identical": not bool(diff.any()),
            "a_summary": first, "b_summary": second,
            "difference_mean": gain["mean"], "difference_se": gain["se"], "difference_median": gain["median"],
            "b_higher": int((diff > 0).sum()), "ms_ratio": second["ms_per_decision"] / first["ms_per_decision"]}


def score_matrix(runs: list[dict]) -> tuple[np.ndarray, list[int]]:
    """(R runs, T tracks) scores on the tracks every run finished, and those seeds (ascending)."""
    by_seed = [{t["seed"]: t["score"] for t in run["trials"]} for run in runs]
    seeds = sorted(set.intersection(*(set(s) for s in by_seed)))
    if len(seeds) < 2:
        raise RecordError("the runs share fewer than 2 finished tracks")
    return np.array([[s[seed] for seed in seeds] for s in by_seed], dtype=float), seeds


def spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rank correlation along the last axis: a (..., R), b (R,) -> (...); ties broken by order."""
    ra = np.argsort(np.argsort(a, axis=-1), axis=-1).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    ra, rb = ra - ra.mean(-1, keepdims=True), rb - rb.mean()
    return (ra * rb).sum(-1) / np.sqrt((ra ** 2).sum(-1) * (rb ** 2).sum())


def subset_agreement(scores: np.ndarray, sizes: list[int], draws: int = 2000, seed: int = 0) -> dict:
    """How well n of the tracks stand in for all of them. scores (R runs, T tracks); per n in
    ``sizes``, over ``draws`` random sets of n tracks (one set for all runs): the Spearman
    correlation of the set's means with the full means (mean, 10th percentile), and, over the pairs
    of runs whose full paired difference is at least 2 standard errors, how often the set's
    difference has the same sign (mean over pairs, and the closest pair's)."""
    n_runs, n_tracks = scores.shape
    full = scores.mean(1)
    resolved = []
    for i in range(n_runs):
        for j in range(i + 1, n_runs):
            diff = scores[j] - scores[i]
            if abs(diff.mean()) >= 2 * diff.std(ddof=1) / np.sqrt(n_tracks):
                resolved.append((i, j))
    rng = np.random.default_rng(seed)
    rows = []
    for n in sizes:
        if not 1 <= n <= n_tracks:
            raise RecordError(f"a subset of {n} tracks: there are {n_tracks}")
        sets = np.stack([rng.choice(n_tracks, n, replace=False) for _ in range(draws)])  # (D, n)
        means = scores[:, sets].mean(-1).T  # (D, R)
        rho = spearman(means, full) if n_runs > 2 else np.full(draws, np.nan)
        agree = [float(np.mean(np.sign(means[:, j] - means[:, i]) == np.sign(full[j] - full[i])))
                 for i, j in resolved]
        rows.append({"tracks": n, "spearman_mean": float(rho.mean()), "spearman_p10": float(np.quantile(rho, 0.1)),
                     "pair_sign_agreement": float(np.mean(agree)) if agree else None,
                     "closest_pair_sign_agreement": float(min(agree)) if agree else None})
    return {"resolved_pairs": len(resolved), "pairs": n_runs * (n_runs - 1) // 2, "rows": rows}
