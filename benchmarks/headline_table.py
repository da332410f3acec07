"""The headline table and plots (thesis table 5.6) from benchmark runs or their committed records.

    python benchmarks/headline_table.py                          # live runs under runs/
    python benchmarks/headline_table.py --runs benchmarks/results --out /tmp/table   # committed records only
    python benchmarks/headline_table.py --save benchmarks/results  # write compact records of the live runs
    python benchmarks/headline_table.py --previous runs/headline-speed   # also an earlier model's rows

Each row is a run of ``benchmarks/recipes/headline.toml`` (``headline/<row>-<tracks>``),
``benchmarks/recipes/world_model.toml`` (``road8/...``, ``model2/...``) or ``benchmarks/recipes/model1_value.toml``
(``value/...``) under ``--runs``: a ``worldplan benchmark`` output directory or a compact record
``<path>.json`` (``worldplan.evaluation.records``), the first of a row's paths that exists,
labelled with the world model it drove (``model_of``). Prints a markdown table (mean +- std over
the trials each run holds, median, min, max, how many scored below 0 and at least 900, median ms per decision; with
``--previous`` the earlier model's mean and trials in a last column) beside the thesis's reference
numbers, and writes ``headline.md``, ``headline.json``, ``headline.png`` (scores per row) and
``horizon.png`` (the horizon sweeps) into ``--out``. Rows whose runs do not exist are left out, so
it can be rerun while benchmarks are going.
"""

from __future__ import annotations

import argparse
import json
from functools import cache
from pathlib import Path

from matplotlib.figure import Figure

from worldplan.evaluation.records import RecordError, load_run, save_record, summarise
from worldplan.files import sha256_file
from worldplan.training.figures import save_figure

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "src" / "worldplan" / "pretrained"
VALUE = "value/rhea-value0.1"
SHIPPED_ROW = "RHEA, tuned (NTBEA), with the learned value (w 0.1), brake capped at 0.3, int8"
BEFORE_ROW = "the same planner, int8, the model shipped before"
BEFORE_FLOAT32_ROW = "the same planner, float32, the model shipped before"
UNCAPPED_ROW = "RHEA, tuned, with the learned value (w 0.1), brake up to 1, float32 (its planner before the cap)"
MODEL2_ROW = "RHEA, tuned, with the learned value (w 0.1), brake up to 1, float32 (shipped before road8)"
VALUE_ROW = "RHEA, tuned, with the learned value (w 0.1)"  # model1's value study
NO_VALUE_ROW = "RHEA, tuned, without the value (w 0)"
ROWS = [  # (label, paths under --runs: the first that exists)
    (SHIPPED_ROW, ("headline/rhea-tuned-random", "road8-round1/road8-round1-int8")),
    (BEFORE_ROW, ("road8-round1/shipped-int8",)),
    (BEFORE_FLOAT32_ROW, ("road8/road8-brake_cap0.3-seed0",)),
    (UNCAPPED_ROW, ("road8/road8-rhea-seed0",)),
    (MODEL2_ROW, ("model2/model2-rhea-seed0",)),
    (VALUE_ROW, (f"{VALUE}-seed0",)),
    (NO_VALUE_ROW, ("value/rhea-value0-seed0",)),
    ("RMHC, tuned (NTBEA)", ("headline/rmhc-tuned-random",)),
    ("RHEA, thesis preliminary parameters", ("headline/rhea-preliminary-random",)),
    ("RMHC, thesis preliminary parameters", ("headline/rmhc-preliminary-random",)),
    ("RHEA, the thesis's best parameters", ("headline/thesis-best-random",)),
    ("random shooting, equal compute", ("headline/random_shooting-random",)),
    ("CEM, equal compute", ("headline/cem-random",)),
    ("MCTS, equal compute", ("headline/mcts-random",)),
    ("RHEA, tuned: simple track", ("headline/rhea-tuned-simple",)),
    ("RMHC, tuned: simple track", ("headline/rmhc-tuned-simple",)),
    ("RHEA, preliminary: simple track", ("headline/rhea-preliminary-simple",)),
    ("RMHC, preliminary: simple track", ("headline/rmhc-preliminary-simple",)),
    ("RHEA, thesis's best, shift buffer on (off: the thesis's best row)", ("headline/shift-true-random",)),
] + [(f"RHEA, thesis's best, horizon {h}", (f"headline/horizon{h}-random",)) for h in (5, 15, 20, 30)] + [
    (f"RHEA, tuned, with the value, horizon {h}", (f"{VALUE}-h{h}-seed0",)) for h in (5, 10, 20)] + [
    (f"RHEA, tuned, each action held {r} model step{'s' if r > 1 else ''}", (f"headline/repeat{r}-random",))
    for r in (1, 3)]
# rows that must (not) plan with the value
VALUED = {SHIPPED_ROW: True, BEFORE_ROW: True, BEFORE_FLOAT32_ROW: True, UNCAPPED_ROW: True, MODEL2_ROW: True,
          VALUE_ROW: True, NO_VALUE_ROW: False}
SWEEPS = {  # legend -> {horizon: row label}
    "the thesis's best RHEA": {h: f"RHEA, thesis's best, horizon {h}" for h in (5, 15, 20, 30)}
    | {10: "RHEA, the thesis's best parameters"},
    "tuned RHEA with the value": {h: VALUE_ROW if h == 15 else f"RHEA, tuned, with the value, horizon {h}"
                                  for h in (5, 10, 15, 20)},
}

THESIS = [  # thesis table 5.6, random tracks
    ("thesis model M (random data only) + RHEA", "64 +- 5", 64),
    ("DQN", "343 +- 18", 343),
    ("thesis model F (256 units, seq 64) + RHEA", "364 +- 101", 364),
    ("A3C continuous / discrete", "591 +- 45 / 652 +- 10", 652),
    ("thesis model L (512 units, seq 500, N_z 64) + RHEA", "695 +- 13", 695),
    ("World Models (learned controller, real rewards)", "906 +- 21 (100 trials)", 906),
]


def model_of(run: dict, shipped: Path = SHIPPED, models: Path = ROOT / "benchmarks" / "models") -> str:
    """The world model a run drove: by the sha256 of its MDRNN, else of its VAE, where its trials
    carry them (models may share a VAE: model3 drives model2's), else by the folder its VAE path
    names, each model named by its folder under ``models`` (the shipped one by the name in its
    card.json, marked shipped). Records from before the benchmark hashed its models that name the
    shipped folder drove model1, shipped until then."""
    names = _model_names(shipped, models)
    for key in ("mdrnn_sha256", "vae_sha256"):
        if run.get(key):
            return names.get(run[key], "an unknown model")
    folder = Path(str(run.get("vae") or "")).parent
    if folder.parent.name == "models":
        digest = _kept_weights(models / folder.name).get("vae.pt")
        return names.get(digest, folder.name) if digest else folder.name
    return "model1" if folder.parts[-3:] == ("src", "worldplan", "pretrained") else str(folder)


def _kept_weights(folder: Path) -> dict[str, str]:
    """{file name: sha256} of a kept model's weights: from its weights.json (the weights are out of
    the tree), else from the files themselves."""
    record = folder / "weights.json"
    if record.is_file():
        return {name: entry["sha256"] for name, entry in json.loads(record.read_text())["files"].items()}
    return {name: sha256_file(folder / name) for name in ("vae.pt", "mdrnn.pt") if (folder / name).is_file()}


@cache
def _model_names(shipped: Path, models: Path) -> dict[str, str]:
    """{sha256 of a VAE or an MDRNN: its model's name} for the kept models and the shipped one (a
    file that several kept models share names the first of them by folder: model2's VAE, which
    model3 drives too, is model2's; their MDRNNs tell them apart)."""
    names: dict[str, str] = {}
    for folder in sorted(p for p in models.iterdir() if p.is_dir()) if models.is_dir() else []:
        for digest in _kept_weights(folder).values():
            names.setdefault(digest, folder.name)
    card = shipped / "card.json"
    name = json.loads(card.read_text()).get("name", "the model") if card.is_file() else "the model"
    for part in ("vae.pt", "mdrnn.pt"):
        if (shipped / part).is_file():
            names[sha256_file(shipped / part)] = f"{name} (shipped)"
    return names


def plans_with_value(run: dict) -> bool:
    return float(run["config"].get("planner", {}).get("value_weight", 0.0)) > 0


def find(runs: Path, label: str, paths: tuple[str, ...]) -> tuple[str, dict] | None:
    """(path, run) of the first of a row's runs that exists under ``runs`` (directory or compact
    record) and, for the rows about the value, planned with it (or without) as the label says."""
    for path in paths:  # under runs/ as the recipes lay them out, or a headline recipe OUT directory's rows
        name = Path(path).name
        for candidate in (runs / path, runs / f"{path}.json", runs / name, runs / f"{name}.json"):
            if candidate.exists():
                try:
                    run = load_run(candidate, name=Path(path).name)
                except RecordError:
                    continue
                if label in VALUED and plans_with_value(run) != VALUED[label]:
                    continue  # e.g. a headline run from before the value was shipped
                return path, run
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=Path("runs"),
                        help="where the rows' runs or records are (headline/..., value/...)")
    parser.add_argument("--out", type=Path, default=None, help="default: RUNS/headline")
    parser.add_argument("--save", type=Path, metavar="DIR",
                        help="write each row's compact record to DIR/<path>.json (commit them: benchmarks/results)")
    parser.add_argument("--previous", type=Path, help="runs of an earlier shipped model (the headline recipe with "
                                                      "--var OUT=DIR, or a --save directory): its mean score per row "
                                                      "goes in a column of its own")
    parser.add_argument("--previous-label", default="previous model",
                        help="the heading of that column")
    args = parser.parse_args()
    out = args.out or args.runs / "headline"
    out.mkdir(parents=True, exist_ok=True)
    found = {}  # label -> summary; an earlier model's under "previous/" + label
    sources = [(args.runs, "")] + ([(args.previous, "previous/")] if args.previous else [])
    for runs, key in sources:
        for label, paths in ROWS:
            hit = find(runs, label, paths)
            if hit is None:
                continue
            path, run = hit
            found[key + label] = {"run": path, "git": run.get("git"), "model": model_of(run)} | summarise(run["trials"])
            if args.save and not key:
                save_record(run, args.save / f"{path}.json")
    rows = [(label, found.get(label), found.get("previous/" + label)) for label, _ in ROWS
            if label in found or "previous/" + label in found]
    previous = f" | {args.previous_label}" if args.previous else ""
    lines = ["| method | score | trials | median | min | max | < 0 | >= 900 | ms / decision" + previous + " |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---:"
             + (" | ---" if args.previous else "") + " |"]
    for label, now, before in rows:
        cells = ([f"{now['mean']:.0f} +- {now['std']:.0f}", now["tracks"], f"{now['median']:.0f}", f"{now['min']:.0f}",
                  f"{now['max']:.0f}", now["below_0"], now["solved"], f"{now['ms_per_decision']:.1f}"]
                 if now else ["not run"] + [""] * 7)
        if args.previous:
            cells.append(f"{before['mean']:.0f} +- {before['std']:.0f} ({before['tracks']})" if before else "")
        model = (now or before)["model"]
        lines.append(f"| {model}: {label} | " + " | ".join(str(c) for c in cells) + " |")
    empty = " |" * (7 + bool(args.previous))  # the cells after the thesis's score
    lines += [f"| {label} | {text} |" + empty for label, text, _ in THESIS]
    table = "\n".join(lines)
    print(table)
    (out / "headline.md").write_text(table + "\n")
    (out / "headline.json").write_text(json.dumps(found, indent=2))

    labels = [f"{(now or before)['model']}: {label}" for label, now, before in rows] + [label for label, _, _ in THESIS]
    fig = Figure(figsize=(9, 0.45 * len(labels) + 1))
    ax = fig.add_subplot(1, 1, 1)
    series = [("shipped model", [now for _, now, _ in rows], "tab:blue")]
    if args.previous:
        series.append((args.previous_label, [before for _, _, before in rows], "lightsteelblue"))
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

    fig = Figure(figsize=(5.5, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    swept = False
    for prefix, model in (("", "shipped model"), ("previous/", args.previous_label)):
        for legend, points in SWEEPS.items():
            sweep = [(h, found[prefix + label]) for h, label in sorted(points.items()) if prefix + label in found]
            if len(sweep) > 1:
                swept = True
                ax.errorbar([h for h, _ in sweep], [r["mean"] for _, r in sweep],
                            yerr=[r["std"] / r["tracks"] ** 0.5 for _, r in sweep], marker="o", capsize=3,
                            label=f"{legend}, {model} ({min(r['tracks'] for _, r in sweep)}+ tracks)")
    if swept:
        ax.set_xlabel("horizon (genes)")
        ax.set_ylabel("mean score (+- standard error)")
        ax.legend(fontsize=7)
        save_figure(fig, out / "horizon.png", dpi=110)
    print(f"wrote {out}/headline.md, headline.json, headline.png" + (", horizon.png" if swept else ""))
    if args.save:
        print(f"wrote the rows' records under {args.save}")


if __name__ == "__main__":
    main()
