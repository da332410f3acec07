"""Two benchmark runs on the same tracks, compared track by track.

    python benchmarks/paired.py runs/value/rhea-value0-seed0 runs/value/rhea-value1-seed0
    python benchmarks/paired.py A B --save benchmarks/results/value --markdown docs/value-table.md

Each argument is a ``worldplan benchmark`` output directory (its ``trials.jsonl``) or a compact
record written by ``--save``. Only tracks both runs finished are compared. Per run: mean +- std,
median, tracks below 0 and below 100, tracks where the car stood still (speed < 1) for more than
100 steps in a row, median ms per decision; then B - A per track: the mean difference +- its
standard error, the median difference and how often B scored higher. ``--save DIR`` writes each
run as one compact JSON file (the config once; per track seed, score, tiles, steps, ms, the
longest standstill and the steps on the grass), so the table regenerates without driving.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FIELDS = ("trial", "seed", "score", "tiles_visited", "track_tiles", "steps", "ms_per_decision_p50",
          "longest_still_steps", "grass_steps", "seconds")


def load(path: Path) -> dict:
    """A run as {"name", "config", "trials": [compact trial, ...]} from a run directory or a
    compact record."""
    path = Path(path)
    if path.is_file():
        return json.loads(path.read_text())
    lines = [json.loads(line) for line in (path / "trials.jsonl").read_text().splitlines() if line.strip()]
    if not lines:
        raise SystemExit(f"{path}: no finished trials")
    trials = sorted(({k: t[k] for k in FIELDS if k in t} for t in lines), key=lambda t: t["trial"])
    return {"name": path.name, "config": lines[0].get("config", {}), "git": lines[0].get("git"),
            "vae": lines[0].get("vae"), "mdrnn": lines[0].get("mdrnn"), "trials": trials}


def seconds_per_track(trials: list[dict]) -> dict:
    """Mean seconds per track of each part of an episode (encode, plan, sync, game, episode)."""
    parts = ("encode", "plan", "sync", "game", "episode")
    timed = [t["seconds"] for t in trials if "seconds" in t]
    return {p: float(np.mean([s.get(p, 0.0) for s in timed])) for p in parts} if timed else {}


def summary(trials: list[dict]) -> dict:
    scores = np.array([t["score"] for t in trials])
    still = [t.get("longest_still_steps") for t in trials]
    return {"seconds_per_track": seconds_per_track(trials), "tracks": len(scores), "mean": float(scores.mean()),
            "std": float(scores.std()),
            "median": float(np.median(scores)), "below_0": int((scores < 0).sum()),
            "below_100": int((scores < 100).sum()),
            "still_over_100": None if None in still else int(sum(s > 100 for s in still)),
            "ms_per_decision": float(np.median([t["ms_per_decision_p50"] for t in trials]))}


def compare(a: dict, b: dict) -> dict:
    by_seed = {t["seed"]: t for t in a["trials"]}
    pairs = [(by_seed[t["seed"]], t) for t in b["trials"] if t["seed"] in by_seed]
    if not pairs:
        raise SystemExit("the two runs share no finished track")
    diff = np.array([y["score"] - x["score"] for x, y in pairs])
    return {"a": a["name"], "b": b["name"], "tracks": len(pairs),
            "a_summary": summary([x for x, _ in pairs]), "b_summary": summary([y for _, y in pairs]),
            "difference_mean": float(diff.mean()),
            "difference_se": float(diff.std(ddof=1) / np.sqrt(len(diff))) if len(diff) > 1 else float("nan"),
            "difference_median": float(np.median(diff)), "b_higher": int((diff > 0).sum()),
            "ms_ratio": summary([y for _, y in pairs])["ms_per_decision"]
            / summary([x for x, _ in pairs])["ms_per_decision"]}


def markdown(result: dict) -> str:
    rows = ["| run | tracks | mean +- std | median | < 0 | < 100 | still > 100 steps | ms / decision |",
            "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    for key in ("a", "b"):
        s = result[f"{key}_summary"]
        rows.append(f"| {result[key]} | {s['tracks']} | {s['mean']:.1f} +- {s['std']:.1f} | {s['median']:.1f} | "
                    f"{s['below_0']} | {s['below_100']} | {s['still_over_100']} | {s['ms_per_decision']:.1f} |")
    rows.append("")
    for key in ("a", "b"):
        t = result[f"{key}_summary"]["seconds_per_track"]
        if t:
            other = t["episode"] - t["plan"] - t["game"] - t["encode"] - t["sync"]
            rows.append(f"{result[key]}: {t['episode']:.1f} s a track: planning {t['plan']:.1f}, game {t['game']:.1f}, "
                        f"encoding {t['encode']:.1f}, syncing {t['sync']:.1f}, other {other:.1f}")
    rows.append("")
    rows.append(f"{result['b']} - {result['a']}, paired over {result['tracks']} tracks: "
                f"{result['difference_mean']:+.1f} +- {result['difference_se']:.1f} (standard error), median "
                f"{result['difference_median']:+.1f}, higher on {result['b_higher']} of {result['tracks']}; "
                f"ms per decision x{result['ms_ratio']:.2f}")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="the reference run (directory or compact record)")
    parser.add_argument("b", type=Path, help="the run compared with it")
    parser.add_argument("--save", type=Path, metavar="DIR", help="write both runs' compact records here")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="also write the table here")
    args = parser.parse_args()
    a, b = load(args.a), load(args.b)
    result = compare(a, b)
    text = markdown(result)
    print(text)
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
        for run in (a, b):
            (args.save / f"{run['name']}.json").write_text(json.dumps(run, indent=None, separators=(",", ":")) + "\n")
        (args.save / f"{a['name']}-vs-{b['name']}.json").write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.save}")
    if args.markdown:
        args.markdown.write_text(text + "\n")


if __name__ == "__main__":
    main()
