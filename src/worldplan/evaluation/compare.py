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
from worldplan.files import write_atomic
from worldplan.planning.precision import int8_reduce_range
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
    if result.get("identical", diff == 0 and se == 0):
        return f"{result['b']} and {result['a']} scored the same on every track: no difference passes the gate"
    if result.get("allowed_differences"):
        differs = "; ".join(result["allowed_differences"])
        return f"{result['b']} and {result['a']} were driven differently ({differs}): the gate needs the same env " \
               f"and precision"
    tested = on_test_set(result.get("seeds", []))
    if tested:
        return (f"{len(tested)} of the tracks paired (seed {tested[0]:,} first) are {TEST.describe()}, which only "
                f"report: the gate runs on {VALIDATION.describe()}")
    if tracks < min_tracks:
        return f"the comparison pairs {tracks} tracks; the gate needs {min_tracks}"
    if not (diff > 0 and diff >= min_se * se):
        return (f"{result['b']} - {result['a']} = {diff:+.1f} +- {se:.1f} over {tracks} tracks: "
                f"not {min_se:g} standard errors above {result['a']}")
    return None


IGNORED_ENV = ("renderer",)  # env keys that do not change the game: the renderers draw the same frames


def effective_precision(trial: dict) -> str | None:
    """The precision a trial planned in, int8 told apart by its activations: 7-bit on a CPU
    without AVX-512 VNNI (the flags its ``cpu_summary`` recorded), where the plans differ from 8-bit's."""
    precision, cpu = trial.get("precision"), trial.get("cpu")
    if precision == "int8" and cpu and "[" in cpu:
        flags = frozenset(cpu[cpu.rindex("[") + 1:].rstrip("]").split())
        if int8_reduce_range(flags):
            return "int8 with 7-bit activations"
    return precision


def differences(a: dict, b: dict) -> list[str]:
    """What makes two runs not comparable: each env setting they were driven with that differs
    (where both recorded it), and their planning precisions, as "key: a's against b's"."""
    env_a, env_b = a.get("config", {}).get("env", {}), b.get("config", {}).get("env", {})
    found = [f"env.{key}: {env_a[key]!r} against {env_b[key]!r}" for key in sorted(set(env_a) & set(env_b))
             if key not in IGNORED_ENV and env_a[key] != env_b[key]]
    precisions = [sorted({effective_precision(t) for t in run["trials"]} - {None}) for run in (a, b)]
    if all(precisions) and precisions[0] != precisions[1]:
        found.append(f"precision: {', '.join(precisions[0])} against {', '.join(precisions[1])}")
    return found


def compare(a_path: Path, b_path: Path, save: Path | None = None, table: Path | None = None,
            allow_differences: bool = False, allow_identical: bool = False) -> tuple[dict, str]:
    """(the paired comparison of run b against run a, its Markdown table); with ``save``, both
    compact records and ``A-vs-B.json`` are written there (atomically), with ``table`` the table.
    Raises RecordError for runs that are not comparable: driven with other env settings or in
    another precision (unless ``allow_differences``, and then the comparison records them under
    "allowed_differences"), or whose scores are the same on every track (unless
    ``allow_identical``: a check that a run repeats; the comparison then says "identical" and the
    gate refuses it)."""
    a, b = load_run(Path(a_path)), load_run(Path(b_path))
    differs = differences(a, b)
    if differs and not allow_differences:
        raise RecordError(f"{a['name']} and {b['name']} were driven differently ({'; '.join(differs)}): not "
                          f"comparable (--allow-different compares them and records it)")
    result = paired(a, b)
    if result["identical"] and not allow_identical:
        raise RecordError(f"{a['name']} and {b['name']} scored the same on all {result['tracks']} tracks: the same "
                          f"agent twice, or a setting the planner never reads (--allow-identical checks a run repeats)")
    if differs:
        result["allowed_differences"] = differs
    if save is not None:
        if a["name"] == b["name"]:
            raise RecordError(f"both runs are named {a['name']}: their records would be one file in {save}")
        save = Path(save)
        save.mkdir(parents=True, exist_ok=True)
        for run in (a, b):
            save_record(run, save / f"{run['name']}.json")
        write_atomic(save / f"{a['name']}-vs-{b['name']}.json", (json.dumps(result, indent=1) + "\n").encode())
    text = markdown(result)
    if differs:
        text += "\n\nnot alike, allowed: " + "; ".join(differs)
    if table is not None:
        write_atomic(Path(table), (text + "\n").encode())
    return result, text
