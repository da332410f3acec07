"""The headline table and plots from the runs of benchmarks/headline.sh (thesis table 5.6).

    python benchmarks/headline_table.py                  # reads runs/headline, writes table + plots
    python benchmarks/headline_table.py --runs DIR --out DIR
    python benchmarks/headline_table.py --previous runs/headline-speed   # also an earlier model's rows

Prints a markdown table (mean +- std over the trials each run holds, median, min, max, how many
scored below 0 and at least 900, median ms per decision; with ``--previous`` the earlier model's
mean and trials in a last column) beside the thesis's reference numbers,
and writes ``headline.md``, ``headline.json``, ``headline.png`` (scores per row) and
``horizon.png`` (the horizon sweep) into ``--out``. Rows whose runs do not exist yet are left
out, so it can be rerun while benchmarks are going.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from worldplan.files import read_json_lines
from worldplan.training.figures import save_figure

ROWS = [  # (run directory, label)
    ("rhea-tuned-random", "RHEA, tuned (NTBEA)"),
    ("rmhc-tuned-random", "RMHC, tuned (NTBEA)"),
    ("rhea-preliminary-random", "RHEA, thesis preliminary parameters"),
    ("rmhc-preliminary-random", "RMHC, thesis preliminary parameters"),
    ("thesis-best-random", "RHEA, the thesis's best parameters"),
    ("random_shooting-random", "random shooting, equal compute"),
    ("cem-random", "CEM, equal compute"),
    ("mcts-random", "MCTS, equal compute"),
    ("rhea-tuned-simple", "RHEA, tuned: simple track"),
    ("rmhc-tuned-simple", "RMHC, tuned: simple track"),
    ("rhea-preliminary-simple", "RHEA, preliminary: simple track"),
    ("rmhc-preliminary-simple", "RMHC, preliminary: simple track"),
    ("shift-true-random", "RHEA, thesis's best, shift buffer on (off: the thesis's best row)"),
] + [(f"horizon{h}-random", f"RHEA, thesis's best, horizon {h}") for h in (5, 15, 20, 30)] + [
    (f"repeat{r}-random", f"RHEA, tuned, each action held {r} model step{'s' if r > 1 else ''}") for r in (1, 3)]
SWEEP_DIRS = {h: "thesis-best-random" if h == 10 else f"horizon{h}-random" for h in (5, 10, 15, 20, 30)}

THESIS = [  # thesis table 5.6, random tracks
    ("thesis model M (random data only) + RHEA", "64 +- 5", 64),
    ("DQN", "343 +- 18", 343),
    ("thesis model F (256 units, seq 64) + RHEA", "364 +- 101", 364),
    ("A3C continuous / discrete", "591 +- 45 / 652 +- 10", 652),
    ("thesis model L (512 units, seq 500, N_z 64) + RHEA", "695 +- 13", 695),
    ("World Models (learned controller, real rewards)", "906 +- 21 (100 trials)", 906),
]


def summarise(trials: list[dict]) -> dict:
    scores = np.array([t["score"] for t in trials])
    ms = np.array([t["ms_per_decision_p50"] for t in trials])
    planner = trials[0]["config"]["planner"]
    return {"n": len(scores), "mean": float(scores.mean()), "std": float(scores.std()),
            "median": float(np.median(scores)), "min": float(scores.min()), "max": float(scores.max()),
            "ms_per_decision": float(np.median(ms)), "below_zero": int((scores < 0).sum()),
            "solved": int((scores >= 900).sum()), "planner": planner, "git": trials[0].get("git")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path("runs/headline"))
    parser.add_argument("--out", type=Path, default=None, help="default: the --runs directory")
    parser.add_argument("--previous", type=Path, help="runs of an earlier shipped model (headline.sh with OUT=...): "
                                                      "its mean score per row goes in a column of its own")
    parser.add_argument("--previous-label", default="previous model",
                        help="the heading of that column")
    args = parser.parse_args()
    out = args.out or args.runs
    out.mkdir(parents=True, exist_ok=True)
    found = {}  # run name -> summary; an earlier model's under "previous/" + name
    sources = [(args.runs, "")] + ([(args.previous, "previous/")] if args.previous else [])
    for runs, key in sources:
        for name, label in ROWS:
            path = runs / name / "trials.jsonl"
            trials = read_json_lines(path) if path.is_file() else []
            if trials:
                found[key + name] = {"label": label} | summarise(trials)
    rows = [(name, label, found.get(name), found.get("previous/" + name)) for name, label in ROWS
            if name in found or "previous/" + name in found]
    previous = f" | {args.previous_label}" if args.previous else ""
    lines = ["| method | score | trials | median | min | max | < 0 | >= 900 | ms / decision" + previous + " |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---:"
             + (" | ---" if args.previous else "") + " |"]
    for _name, label, now, before in rows:
        cells = ([f"{now['mean']:.0f} +- {now['std']:.0f}", now["n"], f"{now['median']:.0f}", f"{now['min']:.0f}",
                  f"{now['max']:.0f}", now["below_zero"], now["solved"], f"{now['ms_per_decision']:.1f}"]
                 if now else ["not run"] + [""] * 7)
        if args.previous:
            cells.append(f"{before['mean']:.0f} +- {before['std']:.0f} ({before['n']})" if before else "")
        lines.append(f"| {label} | " + " | ".join(str(c) for c in cells) + " |")
    empty = " |" * (7 + bool(args.previous))  # the cells after the thesis's score
    lines += [f"| {label} | {text} |" + empty for label, text, _ in THESIS]
    table = "\n".join(lines)
    print(table)
    (out / "headline.md").write_text(table + "\n")
    (out / "headline.json").write_text(json.dumps(found, indent=2))

    labels = [label for _, label, _, _ in rows] + [label for label, _, _ in THESIS]
    fig = Figure(figsize=(9, 0.45 * len(labels) + 1))
    ax = fig.add_subplot(1, 1, 1)
    series = [("shipped model", [now for _, _, now, _ in rows], "tab:blue")]
    if args.previous:
        series.append((args.previous_label, [before for _, _, _, before in rows], "lightsteelblue"))
    width = 0.8 / len(series)
    for k, (legend, summaries, colour) in enumerate(series):
        ran = [(i + k * width, r) for i, r in enumerate(summaries) if r]
        ax.barh([at for at, _ in ran], [r["mean"] for _, r in ran], height=width,
                xerr=[r["std"] for _, r in ran], color=colour, label=legend)
    ax.barh(range(len(rows), len(labels)), [v for _, _, v in THESIS], color="tab:gray", label="thesis table 5.6")
    ax.set_yticks([i + (width * (len(series) - 1) / 2 if i < len(rows) else 0) for i in range(len(labels))],
                  labels, fontsize=7)
    ax.invert_yaxis()
    ax.axvline(900, color="tab:green", linestyle="--", linewidth=1)
    ax.set_xlabel("mean score (+- std over the trials)")
    ax.legend(fontsize=7, loc="lower right")
    save_figure(fig, out / "headline.png", dpi=110)

    fig = Figure(figsize=(5, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    swept = False
    for prefix, legend in (("", "shipped model"), ("previous/", args.previous_label)):
        sweep = [(h, found[prefix + d]) for h, d in SWEEP_DIRS.items() if prefix + d in found]
        if sweep:
            swept = True
            ax.errorbar([h for h, _ in sweep], [r["mean"] for _, r in sweep], yerr=[r["std"] for _, r in sweep],
                        marker="o", capsize=3, label=f"{legend} ({sweep[0][1]['n']} random tracks)")
    if swept:
        ax.set_xlabel("horizon (the thesis's best RHEA otherwise)")
        ax.set_ylabel("mean score (+- std)")
        ax.legend(fontsize=7)
        save_figure(fig, out / "horizon.png", dpi=110)
    print(f"wrote {out}/headline.md, headline.json, headline.png" + (", horizon.png" if swept else ""))


if __name__ == "__main__":
    main()
