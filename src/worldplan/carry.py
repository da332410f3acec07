"""Carry a ``worldplan iterate`` run to another session or machine without its data
(``worldplan carry-run``).

    worldplan carry-run save runs/from_nothing benchmarks/results/from_nothing \\
        --models benchmarks/models/from-nothing
    worldplan carry-run restore benchmarks/results/from_nothing runs/from_nothing
    worldplan iterate --config benchmarks/configs/from_nothing.toml --out runs/from_nothing   # goes on

A run's episodes (hundreds of MB) need not travel: ``worldplan iterate`` collects a round's episodes
again wherever they are missing (the same tracks, starts and seeds, driven by the same kept models)
and does not redo a round that ``rounds.jsonl`` names as finished. What it cannot make again is
what the finished rounds left: the kept rounds' models and their check-track trials (a later round
is paired against the best's). ``save`` writes them beside the run's records: ``rounds.jsonl``,
the run's ``config.toml`` (a restored run resumes only the same work), one compact record of the
check tracks per round (``round_NN-select.json``, or ``round_NN-baseline.json``), each round's
evaluations (``round_NN-{vae,mdrnn,value}_eval.json``, ``round_NN-model_test.json``), and
``carry.json``, naming each kept round's model folder ``MODELS-roundN`` (its ``vae.pt`` and
``mdrnn.pt``; commit them, then record them in ``weights.json`` for
``worldplan restore-model`` and take them out of the tree). ``restore`` rebuilds the run
directory from them: the model files where the rounds name them (restored from git history where
the folder keeps only ``weights.json``; sha256 checked), the check trials, ``rounds.jsonl`` with its
paths moved to the new directory. Episodes collected again by a kept model are the same only where
the CPU plans the same way (the same precision and instruction set).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from worldplan.data.lineage import model_lineage
from worldplan.evaluation.records import RecordError, load_run, save_record
from worldplan.files import (
    LOCK,
    hold_run_directory,
    read_json_lines,
    sha256_file,
    shown_path,
    write_atomic,
    write_json_atomic,
)
from worldplan.kept import RestoreError, read_weights, restore
from worldplan.models.world_model import PART_FILES

CARRY = "carry.json"
ROUNDS = "rounds.jsonl"
EVALS = {"vae/eval.json": "vae_eval", "mdrnn/eval.json": "mdrnn_eval", "value/eval.json": "value_eval",
         "model_test/model_test.json": "model_test"}
MODEL_FILES = PART_FILES  # a round entry's key -> the file name in its model folder


class CarryError(Exception):
    """A run cannot be saved or restored as asked (checked before anything is written)."""


def inside(path: str, run: Path) -> str | None:
    """``path`` relative to ``run`` where it lies inside it, else None (a given model's file)."""
    try:
        return Path(path).resolve().relative_to(run.resolve()).as_posix()
    except ValueError:
        return None


def finished_rounds(run: Path) -> list[dict]:
    rounds = [e for e in read_json_lines(run / ROUNDS) if "round" in e]
    if not rounds:
        raise CarryError(f"{run / ROUNDS} names no finished round: nothing to carry")
    return rounds


def save(run: Path, records: Path, models: str, log=print) -> dict:
    """The records and kept models of ``run`` into ``records`` and ``models``-roundN folders;
    returns the carry manifest it wrote."""
    run, records = Path(run), Path(records)
    rounds = finished_rounds(run)
    checks = {}  # every round's check trials are read before anything is written
    for entry in rounds:
        here = run / f"round_{entry['round']:02d}"
        if not (here / "baseline.json").is_file():
            try:
                checks[entry["round"]] = load_run(here / "benchmark", name=here.name)
            except RecordError as err:
                raise CarryError(f"round {entry['round']}: {err}") from None
    records.mkdir(parents=True, exist_ok=True)
    carried = {}
    for entry in rounds:
        r, here = entry["round"], run / f"round_{entry['round']:02d}"
        item = {"kept": entry["kept"]}
        if r in checks:
            item["check"] = f"round_{r:02d}-select.json"
            save_record(checks[r], records / item["check"])
        else:
            item["check"] = f"round_{r:02d}-baseline.json"
            shutil.copyfile(here / "baseline.json", records / item["check"])
        for source, name in EVALS.items():
            if (here / source).is_file():
                shutil.copyfile(here / source, records / f"round_{r:02d}-{name}.json")
        if entry["kept"]:
            folder = Path(f"{models}-round{r}")
            item["files"] = {}
            for key, name in MODEL_FILES.items():
                if key not in entry:
                    continue
                relative = inside(entry[key], run)
                item["files"][key] = {"file": name, "in_run": relative, "path": entry[key],
                                      "sha256": sha256_file(entry[key])}
                if relative is not None:  # a given model's file stays where it is: restore checks it there
                    item["models"] = shown_path(folder)
                    folder.mkdir(parents=True, exist_ok=True)
                    if not (folder / name).is_file() or sha256_file(folder / name) != item["files"][key]["sha256"]:
                        shutil.copyfile(entry[key], folder / name)
                        log(f"{shown_path(folder / name)}: round {r}'s {key}")
            lineage = model_lineage(entry["mdrnn"]) if "mdrnn" in entry else None
            if lineage is not None and "models" in item:  # what it learned from stays when its weights leave git
                write_json_atomic(folder / "lineage.json", lineage)
        carried[str(r)] = item
    manifest = {"run": shown_path(run), "rounds": carried}
    write_atomic(records / ROUNDS, "".join(json.dumps(e) + "\n" for e in rounds).encode())
    if (run / "config.toml").is_file():
        write_atomic(records / "config.toml", (run / "config.toml").read_bytes())
    write_atomic(records / CARRY, (json.dumps(manifest, indent=1) + "\n").encode())
    log(f"{shown_path(records)}: {len(rounds)} round(s), {sum(e['kept'] for e in rounds)} kept")
    return manifest


def model_file(item: dict, key: str, log) -> Path:
    """A kept round's ``key`` file: from its model folder (restored from history where needed), or,
    for a given model's, where the run read it; sha256 checked."""
    spec = item["files"][key]
    if spec["in_run"] is None:
        path = Path(spec["path"])
    else:
        folder = Path(item["models"])
        path = folder / spec["file"]
        if not path.is_file():
            try:
                if spec["file"] not in read_weights(folder):
                    raise CarryError(f"{folder / 'weights.json'} does not name {spec['file']}")
                restore(folder, log=log)
            except RestoreError as err:
                raise CarryError(str(err)) from None
    if not path.is_file():
        raise CarryError(f"{path} is missing (a given model: restore it first)")
    if sha256_file(path) != spec["sha256"]:
        raise CarryError(f"{path} is not the file the run used (sha256 {sha256_file(path)[:12]}..., "
                         f"recorded {spec['sha256'][:12]}...)")
    return path


def restore_run(records: Path, run: Path, log=print) -> list[dict]:
    """Rebuild ``run`` from ``records`` (as ``save`` wrote them); returns its rounds."""
    records, run = Path(records), Path(run)
    try:
        manifest = json.loads((records / CARRY).read_text())
        rounds = [e for e in read_json_lines(records / ROUNDS) if "round" in e]
    except (OSError, json.JSONDecodeError) as err:
        raise CarryError(f"{records}: no carried run ({err})") from None
    old = Path(manifest["run"])

    def moved_path(key: str, value):  # a model file inside the old run directory, at its place in the new one
        relative = inside(value, old) if key in MODEL_FILES else None
        return str(run / relative) if relative else value

    moved = [{k: moved_path(k, v) for k, v in e.items()} for e in rounds]
    text = "".join(json.dumps(e) + "\n" for e in moved)
    sources = {}  # every file is found and checked before anything is written
    for entry in rounds:
        item = manifest["rounds"][str(entry["round"])]
        if item["kept"]:
            for key in item["files"]:
                if item["files"][key]["in_run"] is not None:
                    sources[run / item["files"][key]["in_run"]] = model_file(item, key, log)
                else:
                    model_file(item, key, log)
    run.mkdir(parents=True, exist_ok=True)
    hold_run_directory(run)  # one writer: not while an iterate (or another restore) writes there
    if (run / ROUNDS).exists() and (run / ROUNDS).read_text() != text:
        raise CarryError(f"{run} already holds other rounds; restore into a new directory")
    foreign = sorted(p.name for p in run.iterdir() if p.name not in (LOCK, "config.toml")
                     and not re.fullmatch(r"round_\d\d", p.name))  # what no restore writes (one cut short: these)
    if foreign and not (run / ROUNDS).exists():
        raise CarryError(f"{run} holds {foreign[0]} and is no restored run of these records: restore into an empty "
                         f"directory")
    for target, source in sources.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(target, source.read_bytes())
    for entry in rounds:
        item, here = manifest["rounds"][str(entry["round"])], run / f"round_{entry['round']:02d}"
        if not item["kept"]:
            continue
        if item["check"].endswith("-baseline.json"):
            here.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(records / item["check"], here / "baseline.json")
        else:
            trials = load_run(records / item["check"])["trials"]
            (here / "benchmark").mkdir(parents=True, exist_ok=True)
            write_atomic(here / "benchmark" / "trials.jsonl", "".join(json.dumps(t) + "\n" for t in trials).encode())
    if (records / "config.toml").is_file():
        write_atomic(run / "config.toml", (records / "config.toml").read_bytes())
    write_atomic(run / ROUNDS, text.encode())
    log(f"{shown_path(run)}: {len(rounds)} finished round(s) restored; `worldplan iterate` with its config and "
        f"--out {shown_path(run)} collects their episodes again and goes on")
    return moved
