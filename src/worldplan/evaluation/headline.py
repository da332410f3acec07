"""The headline table and plots (thesis table 5.6) from committed records, and the README's table.

``worldplan headline`` reads a manifest (``benchmarks/manifests/headline.toml``: the rows in order,
each a label, the runs that hold its validation figure (tracks 0-99) and, where it was driven
there, the runs that hold its test-track figure (9,000,000-9,000,099); the published rows, each
with its source; the sweeps and the frames curve's points) and fills each row from the first of
its runs that exists under ``--runs``: a ``worldplan benchmark`` output directory or a compact
record ``<run>.json`` (:mod:`worldplan.evaluation.records`), labelled with the world model it
drove (:func:`model_of`). A row or point whose runs hold no record is an error
(:class:`MissingRecord`), unless asked for a partial table (``--partial``, while benchmarks are
going), which names what it left out. A manifest that names the records' index at its top
(``index = "index.json"``, under ``--runs``: :mod:`worldplan.evaluation.results_index`) reads only
records that index holds, with the sha256 it holds: any other is a one-line error naming the record
and the command that writes the index again. It prints a Markdown table (mean +- std over the
trials each run holds, median, min, max, how many scored below 0 and at least 900, median ms per decision, the
test tracks' mean; with an earlier model's runs, its mean and trials in a last column) beside the
published numbers, and writes ``headline.md``, ``headline.json``, ``headline.png`` (scores per
row), ``horizon.png`` (the sweeps) and ``frames.png`` with ``frames.json`` (score against the real
frames each model learned from, expert data against random data only and PPO's checkpoints, on
the validation and on the selection tracks). With ``--readme``, the rows marked ``readme = true`` go into the README
between :data:`README_BEGIN` and :data:`README_END` (:func:`write_readme`); a test fails when the
README differs from what the records write.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from worldplan import pretrained
from worldplan.config import ConfigError, read_config_text
from worldplan.data.lineage import model_lineage, totals
from worldplan.evaluation.compare import effective_precision
from worldplan.evaluation.records import RecordError, load_run, save_record, spread, summarise
from worldplan.evaluation.results_index import REFRESH, indexed_files
from worldplan.files import sha256_file, write_atomic, write_json_atomic
from worldplan.models.world_model import PART_FILES
from worldplan.tracks import TEST, VALIDATION, on_test_set
from worldplan.training.figures import save_figure

MANIFEST = Path("benchmarks/manifests/headline.toml")
KEPT_MODELS = Path("benchmarks/models")
README_BEGIN = ("<!-- headline: written by `worldplan headline --readme README.md` from the records that "
                "benchmarks/manifests/headline.toml names; edit those, not this table -->")
README_END = "<!-- headline: end -->"


class MissingRecord(ConfigError):
    """A manifest row or point whose runs hold no record."""


@dataclass(frozen=True)
class Row:
    label: str
    runs: tuple[str, ...]  # paths under --runs, the first that exists fills the row (its validation figure)
    value: bool | None = None  # only a run that planned with (True) or without (False) the value
    test: tuple[str, ...] = ()  # the same agent on the test tracks, where it was driven there
    readme: bool = False  # the row is in the README's table
    model: str | None = None  # what drove, where no world model names it (the expert driver)
    lineage: bool = False  # the label begins with what the model learned from, read from its lineage


@dataclass(frozen=True)
class ThesisRow:
    """A published number: the thesis's or a paper's, on its own tracks and protocol."""

    label: str
    score: str  # as its source prints it
    mean: float  # for the plot
    source: str  # where it is published
    readme: bool = False


@dataclass(frozen=True)
class Sweep:
    legend: str
    x: tuple[float, ...]  # the horizon in genes
    rows: tuple[str, ...]  # the row label of each point


DATA = {"expert": "expert data (a driver that reads the simulator)", "random": "random data only",
        "ppo": "PPO (stable-baselines3), model-free"}
TRACKS = {"benchmark": "the benchmark's random tracks", "selection": "the 20 selection tracks (8000-8019)"}


@dataclass(frozen=True)
class Point:
    label: str  # the model
    data: str  # a key of DATA: what the model (and every model it was fine-tuned from) learned from
    frames: int  # the real frames behind it: its own data and that of every model it was fine-tuned from
    tracks: str  # a key of TRACKS: the panel it goes in
    runs: tuple[str, ...]  # as Row.runs


@dataclass(frozen=True)
class Manifest:
    rows: tuple[Row, ...]
    thesis: tuple[ThesisRow, ...]
    sweeps: tuple[Sweep, ...]
    points: tuple[Point, ...] = ()
    index: str | None = None  # the index of the records under --runs (relative to it) that every record read must be in


def _check_keys(table: dict, allowed: set[str], needed: set[str], where: str) -> None:
    unknown, missing = sorted(set(table) - allowed), sorted(needed - set(table))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(allowed))})")
    if missing:
        raise ConfigError(f"{where}: {missing[0]!r} is missing")


def load_manifest(path: Path = MANIFEST) -> Manifest:
    """The manifest at ``path``, every key checked (a ConfigError in one line naming what is wrong)."""
    try:
        data = tomllib.loads(read_config_text(Path(path)))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path} is not valid TOML: {err}") from None
    _check_keys(data, {"row", "thesis", "sweep", "point", "index"}, {"row"}, str(path))
    if "index" in data and (not isinstance(data["index"], str) or not data["index"]):
        raise ConfigError(f"{path}: index must be the path of the records' index under --runs (\"index.json\")")
    rows = []
    for i, table in enumerate(data["row"]):
        where = f"{path} row {i + 1}"
        _check_keys(table, {"label", "runs", "value", "test", "readme", "model", "lineage"}, {"label"}, where)
        if "runs" not in table and "test" not in table:
            raise ConfigError(f"{where}: give runs (tracks 0-99), test (the test tracks) or both")
        if "runs" in table:
            _check_runs(table["runs"], where)
        if "test" in table:
            _check_runs(table["test"], where + " test")
        for key in ("value", "readme", "lineage"):
            if key in table and not isinstance(table[key], bool):
                raise ConfigError(f"{where}: {key} must be true or false")
        rows.append(Row(str(table["label"]), tuple(table.get("runs", ())), table.get("value"),
                        tuple(table.get("test", ())),
                        table.get("readme", False), table.get("model"), table.get("lineage", False)))
    labels = [r.label for r in rows]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise ConfigError(f"{path}: two rows are labelled {twice[0]!r}")
    thesis = []
    for i, table in enumerate(data.get("thesis", [])):
        where = f"{path} thesis row {i + 1}"
        _check_keys(table, {"label", "score", "mean", "source", "readme"}, {"label", "score", "mean", "source"}, where)
        if "readme" in table and not isinstance(table["readme"], bool):
            raise ConfigError(f"{where}: readme must be true or false")
        thesis.append(ThesisRow(str(table["label"]), str(table["score"]), float(table["mean"]), str(table["source"]),
                                table.get("readme", False)))
    sweeps = []
    for i, table in enumerate(data.get("sweep", [])):
        where = f"{path} sweep {i + 1}"
        _check_keys(table, {"legend", "x", "rows"}, {"legend", "x", "rows"}, where)
        if len(table["x"]) != len(table["rows"]):
            raise ConfigError(f"{where}: x and rows differ in length")
        unknown = [label for label in table["rows"] if label not in labels]
        if unknown:
            raise ConfigError(f"{where}: {unknown[0]!r} is not a row")
        sweeps.append(Sweep(str(table["legend"]), tuple(float(x) for x in table["x"]), tuple(table["rows"])))
    points = []
    for i, table in enumerate(data.get("point", [])):
        where = f"{path} point {i + 1}"
        _check_keys(table, {"label", "data", "frames", "tracks", "runs"}, {"label", "data", "frames", "tracks", "runs"},
                    where)
        for key, known in (("data", DATA), ("tracks", TRACKS)):
            if table[key] not in known:
                raise ConfigError(f"{where}: {key} must be one of {', '.join(map(repr, known))}, not {table[key]!r}")
        if not isinstance(table["frames"], int) or table["frames"] <= 0:
            raise ConfigError(f"{where}: frames must be a positive whole number, not {table['frames']!r}")
        _check_runs(table["runs"], where)
        points.append(Point(str(table["label"]), table["data"], table["frames"], table["tracks"], tuple(table["runs"])))
    return Manifest(tuple(rows), tuple(thesis), tuple(sweeps), tuple(points), data.get("index"))


def _check_runs(paths, where: str) -> None:
    if not isinstance(paths, list) or not paths or not all(isinstance(r, str) for r in paths):
        raise ConfigError(f"{where}: runs must be a non-empty list of paths")


def model_of(run: dict, shipped: Path = pretrained.FOLDER, models: Path = KEPT_MODELS) -> str:
    """The world model a run drove: by the sha256 of its MDRNN, else of its VAE, where its trials
    carry them (models may share a VAE: model3 drives model2's), else by the folder its VAE path
    names, each model named by its folder under ``models`` (the shipped one by the name in its
    card.json, marked shipped). Records from before the benchmark hashed its models that name the
    shipped folder drove model1, shipped until then."""
    if run.get("ppo_sha256"):
        return f"PPO ({run['ppo_frames']:,} real frames, sha256 {run['ppo_sha256'][:12]}...)"
    names = _model_names(Path(shipped), Path(models))
    for key in ("mdrnn_sha256", "vae_sha256"):
        if run.get(key):
            return names.get(run[key], "an unknown model")
    folder = Path(str(run.get("vae") or "")).parent
    if folder.parent.name == "models":
        digest = _kept_weights(Path(models) / folder.name).get(PART_FILES["vae"])
        return names.get(digest, folder.name) if digest else folder.name
    return "model1" if folder.parts[-3:] == ("src", "worldplan", "pretrained") else str(folder)


def _kept_weights(folder: Path) -> dict[str, str]:
    """{file name: sha256} of a kept model's weights: from its weights.json (the weights are out of
    the tree), else from the files themselves."""
    record = folder / "weights.json"
    if record.is_file():
        return {name: entry["sha256"] for name, entry in json.loads(record.read_text())["files"].items()}
    return {name: sha256_file(folder / name) for name in PART_FILES.values() if (folder / name).is_file()}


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
    for part in PART_FILES.values():
        if (shipped / part).is_file():
            names[sha256_file(shipped / part)] = f"{name} (shipped)"
    return names


def lineage_of(run: dict, shipped: Path = pretrained.FOLDER, models: Path = KEPT_MODELS) -> dict | None:
    """The lineage of the MDRNN a run drove (by the sha256 its trials recorded): a kept model's
    ``lineage.json``, else the lineage its checkpoint carries, where its weights are here; None
    where neither is known."""
    for folder in _mdrnn_folders(Path(shipped), Path(models)).get(run.get("mdrnn_sha256") or "", ()):
        if (folder / "lineage.json").is_file():
            return json.loads((folder / "lineage.json").read_text())
        found = model_lineage(folder / PART_FILES["mdrnn"]) if (folder / PART_FILES["mdrnn"]).is_file() else None
        if found is not None:
            return found
    return None


@cache
def _mdrnn_folders(shipped: Path, models: Path) -> dict[str, tuple[Path, ...]]:
    """{sha256 of an MDRNN: the folders that keep it, the shipped one first}: each file hashed once."""
    folders: dict[str, tuple[Path, ...]] = {}
    if (shipped / PART_FILES["mdrnn"]).is_file():
        folders[sha256_file(shipped / PART_FILES["mdrnn"])] = (shipped,)
    for folder in sorted(p for p in models.iterdir() if p.is_dir()) if models.is_dir() else []:
        digest = _kept_weights(folder).get(PART_FILES["mdrnn"])
        if digest:
            folders[digest] = folders.get(digest, ()) + (folder,)
    return folders


def lineage_label(lineage: dict) -> str:
    """What a model learned from, in words: the kind of data, its real frames and episodes by policy."""
    t = totals(lineage)
    kind = {True: "from random data only", False: "with data of a driver that reads the simulator",
            None: "from data of unknown lineage"}[t["random_only"]]
    episodes = ", ".join(f"{c['episodes']} episodes of {policy}" for policy, c in t["by_policy"].items())
    return f"{kind} ({t['frames']:,} real frames: {episodes})"


def plans_with_value(run: dict) -> bool:
    return float(run["config"].get("planner", {}).get("value_weight", 0.0)) > 0


def indexed_records(manifest: Manifest, runs: Path) -> dict[str, str] | None:
    """{record path under ``runs``: its file's sha256} of the index the manifest names (None where it
    names none); a ConfigError where that index is missing or unreadable."""
    if manifest.index is None:
        return None
    path = Path(runs) / manifest.index
    try:
        return indexed_files(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise ConfigError(f"the manifest names the index {path}, which is missing or unreadable (write it: "
                          f"{REFRESH.format(runs=runs)})") from None


def _check_indexed(candidate: Path, runs: Path, index: dict[str, str]) -> None:
    """A record read from ``runs`` is the file the index holds (a ConfigError naming it otherwise)."""
    try:
        relative = candidate.relative_to(runs).as_posix()
    except ValueError:
        relative = None
    if relative not in index or not candidate.is_file():
        why = "is not in the records' index"
    elif sha256_file(candidate) != index[relative]:
        why = "changed since the records' index was written"
    else:
        return
    raise ConfigError(f"{candidate} {why} (refresh it: {REFRESH.format(runs=runs)})")


def find(runs: Path, paths: tuple[str, ...], value: bool | None = None,
         index: dict[str, str] | None = None) -> tuple[str, dict] | None:
    """(path, run) of the first of ``paths`` (a row's or a point's runs) that exists under ``runs``
    (directory or compact record) and, where ``value`` is given, plans with the value (or without);
    with ``index`` (:func:`indexed_records`), the record it reads must be an indexed file, unchanged."""
    for path in paths:  # under runs/ as the recipes lay them out, or a headline recipe's OUT directory
        name = Path(path).name
        for candidate in (runs / path, runs / f"{path}.json", runs / name, runs / f"{name}.json"):
            if candidate.exists():
                try:
                    run = load_run(candidate, name=name)
                except RecordError:
                    continue
                if value is not None and plans_with_value(run) != value:
                    continue  # e.g. a headline run from before the value was shipped
                if index is not None:
                    _check_indexed(candidate, runs, index)
                return path, run
    return None


def _check_tracks(run: dict, path: str, test: bool, where: str) -> None:
    """A row's test run holds only test tracks, its validation run none (a ConfigError otherwise)."""
    seeds = [t["seed"] for t in run["trials"]]
    tested = on_test_set(seeds)
    if test and len(tested) != len(seeds):
        raise ConfigError(f"{where}: {path} holds tracks off {TEST.describe()}; its test runs must be driven there")
    if not test and tested:
        raise ConfigError(f"{where}: {path} holds {len(tested)} of {TEST.describe()}: list it under the row's test "
                          f"runs, which only report")


def collect_rows(manifest: Manifest, runs: Path, previous: Path | None = None, save: Path | None = None,
                 models: Path = KEPT_MODELS, partial: bool = False) -> tuple[dict[str, dict], list[str]]:
    """(label -> the row's summary (its run, git, model and scores); the same agent on the test
    tracks under "test/" + label; an earlier model's rows under "previous/" + label, and the rows
    left out). A row whose runs (or test runs) hold no record under ``runs`` raises MissingRecord,
    unless ``partial``; an earlier model's rows may be missing. With ``save``, each record goes to
    ``save/<path>.json``."""
    found, missing, index = {}, [], indexed_records(manifest, runs)
    for where, key in [(runs, "")] + ([(previous, "previous/")] if previous else []):
        for row in manifest.rows:
            for prefix, paths in (("", row.runs), ("test/", row.test)):
                if not paths or key and prefix:
                    continue
                hit = find(where, paths, row.value, None if key else index)
                if hit is None:
                    if not key:
                        missing.append(row.label + (" (test tracks)" if prefix else ""))
                    continue
                path, run = hit
                _check_tracks(run, path, bool(prefix), f"row {row.label!r}")
                label = row.label
                if row.lineage:
                    lineage = lineage_of(run, models=models)
                    if lineage is None and key:  # an earlier model's row: its plain label
                        lineage = {"data": [], "complete": False, "unknown": True}
                    if lineage is None:
                        raise ConfigError(f"row {row.label!r}: the model {path} drove has no lineage here "
                                          f"(a kept model's lineage.json, or a checkpoint that carries one)")
                    label = row.label if lineage.get("unknown") else f"{lineage_label(lineage)}: {row.label}"
                planned_in = sorted({effective_precision(t) or "not recorded" for t in run["trials"]})
                found[key + prefix + row.label] = ({"run": path, "git": run.get("git"), "label": label,
                                                    "model": row.model or model_of(run, models=models),
                                                    "planned_in": planned_in}
                                                   | summarise(run["trials"]))
                if save and not key:
                    save_record(run, save / f"{path}.json")
    if missing and not partial:
        raise MissingRecord(f"no record under {runs} for the row {missing[0]!r}"
                            + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
                            + " (a table while benchmarks run: --partial)")
    return found, missing


def _cell(summary: dict | None, precision: bool = False) -> str:
    """mean +- std, with the tracks where not 100 and, with ``precision``, what it planned in."""
    if not summary:
        return ""
    notes = ([f"{summary['tracks']} tracks"] if summary["tracks"] != 100 else []) + \
        (summary["planned_in"] if precision else [])
    return f"{summary['mean']:.0f} +- {summary['std']:.0f}" + (f" ({'; '.join(notes)})" if notes else "")


def table(manifest: Manifest, found: dict[str, dict], previous_label: str | None = None) -> str:
    """The Markdown table: the rows that ran, each with the test tracks' figure where it was driven
    there, then the published rows with their sources."""
    extra = f" | {previous_label}" if previous_label else ""
    lines = ["| method | score | trials | median | min | max | < 0 | >= 900 | ms / decision | test tracks" + extra
             + " |", "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---" + (" | ---" if extra else "")
             + " |"]
    for row in manifest.rows:
        now, before, test = found.get(row.label), found.get("previous/" + row.label), found.get("test/" + row.label)
        if not now and not before and not test:
            continue
        cells = ([f"{now['mean']:.0f} +- {now['std']:.0f}", now["tracks"], f"{now['median']:.0f}", f"{now['min']:.0f}",
                  f"{now['max']:.0f}", now["below_0"], now["solved"], f"{now['ms_per_decision']:.1f}"]
                 if now else ["not run"] + [""] * 7)
        cells.append(_cell(test))
        if previous_label:
            cells.append(f"{before['mean']:.0f} +- {before['std']:.0f} ({before['tracks']})" if before else "")
        named = now or before or test
        lines.append(f"| {named['model']}: {named['label']} | " + " | ".join(str(c) for c in cells) + " |")
    empty = " |" * (8 + bool(previous_label))  # the cells after the published score
    lines += [f"| {t.label} [{t.source}] | {t.score} |" + empty for t in manifest.thesis]
    return "\n".join(lines)


def readme_table(manifest: Manifest, found: dict[str, dict]) -> str:
    """The README's tables: the rows marked ``readme``, the test tracks beside tracks 0-99, then the
    published rows marked ``readme`` with their sources."""
    validation = f"tracks {VALIDATION.first}-{VALIDATION.last}"
    lines = [f"| agent | test tracks ({TEST.first:,}-{TEST.last:,}) | median | {validation} | median |",
             "| --- | --- | ---: | --- | ---: |"]
    for row in manifest.rows:
        now, test = found.get(row.label), found.get("test/" + row.label)
        if row.readme and (now or test):
            median = f"{test['median']:.0f}" if test else ""
            apart = bool(test and now) and test["planned_in"] != now["planned_in"]  # say so where they differ
            named = now or test
            lines.append(f"| {named['model']}: {named['label']} | {_cell(test, apart)} | {median} | "
                         f"{_cell(now, apart)} | {now['median']:.0f} |" if now else
                         f"| {named['model']}: {named['label']} | {_cell(test, apart)} | {median} |  |  |")
    published = [t for t in manifest.thesis if t.readme]
    if published:
        lines += ["", "| published, on its own tracks and protocol | score | source |", "| --- | --- | --- |"]
        lines += [f"| {t.label} | {t.score} | {t.source} |" for t in published]
    return "\n".join(lines)


def write_readme(path: Path, text: str) -> bool:
    """Put ``text`` between the README's markers (atomically); whether the file changed. A README
    without both markers, in order, is a ConfigError."""
    old = Path(path).read_text()
    begin, end = old.find(README_BEGIN), old.find(README_END)
    if begin < 0 or end < begin:
        raise ConfigError(f"{path} has no headline markers ({README_BEGIN!r} ... {README_END!r})")
    new = old[:begin] + README_BEGIN + "\n\n" + text + "\n\n" + old[end:]
    if new != old:
        write_atomic(Path(path), new.encode())
    return new != old


def scores_figure(manifest: Manifest, found: dict[str, dict], path: Path, previous_label: str | None = None) -> Path:
    """Mean +- std per row that ran (and the earlier model's beside it), then the thesis's rows."""
    rows = [(r.label, found.get(r.label), found.get("previous/" + r.label)) for r in manifest.rows
            if r.label in found or "previous/" + r.label in found]
    labels = [f"{(now or before)['model']}: {label}" for label, now, before in rows]
    labels += [t.label for t in manifest.thesis]
    fig = Figure(figsize=(9, 0.45 * len(labels) + 1))
    ax = fig.add_subplot(1, 1, 1)
    series = [("shipped model", [now for _, now, _ in rows], "tab:blue")]
    if previous_label:
        series.append((previous_label, [before for _, _, before in rows], "lightsteelblue"))
    width = 0.8 / len(series)
    for k, (legend, summaries, colour) in enumerate(series):
        ran = [(i + k * width, r) for i, r in enumerate(summaries) if r]
        ax.barh([at for at, _ in ran], [r["mean"] for _, r in ran], height=width,
                xerr=[r["std"] for _, r in ran], color=colour, label=legend)
    ax.barh(range(len(rows), len(labels)), [t.mean for t in manifest.thesis], color="tab:gray",
            label="published (their own tracks)")
    ax.set_yticks([i + (width * (len(series) - 1) / 2 if i < len(rows) else 0) for i in range(len(labels))],
                  labels, fontsize=7)
    ax.invert_yaxis()
    ax.axvline(900, color="tab:green", linestyle="--", linewidth=1)
    ax.set_xlabel("mean score (+- std over the trials)")
    ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, path, dpi=110)


def sweeps_figure(manifest: Manifest, found: dict[str, dict], path: Path,
                  previous_label: str | None = None) -> Path | None:
    """Mean +- standard error against the horizon, per sweep with at least two points that ran;
    None (no file) where none has."""
    fig = Figure(figsize=(5.5, 3.4))
    ax = fig.add_subplot(1, 1, 1)
    swept = False
    for prefix, model in [("", "shipped model")] + ([("previous/", previous_label)] if previous_label else []):
        for sweep in manifest.sweeps:
            points = [(x, found[prefix + label]) for x, label in sorted(zip(sweep.x, sweep.rows, strict=True))
                      if prefix + label in found]
            if len(points) > 1:
                swept = True
                ax.errorbar([x for x, _ in points], [r["mean"] for _, r in points],
                            yerr=[r["std"] / r["tracks"] ** 0.5 for _, r in points], marker="o", capsize=3,
                            label=f"{sweep.legend}, {model} ({min(r['tracks'] for _, r in points)}+ tracks)")
    if not swept:
        return None
    ax.set_xlabel("horizon (genes)")
    ax.set_ylabel("mean score (+- standard error)")
    ax.legend(fontsize=7)
    return save_figure(fig, path, dpi=110)


def collect_points(manifest: Manifest, runs: Path, partial: bool = False, models: Path = KEPT_MODELS) -> list[dict]:
    """The manifest's points, each its fields, its run and the mean, standard error and count of
    its tracks' scores; a point with no record under ``runs`` raises MissingRecord unless
    ``partial`` (then it is left out); where the model's lineage is known, its frames and kind of
    data must be the point's (a ConfigError otherwise)."""
    found, index = [], indexed_records(manifest, runs)
    for point in manifest.points:
        hit = find(runs, point.runs, index=index)
        if hit is None and not partial:
            raise MissingRecord(f"no record under {runs} for the frames curve's point {point.label!r} "
                                f"({point.tracks} tracks)")
        if hit is not None:
            path, run = hit
            lineage = lineage_of(run, models=models)
            if lineage is not None and not lineage.get("complete", True):
                lineage = None  # a model built on one from before lineages: its frames are not all known
            if lineage is not None and totals(lineage)["frames"] != point.frames:
                raise ConfigError(f"the frames curve's point {point.label!r} says {point.frames:,} real frames, the "
                                  f"lineage of the model {path} drove {totals(lineage)['frames']:,}")
            if lineage is not None and totals(lineage)["random_only"] is not (point.data == "random"):
                raise ConfigError(f"the frames curve's point {point.label!r} says {DATA[point.data]}, the lineage of "
                                  f"the model {path} drove says otherwise")
            if point.data == "ppo" and run.get("ppo_frames") != point.frames:
                raise ConfigError(f"the frames curve's point {point.label!r} says {point.frames:,} real frames, the "
                                  f"PPO checkpoint {path} drove learned from {run.get('ppo_frames')!r}")
            if (point.data == "ppo") != bool(run.get("ppo_sha256")):
                raise ConfigError(f"the frames curve's point {point.label!r} says {DATA[point.data]}; {path} is "
                                  f"{'a PPO run' if run.get('ppo_sha256') else 'no PPO run'}")
            scores = spread([t["score"] for t in run["trials"]])
            found.append({"label": point.label, "data": point.data, "frames": point.frames, "tracks": point.tracks,
                          "run": path, "mean": scores["mean"], "se": scores["se"], "trials": len(run["trials"])})
    return found


def label_heights(heights: list[float], gap: float) -> list[float]:
    """Where to write each point's label: at its own height, moved down just enough that no two
    labels are closer than ``gap`` (labels of points at nearly the same score would overlap)."""
    placed = [0.0] * len(heights)
    lowest = float("inf")
    for i in sorted(range(len(heights)), key=lambda i: -heights[i]):
        lowest = placed[i] = min(heights[i], lowest - gap)
    return placed


def frames_figure(points: list[dict], path: Path) -> Path:
    """Score (mean +- standard error) against the real frames behind each model (log scale): one
    panel per kind of tracks that ``points`` (at least one) use, expert data and random data only apart."""
    panels = [kind for kind in TRACKS if any(p["tracks"] == kind for p in points)]
    fig = Figure(figsize=(5.2 * len(panels), 3.8))
    style = {"expert": ("tab:blue", "o"), "random": ("tab:orange", "s"), "ppo": ("tab:green", "^-")}
    for k, kind in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), k + 1)
        for data, (colour, marker) in style.items():
            mine = sorted((p for p in points if p["tracks"] == kind and p["data"] == data), key=lambda p: p["frames"])
            if mine:  # PPO's checkpoints of one run are a curve, joined in the order of their frames
                ax.errorbar([p["frames"] for p in mine], [p["mean"] for p in mine], yerr=[p["se"] for p in mine],
                            fmt=marker, color=colour, capsize=3, label=DATA[data])
        bottom = min(0.0, min(p["mean"] - p["se"] for p in points) - 50)
        mine, gap = [p for p in points if p["tracks"] == kind], 0.045 * (950 - bottom)
        heights = label_heights([p["mean"] for p in mine], gap)
        for p, y in zip(mine, heights, strict=True):
            beside = max(q["frames"] for q, h in zip(mine, heights, strict=True) if abs(h - y) < 2 * gap)
            ax.annotate(f"{p['label']} ({p['trials']})", (p["frames"], p["mean"]), xytext=(beside * 1.1, y),
                        textcoords="data", fontsize=6, va="center",  # right of the points whose labels are near
                        arrowprops=dict(arrowstyle="-", linewidth=0.4, color="grey") if y != p["mean"] else None)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlim(min(p["frames"] for p in points) / 3, max(p["frames"] for p in points) * 3)
        ax.set_ylim(bottom, 950)
        ax.axhline(900, color="tab:green", linestyle="--", linewidth=1)
        ax.set_title(TRACKS[kind], fontsize=9)
        ax.set_xlabel("real frames the model (or PPO) learned from")
        ax.set_ylabel("mean score (+- standard error; tracks in brackets)")
        ax.legend(fontsize=7, loc="lower left")
    return save_figure(fig, path, dpi=110)


def headline(manifest: Manifest, runs: Path, out: Path, save: Path | None = None, previous: Path | None = None,
             previous_label: str = "previous model", models: Path = KEPT_MODELS, partial: bool = False,
             readme: Path | None = None) -> tuple[str, list[Path], list[str]]:
    """Fill the manifest's rows from ``runs`` (and ``previous``), write the table, its JSON and the
    figures into ``out`` and, with ``readme``, the README's table: (the table, the files written,
    the rows left out of a ``partial`` table)."""
    found, missing = collect_rows(manifest, runs, previous, save, models, partial)
    points = collect_points(manifest, runs, partial, models)
    out.mkdir(parents=True, exist_ok=True)
    label = previous_label if previous else None
    text = table(manifest, found, label)
    write_atomic(out / "headline.md", (text + "\n").encode())
    write_json_atomic(out / "headline.json", found)
    written = [out / "headline.md", out / "headline.json", scores_figure(manifest, found, out / "headline.png", label)]
    swept = sweeps_figure(manifest, found, out / "horizon.png", label)
    if points:
        write_json_atomic(out / "frames.json", points)
        written += [out / "frames.json", frames_figure(points, out / "frames.png")]
    if readme is not None:
        if missing:
            raise ConfigError(f"--readme: a partial table ({len(missing)} rows without records) is not the README's")
        write_readme(readme, readme_table(manifest, found))
        written.append(readme)
    return text, written + ([swept] if swept else []), missing
