"""The index of the committed benchmark records: each run stored once, and what names it
(``worldplan index-results``).

``RUNS/index.json`` (RUNS is ``benchmarks/results``) is one JSON object, written with sorted keys
and no timestamps, so that the index of an unchanged tree rebuilds to the same bytes::

    {"format": "worldplan-results-index",
     "runs": {"<record path, relative to RUNS>": {
         "name": the record's name, "sha256": of the file's bytes,
         "trials_sha256": of its trials (the run's identity: see trials_sha256),
         "tracks": {"count": N, "first_seed": the lowest seed},
         "drove": {"policy" or "planner": its name, "mdrnn_sha256" / "ppo_sha256": where recorded},
         "mean": the mean score, "git": the revision it was driven at (None where not recorded),
         "carried": [{"path": ..., "sha256": ..., "carry": the carry.json that needs it}, ...]}},
     "comparisons": {"<A-vs-B.json path>": {"a": record path, "b": record path}}}

A record is a compact benchmark record (:func:`worldplan.evaluation.records.load_run` reads it: a
``trials`` list); a comparison is ``worldplan compare --save``'s ``A-vs-B.json``, which names its
two runs by name only: each is resolved to a record in the comparison's own folder first (the
file ``<name>.json``, else the record there whose ``name`` it is), else to the one indexed record
of that name anywhere, and the two must pair to the comparison's difference. Any other JSON
(evaluations, speed runs) is not indexed.

A run is stored once. Two records of the same trials are refused, naming both files, except a
copy that a ``worldplan carry-run`` directory needs: a record that the ``carry.json`` beside it
names as a round's check (``carry-run restore`` reads it there) is listed as carried under the
entry of the file it copies (where all of a run's files are needed so, a round's own
``round_NN-select.json`` is the entry and a ``round_NN-baseline.json``, taken from another run, is
the copy).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from worldplan.evaluation.records import RecordError, load_run, paired
from worldplan.files import TMP_PREFIX, write_atomic

INDEX = "index.json"
FORMAT = "worldplan-results-index"
CARRY = "carry.json"  # worldplan.carry's manifest of a carried run (that module is a layer above this one)
REFRESH = "worldplan index-results --runs {runs}"  # the command that brings the index up to date


class ResultsIndexError(ValueError):
    """The records cannot be indexed as they are: ``problems``, one line each."""

    def __init__(self, problems: list[str]):
        super().__init__("; ".join(problems))
        self.problems = problems


def trials_sha256(trials: list[dict]) -> str:
    """The sha256 of a run's trials as canonical JSON (sorted keys, no spaces): the same run
    whatever file, name or formatting holds it."""
    return hashlib.sha256(json.dumps(trials, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _read_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def _entry(record: dict, path: Path, data: bytes) -> dict:
    """The index entry of one record (``data``: the file's bytes)."""
    trials, config = record["trials"], record.get("config") or {}
    planner = config.get("planner") if isinstance(config.get("planner"), dict) else {}
    drove = {"policy": record.get("policy"), "planner": None if record.get("policy") else planner.get("name"),
             "mdrnn_sha256": record.get("mdrnn_sha256"), "ppo_sha256": record.get("ppo_sha256")}
    return {"name": record.get("name") or path.stem, "sha256": hashlib.sha256(data).hexdigest(),
            "trials_sha256": trials_sha256(trials),
            "tracks": {"count": len(trials), "first_seed": min(t["seed"] for t in trials)},
            "drove": {key: value for key, value in drove.items() if value},
            "mean": round(sum(t["score"] for t in trials) / len(trials), 3), "git": record.get("git")}


def _carried(root: Path) -> dict[str, str]:
    """{record path: the carry.json that names it as a round's check}, both relative to ``root``."""
    needed = {}
    for carry in sorted(root.rglob(CARRY)):
        manifest = _read_json(carry)
        rounds = manifest.get("rounds") if isinstance(manifest, dict) else None
        for item in rounds.values() if isinstance(rounds, dict) else ():
            if isinstance(item, dict) and isinstance(item.get("check"), str):
                needed[(carry.parent / item["check"]).relative_to(root).as_posix()] = carry.relative_to(root).as_posix()
    return needed


def scan(root: Path) -> tuple[dict, list[str]]:
    """(the index of the records under ``root``, the problems found: a run stored twice (indexed
    by its first file), a record that cannot be read, a comparison whose runs are not found or do
    not pair to its numbers (left out))."""
    root = Path(root)
    loaded, records, comparisons, problems = {}, {}, {}, []
    for path in sorted(root.rglob("*.json")):
        relative = path.relative_to(root).as_posix()
        if relative == INDEX or path.name.startswith(TMP_PREFIX):
            continue
        data = _read_json(path)
        if isinstance(data, dict) and "trials" in data:
            try:
                loaded[relative] = load_run(path)
                records[relative] = _entry(loaded[relative], path, path.read_bytes())
            except RecordError as err:
                problems.append(str(err))
        elif isinstance(data, dict) and isinstance(data.get("a"), str) and isinstance(data.get("b"), str) \
                and "difference_mean" in data:
            comparisons[relative] = data
    carried = _carried(root)
    runs, by_trials = {}, {}
    for relative, entry in records.items():
        by_trials.setdefault(entry["trials_sha256"], []).append(relative)
    for paths in by_trials.values():  # the entry first: a file no carry.json needs, then a round's own check
        paths.sort(key=lambda p: (p in carried, p.endswith("-baseline.json"), p))
        first, rest = paths[0], paths[1:]
        twice = [p for p in rest if p not in carried]
        if twice:
            problems.append(f"{' and '.join(str(root / p) for p in [first, *twice])} hold the same run (the same "
                            f"trials): keep one, and name it where the others are named")
        runs[first] = records[first] | {"carried": [{"path": p, "sha256": records[p]["sha256"], "carry": carried[p]}
                                                    for p in rest if p in carried]}
    index = {"format": FORMAT, "runs": runs, "comparisons": {}}
    for relative, comparison in comparisons.items():
        try:
            named = {side: _resolve(runs, relative, comparison[side]) for side in ("a", "b")}
            again = paired(loaded[named["a"]], loaded[named["b"]])  # the runs it names give its numbers
            if (again["tracks"], round(again["difference_mean"], 6)) != \
                    (comparison.get("tracks"), round(comparison["difference_mean"], 6)):
                raise ResultsIndexError([f"{named['a']} and {named['b']}, the records of its runs' names, do not "
                                         f"pair to its difference"])
            index["comparisons"][relative] = named
        except (ResultsIndexError, RecordError) as err:
            problems.append(f"{root / relative}: {err}")
    return index, problems


def _resolve(runs: dict, comparison: str, name: str) -> str:
    """The record path a comparison's run ``name`` stands for (see the module's docstring)."""
    folder = Path(comparison).parent
    here = [p for p in runs if Path(p).parent == folder and Path(p).stem == name] \
        or [p for p, e in runs.items() if Path(p).parent == folder and e["name"] == name] \
        or [c["path"] for e in runs.values() for c in e["carried"] if Path(c["path"]) == folder / f"{name}.json"]
    anywhere = [p for p in runs if Path(p).stem == name] or [p for p, e in runs.items() if e["name"] == name]
    found = here or anywhere
    if len(found) != 1:
        raise ResultsIndexError([f"its run {name!r} is " + (f"any of {', '.join(found)}" if found else "no record")])
    return found[0]


def build_index(root: Path) -> dict:
    """The index of the records under ``root``; a ResultsIndexError naming every problem."""
    index, problems = scan(root)
    if problems:
        raise ResultsIndexError(problems)
    return index


def index_bytes(index: dict) -> bytes:
    """``index`` as ``index.json`` holds it: sorted keys, one space of indent, a final newline."""
    return (json.dumps(index, indent=1, sort_keys=True) + "\n").encode()


def write_index(root: Path) -> dict:
    """Write ``root/index.json`` (atomically) and return it; a ResultsIndexError, and nothing
    written, where the records cannot be indexed."""
    index = build_index(root)
    write_atomic(Path(root) / INDEX, index_bytes(index))
    return index


def check_index(root: Path) -> list[str]:
    """One line per way ``root/index.json`` is not the index of the records there now: a record
    not indexed, an entry whose file changed or is gone, a run stored twice ([] when current)."""
    root = Path(root)
    fresh, problems = scan(root)
    path, refresh = root / INDEX, REFRESH.format(runs=root)
    old = _read_json(path)
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        return problems + [f"{path}: no index of the records ({refresh})"]
    for section, what in (("runs", "record"), ("comparisons", "comparison")):
        before, now = old.get(section) or {}, fresh[section]
        for key in sorted(set(before) | set(now)):
            if key not in before:
                problems.append(f"{root / key}: a {what} not in the index ({refresh})")
            elif key not in now:
                problems.append(f"{root / key}: indexed, but gone or no longer a {what} ({refresh})")
            elif before[key] != now[key]:
                changed = before[key].get("sha256") != now[key].get("sha256")
                problems.append(f"{root / key}: " + ("changed since it was indexed" if changed else
                                                     "its index entry is stale") + f" ({refresh})")
    if not problems and path.read_bytes() != index_bytes(fresh):
        problems.append(f"{path}: not as `{refresh}` writes it")
    return problems


def indexed_files(index: dict) -> dict[str, str]:
    """{record path: sha256 of its file} of every file an index knows: its entries and their
    carried copies."""
    files = {}
    for path, entry in index.get("runs", {}).items():
        files[path] = entry["sha256"]
        files.update({copy["path"]: copy["sha256"] for copy in entry.get("carried", ())})
    return files
