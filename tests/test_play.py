"""A tiny-model agent on real tracks: play and benchmark end to end."""

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.config import EnvConfig, PlannerConfig
from worldplan.data.rollout import Scripted, drive
from worldplan.env import make_env
from worldplan.evaluation.benchmark import TRIALS, DriveMeter, read_trials
from worldplan.evaluation.episode import run_episode
from worldplan.models.checkpoint import load_model, save_model
from worldplan.models.world_model import ModelFiles
from worldplan.planning.agent import load_agent
from worldplan.planning.precision import cpu_summary, resolve


@pytest.fixture
def checkpoints(tiny_checkpoints):
    return tiny_checkpoints


@pytest.mark.parametrize("planner", ["rhea", "rmhc", "random_shooting", "cem", "mcts", "random", "nothing"])
def test_a_tiny_model_agent_drives_a_real_track_for_50_steps(checkpoints, planner):
    cfg = PlannerConfig(name=planner, horizon=4, generations=3, population=4, mcts_iterations=8)
    agent = load_agent(ModelFiles(*checkpoints), cfg)
    env = make_env(EnvConfig())
    result = run_episode(env, agent, seed=3, max_steps=50)
    assert result.steps == 50 and len(result.decision_ms) == 50
    assert np.isfinite(result.score)
    again = run_episode(env, load_agent(ModelFiles(*checkpoints), cfg), seed=3, max_steps=50)
    assert again.score == result.score  # same seeds, same episode


def test_a_holding_agent_plans_once_per_action_and_plays_it_for_its_frames(checkpoints):
    cfg = PlannerConfig(name="rhea", horizon=4, generations=2, population=4, action_repeat=3, shift_buffer=True,
                        hold_actions=True)
    agent = load_agent(ModelFiles(*checkpoints), cfg)
    played = []
    result = run_episode(make_env(EnvConfig()), agent, seed=3, max_steps=31,
                         on_step=lambda t, frame, action: played.append(action))
    assert result.steps == 31 and len(result.decision_ms) == 11  # frames 0, 3, ..., 30 plan
    runs = np.array(played[:30]).reshape(10, 3, 3)
    assert (runs == runs[:, :1]).all()  # each planned action is played for three frames
    assert len({tuple(r[0]) for r in runs}) > 1  # and the plans change from one action to the next
    every_frame = run_episode(make_env(EnvConfig()),
                              load_agent(ModelFiles(*checkpoints), replace(cfg, hold_actions=False)), seed=3,
                              max_steps=31)
    assert len(every_frame.decision_ms) == 31


def test_play_writes_video_map_and_result(checkpoints, tmp_path, capsys):
    vae, _ = checkpoints
    threads = torch.get_num_threads()
    assert main(["play", "--model", str(vae.parent), "--steps", "30", "--seed", "2", "--live",
                 "--out", str(tmp_path), "--set", "planner.generations=2", "--set", "planner.population=4",
                 "--set", f"executor.threads={threads + 1}"]) == 0
    assert torch.get_num_threads() == threads  # given back when play is done
    assert "score" in capsys.readouterr().out
    for name in ("play.mp4", "trajectory.png", "result.json"):
        assert (tmp_path / name).stat().st_size > 1000
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["steps"] == 30 and result["config"]["planner"]["population"] == 4
    assert result["torch_threads"] == threads + 1  # planned with a benchmark worker's threads


def test_the_benchmark_records_how_the_car_drove():
    env = make_env(EnvConfig())
    weave = [np.array([0.5 if t // 10 % 2 == 0 else -0.5, 0.3, 0.0], dtype=np.float32) for t in range(40)]
    actions = weave + [np.array([0.0, 0.0, 1.0], dtype=np.float32)] * 10 + [np.zeros(3, np.float32)] * 30
    meter = DriveMeter(env)
    assert drive(env, Scripted(np.stack(actions)), seed=3, max_steps=80, on_action=meter).steps == 80
    drove = meter.stats()
    assert drove["mean_gas"] == pytest.approx(0.3 * 40 / 80) and drove["brake_pct"] == pytest.approx(100 * 10 / 80)
    assert drove["reversals_per_100"] == pytest.approx(100 * 3 / 80)  # +, -, +, -: three sign changes
    assert drove["grass_steps"] == 0 and drove["road_speed"] > 1  # a weave at 0.3 gas stays on the road
    assert drove["longest_still_steps"] >= 30  # braked to a standstill and stood there
    assert meter.speed[0] < 1 < max(meter.speed[:40])
    assert drove["backwards_steps"] == 0 and max(np.abs(meter.angle)) < np.pi / 2  # along the track all the way
    _, n_tiles = env.tiles
    assert len(drove["missed_tiles"]) == n_tiles - env.tiles[0] > 0 and 0 not in drove["missed_tiles"]
    assert drove["missed_tiles"] == sorted(drove["missed_tiles"]) and max(drove["missed_tiles"]) < n_tiles
    assert DriveMeter(env).stats() == {"missed_tiles": None, "longest_still_steps": 0, "grass_steps": 0,
                                       "backwards_steps": 0, "road_speed": None, "mean_gas": None, "brake_pct": None,
                                       "reversals_per_100": None}


def test_the_meter_sees_a_car_turned_against_the_track_and_counts_it_only_on_the_road():
    env = make_env(EnvConfig())
    u_turn = [np.array([0.0, 0.5, 0.0], np.float32)] * 10 + [np.array([1.0, 0.1, 0.0], np.float32)] * 60 \
        + [np.array([0.0, 0.0, 0.5], np.float32)] * 20
    meter = DriveMeter(env)
    drive(env, Scripted(np.stack(u_turn)), seed=3, max_steps=len(u_turn), on_action=meter)
    backwards = np.abs(meter.angle) > np.pi / 2
    assert not backwards[:40].any() and backwards[-30:].all()  # turned round by full lock
    assert all(meter.grass[-30:])  # the turn is wider than the road: it ends on the grass
    on_road_backwards = sum(b and not g for b, g in zip(backwards, meter.grass, strict=True))
    assert meter.stats()["backwards_steps"] == on_road_backwards == meter.wrong_way().sum() < backwards.sum()


@pytest.mark.slow
def test_benchmark_is_resumable_and_replays(checkpoints, tmp_path, capsys):
    import shutil

    vae, mdrnn = checkpoints
    args = ["benchmark", "--model", str(vae.parent), "--trials", "2", "--out", str(tmp_path),
            "--no-progress", "--set", "env.time_limit=70", "--set", "planner.generations=2",
            "--set", "planner.population=4", "--planner", "random_shooting"]
    assert main(args) == 0
    first = sorted(read_trials(tmp_path / TRIALS), key=lambda t: t["trial"])  # lines in finishing order
    assert [t["seed"] for t in first] == [0, 1] and all(t["steps"] == 20 for t in first)
    assert {"score", "tiles_visited", "ms_per_decision_p50", "ms_per_decision_p95", "git", "config", "grass_steps",
            "road_speed", "mean_gas", "brake_pct", "reversals_per_100"} <= set(first[0])
    assert first[0]["precision"] == resolve("auto") and first[0]["cpu"] == cpu_summary()  # what changes the plans
    assert first[0]["mdrnn_sha256"] == hashlib.sha256(mdrnn.read_bytes()).hexdigest()  # which weights drove
    assert main([*args[:4], "3", *args[5:]]) == 0  # one more trial: only that one runs
    trials = sorted(read_trials(tmp_path / TRIALS), key=lambda t: t["trial"])
    assert len(trials) == 3 and trials[:2] == first
    assert (tmp_path / "scores.png").is_file()
    other = tmp_path / "retrained"  # the same VAE, and an MDRNN of the same name with other bytes: not the same run
    other.mkdir()
    shutil.copy(vae, other / vae.name)
    save_model(other / mdrnn.name, load_model(mdrnn), meta={"retrained": True})
    assert main([*args[:2], str(other), *args[3:]]) == 2
    assert "holds work made from a mdrnn with sha256" in capsys.readouterr().err
    assert len(read_trials(tmp_path / TRIALS)) == 3
    assert main(["benchmark", "--replay", str(tmp_path / TRIALS)]) == 0
    assert "random_shooting on 3 random tracks: mean" in capsys.readouterr().out


@pytest.fixture
def shipped(checkpoints, tmp_path, monkeypatch):
    """A stand-in for the shipped folder: the tiny checkpoints plus tuned RHEA parameters."""
    import shutil

    from worldplan import pretrained

    folder = tmp_path / "pretrained"
    folder.mkdir()
    for path in checkpoints:
        shutil.copy(path, folder / path.name)
    (folder / "rhea.toml").write_text('[planner]\nname = "rhea"\npopulation = 3\nhorizon = 4\ngenerations = 2\n')
    monkeypatch.setattr(pretrained, "FOLDER", folder)
    monkeypatch.setattr(pretrained, "VAE", folder / "vae.pt")
    monkeypatch.setattr(pretrained, "MDRNN", folder / "mdrnn.pt")
    return folder


def test_play_without_a_model_uses_the_shipped_one_and_its_tuned_planner(shipped, tmp_path, capsys):
    out = tmp_path / "play"
    assert main(["play", "--steps", "5", "--no-video", "--out", str(out), "--set", "planner.horizon=6"]) == 0
    captured = capsys.readouterr()
    assert "random track: seed" in captured.out and "tuned rhea parameters" in captured.err
    planner = json.loads((out / "result.json").read_text())["config"]["planner"]
    assert planner["population"] == 3 and planner["generations"] == 2  # from the tuned file
    assert planner["horizon"] == 6  # the user's --set wins over it


def test_a_checkpoint_given_alone_is_refused_not_paired_with_the_shipped_one(shipped, checkpoints, tmp_path, capsys):
    """The retired --vae (or --mdrnn) is no half of a model the shipped one completes: refused, nothing driven."""
    out = tmp_path / "play"
    for flag, path in (("--vae", checkpoints[0]), ("--mdrnn", checkpoints[1])):
        with pytest.raises(SystemExit) as exit_info:
            main(["play", flag, str(path), "--steps", "5", "--no-video", "--out", str(out)])
        assert exit_info.value.code == 2 and f"{flag} is retired" in capsys.readouterr().err
    assert not out.exists()


def test_no_shipped_model_is_a_clear_error(tmp_path, monkeypatch, capsys):
    from worldplan import pretrained

    monkeypatch.setattr(pretrained, "VAE", tmp_path / "missing.pt")
    assert main(["benchmark", "--trials", "1", "--out", str(tmp_path)]) == 2
    assert "no shipped model" in capsys.readouterr().err


def test_the_shipped_model_drives_a_real_track_by_default(tmp_path, capsys):
    """What the README's main command runs, cut to a few steps and a small planner."""
    from worldplan import pretrained
    from worldplan.models.checkpoint import read_checkpoint

    assert pretrained.available() and pretrained.tuned_planner("rhea") is not None
    assert sum(p.stat().st_size for p in pretrained.FOLDER.glob("*.pt")) <= 30e6
    assert read_checkpoint(pretrained.MDRNN)["arch"]["hidden"] == 512
    assert read_checkpoint(pretrained.MDRNN)["arch"]["value_hidden"] > 0  # rhea.toml plans with its value
    assert main(["play", "--seed", "4", "--steps", "4", "--no-video", "--out", str(tmp_path),
                 "--set", "planner.population=2", "--set", "planner.generations=1"]) == 0
    assert "score" in capsys.readouterr().out
    assert json.loads((tmp_path / "result.json").read_text())["steps"] == 4
