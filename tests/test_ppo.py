"""The PPO baseline: what it sees when it trains is what it sees when it drives, its frames are
the game's (held ones included), its training resumes, and the benchmark drives a checkpoint like
any agent."""

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from worldplan.baselines.observation import SkipGray  # noqa: E402
from worldplan.baselines.ppo import new_model, train_ppo, training_games  # noqa: E402
from worldplan.baselines.ppo_driver import PPOCheckpoint, PPODriver  # noqa: E402
from worldplan.cli import main  # noqa: E402
from worldplan.config import ConfigError  # noqa: E402
from worldplan.env import make_env  # noqa: E402
from worldplan.evaluation.episode import run_episode  # noqa: E402
from worldplan.tracks import TestTrackError  # noqa: E402


@pytest.fixture
def short(cfg):
    """The tiny preset on 100-frame episodes: 50 frames of driving after the zoom."""
    return replace(cfg, env=replace(cfg.env, time_limit=100))


def test_a_step_holds_the_action_and_counts_the_frames_it_played_to_the_end(short):
    game = SkipGray(make_env(short.env), skip=3)
    observation, _ = game.reset(seed=5)
    assert observation.shape == (1, 64, 64) and observation.dtype == np.uint8
    frames, steps, done = [], 0, False
    while not done:
        observation, _, terminated, truncated, info = game.step(np.array([0.2, 0.5, 0.0], np.float32))
        frames.append(info["frames"])
        steps, done = steps + 1, terminated or truncated
    # 50 frames after the zoom: 16 steps of 3 frames, then the clock ends the 17th after 2
    assert steps == 17 and frames[:-1] == [3] * 16 and frames[-1] == 2 and sum(frames) == 50
    assert game.env.frames == 100
    game.close()


def test_the_driver_acts_on_the_observations_training_gave_the_policy(short):
    """The same weights pick the same actions through the training games (skip wrapper, stacked
    in stable-baselines3's VecFrameStack) and through the driver on the benchmark's episode loop:
    so the driver sees what the policy learned from."""
    one = replace(short, ppo=replace(short.ppo, envs=1))
    games = training_games(one, 0, processes=False)
    model = new_model(one, games)
    games.seed(11)
    observation = games.reset()
    trained = []
    for _ in range(25):
        action, _ = model.predict(observation, deterministic=True)
        trained.append(action[0])
        observation, *_ = games.step(action)
    games.close()
    driver = PPODriver(model)
    env = make_env(short.env)
    driven = []
    result = run_episode(env, driver, seed=11, on_step=lambda t, frame, action: driven.append(action))
    env.close()
    assert result.steps == 50 and len(driver.decision_ms) == 25
    held = np.array(driven)
    np.testing.assert_array_equal(held[0::2], held[1::2])  # each decision held for its 2 frames
    np.testing.assert_allclose(held[0::2], np.array(trained), atol=1e-6)
    assert np.ptp(held[:, 0]) > 0  # the actions moved: the comparison compared something


def test_training_counts_real_frames_resumes_and_the_benchmark_drives_a_checkpoint(short, tmp_path, capsys):
    out = tmp_path / "ppo"
    first = train_ppo(short, out, 128, (64, 128), progress=False, processes=False)
    # a rollout is 2 games x 32 decisions x 2 frames = 128 frames: both milestones fall at its end
    assert [(c["milestone"], c["frames"], c["decisions"]) for c in first] == [(64, 128, 64), (128, 128, 64)]
    again = train_ppo(short, out, 256, (64, 128, 256), progress=False, processes=False)
    assert [(c["milestone"], c["frames"]) for c in again] == [(64, 128), (128, 128), (256, 256)]
    lines = [json.loads(line) for line in (out / "progress.jsonl").read_text().splitlines()]
    assert [line["frames"] for line in lines] == [128, 256]  # resumed, not restarted
    assert all(line["frames"] == 2 * line["decisions"] for line in lines)
    assert lines[-1]["episodes"] == 4  # each game's 50-frame episodes: 64 decisions of 2 frames, two of them
    assert (out / "training.png").stat().st_size > 0
    with pytest.raises(ConfigError, match="ppo.n_steps"):
        train_ppo(replace(short, ppo=replace(short.ppo, n_steps=64)), out, 512, (512,), progress=False,
                  processes=False)

    checkpoint = out / again[-1]["file"]
    argv = ["benchmark", "--preset", "tiny", "--ppo", str(checkpoint), "--trials", "1", "--workers", "1",
            "--set", "env.time_limit=100", "--out", str(tmp_path / "bench"), "--no-progress"]
    assert main(argv) == 0
    trials = [json.loads(line) for line in (tmp_path / "bench" / "trials.jsonl").read_text().splitlines()]
    assert [(t["seed"], t["steps"], t["planner"], t["ppo_frames"]) for t in trials] == [(0, 50, "ppo", 256)]
    assert trials[0]["ppo_sha256"] == again[-1]["sha256"] == PPOCheckpoint(checkpoint).read().hashes()["ppo_sha256"]
    assert main([*argv, "--model", "src/worldplan/pretrained"]) == 2
    assert "give no --model" in capsys.readouterr().err


def test_training_refuses_the_test_tracks(short, tmp_path):
    with pytest.raises(TestTrackError):
        train_ppo(replace(short, ppo=replace(short.ppo, first_track=9_000_050)), tmp_path / "p", 128, (128,),
                  progress=False, processes=False)


def test_a_file_that_is_not_a_checkpoint_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    assert main(["benchmark", "--preset", "tiny", "--ppo", str(bad), "--trials", "1", "--out",
                 str(tmp_path / "b"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is not a PPO checkpoint" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_an_interrupt_in_the_middle_of_a_step_ends_the_games_at_once_and_keeps_the_last_rollout(short, tmp_path,
                                                                                               monkeypatch):
    """A step cut short between its request and its replies (Ctrl-C, SIGTERM) used to leave the
    close waiting for a reply that never came; the games end at once, and the run resumes from the
    rollout saved before."""
    import multiprocessing
    import time

    from stable_baselines3.common.vec_env import SubprocVecEnv

    real, calls = SubprocVecEnv.step_wait, {"n": 0}

    def cut_short(self):
        calls["n"] += 1
        if calls["n"] == 40:  # in the second rollout: one game's reply read, the other's left in its pipe
            self.remotes[0].recv()
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(SubprocVecEnv, "step_wait", cut_short)
    began = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        train_ppo(short, tmp_path / "ppo", 256, (256,), progress=False, processes=True)
    assert time.perf_counter() - began < 120 and not multiprocessing.active_children()
    lines = [json.loads(line) for line in (tmp_path / "ppo" / "progress.jsonl").read_text().splitlines()]
    assert [line["frames"] for line in lines] == [128]  # the first rollout, saved whole
    assert (tmp_path / "ppo" / "training.png").stat().st_size > 0  # the figure of the rollouts done, drawn too
