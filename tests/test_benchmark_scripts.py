"""Every script under benchmarks/ still runs (issue 37): each Python script's ``--help``, a small
real call of each script that can make one in seconds (most on the records committed under
benchmarks/results); and no shell scripts (experiments are recipes).

The scripts are found by glob, so a new one gets its ``--help`` checked without a line here, and
fails ``test_every_script_has_a_small_call_or_a_reason`` until it is given a small call below or a
reason in ``NO_SMALL_CALL``. Calls that take more than a few seconds are marked slow."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from script_loader import load_script, script_path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
RESULTS = BENCHMARKS / "results"
SHIPPED = ROOT / "src" / "worldplan" / "pretrained"
SCRIPTS = sorted(BENCHMARKS.rglob("*.py"))
SHELL_SCRIPTS = sorted(BENCHMARKS.rglob("*.sh"))
TIMEOUT = 300

# script -> the tests below that make its small call
SMALL_CALLS = {
    "selection_proxy.py": "test_selection_proxy_ranks_the_committed_runs",
    "planning_speed.py": "test_planning_speed_quick_times_the_shipped_planner_at_every_precision",
    "ensemble_speed.py": "test_ensemble_speed_times_the_shipped_planner_with_and_without_an_ensemble",
    "int8_ranking.py": "test_int8_ranking_scores_the_plans_of_a_short_drive_at_each_precision",
    "drive_stats.py": "test_drive_stats_drives_a_few_steps_with_each_driver",
    "expert_score.py": "test_expert_score_scores_one_short_track",
    "render_speed.py": "test_render_speed_checks_the_fast_frames_on_a_few_steps",
    "reward_probe.py": "test_reward_probe_imagines_the_fixed_plans",
    "wrong_way.py": "test_wrong_way_replays_a_few_steps",
    "train_speed.py": "test_train_speed_times_one_step_of_each_size",
    "collect_speed.py": "test_collect_speed_collects_tiny_runs",
    "value_foresight.py": "test_value_foresight_scores_the_value_on_a_fresh_labelled_dataset",
    "case_proxy.py": "test_case_proxy_drives_the_cases_of_two_committed_records",
    "model_directory.py": "test_model_directory_binds_a_vae_and_an_mdrnn_that_lie_apart",
    "decision_speed.py": "test_decision_speed_times_the_shipped_planner_beside_a_ppo_checkpoint",
}
# script -> why it has no small call (its --help is still checked)
NO_SMALL_CALL = {
    "reward_vs_score.py": "its seven models and their benchmark runs are fixed paths under runs/, which is not "
                          "committed; a call trains nothing but needs hours of benchmarks",
    "export_pretrained.py": "model1's export from a finished benchmarks/recipes/model1.toml run under runs/pretrained "
                            "(retired)",
    "ship_value.py": "model1's value head from a train-value run under runs/value (retired)",
}


def run_script(script: str, *args, expect_ok: bool = True) -> subprocess.CompletedProcess:
    """benchmarks/<script> with ``args`` in a fresh interpreter at the repository root; unless told
    otherwise, fails the test with the script's output when it does not exit 0."""
    command = [sys.executable, str(script_path(script.removesuffix(".py"))), *map(str, args)]
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT)
    if expect_ok:
        assert done.returncode == 0, f"{script} exited {done.returncode}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


# Runs each script given as __main__ with --help, one after the other, in one fresh interpreter (each
# would import torch on its own: seconds a script), the script's folder first on sys.path as for
# `python SCRIPT`; prints {script: {code, stdout, stderr}} as JSON.
HELP_EACH = """
import contextlib, io, json, os, runpy, sys, traceback
found = {}
for path in sys.argv[1:]:
    sys.argv, out, err, code = [path, "--help"], io.StringIO(), io.StringIO(), 0
    sys.path.insert(0, os.path.dirname(path))
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            runpy.run_path(path, run_name="__main__")
    except SystemExit as done:
        code = done.code if isinstance(done.code, int) else (0 if done.code is None else str(done.code))
    except BaseException:
        code, _ = "raised", err.write(traceback.format_exc())
    finally:
        sys.path.pop(0)
    found[path] = {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}
print(json.dumps(found))
"""


@pytest.fixture(scope="module")
def helps() -> dict[str, dict]:
    """Every script's ``--help``: exit code, stdout and stderr, from one subprocess."""
    done = subprocess.run([sys.executable, "-c", HELP_EACH, *map(str, SCRIPTS)], cwd=ROOT, capture_output=True,
                          text=True, timeout=TIMEOUT)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: str(p.relative_to(BENCHMARKS)))
def test_help_exits_0_and_prints_the_usage(script, helps):
    helped = helps[str(script)]
    assert helped["code"] == 0, helped["stderr"][-3000:]
    assert helped["stdout"].startswith(f"usage: {script.name}"), helped["stdout"][:500]
    assert "-h, --help" in helped["stdout"]


def test_experiments_are_recipes_not_shell_scripts():
    """A staged experiment is a recipe file (benchmarks/recipes, run by `worldplan recipe`: typed,
    validated, resumable, recorded), not a shell script."""
    assert not SHELL_SCRIPTS, f"write these as recipes under benchmarks/recipes: {SHELL_SCRIPTS}"


CONFIGS = sorted(p for p in BENCHMARKS.rglob("*.toml") if not {"recipes", "manifests", "results"} & set(p.parts))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(BENCHMARKS)))
def test_config_file_resolves(path):
    """Every config file the docs run a command with resolves (its includes, keys and values)."""
    from worldplan.config import load_config

    load_config(config_file=path)


def defined(test: str) -> bool:
    """Whether ``test`` (a test of this file, or ``FILE::NAME`` of another test file) exists."""
    if "::" in test:
        file, name = test.split("::")
        return f"\ndef {name}(" in (ROOT / "tests" / file).read_text()
    return callable(globals().get(test))


def test_every_script_has_a_small_call_or_a_reason():
    names = [script.name for script in SCRIPTS]
    assert len(names) == len(set(names)), "two scripts of one name: key SMALL_CALLS by path"
    uncovered = [n for n in names if n not in SMALL_CALLS and n not in NO_SMALL_CALL]
    assert not uncovered, f"give these a small call in this file, or a reason in NO_SMALL_CALL: {uncovered}"
    assert not set(SMALL_CALLS) & set(NO_SMALL_CALL)
    assert set(SMALL_CALLS) | set(NO_SMALL_CALL) <= set(names), "an entry for a script that is gone"
    missing = [test for test in SMALL_CALLS.values() if not defined(test)]
    assert not missing, f"SMALL_CALLS names tests that do not exist: {missing}"


# ---- on committed records: seconds


def test_selection_proxy_ranks_the_committed_runs(tmp_path):
    committed = json.loads((RESULTS / "selection" / "proxy.json").read_text())
    records = [path for name in committed["runs"] for path in RESULTS.glob(f"*/{name}.json")]
    assert len(records) == len(committed["runs"])
    run_script("selection_proxy.py", *records, "--sizes", "5", "50", "--draws", "200", "--save", tmp_path / "p.json")
    fresh = json.loads((tmp_path / "p.json").read_text())
    assert fresh["runs"] == committed["runs"] and fresh["tracks"] == committed["tracks"] == 100
    assert fresh["resolved_pairs"] == committed["resolved_pairs"]
    by_size = {r["tracks"]: r for r in fresh["rows"]}
    assert by_size[5]["spearman_mean"] < by_size[50]["spearman_mean"] <= 1.0  # more tracks rank better


# ---- planning speed


def rows_by_path(record: dict) -> dict[tuple[str, str], dict]:
    return {(r["path"], r["precision"]): r for r in record["rows"]}


def test_ensemble_speed_times_the_shipped_planner_with_and_without_an_ensemble(tmp_path):
    run_script("ensemble_speed.py", "--members", "3", "--decisions", "5", "--out", tmp_path / "speed.json")
    rows = json.loads((tmp_path / "speed.json").read_text())["rows"]
    assert set(rows) == {"shipped", "ensemble of 3, pessimism 1"}
    assert rows["shipped"]["x_shipped"] == 1.0
    assert all(r["decisions"] == 5 and r["median_ms"] > 0 for r in rows.values())


def test_ensemble_speed_takes_the_ensemble_as_a_model_directory(tmp_path):
    from worldplan.models.checkpoint import load_model, save_model
    from worldplan.models.world_model import write_manifest

    model = tmp_path / "ensemble"
    model.mkdir()
    save_model(model / "model.pt", load_model(SHIPPED / "mdrnn.pt", "mdrnn").with_ensemble(2))
    write_manifest(model, SHIPPED / "vae.pt", model / "model.pt")  # as train-ensemble --out writes it
    run_script("ensemble_speed.py", "--ensemble", model, "--decisions", "5", "--out", tmp_path / "speed.json")
    record = json.loads((tmp_path / "speed.json").read_text())
    assert set(record["rows"]) == {"shipped", "ensemble of 2, pessimism 1"}
    assert record["ensemble"].endswith("ensemble")


def test_planning_speed_quick_times_the_shipped_planner_at_every_precision(tmp_path):
    from worldplan.planning.precision import NEEDS, PRECISIONS, supported

    done = run_script("planning_speed.py", "--quick", "--out", tmp_path / "speed.json")
    record = json.loads((tmp_path / "speed.json").read_text())
    assert record["settings"]["rhea"]["planner"]["value_weight"] > 0  # the shipped planner, value and all
    assert record["arch"]["value_hidden"] > 0 and record["decisions"] == 5
    rows = rows_by_path(record)
    timed = [p for p in PRECISIONS if supported(p)]
    assert "float32" in timed
    assert set(rows) == {("naive", "float32")} | {(path, p) for path in ("stepwise", "imagine") for p in PRECISIONS}
    for (path, precision), row in rows.items():
        if path == "naive" or precision in timed:
            assert row["decisions"] == 5 and row["ms_p50"] > 0 and row["plan_steps_per_s"] > 0, row
            assert row["x_naive"] == pytest.approx(rows["naive", "float32"]["ms_p50"] / row["ms_p50"])
        else:
            assert row["skipped"] == f"skipped: needs {' or '.join(NEEDS[precision])}, which this CPU lacks"
    imagine = rows["imagine", "float32"]
    assert imagine["computed_steps_per_s"] < imagine["plan_steps_per_s"]  # prefix reuse skips steps
    assert (tmp_path / "speed.md").read_text().startswith(f"cpu: {record['cpu']}")
    assert "| shipped RHEA (pretrained/rhea.toml, value w 0.1) | imagine | float32 |" in done.stdout


def test_int8_ranking_scores_the_plans_of_a_short_drive_at_each_precision(tmp_path):
    """Two states of a 10-frame drive of the shipped agent: float32's own scores agree with
    themselves, so every low precision is compared with a reference it can fall short of."""
    run_script("int8_ranking.py", "--steps", "10", "--every", "5", "--plans", "8", "--out", tmp_path / "rank.json")
    record = json.loads((tmp_path / "rank.json").read_text())
    result = record["result"]
    assert {"int8, 8-bit activations", "int8, 7-bit activations"} <= set(result)
    for kinds in result.values():
        assert set(kinds) == {"evolved", "random"}
        for row in kinds.values():
            assert row["states"] == 2 and -1 <= row["spearman_min"] <= row["spearman_mean"] <= 1
            assert 0 <= row["same_best"] <= 1 and row["regret_sd_mean"] >= 0
    assert result["int8, 7-bit activations"]["random"]["plans_mean"] == 8
    assert (tmp_path / "rank.md").read_text().startswith(f"cpu: {record['cpu']}")


def test_int8_ranking_agrees_with_float32_exactly_on_float32():
    """The measure itself: a precision scored against itself agrees fully (Spearman 1, no regret),
    and a reversed ranking is found out."""
    ranking = load_script("int8_ranking")
    reference = np.array([3.0, 1.0, 2.0, 5.0])
    same = ranking.agreement(reference, reference.copy())
    assert same == {"spearman": pytest.approx(1.0), "same_best": True, "regret_sd": 0.0}
    reversed_ = ranking.agreement(reference, -reference)
    assert reversed_["spearman"] == pytest.approx(-1.0) and not reversed_["same_best"]
    assert reversed_["regret_sd"] == pytest.approx((5.0 - 1.0) / reference.std())


def test_planning_speed_skips_a_valued_planner_on_a_model_without_a_value(tmp_path, tiny_checkpoints):
    _, mdrnn = tiny_checkpoints  # no value head; their folder holds vae.pt and mdrnn.pt: a model
    run_script("planning_speed.py", "--model", mdrnn.parent, "--settings", "rhea", "thesis", "--precision", "float32",
               "--decisions", "5", "--out", tmp_path / "speed.json")
    record = json.loads((tmp_path / "speed.json").read_text())
    assert record["precisions"] == {"float32": "float32"} and record["model"] == str(mdrnn.parent)
    rhea = [r for r in record["rows"] if r["key"] == "rhea"]
    assert len(rhea) == 1 and rhea[0]["skipped"].endswith("but the model has no value head")
    thesis = {(r["path"], r["precision"]) for r in record["rows"] if r["key"] == "thesis" and "ms_p50" in r}
    assert thesis == {("naive", "float32"), ("stepwise", "float32"), ("imagine", "float32")}


def test_planning_speed_says_why_a_cpu_without_the_flags_skips_a_precision():
    from worldplan.planning.precision import NEEDS

    precisions = load_script("planning_speed").precisions
    assert precisions(["float32", "bfloat16", "int8"], frozenset()) == {
        "float32": None, "bfloat16": f"skipped: needs {' or '.join(NEEDS['bfloat16'])}, which this CPU lacks",
        "int8": f"skipped: needs {' or '.join(NEEDS['int8'])}, which this CPU lacks"}
    assert list(precisions(["int8", "float32", "bfloat16"], frozenset({"avx512_vnni", "avx512_bf16"}))) == [
        "float32", "bfloat16", "int8"]  # in one order, whatever the order asked
    assert precisions(["auto", "float32"], frozenset({"avx512_vnni"})) == {"float32": None, "int8": None}
    assert precisions(["auto"], frozenset()) == {"float32": None}


# ---- a few steps of the real game: seconds each


def test_drive_stats_drives_a_few_steps_with_each_driver(tmp_path):
    run_script("drive_stats.py", "--seeds", "5000", "--steps", "4", "--drivers", "rhea", "expert", "--out", tmp_path)
    rows = json.loads((tmp_path / "drive_stats.json").read_text())["rows"]
    assert [(r["driver"], r["seed"], r["steps"]) for r in rows] == [("rhea", 5000, 4), ("expert", 5000, 4)]
    assert (tmp_path / "drive_stats.png").stat().st_size > 0


def test_expert_score_scores_one_short_track():
    done = run_script("expert_score.py", "--tracks", "1", "--workers", "1", "--set", "collect.max_steps=20")
    assert "track seed     0: score" in done.stdout and " in 20 steps" in done.stdout
    assert "expert on 1 tracks (seeds 0..0): mean" in done.stdout


def test_render_speed_checks_the_fast_frames_on_a_few_steps():
    done = run_script("render_speed.py", "--rounds", "1", "--tracks", "1", "--steps", "5")
    assert "5 steps each, every frame equal" in done.stdout and "ms with the zoom frames undrawn" in done.stdout


def test_reward_probe_imagines_the_fixed_plans():
    done = run_script("reward_probe.py", "--after", "3", "--steps", "2")
    assert "track 5, expert, step 3" in done.stdout
    assert "  2 imagined steps:" in done.stdout


def test_wrong_way_replays_a_few_steps(tmp_path):
    record = RESULTS / "road8-round1/select-road8-round1.json"  # the shipped model's drives of tracks 8000..
    done = run_script("wrong_way.py", "--seed", "8000", "--steps", "3", "--model", SHIPPED, "--config",
                      SHIPPED / "rhea.toml", "--record", record, "--out", tmp_path / "replay.json")
    replay = json.loads((tmp_path / "replay.json").read_text())
    assert replay["steps"] == 3 and replay["trial"] == 0
    recorded = next(t["score"] for t in json.loads(record.read_text())["trials"] if t["seed"] == 8000)
    assert replay["recorded_score"] == recorded and "not the same episode" in done.stderr  # 3 steps of 950
    assert all(len(values) == 3 for values in replay["log"].values())
    assert all(len(fitness) == 3 for fitness in replay["log"]["probe_fitness"])  # left, right, straight
    assert "summary" in replay


# ---- slower: tens of seconds


@pytest.mark.slow
def test_train_speed_times_one_step_of_each_size():
    done = run_script("train_speed.py", "--steps", "1", "--warmup", "0", "--threads", "1", "--tiny-only")
    assert done.stdout.count("images/s") == 1 and done.stdout.count("frames/s") == 1 and "tiny" in done.stdout
    done = run_script("train_speed.py", "--vae-variants", "--rounds", "1", "--steps", "1", "--warmup", "0",
                      "--batch", "4", "--threads", "1")
    assert "| float32 |" in done.stdout and "| 1.00 |" in done.stdout


@pytest.mark.slow
def test_collect_speed_collects_tiny_runs():
    done = run_script("collect_speed.py", "--episodes", "1", "--steps", "5", "--rounds", "1", "--memory-episodes", "2")
    assert "speed-up K=2 / K=1" in done.stdout and "collector peak memory" in done.stdout


@pytest.mark.slow
def test_value_foresight_scores_the_value_on_a_fresh_labelled_dataset(tmp_path):
    data = tmp_path / "data"
    subprocess.run([sys.executable, "-m", "worldplan", "collect", "--episodes", "2", "--workers", "1", "--policy",
                    "expert", "--start", "default", "--set", "collect.max_steps=80", "--out", str(data),
                    "--no-progress"], cwd=ROOT, check=True, capture_output=True, timeout=TIMEOUT)
    done = run_script("value_foresight.py", data, "--model", SHIPPED, "--split", "all", "--horizon", "5", "--beyond",
                      "5", "--out", tmp_path / "foresight.json")
    result = json.loads((tmp_path / "foresight.json").read_text())
    assert result["episodes"] == 2 and result["horizon"] == 5
    assert result["all"]["doomed"]["cases"] + result["all"]["safe"]["cases"] > 0
    assert "2 training and held-out episodes" in done.stdout


@pytest.mark.slow
def test_case_proxy_drives_the_cases_of_two_committed_records(tmp_path):
    value = RESULTS / "value"
    shipped = SHIPPED  # model1's weights are out of the tree
    run_script("case_proxy.py", value / "rhea-value0-seed0.json", value / "rhea-value0.1-seed0.json", "--steps", "2",
               "--model", f"rhea-value0-seed0={shipped}", "--model", f"rhea-value0.1-seed0={shipped}",
               "--save", tmp_path / "cases.json")
    result = json.loads((tmp_path / "cases.json").read_text())
    assert [r["run"] for r in result["rows"]] == ["rhea-value0-seed0", "rhea-value0.1-seed0"]
    assert result["steps"] == 2 and all(len(r["cases"]) == 5 for r in result["rows"])


def test_model_directory_binds_a_vae_and_an_mdrnn_that_lie_apart(tmp_path, tiny_checkpoints):
    from worldplan.models.world_model import model_files

    vae, mdrnn = tiny_checkpoints
    run_script("model_directory.py", tmp_path / "pair", vae, mdrnn)
    files = model_files(tmp_path / "pair")
    assert (files.vae, files.mdrnn) == (vae.resolve(), mdrnn.resolve())
    assert files.load().n_z == 32  # what the manifest names loads and fits together
    missing = run_script("model_directory.py", tmp_path / "none", vae, tmp_path / "nope.pt", expect_ok=False)
    assert missing.returncode != 0 and "nope.pt: no such file" in missing.stderr
    assert not (tmp_path / "none").exists()


def test_decision_speed_times_the_shipped_planner_beside_a_ppo_checkpoint(tmp_path, cfg):
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    from worldplan.baselines.ppo import new_model, training_games

    one = replace(cfg, ppo=replace(cfg.ppo, envs=1))
    games = training_games(one, 0, processes=False)
    new_model(one, games).save(tmp_path / "ppo.zip")  # an untrained policy decides as fast as a trained one
    games.close()
    run_script("decision_speed.py", "--ppo", tmp_path / "ppo.zip", "--steps", "4", "--rounds", "1",
               "--out", tmp_path / "speed.json")
    rows = json.loads((tmp_path / "speed.json").read_text())["rows"]
    assert rows["planner"]["frames"] == rows["ppo"]["frames"] == 4
    assert rows["ppo"]["decisions"] == 2  # PPO decides on every second frame, the shipped planner on each
    assert rows["planner"]["decisions"] == 4 and rows["planner"]["ms_per_frame"] > 0
