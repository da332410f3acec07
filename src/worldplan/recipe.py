"""Experiments as data: a recipe file names the stages of an experiment, the runner runs them.

A recipe is a TOML file::

    [recipe]
    name = "road_gain"
    description = "what the experiment asks"
    work = "runs/road_gain{GAIN}"          # where its stages write; {NAME} is a var

    [vars]                                  # strings; `worldplan recipe FILE --var GAIN=4` overrides
    GAIN = "8"
    DATA = "data/model2"
    VAE = "runs/vae{GAIN}/model.pt"         # a var may name the vars above it

    [selection]                             # the tracks candidates are chosen on (never the benchmark's)
    first_seed = 8000
    trials = 20
    workers = 2

    [gate]                                  # what shipping asks of a paired comparison
    min_tracks = 100
    min_se = 2.0

    [[stage]]
    name = "vae"
    needs = ["{DATA}"]                      # inputs that must exist before the stage runs
    run = ["train-vae", "{DATA}", "--set", "vae.road_gain={GAIN}", "--out", "{work}/vae", "--no-progress"]
    done = "{work}/vae/eval.json"           # the stage is finished when this exists

A stage with ``optional = true`` runs only when ``--stages`` names it (e.g. shipping). A stage does
one of four things: ``run`` (a ``worldplan`` command), ``script`` (a Python file and its arguments,
in a fresh interpreter), ``select`` (a model, ``model = DIR``, with the shipped planner parameters
or ``config`` on the selection tracks: a benchmark into ``out``) or ``compare`` (two benchmark runs
paired track by track, saved as compact records; ``gate = true`` also checks the gate and fails
the stage when the comparison does not pass it; ``allow_different = true`` compares runs driven
with other env settings or in other precisions, ``allow_identical = true`` runs that scored the
same on every track, as a check that a run repeats). ``{work}`` and every var are substituted in all
strings; an unknown name is an error before anything runs.

The runner is resumable: a stage whose ``done`` file exists is skipped, every command it runs
resumes on its own, and what ran is appended to ``WORK/recipe.jsonl`` (stage, command, exit code,
seconds). ``WORK/recipe.toml`` keeps the resolved recipe; running it again with other vars or
stages into the same work directory is refused, so the record describes the work.
"""

from __future__ import annotations

import dataclasses
import re
import shlex
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import tomli_w

from worldplan.config import ConfigError, read_config_text
from worldplan.files import JsonLinesWriter, hold_run_directory, read_json_lines, write_atomic
from worldplan.tracks import TestTrackError, refuse_test_range

LOG = "recipe.jsonl"
RESOLVED = "recipe.toml"
KINDS = ("run", "script", "select", "compare")
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_-]*$")
SHIPPED_PLANNER = "src/worldplan/pretrained/rhea.toml"


@dataclass(frozen=True)
class Selection:
    """The selection tracks: ``trials`` random tracks from ``first_seed``, ``workers`` at once."""

    first_seed: int = 8000
    trials: int = 20
    workers: int = 2


@dataclass(frozen=True)
class Gate:
    """A candidate ships only with at least ``min_tracks`` paired tracks and a gain of ``min_se``
    standard errors of the paired difference."""

    min_tracks: int = 100
    min_se: float = 2.0


@dataclass(frozen=True)
class Stage:
    """One step of a recipe; exactly one of run, script, select, compare is set."""

    name: str
    run: tuple[str, ...] = ()
    script: tuple[str, ...] = ()
    select: dict = field(default_factory=dict)
    compare: dict = field(default_factory=dict)
    needs: tuple[str, ...] = ()
    done: str = ""
    allow_failure: bool = False
    optional: bool = False  # runs only when --stages names it

    @property
    def kind(self) -> str:
        return next(kind for kind in KINDS if getattr(self, kind))


@dataclass(frozen=True)
class Recipe:
    name: str
    work: Path
    stages: tuple[Stage, ...]
    description: str = ""
    vars: dict[str, str] = field(default_factory=dict)
    selection: Selection = Selection()
    gate: Gate = Gate()


class StageFailed(Exception):
    """A stage's command exited non-zero (its exit code is ``code``)."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


def _keys(table: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(allowed))})")


def _typed(value, kind: type, where: str):
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise ConfigError(f"{where} must be {kind.__name__}, got {value!r}")
    return value


def _table(cls, table: dict, where: str):
    """``cls`` (a frozen dataclass of ints and floats) from ``table``, every key checked."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _keys(table, set(fields), where)
    values = {k: _typed(v, type(getattr(cls(), k)), f"{where}.{k}") for k, v in table.items()}
    made = cls(**values)
    for k in fields:
        if getattr(made, k) <= 0:
            raise ConfigError(f"{where}.{k} must be > 0, got {getattr(made, k)}")
    return made


def _strings(value, where: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where} must be a list of strings, got {value!r}")
    return tuple(value)


SELECT_KEYS = {"model", "out", "config", "set"}
COMPARE_KEYS = {"a", "b", "save", "gate", "allow_different", "allow_identical"}


def _stage(table: dict, index: int, commands: tuple[str, ...] | None) -> Stage:
    where = f"stage {index + 1}"
    if not isinstance(table.get("name"), str) or not NAME.match(table["name"]):
        raise ConfigError(f"{where}: name must be a word (letters, digits, - and _), got {table.get('name')!r}")
    where = f"stage {table['name']!r}"
    _keys(table, {f.name for f in dataclasses.fields(Stage)}, where)
    given = [kind for kind in KINDS if kind in table]
    if len(given) != 1:
        raise ConfigError(f"{where}: give exactly one of {', '.join(KINDS)} (got {', '.join(given) or 'none'})")
    kind = given[0]
    values = {"name": table["name"], "needs": _strings(table.get("needs", []), f"{where}.needs"),
              "done": _typed(table.get("done", ""), str, f"{where}.done"),
              "allow_failure": _typed(table.get("allow_failure", False), bool, f"{where}.allow_failure"),
              "optional": _typed(table.get("optional", False), bool, f"{where}.optional")}
    if kind in ("run", "script"):
        values[kind] = _strings(table[kind], f"{where}.{kind}")
        if not values[kind]:
            raise ConfigError(f"{where}.{kind} is empty")
        if kind == "run" and commands is not None and values["run"][0] not in commands:
            raise ConfigError(f"{where}.run: {values['run'][0]!r} is not a worldplan command ({', '.join(commands)})")
    else:
        spec = table[kind]
        if not isinstance(spec, dict):
            raise ConfigError(f"{where}.{kind} must be a table")
        if kind == "select" and {"vae", "mdrnn"} & set(spec):
            raise ConfigError(f"{where}.select: the keys vae and mdrnn are retired: a world model is one directory, "
                              f"give it as model = DIR")
        allowed, needed = (SELECT_KEYS, {"out", "model"}) if kind == "select" else (COMPARE_KEYS, {"a", "b", "save"})
        _keys(spec, allowed, f"{where}.{kind}")
        missing = sorted(needed - set(spec))
        if missing:
            raise ConfigError(f"{where}.{kind} needs {', '.join(missing)}")
        for key, value in spec.items():
            if key == "set":
                _strings(value, f"{where}.{kind}.set")
            elif key in ("gate", "allow_different", "allow_identical"):
                _typed(value, bool, f"{where}.{kind}.{key}")
            else:
                _typed(value, str, f"{where}.{kind}.{key}")
        values[kind] = dict(spec)
    return Stage(**values)


def _substitute(text: str, names: dict[str, str], where: str) -> str:
    def one(match: re.Match) -> str:
        key = match[1]
        if key not in names:
            raise ConfigError(f"{where}: {{{key}}} is not a var of this recipe (vars: {', '.join(sorted(names))})")
        return names[key]

    return re.sub(r"\{([A-Za-z_][A-Za-z0-9_]*)\}", one, text)


def _resolve(value, names: dict[str, str], where: str):
    """``value`` (a string, or lists and tables of them) with every {NAME} replaced."""
    if isinstance(value, str):
        return _substitute(value, names, where)
    if isinstance(value, (list, tuple)):
        return type(value)(_resolve(v, names, where) for v in value)
    if isinstance(value, dict):
        return {k: _resolve(v, names, where) for k, v in value.items()}
    return value


def parse_recipe(text: str, source: str = "recipe", overrides: dict[str, str] | None = None,
                 commands: tuple[str, ...] | None = None) -> Recipe:
    """A validated :class:`Recipe` from TOML ``text``, its vars set by ``overrides`` and
    substituted everywhere; a ``run`` stage must name one of ``commands`` where given (the
    command line's). Raises ConfigError in one line naming the key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source} is not valid TOML: {err}") from None
    _keys(data, {"recipe", "vars", "selection", "gate", "stage"}, source)
    head = data.get("recipe")
    if not isinstance(head, dict):
        raise ConfigError(f"{source}: a [recipe] table with name and work is needed")
    _keys(head, {"name", "description", "work"}, f"{source} [recipe]")
    for key in ("name", "work"):
        if not isinstance(head.get(key), str) or not head[key]:
            raise ConfigError(f"{source} [recipe]: {key} must be a non-empty string")
    variables = data.get("vars", {})
    if not isinstance(variables, dict) or not all(isinstance(v, str) for v in variables.values()):
        raise ConfigError(f"{source} [vars]: every var is a string (quote numbers: GAIN = \"8\")")
    for key in overrides or {}:
        if key not in variables:
            raise ConfigError(f"--var {key}: not a var of {source} (vars: {', '.join(sorted(variables)) or 'none'})")
    variables = variables | (overrides or {})
    bad = [k for k in variables if not re.match(r"[A-Za-z_][A-Za-z0-9_]*$", k) or k == "work"]
    if bad:
        raise ConfigError(f"{source} [vars]: {bad[0]!r} cannot be a var name")
    earlier: dict[str, str] = {}
    for key, value in variables.items():  # each var may name those above it
        earlier[key] = _substitute(value, earlier, f"{source} [vars].{key}")
    variables = earlier
    work = _substitute(head["work"], variables, f"{source} [recipe].work")
    names = variables | {"work": work}
    stages_data = data.get("stage", [])
    if not isinstance(stages_data, list) or not stages_data:
        raise ConfigError(f"{source}: no [[stage]] to run")
    stages = []
    for i, table in enumerate(stages_data):
        if not isinstance(table, dict):
            raise ConfigError(f"{source}: stage {i + 1} must be a table")
        stage = _stage(table, i, commands)
        stages.append(Stage(**{f.name: _resolve(getattr(stage, f.name), names, f"stage {stage.name!r}")
                               for f in dataclasses.fields(Stage)}))
    seen = [s.name for s in stages]
    twice = sorted({n for n in seen if seen.count(n) > 1})
    if twice:
        raise ConfigError(f"{source}: two stages are named {twice[0]!r}")
    selection = _table(Selection, data.get("selection", {}), f"{source} [selection]")
    try:
        refuse_test_range(selection.first_seed, selection.trials, f"{source} [selection]")
    except TestTrackError as err:
        raise ConfigError(str(err)) from None
    return Recipe(name=head["name"], work=Path(work), stages=tuple(stages), description=head.get("description", ""),
                  vars=variables, selection=selection, gate=_table(Gate, data.get("gate", {}), f"{source} [gate]"))


def load_recipe(path: Path, overrides: dict[str, str] | None = None, commands: tuple[str, ...] | None = None) -> Recipe:
    return parse_recipe(read_config_text(Path(path)), str(path), overrides, commands)


def resolved_toml(recipe: Recipe) -> str:
    """The recipe as run: vars substituted, defaults filled in (what ``WORK/recipe.toml`` keeps)."""
    def stage(s: Stage) -> dict:
        out = {"name": s.name, s.kind: list(getattr(s, s.kind)) if s.kind in ("run", "script") else getattr(s, s.kind)}
        return out | ({"needs": list(s.needs)} if s.needs else {}) | ({"done": s.done} if s.done else {}) \
            | ({"allow_failure": True} if s.allow_failure else {}) | ({"optional": True} if s.optional else {})

    return tomli_w.dumps({"recipe": {"name": recipe.name, "description": recipe.description, "work": str(recipe.work)},
                          "vars": recipe.vars, "selection": dataclasses.asdict(recipe.selection),
                          "gate": dataclasses.asdict(recipe.gate), "stage": [stage(s) for s in recipe.stages]})


def stage_argv(stage: Stage, recipe: Recipe) -> list[str]:
    """The command line a stage runs: worldplan arguments for run, select and compare; the
    interpreter and the script for script."""
    if stage.kind == "run":
        return list(stage.run)
    if stage.kind == "script":
        return [sys.executable, *stage.script]
    if stage.kind == "select":
        spec, sel = stage.select, recipe.selection
        sets = [word for kv in spec.get("set", []) for word in ("--set", kv)]
        return ["benchmark", "--trials", str(sel.trials), "--first-seed", str(sel.first_seed), "--workers",
                str(sel.workers), "--planner", "rhea", "--model", spec["model"], "--config",
                spec.get("config", SHIPPED_PLANNER), *sets, "--out", spec["out"], "--no-progress"]
    spec = stage.compare
    gate = recipe.gate
    gate = ["--min-tracks", str(gate.min_tracks), "--min-se", str(gate.min_se)] if spec.get("gate") else []
    allow = [flag for key, flag in (("allow_different", "--allow-different"), ("allow_identical", "--allow-identical"))
             if spec.get(key)]
    return ["compare", spec["a"], spec["b"], "--save", spec["save"], *gate, *allow]


def _check_resume(recipe: Recipe) -> None:
    """Refuse a work directory that holds another recipe's work (other vars, stages or gate)."""
    path = recipe.work / RESOLVED
    new = resolved_toml(recipe)
    if path.exists():
        old = tomllib.loads(path.read_text())
        now = tomllib.loads(new)
        for key in ("recipe", "vars", "selection", "gate", "stage"):
            if old.get(key) != now.get(key):
                raise ConfigError(f"{recipe.work} holds the work of another recipe ({key} differs from {path}); "
                                  f"use another work directory, or the same recipe and vars to resume")
    else:
        write_atomic(path, new.encode())


def _selected(recipe: Recipe, only: list[str] | None) -> list[Stage]:
    """The stages a run takes, in order: those ``only`` names, else all but the optional ones."""
    return [s for s in recipe.stages if (s.name in only if only else not s.optional)]


def check_stages(stages: list[Stage], recipe: Recipe, check: Callable[[list[str]], None]) -> None:
    """Every stage's command line checked by ``check`` (a worldplan command's parser and config)
    and every script found, before the first stage runs: a ConfigError naming the stage."""
    for stage in stages:
        argv = stage_argv(stage, recipe)
        if stage.kind == "script":
            if not stage.script[0].startswith("-") and not Path(stage.script[0]).is_file():  # -c CODE, -m MODULE
                raise ConfigError(f"stage {stage.name!r}: the script {stage.script[0]} does not exist")
            continue
        try:
            check(argv)
        except ConfigError as err:
            raise ConfigError(f"stage {stage.name!r} ({shlex.join(['worldplan', *argv])}): {err}") from None


def _finished_cleanly(recipe: Recipe) -> dict[str, bool]:
    """stage name -> whether its last recorded run in ``recipe.jsonl`` ended well (exit 0, or the
    finding, exit 1, of a stage allowed to fail; never an interrupt or a usage error)."""
    allowed = {s.name for s in recipe.stages if s.allow_failure}
    return {e["stage"]: e.get("exit") == 0 or (e["stage"] in allowed and e.get("exit") == 1)
            for e in read_json_lines(recipe.work / LOG) if isinstance(e, dict) and "stage" in e}


def run_recipe(recipe: Recipe, worldplan: Callable[[list[str]], int], only: list[str] | None = None,
               dry_run: bool = False, log=print, check: Callable[[list[str]], None] | None = None) -> list[dict]:
    """Run the recipe's stages in order (``only``: those named), skipping finished ones, each
    worldplan command by ``worldplan(argv) -> exit code`` (the command line's entry point); returns
    one record per stage (what ran, or why it was skipped). With ``check``, every stage's command
    line is checked by it before anything runs. A stage is finished when its ``done`` file exists
    and its last recorded run ended well (a ``done`` file of a run that failed is not enough).
    Raises StageFailed on a stage that failed and may not, FileNotFoundError on a missing input."""
    names = [s.name for s in recipe.stages]
    unknown = [n for n in only or [] if n not in names]
    if unknown:
        raise ConfigError(f"--stages {unknown[0]}: not a stage of {recipe.name} ({', '.join(names)})")
    if check is not None:
        check_stages(_selected(recipe, only), recipe, check)
    if not dry_run:
        recipe.work.mkdir(parents=True, exist_ok=True)
        hold_run_directory(recipe.work)
        _check_resume(recipe)
    cleanly = _finished_cleanly(recipe)
    done = []
    for stage in recipe.stages:
        if only and stage.name not in only:
            continue
        if stage.optional and not only:
            log(f"[{stage.name}] optional: runs only when named (--stages {stage.name})")
            continue
        argv = stage_argv(stage, recipe)
        shown = shlex.join(argv if stage.kind == "script" else ["worldplan", *argv])
        if stage.done and Path(stage.done).exists():
            if cleanly.get(stage.name, True):
                log(f"[{stage.name}] finished ({stage.done} exists)")
                done.append({"stage": stage.name, "skipped": "finished"})
                continue
            log(f"[{stage.name}] {stage.done} exists, but the stage's last run failed: running it again")
        missing = [p for p in stage.needs if not Path(p).exists()]
        if dry_run:
            log(f"[{stage.name}] {shown}" + (f"  (needs {', '.join(missing)}: not there yet)" if missing else ""))
            done.append({"stage": stage.name, "command": shown, "skipped": "dry run"})
            continue
        if missing:
            raise FileNotFoundError(f"stage {stage.name!r} needs {missing[0]}, which does not exist")
        log(f"[{stage.name}] {shown}")
        start = time.perf_counter()
        if stage.kind == "script":
            code = subprocess.run(argv).returncode
        else:
            code = worldplan(argv)
        entry = {"stage": stage.name, "command": shown, "exit": code, "seconds": round(time.perf_counter() - start, 1),
                 "finished": datetime.now(UTC).isoformat(timespec="seconds")}
        with JsonLinesWriter(recipe.work / LOG) as writer:
            writer.add(entry)
        done.append(entry)
        if code != 0 and not stage.allow_failure:
            raise StageFailed(f"stage {stage.name!r} failed (exit {code}): {shown}", code)
        if code != 0:
            log(f"[{stage.name}] exit {code}, allowed (a finding, not an error)")
    return done
