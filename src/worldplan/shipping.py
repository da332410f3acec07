"""``worldplan ship``: make a trained world model the shipped one, only if it drove better on the benchmark tracks.

    worldplan ship --model runs/model2/value \\
        --evidence runs/model2/records/rhea-value0.1-seed0-vs-model2-rhea-seed0.json \\
        --card benchmarks/results/model2/card.md --retire benchmarks/models/model1
    worldplan ship --model src/worldplan/pretrained \\
        --evidence benchmarks/results/road8/road8-rhea-seed0-vs-road8-brake_cap0.3-seed0.json \\
        --rhea benchmarks/results/road8/rhea-brake_cap0.3.toml --retire benchmarks/models/road8   # the planner alone

``--evidence`` is ``worldplan compare --save``'s comparison: run a is the shipped model, run b
the candidate (its record lies beside it). The script refuses, with the reason, unless

- the pairing covers at least ``--min-tracks`` tracks (100) and b beats a by at least
  ``--min-se`` standard errors of the paired difference (2);
- a drove the shipped files, where its record carries their sha256 (records before the benchmark
  hashed its models carry none, and pass);
- b drove these very files (the sha256 its record carries, or in older records the files its model
  paths name, hold the same bytes) with
  the planner it ships with (``--rhea``, which replaces the shipped ``rhea.toml``; without it the
  shipped ``rhea.toml`` stays): what ``play`` and ``benchmark`` will use;
- the VAE and MDRNN load as a pair, the MDRNN has the value head ``rhea.toml`` plans with, and
  the weights fit in ``--max-mb`` (30).

Where the candidate's weights are the shipped ones byte for byte, only the planner changes (the
evidence then pairs the shipped model with itself under the new ``--rhea``, which must be given):
the shipped ``rhea.toml`` goes to ``--retire`` (the folder that keeps these weights; a
``rhea.toml`` already there must be the same), the new one takes its place, ``CARD.md`` keeps its
text and gains a section on the new planner's benchmark, and ``card.json`` its numbers.

Otherwise it copies the shipped weights, card and planner files to ``--retire`` (the weights stay
out of git there, ``.gitignore``; ``weights.json`` records their sha256, size and the commit that
holds them, for ``worldplan restore-model``; a new folder, or one
that keeps the shipped weights already, byte for byte, and no other ``rhea.toml``; the old records
replay from there; a line
atop the card says when it was retired), and puts the candidate's files in byte for byte as one
change: staged beside the old ones, then a journal, then moved in (:func:`install_all`), so a kill
at any point leaves one whole model, the old or the new, and ``play``, ``benchmark`` or the same
``ship`` command finishes an interrupted one (planning with the shipped files is planning with the
benchmarked model);
``CARD.md`` becomes the recipe's card (``--card``, what its training and tests measured) and a
section on the benchmark from the evidence; ``card.json`` holds the model's name (``--name``,
default the folder of ``--card``), the files' sha256, their sizes and the evidence's numbers.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
from dataclasses import dataclass
from datetime import date
from pathlib import Path

from worldplan import pretrained
from worldplan.config import Config, ConfigError, apply_table, load_config
from worldplan.evaluation.compare import IGNORED_ENV, differences, gate_refusal
from worldplan.evaluation.records import RecordError, driving_table, load_run
from worldplan.files import hold_run_directory, write_atomic
from worldplan.files import sha256_file as sha256
from worldplan.models.checkpoint import CheckpointError, load_world_model
from worldplan.models.world_model import MANIFEST, PART_FILES, PARTS, ModelFiles, build_manifest, write_manifest
from worldplan.pretrained import INCOMING, JOURNAL, finish_interrupted_ship
from worldplan.tracks import TEST, on_test_set

SECTION = "## Benchmark: the tuned RHEA on the random tracks"


@dataclass(frozen=True)
class ShipRequest:
    """What ``worldplan ship`` is asked: the candidate's files, the evidence, where things go."""

    candidate: ModelFiles  # its MDRNN with its value head
    evidence: Path  # worldplan compare --save's A-vs-B.json, the records beside it
    retire: Path  # where the model shipped before goes
    card: Path | None = None  # the recipe's card (not read where only the planner changes)
    name: str | None = None  # the model's name in card.json (default: the folder of card)
    rhea: Path | None = None  # the RHEA parameters the evidence used, shipped as rhea.toml
    folder: Path = pretrained.FOLDER
    min_tracks: int = 100
    min_se: float = 2.0
    max_mb: float = 30.0


class Refused(Exception):
    """A check failed: nothing was written."""


def planned_with(run: dict) -> dict | None:
    """The planner settings a record drove with, keys added since it was made at their defaults
    (which are the behaviour before them); None where it recorded none or none this version reads."""
    recorded = run.get("config", {}).get("planner")
    if not isinstance(recorded, dict):
        return None
    cfg = Config()
    try:
        apply_table(cfg, {"planner": recorded}, run.get("name", "the record"))
    except ConfigError:
        return None
    return cfg.to_dict()["planner"]


def check(args: ShipRequest, folder: Path) -> tuple[dict, dict, bool]:
    """(the paired comparison, the candidate's record, whether only the planner changes: the
    candidate's weights are the shipped files), or Refused saying what is wrong."""
    try:
        result = json.loads(args.evidence.read_text())
        candidate = load_run(args.evidence.parent / f"{result['b']}.json")
        absent = [key for key in ("difference_mean", "difference_se", "tracks") if key not in result]
        if absent:
            raise KeyError(absent[0])
    except (OSError, json.JSONDecodeError, KeyError, TypeError, RecordError) as err:
        raise Refused(f"{args.evidence}: not worldplan compare --save's comparison with its records beside it "
                      f"({err})") \
            from None
    missing = [str(p) for p in args.candidate.paths().values() if not p.is_file()]
    if missing:
        raise Refused(f"no such file: {', '.join(missing)}")
    refusal = gate_refusal(result, args.min_tracks, args.min_se)
    if refusal:
        raise Refused(refusal)
    try:
        baseline = load_run(args.evidence.parent / f"{result['a']}.json")
    except RecordError as err:
        raise Refused(f"the shipped model's record: {err}") from None
    tested = on_test_set(t["seed"] for run in (baseline, candidate) for t in run["trials"])
    if tested:
        raise Refused(f"the evidence's records drove {len(tested)} of {TEST.describe()}, which only report: "
                      f"ship on the gate's tracks")
    benchmark_env = {k: v for k, v in Config().to_dict()["env"].items() if k not in IGNORED_ENV}
    for role, run in (("shipped model's", baseline), ("candidate's", candidate)):
        env = run.get("config", {}).get("env")
        if not isinstance(env, dict):
            raise Refused(f"the {role} run {run['name']} does not record its env settings: drive it again with "
                          f"worldplan benchmark")
        for key, value in benchmark_env.items():
            if env.get(key, value) != value:
                raise Refused(f"the {role} run {run['name']} was driven with env.{key} = {env[key]!r}, the "
                              f"benchmark's is {value!r}")
    allowed = result.get("allowed_differences") or differences(baseline, candidate)
    if allowed:
        raise Refused(f"the evidence compares runs driven differently ({'; '.join(allowed)}): the gate needs the "
                      f"same env and precision")
    shipped_planner_file = folder / "rhea.toml"
    if shipped_planner_file.is_file() and planned_with(baseline) != \
            load_config(base_file=shipped_planner_file).to_dict()["planner"]:
        raise Refused(f"the evidence's run {result['a']} did not plan with the shipped {shipped_planner_file.name}: "
                      f"compare with a benchmark of the shipped agent")
    for kind, given in args.candidate.paths().items():
        drove_shipped = baseline.get(f"{kind}_sha256")
        if not drove_shipped and (folder / f"{kind}.pt").is_file():
            raise Refused(f"the evidence's run {result['a']} does not record the {kind}.pt it drove: compare with a "
                          f"benchmark of the model in {folder}")
        if drove_shipped and (folder / f"{kind}.pt").is_file() and drove_shipped != sha256(folder / f"{kind}.pt"):
            raise Refused(f"the evidence's run {result['a']} did not drive the shipped {kind}.pt: compare with "
                          f"a benchmark of the model in {folder}")
        drove = candidate.get(f"{kind}_sha256")
        if drove:  # recorded by the benchmark itself: the strongest evidence
            if drove != sha256(given):
                raise Refused(f"the evidence's run drove a {kind} whose bytes differ from {given}")
            continue
        driven = Path(candidate.get(kind) or "")  # an older record: compare the file its path names
        driven = driven if driven.is_absolute() else Path.cwd() / driven  # records name them from the checkout
        if driven.is_file() and sha256(driven) != sha256(given):
            raise Refused(f"the evidence's run drove {driven}, whose bytes differ from {given}")
        if not driven.is_file() and driven.resolve() != given.resolve():
            raise Refused(f"the evidence's run drove {driven}, which is not here to compare with {given}")
    tuned = args.rhea or folder / "rhea.toml"
    shipped_planner = load_config(base_file=tuned) if tuned.is_file() else None
    if shipped_planner is None or planned_with(candidate) != shipped_planner.to_dict()["planner"]:
        raise Refused(f"the evidence's run did not plan with {tuned}: ship the planner it used")
    planner = shipped_planner.planner
    try:
        _, mdrnn = load_world_model(*args.candidate.paths().values())
    except CheckpointError as err:
        raise Refused(str(err)) from None
    if planner.value_weight > 0 and mdrnn.value_head is None:
        raise Refused(f"rhea.toml plans with value_weight {planner.value_weight}, and {args.candidate.mdrnn} has no "
                      f"value head")
    size = sum(path.stat().st_size for path in args.candidate.paths().values()) / 1e6
    if size > args.max_mb:
        raise Refused(f"the weights are {size:.1f} MB, over the {args.max_mb} MB limit")
    planner_only = same_weights(args, folder)
    if not planner_only and not (args.card and args.card.is_file()):
        raise Refused(f"{args.card or '--card'}: the recipe's card is missing (a new model needs one)")
    if args.retire.resolve() == folder.resolve():
        raise Refused(f"--retire {args.retire} is the shipped folder itself")
    shipped_rhea, kept = folder / "rhea.toml", args.retire / "rhea.toml"  # either way the shipped rhea.toml is retired
    if planner_only:
        if args.rhea is None or shipped_rhea.is_file() and args.rhea.read_bytes() == shipped_rhea.read_bytes():
            raise Refused("these are the shipped weights and the shipped rhea.toml: nothing to ship "
                          "(a new planner comes with --rhea)")
    if kept.is_file() and shipped_rhea.is_file() and kept.read_bytes() != shipped_rhea.read_bytes():
        raise Refused(f"{kept} already holds other planner parameters: keep the shipped rhea.toml elsewhere")
    held = [n for n in (*PART_FILES.values(), "CARD.md") if (args.retire / n).exists()]
    weights = [n for n in PART_FILES.values() if (args.retire / n).exists()]
    keeps_it = bool(weights) and all((folder / n).is_file() and sha256(args.retire / n) == sha256(folder / n)
                                     for n in weights)  # the shipped weights (or some, copied when a kill came)
    if held and not keeps_it:
        raise Refused(f"{args.retire} already holds {', '.join(held)}: retire the shipped model to a new folder "
                      f"(or to one that keeps its very weights)")
    return result, candidate, planner_only


def same_weights(args: ShipRequest, folder: Path) -> bool:
    """The candidate's VAE and MDRNN are the shipped files byte for byte (only the planner changes)."""
    return all((folder / name).is_file() and sha256(folder / name) == sha256(given)
               for name, given in ((f"{part}.pt", path) for part, path in args.candidate.paths().items()))


def benchmark_section(result: dict, candidate: dict, title: str = SECTION, before: str = "the model shipped before",
                      labels: tuple[str, str] = ("shipped before", "this model"), intro: str = "") -> str:
    a, b = result["a_summary"], result["b_summary"]
    seeds = sorted(t["seed"] for t in candidate["trials"])
    rows = ["| model | mean +- std | median | < 100 | still > 100 steps | ms / decision |",
            "| --- | --- | ---: | ---: | ---: | ---: |"]
    for name, s in ((f"{result['a']} ({labels[0]})", a), (f"{result['b']} ({labels[1]})", b)):
        rows.append(f"| {name} | {s['mean']:.1f} +- {s['std']:.1f} | {s['median']:.1f} | {s['below_100']} | "
                    f"{s['still_over_100']} | {s['ms_per_decision']:.1f} |")
    driven = driving_table([(result["a"], a), (result["b"], b)])
    rows += [""] + driven if driven else []
    return f"""{title}

{intro}The tuned RHEA (`rhea.toml`) on {result['tracks']} random tracks (seeds {seeds[0]}..{seeds[-1]}), paired with
{before} (the ms per decision are each run's own, on its own machine):

{chr(10).join(rows)}

Paired difference {result['difference_mean']:+.1f} +- {result['difference_se']:.1f} (standard error),
median {result["difference_median"]:+.1f}; {labels[1]} scored higher on {result['b_higher']} of
{result['tracks']} tracks. Records: `{result['b']}.json` and `{result['a']}.json`, the comparison
`{result['a']}-vs-{result['b']}.json`.
"""


KILL_AT = "WORLDPLAN_SHIP_KILL_AT"  # fault injection for the tests: SIGKILL this process at the named step


def _step(name: str) -> None:
    """A point where a ship may be killed; with KILL_AT naming it, the process kills itself there
    (how tests/test_ship_model.py proves that every point leaves one whole model)."""
    if os.environ.get(KILL_AT) == name:
        os.kill(os.getpid(), signal.SIGKILL)


def install_all(folder: Path, files: dict[str, bytes]) -> None:
    """Put ``files`` (name -> bytes) into ``folder`` as one change: each is staged beside the old
    ones, then the journal (the commit point) is written, then they are moved into place. A kill
    before the journal leaves the old files; after it,
    :func:`~worldplan.pretrained.finish_interrupted_ship` (which ``play``, ``benchmark`` and ``ship``
    run first) moves in the rest."""
    finish_interrupted_ship(folder, clean_staging=True)
    incoming = folder / INCOMING
    incoming.mkdir()
    for name, data in files.items():
        write_atomic(incoming / name, data)
        _step(f"staged {name}")
    journal = {"files": {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}}
    write_atomic(folder / JOURNAL, json.dumps(journal).encode())
    _step("journal")
    for name in files:
        os.replace(incoming / name, folder / name)
        _step(f"moved {name}")
    finish_interrupted_ship(folder, clean_staging=True)


def _facts(result: dict) -> dict:
    """The evidence's numbers that card.json keeps."""
    kept = ("a", "b", "tracks", "difference_mean", "difference_se", "difference_median", "b_higher")
    return {k: result[k] for k in kept} | {"mean": result["b_summary"]["mean"], "std": result["b_summary"]["std"]}


def ship_planner(args: ShipRequest, folder: Path, result: dict, candidate: dict) -> None:
    """The shipped weights stay; the shipped rhea.toml goes to --retire and --rhea replaces it."""
    args.retire.mkdir(parents=True, exist_ok=True)
    if (folder / "rhea.toml").is_file():
        write_atomic(args.retire / "rhea.toml", (folder / "rhea.toml").read_bytes())
    today = date.today().isoformat()
    intro = (f"The same weights, planning with `{args.rhea}` (now `rhea.toml`) instead of the parameters "
             f"kept in `{args.retire / 'rhea.toml'}`. ")
    section = benchmark_section(result, candidate, f"## Benchmark: the planner shipped since {today}",
                                "the same weights with the planner shipped before",
                                ("the planner shipped before", "this planner"), intro)
    card = (folder / "CARD.md").read_text().rstrip("\n") + "\n\n" + section
    facts = json.loads((folder / "card.json").read_text()) if (folder / "card.json").is_file() else {}
    facts["planner"] = {"since": today, "shipped_as": str(args.rhea), "retired_to": str(args.retire / "rhea.toml"),
                        "benchmark": _facts(result)}
    install_all(folder, {"rhea.toml": args.rhea.read_bytes(), "CARD.md": card.encode(),
                         "card.json": (json.dumps(facts, indent=1) + "\n").encode()})
    print(section)
    print(f"shipped the planner {args.rhea} as {folder / 'rhea.toml'}; the one before is in {args.retire}")


def committed_at(path: Path) -> tuple[str | None, str | None]:
    """(HEAD's commit, the path in its tree) where HEAD holds ``path``'s very bytes, else (None, None)."""
    def git(*words: str) -> str:
        return subprocess.run(["git", "-C", str(path.parent), *words], capture_output=True, text=True,
                              check=True, timeout=60).stdout.strip()

    try:
        top = Path(git("rev-parse", "--show-toplevel"))
        where = path.resolve().relative_to(top.resolve()).as_posix()
        if git("rev-parse", f"HEAD:{where}") != git("hash-object", str(path.resolve())):  # git -C moved the cwd
            return None, None
        return git("rev-parse", "HEAD"), where
    except (subprocess.SubprocessError, FileNotFoundError, ValueError):  # no git, not a clone, outside it
        return None, None


def write_weights_record(folder: Path, retire: Path) -> None:
    """``retire/weights.json``: the sha256, size and a commit holding each of the shipped weights,
    which leave the tree when retired (``worldplan restore-model`` brings them back)."""
    files = {}
    for name in PART_FILES.values():
        if (folder / name).is_file():
            commit, where = committed_at(folder / name)
            files[name] = {"sha256": sha256(folder / name), "bytes": (folder / name).stat().st_size,
                           "commit": commit, "path": where}
            if commit is None:
                print(f"warning: {folder / name} is not committed at HEAD: {retire / 'weights.json'} names no "
                      f"commit to restore it from")
    write_atomic(retire / "weights.json", (json.dumps({"files": files}, indent=1) + "\n").encode())


def ship(args: ShipRequest, folder: Path, result: dict, candidate: dict) -> None:
    """Copy the shipped model to --retire first (it stays in place until then), then replace the
    files one by one."""
    args.retire.mkdir(parents=True, exist_ok=True)
    for name in (*PART_FILES.values(), "card.json", "rhea.toml", "rmhc.toml"):
        if (folder / name).is_file():
            write_atomic(args.retire / name, (folder / name).read_bytes())
            _step(f"retired {name}")
    write_weights_record(folder, args.retire)
    if (folder / "CARD.md").is_file():
        write_atomic(args.retire / "CARD.md", (
            f"> Shipped until {date.today().isoformat()}, when the model trained as {args.candidate.mdrnn} replaced "
            f"it. Records of this model name its files by their old place, src/worldplan/pretrained/: they are "
            f"here now.\n\n" + (folder / "CARD.md").read_text()).encode())
        _step("retired CARD.md")
    if all((args.retire / name).is_file() for name in PART_FILES.values()):
        old_name = json.loads((folder / "card.json").read_text()).get("name") if (folder / "card.json").is_file() \
            else None
        write_manifest(args.retire, *(args.retire / name for name in PART_FILES.values()),
                       name=old_name or args.retire.name)
        _step("retired model.json")
    new = {f"{part}.pt": path.read_bytes() for part, path in args.candidate.paths().items()}
    if args.rhea:
        new["rhea.toml"] = args.rhea.read_bytes()
    card = args.card.read_text().rstrip("\n") + "\n\n" + benchmark_section(result, candidate)
    files = {name: {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
             for name, data in new.items() if name.endswith(".pt")}
    facts = {"name": args.name or args.card.parent.name, "files": files,
             "trained_as": args.candidate.recorded(),
             "benchmark": _facts(result),
             "retired_to": str(args.retire)}
    extra = {"CARD.md": card.encode(), "card.json": (json.dumps(facts, indent=1) + "\n").encode()}
    present = set(new) | set(extra) | {p.name for p in folder.iterdir()}
    manifest = build_manifest(folder, {part: (f"{part}.pt", new[f"{part}.pt"]) for part in PARTS}, facts["name"],
                              present)
    install_all(folder, new | extra | {MANIFEST: (json.dumps(manifest, indent=1) + "\n").encode()})
    print(card)
    print(f"shipped {' and '.join(map(str, args.candidate.paths().values()))} into {folder}; the model before is "
          f"in {args.retire}")


def ship_command(request: ShipRequest) -> str | None:
    """Check the request and ship what it asks for: None once shipped, else why not (nothing written)."""
    folder = request.folder.resolve()
    if (folder / JOURNAL).is_file():
        hold_run_directory(folder)  # one ship at a time; play and benchmark only ever finish one
        finished = finish_interrupted_ship(folder, clean_staging=True)
        print(f"finished the ship a kill interrupted: its {', '.join(finished)} are in {folder}")
        return None
    try:
        result, candidate, planner_only = check(request, folder)
    except Refused as err:
        return str(err)  # nothing written, not even the lock
    hold_run_directory(folder)
    (ship_planner if planner_only else ship)(request, folder, result, candidate)
    return None
