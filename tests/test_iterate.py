"""The iterative trainer: two tiny rounds end to end, then a rerun that redoes nothing, and the same
run carried to a new directory without its data (worldplan carry-run)."""

import json
from pathlib import Path

import numpy as np
import pytest

from worldplan.cli import main
from worldplan.data.dataset import Dataset

FAST = ["--set", "env.time_limit=110", "--set", "train_vae.epochs=1", "--set", "train_mdrnn.epochs=2",
        "--set", "iterate.benchmark_trials=1", "--set", "iterate.model_test_steps=10"]


@pytest.mark.slow
def test_two_rounds_end_to_end_resume_and_carry(tmp_path, capsys):
    out = tmp_path / "it"
    small = [*FAST, "--set", "iterate.initial_episodes=4", "--set", "collect.max_steps=50"]
    assert main(["iterate", "--preset", "tiny", "--out", str(out), "--no-progress", *small]) == 0
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [r["round"] for r in rounds] == [0, 1]
    assert rounds[1]["frames"] > rounds[0]["frames"]  # round 1 trained on the agent's data too
    assert rounds[0]["kept"] and rounds[1]["best_before"] == 0 and rounds[1]["paired_tracks"] == 1  # kept if better
    assert rounds[1]["kept"] == (rounds[1]["gain_over_best"] > 0)
    assert rounds[0]["vae"] == str(out / "round_00/vae/model.pt")
    agent_data = Dataset([out / "data/round_01"])
    assert {e.meta["policy"] for e in agent_data} == {"agent"} and len(agent_data) == 2
    assert {e.meta["policy"] for e in Dataset([out / "data/round_00"])} == {"brownian"}
    for r in ("round_00", "round_01"):
        for part in ("vae/model.pt", "mdrnn/model.pt", "model_test/model_test.json", "benchmark/trials.jsonl"):
            assert (out / r / part).is_file(), f"{r}/{part}"
    assert list((out / "tb").glob("events.out.tfevents.*"))
    capsys.readouterr()
    before = (out / "rounds.jsonl").read_text()
    assert main(["iterate", "--preset", "tiny", "--out", str(out), "--no-progress", *small]) == 0
    assert (out / "rounds.jsonl").read_text() == before  # finished rounds are not redone
    assert "round" in capsys.readouterr().out

    # carried without its data: the kept models and check trials travel, the episodes are collected again
    from worldplan import carry

    records, models, moved = tmp_path / "records", tmp_path / "models/it", tmp_path / "moved"
    manifest = carry.save(out, records, str(models), log=lambda _: None)
    kept = [r["round"] for r in rounds if r["kept"]]
    assert sorted(p.name for p in tmp_path.glob("models/*")) == [f"it-round{r}" for r in kept]
    assert manifest["rounds"]["1"]["check"] == "round_01-select.json"
    learned = json.loads((models.parent / "it-round0/lineage.json").read_text())  # the lineage travels with it
    assert {e["dir"] for e in learned["data"]} == {str(out / "data/round_00")} and learned["complete"]
    assert (records / "round_01-model_test.json").is_file()
    (models.parent / "it-round0/vae.pt").write_bytes(b"not the VAE")
    with pytest.raises(carry.CarryError, match="not the file the run used"):
        carry.restore_run(records, moved, log=lambda _: None)
    assert not moved.exists()  # a bad file is found before anything is written
    (models.parent / "it-round0/vae.pt").write_bytes((out / "round_00/vae/model.pt").read_bytes())
    carry.restore_run(records, moved, log=lambda _: None)
    assert main(["iterate", "--preset", "tiny", "--out", str(moved), "--no-progress", *small]) == 0
    assert (moved / "rounds.jsonl").read_text() == before.replace(str(out), str(moved))  # no round redone
    for data in ("data/round_00", "data/round_01"):  # the same episodes, driven again by the same models
        again, first = Dataset([moved / data]), Dataset([out / data])
        for a, b in zip(again, first, strict=True):
            np.testing.assert_array_equal(a.actions, b.actions)
            np.testing.assert_array_equal(a.frames, b.frames)


def test_a_refinement_round_is_kept_only_by_its_paired_gain():
    from worldplan.iterate import paired_gain

    best = [{"seed": 1, "score": 100.0}, {"seed": 2, "score": 300.0}]
    assert paired_gain(best, [{"seed": 2, "score": 350.0}, {"seed": 1, "score": 80.0}]) == (15.0, 2)
    with pytest.raises(ValueError, match="share no finished track"):
        paired_gain(best, [{"seed": 3, "score": 0.0}])


def test_a_run_directory_resumes_only_the_way_it_began_and_a_prior_is_refused(tmp_path, tiny_checkpoints):
    from worldplan.config import ConfigError, load_config
    from worldplan.iterate import iterate
    from worldplan.models.world_model import ModelFiles

    vae, mdrnn = tiny_checkpoints
    cfg = load_config("tiny")
    with pytest.raises(ConfigError, match="fits no policy prior"):
        iterate(load_config("tiny", overrides=["planner.prior_plans=1"]), tmp_path / "prior")
    (tmp_path / "nothing").mkdir()
    (tmp_path / "nothing/rounds.jsonl").write_text(json.dumps({"round": 0, "kept": True, "from": "nothing"}) + "\n")
    with pytest.raises(ConfigError, match="started from nothing; resume it the same way"):
        iterate(cfg, tmp_path / "nothing", ModelFiles(vae, mdrnn), [tmp_path])
    (tmp_path / "old").mkdir()
    (tmp_path / "old/rounds.jsonl").write_text(json.dumps({"round": 0, "score_mean": 1.0}) + "\n")
    with pytest.raises(ConfigError, match="an earlier version of the trainer"):
        iterate(cfg, tmp_path / "old")
    with pytest.raises(ConfigError, match="has no value head"):
        iterate(load_config("tiny", overrides=["planner.value_weight=0.1"]), tmp_path / "v", ModelFiles(vae, mdrnn),
                [tmp_path])


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny dataset and a model with a value head to refine: (vae, mdrnn, data), the model the
    directory of its vae.pt and mdrnn.pt."""
    import torch

    from worldplan.config import load_config
    from worldplan.data.collector import collect
    from worldplan.models.checkpoint import save_model
    from worldplan.models.mdrnn import MDRNN
    from worldplan.models.vae import ConvVAE

    root = tmp_path_factory.mktemp("trained")
    assert collect(load_config("tiny", overrides=["collect.episodes=6", "collect.max_steps=60"]), root / "data",
                   progress=False).complete
    torch.manual_seed(0)
    save_model(root / "vae.pt", ConvVAE(32))
    save_model(root / "mdrnn.pt", MDRNN(32, 24, 3).with_value_head(8))  # not the tiny preset's 32 and 16 units
    return root / "vae.pt", root / "mdrnn.pt", root / "data"


def refine_args(trained, out, margin):
    vae, _, data = trained
    return ["iterate", "--preset", "tiny", "--model", str(vae.parent), "--data", str(data),
            "--out", str(out), "--no-progress", *FAST, "--set", "train_value.epochs=1",
            "--set", "iterate.episodes_per_iteration=1", "--set", f"iterate.keep_margin={margin}",
            "--set", "planner.value_weight=0.1", "--set", "planner.population=4", "--set", "planner.generations=2",
            "--set", "collect.max_steps=40"]


@pytest.fixture(scope="module")
def refined(trained, tmp_path_factory):
    """Three rounds from the given model with a margin no round can beat: (out, its arguments)."""
    out = tmp_path_factory.mktemp("refined") / "refine"
    args = [*refine_args(trained, out, 1e9), "--iterations", "3"]
    assert main(args) == 0
    return out, args


@pytest.mark.slow
def test_refining_a_trained_model_fine_tunes_from_the_best_round_and_resumes(trained, refined, capsys):
    """Rounds from a given model with a value head: each collects with the best model so far,
    fine-tunes its MDRNN, fits the value again and drives the check track; with a margin no round
    can beat, every round starts again from the given model; a rerun redoes nothing."""
    from worldplan.models.checkpoint import load_model

    out, args = refined
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [(r["round"], r["kept"]) for r in rounds] == [(0, True), (1, False), (2, False)]
    assert [r["best_before"] for r in rounds[1:]] == [0, 0] and rounds[2]["paired_tracks"] == 1
    refined_model = load_model(out / "round_02/value/model.pt")
    assert refined_model.value_head is not None and (refined_model.hidden, refined_model.value_hidden) == (24, 8)
    assert _agent_of(out / "data/round_02").mdrnn.resolve() == Path(trained[1]).resolve()  # the best drove
    assert {e.meta["policy"] for e in Dataset([out / "data/round_01"])} == {"agent"}
    before = (out / "rounds.jsonl").read_text()
    assert main(args) == 0
    assert (out / "rounds.jsonl").read_text() == before
    assert "best: round 0" in capsys.readouterr().out


@pytest.mark.slow
def test_a_kept_round_is_the_best_the_next_round_starts_from_even_after_a_restart(trained, tmp_path):
    out = tmp_path / "refine"
    args = refine_args(trained, out, -1e9)  # every round beats the best
    assert main([*args, "--iterations", "2"]) == 0
    assert main([*args, "--iterations", "3"]) == 0  # one more round, in a new process's place
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    assert [(r["round"], r["kept"]) for r in rounds] == [(0, True), (1, True), (2, True)]
    assert rounds[2]["best_before"] == 1
    assert _agent_of(out / "data/round_02").mdrnn.resolve() == (out / "round_01/value/model.pt").resolve()


@pytest.mark.slow
def test_round_zero_is_taken_from_a_record_of_the_same_model_and_planner_and_refused_from_another(
        trained, refined, tmp_path, capsys):
    """--baseline: round 0's check tracks from a benchmark of the given model instead of driving
    them again, the next round paired with them; a record of other settings, tracks or files is
    refused before anything runs."""
    from worldplan.models.world_model import write_manifest

    driven = refined[0]  # its round 0 drove the given model on the check track
    record = driven / "round_00/benchmark"
    out = tmp_path / "taken"
    args = refine_args(trained, out, 1e9)
    assert main([*args, "--iterations", "2", "--baseline", str(record)]) == 0
    rounds = [json.loads(line) for line in (out / "rounds.jsonl").read_text().splitlines()]
    first = json.loads((driven / "rounds.jsonl").read_text().splitlines()[0])
    assert rounds[0]["score_mean"] == first["score_mean"] and rounds[0]["baseline"] == str(record)
    assert not (out / "round_00/benchmark").exists() and (out / "round_00/baseline.json").is_file()
    assert rounds[1]["paired_tracks"] == 1 and (out / "round_01/benchmark/trials.jsonl").is_file()
    capsys.readouterr()
    other = tmp_path / "other"  # the given VAE with round 1's MDRNN: another model than the record's
    other.mkdir()
    write_manifest(other, trained[0], out / "round_01/value/model.pt")
    garbage = tmp_path / "garbage.json"
    garbage.write_text("{}")
    refusals = [("planner.population", record, ["--set", "planner.population=5"]),
                ("holds no trial 0 on track 5", record, ["--set", "iterate.benchmark_seed=5"]),
                ("sha256", record, ["--model", str(other)]),  # the last --model counts
                ("not a benchmark record", garbage, [])]
    for i, (reason, where, extra) in enumerate(refusals):
        fresh = tmp_path / f"refused-{i}"
        assert main([*refine_args(trained, fresh, 1e9), *extra, "--iterations", "1", "--baseline", str(where)]) == 2
        assert reason in capsys.readouterr().err and not list(fresh.iterdir())  # nothing written


@pytest.mark.parametrize("refinement, planner", [
    ("refine_road8.toml", "src/worldplan/pretrained/rhea.toml"),  # the shipped planner
    ("refine_model2.toml", "benchmarks/models/road8/rhea.toml"),  # the one shipped when model2's round 1 drove
    ("from_nothing.toml", "src/worldplan/pretrained/rhea.toml"),
    ("excursions.toml", "src/worldplan/pretrained/rhea.toml"),
    ("noise_free.toml", "src/worldplan/pretrained/rhea.toml"),
    ("weighted.toml", "src/worldplan/pretrained/rhea.toml"),
    ("refine_where_wrong.toml", "src/worldplan/pretrained/rhea.toml"),  # judged by it; it collects harder
])
def test_the_refinement_configs_plan_with_the_planner_shipped_at_their_time(refinement, planner):
    from pathlib import Path

    from worldplan.config import load_config

    root = Path(__file__).parents[1]
    refine = load_config(None, root / "benchmarks" / "configs" / refinement, [])
    assert refine.planner == load_config(base_file=root / planner).planner
    assert (refine.iterate.benchmark_trials, refine.iterate.benchmark_seed) == (20, 8000)  # the selection tracks


def test_the_excursion_refinement_differs_from_the_run_it_refines_only_in_its_exploration_tracks_and_rounds():
    from pathlib import Path

    from worldplan.config import first_difference, load_config

    root = Path(__file__).parents[1] / "benchmarks" / "configs"
    base, excursions = (load_config(None, root / name, []) for name in ("from_nothing.toml", "excursions.toml"))
    assert excursions.collect.agent_excursions > 0 and base.collect.agent_excursions == 0
    assert first_difference(base, excursions, ("env", "vae", "mdrnn", "train_mdrnn", "value", "planner", "collect",
                                               "iterate"),
                            ("collect.agent_noise", "collect.agent_excursions", "collect.seed",
                             "iterate.iterations")) is None


def test_the_weighted_refinement_differs_from_the_noise_free_one_only_in_its_batches_tracks_and_rounds():
    from pathlib import Path

    from worldplan.config import first_difference, load_config

    root = Path(__file__).parents[1] / "benchmarks" / "configs"
    noise_free, weighted = (load_config(None, root / name, []) for name in ("noise_free.toml", "weighted.toml"))
    assert weighted.train_mdrnn.policy_weights == {"brownian": 0.35} and not noise_free.train_mdrnn.policy_weights
    assert first_difference(noise_free, weighted, ("env", "vae", "mdrnn", "train_mdrnn", "value", "train_value",
                                                   "planner", "collect", "iterate"),
                            ("train_mdrnn.policy_weights", "collect.seed", "iterate.iterations")) is None


def test_error_weighting_needs_rounds_that_fine_tune(tmp_path):
    from dataclasses import replace

    from worldplan.config import ConfigError, load_config
    from worldplan.iterate import iterate

    cfg = load_config("tiny")
    cfg = replace(cfg, train_mdrnn=replace(cfg.train_mdrnn, error_weight=0.5),
                  iterate=replace(cfg.iterate, fine_tune=False))
    with pytest.raises(ConfigError, match="set iterate.fine_tune = true"):
        iterate(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_the_agent_may_collect_with_the_settings_that_fail_and_be_judged_by_its_own():
    from dataclasses import replace

    from worldplan.config import ConfigError, load_config
    from worldplan.iterate import collecting_planner

    cfg = load_config("tiny")
    assert collecting_planner(cfg) is cfg  # nothing asked: the same planner
    harder = collecting_planner(replace(cfg, iterate=replace(cfg.iterate, collect_planner={"gas_cap": 0.5,
                                                                                            "generations": 4.0})))
    assert (harder.planner.gas_cap, harder.planner.generations) == (0.5, 4) and isinstance(harder.planner.generations,
                                                                                          int)
    assert cfg.planner.gas_cap == 0.3  # the judged planner is left as it was
    with pytest.raises(ConfigError, match="gas_cap"):
        collecting_planner(replace(cfg, iterate=replace(cfg.iterate, collect_planner={"gas_cap": 2.0})))
    with pytest.raises(ConfigError, match="iterate.collect_planner.temperature: unknown name"):
        load_config("tiny", overrides=["iterate.collect_planner={temperature = 1.0}"])


def _agent_of(collected: Path):
    """The model directory that drove a collection (its config's collect.agent_model), as files."""
    import tomllib

    from worldplan.models.world_model import model_files

    return model_files(tomllib.loads((collected / "config.toml").read_text())["collect"]["agent_model"])
