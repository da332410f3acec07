"""Two benchmark runs on the same tracks, compared track by track.

    python benchmarks/paired.py runs/value/rhea-value0-seed0 runs/value/rhea-value1-seed0
    python benchmarks/paired.py A B --save benchmarks/results/value --markdown docs/value-table.md

Each argument is a ``worldplan benchmark`` output directory (its ``trials.jsonl``) or a compact
record written by ``--save``. Only tracks both runs finished are compared. Per run: mean +- std,
median, tracks below 0 and below 100, tracks where the car stood still (speed < 1) for more than
100 steps in a row, median ms per decision, the planning precision (int8, bfloat16, float32: it
changes the plans, so compare runs of one precision); then B - A per track: the mean difference +- its
standard error, the median difference and how often B scored higher. ``--save DIR`` writes each
run as one compact JSON file (the config once; per track seed, score, tiles, steps, ms, the
longest standstill, the steps on the grass and the pedals), so the table regenerates without
driving. The driving table gives the tiles, the grass, the pace on the road and, where the
trials recorded them, the speed on the road, the gas, the braking and the steering reversals.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from worldplan.evaluation.records import RecordError, driving_table, load_run, paired, save_record


def markdown(result: dict) -> str:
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="the reference run (directory or compact record)")
    parser.add_argument("b", type=Path, help="the run compared with it")
    parser.add_argument("--save", type=Path, metavar="DIR", help="write both runs' compact records here")
    parser.add_argument("--markdown", type=Path, metavar="FILE", help="also write the table here")
    args = parser.parse_args()
    try:
        a, b = load_run(args.a), load_run(args.b)
        result = paired(a, b)
    except RecordError as err:
        raise SystemExit(str(err)) from None
    text = markdown(result)
    print(text)
    if args.save:
        if a["name"] == b["name"]:
            raise SystemExit(f"both runs are named {a['name']}: their records would be one file in {args.save}")
        args.save.mkdir(parents=True, exist_ok=True)
        for run in (a, b):
            save_record(run, args.save / f"{run['name']}.json")
        (args.save / f"{a['name']}-vs-{b['name']}.json").write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.save}")
    if args.markdown:
        args.markdown.write_text(text + "\n")


if __name__ == "__main__":
    main()
