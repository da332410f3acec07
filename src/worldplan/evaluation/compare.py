"""Two benchmark runs on the same tracks, compared track by track (``worldplan compare``).

Each run is a ``worldplan benchmark`` output directory (its ``trials.jsonl``) or a compact record.
Only tracks both runs finished are compared. The table gives per run the mean +- std, median,
tracks below 0 and below 100, tracks where the car stood still for more than 100 steps in a row,
the median ms per decision and the planning precision (it changes the plans: compare runs of one
precision where a claim rests on it), the driving table (tiles, grass, pace, pedals), where each
track's seconds went, then B - A per track: the mean difference +- its standard error, the median
difference and how often B scored higher. Saved, each run becomes one compact JSON record (the
config once; per track seed, score, tiles, steps, ms...), and the comparison ``A-vs-B.json``
beside them, so the table regenerates without driving. The gate (a gain of ``min_se`` standard
errors over at least ``min_tracks`` tracks) is what shipping asks of such a comparison.
"""

from __future__ import annotations

import json
from pathlib import Path

from worldplan.evaluation.records import RecordError, driving_table, load_run, paired, save_record
from worldplan.tracks import TEST, VALIDATION, on_test_set


def markdown(result: dict) -> str:
    """The comparison as Markdown: the runs' table, the driving table, seconds, the paired line."""
    rows = ["| run | tracks | mean +- std | median | < 0 | < 100 | still > 100 steps | ms / decision | precision |",
            "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for key in ("a", "b"):
        s = result[f"{key}_summary"]
        rows.append(f"| {result[key]} | {s['tracks']} | {s['mean']:.1f} +- {s['std']:.1f} | {s['median']:.1f} | "
                    f"{s['below_0']} | {s['below_100']} | {s['still_over_100']} | {s['ms_per_decision']:.1f} | "
                    f"{', '.join(s.get('precisions', ['not recorded']))} |")
    driven = driving_table([(result[key], result[f"{key}_summary"]) for key in ("a", "b")])
    rows += [""] + driven if driven else []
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


def gate_refusal(result: dict, min_tracks: int = 100, min_se: float = 2.0) -> str | None:
    """Why the comparison does not pass the gate (b at least ``min_se`` standard errors of the
    paired difference above a, over at least ``min_tracks`` tracks), or None where it does."""
    diff, se, tracks = result["difference_mean"], result["difference_se"], result["tracks"]
    tested = on_test_set(result.get("seeds", []))
    if tested:
        return (f"{len(tested)} of the tracks paired (seed {tested[0]:,} first) are {TEST.describe()}, which only "
                f"report: the gate runs on {VALIDATION.describe()}")
    if tracks < min_tracks:
        return f"the comparison pairs {tracks} tracks; the gate needs {min_tracks}"
    if not diff >= min_se * se:
        return (f"{result['b']} - {result['a']} = {diff:+.1f} +- {se:.1f} over {tracks} tracks: "
                f"not {min_se:g} standard errors above {result['a']}")
    return None


def compare(a_path: Path, b_path: Path, save: Path | None = None, table: Path | None = None) -> tuple[dict, str]:
    """(the paired comparison of run b against run a, its Markdown table); with ``save``, both
    compact records and ``A-vs-B.json`` are written there, with ``table`` the table. Raises
    RecordError."""
    a, b = load_run(Path(a_path)), load_run(Path(b_path))
    result = paired(a, b)
    if save is not None:
        if a["name"] == b["name"]:
            raise RecordError(f"both runs are named {a['name']}: their records would be one file in {save}")
        save = Path(save)
        save.mkdir(parents=True, exist_ok=True)
        for run in (a, b):
            save_record(run, save / f"{run['name']}.json")
        (save / f"{a['name']}-vs-{b['name']}.json").write_text(json.dumps(result, indent=1) + "\n")
    text = markdown(result)
    if table is not None:
        Path(table).write_text(text + "\n")
    return result, text
