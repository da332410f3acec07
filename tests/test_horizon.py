"""The model's error over the planning horizon: open-loop from real latents, as a planner imagines."""

import json

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.config import ConfigError, load_config
from worldplan.data.collector import collect
from worldplan.evaluation.horizon import (
    HorizonSamples,
    episode_horizon,
    horizon_report,
    horizon_samples,
    summarize,
)
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE
from worldplan.models.world_model import WorldModel
from worldplan.planning.simulated_env import SimulatedEnv


def _episode(length: int, n_z: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    mu = torch.randn(length + 1, n_z, generator=g).cumsum(0) * 0.1  # a drifting latent
    actions = torch.rand(length, 3, generator=g) * 2 - 1
    rewards = torch.randn(length, generator=g)
    return mu, actions, rewards


def test_first_step_is_the_one_step_prediction_from_the_synced_state_and_copy_is_z_held():
    torch.manual_seed(0)
    mdrnn = MDRNN(6, 16, 3)
    mu, actions, rewards = _episode(40, 6)
    speeds = np.linspace(0, 80, 41).astype(np.float32)
    samples = episode_horizon(SimulatedEnv(mdrnn), mu, actions, rewards, speeds, horizon=4, stride=3, context=5)
    starts = np.arange(5, 40 - 4 + 1, 3)
    assert len(samples) == len(starts) and samples.latent_se.shape == (len(starts), 4)
    # teacher-forced over the real prefix, the likeliest component's mean after step t0 is the first imagined z
    with torch.no_grad():
        pred, _ = mdrnn(mu[None, :-1], actions[None])
    best = pred.log_pi[0].argmax(-1)  # (T,)
    one_step = pred.mu[0, torch.arange(40), best]  # (T, N_z): the prediction of z_{t+1}
    expected = (one_step[starts] - mu[starts + 1]).pow(2).mean(-1).numpy()
    np.testing.assert_allclose(samples.latent_se[:, 0], expected, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(samples.reward_pred[:, 0], pred.reward[0, starts].numpy(), rtol=1e-4, atol=1e-5)
    for row, t0 in enumerate(starts):
        held = (mu[t0] - mu[t0 + 1: t0 + 5]).pow(2).mean(-1).numpy()
        np.testing.assert_allclose(samples.copy_se[row], held, rtol=1e-5)
        np.testing.assert_array_equal(samples.reward_real[row], rewards[t0: t0 + 4].numpy())
    assert (samples.speed == speeds[starts]).all()
    # an episode too short for one window gives none
    assert episode_horizon(SimulatedEnv(mdrnn), mu[:8], actions[:7], rewards[:7], speeds[:8], 4, 1, 5) is None


def test_summary_is_exact_on_known_windows_and_splits_by_speed_and_heading():
    latent = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    samples = HorizonSamples(latent_se=latent, copy_se=2 * latent, reward_pred=np.array([[1.0, 1.0], [0.0, 2.0],
                             [2.0, 0.0]]), reward_real=np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]),
                             speed=np.array([5.0, 50.0, np.nan]), heading=np.array([1, -1, 0], np.int8),
                             value=np.array([10.0, 4.0, 7.0]), real_return=np.array([8.0, 6.0, np.nan]))
    summary = summarize(samples)
    assert summary["latent_mse"] == [3.0, 4.0] and summary["ratio"] == [0.5, 0.5]
    assert summary["reward_mae"] == pytest.approx([1 / 3, 1.0])
    assert summary["return_mae"] == pytest.approx([1 / 3, (1 + 1 + 0) / 3])  # sums (2, 2, 2) against (1, 1, 2)
    assert summary["return_bias"] == pytest.approx([1 / 3, 2 / 3]) and summary["return_real"] == pytest.approx(
        [2 / 3, 4 / 3])
    # the value against the real return where the episode has enough left: (+2, -2), the third has none
    assert summary["value_windows"] == 2 and summary["value_bias"] == 0.0 and summary["value_mae"] == 2.0
    report = horizon_report(samples)
    # no window in the medium bin; the NaN speed and the grass start in "all" only
    assert set(report) == {"all", "slow", "fast", "the track's way", "wrong way"}
    assert report["slow"]["windows"] == 1 and report["fast"]["latent_mse"] == [3.0, 4.0]
    assert report["wrong way"]["value_bias"] == -2.0 and report["the track's way"]["latent_mse"] == [1.0, 2.0]
    assert report["slow"]["return_corr"] == [None, None]  # too few windows to correlate


def test_discounted_returns_run_to_the_end_of_the_episode_or_its_terminal():
    from worldplan.training.value import discounted_returns

    rewards = torch.tensor([[1.0, 0.0, 2.0], [1.0, 4.0, 2.0]])
    assert torch.allclose(discounted_returns(rewards, 0.5), torch.tensor([[1.5, 1.0, 2.0], [3.5, 5.0, 2.0]]))
    ended = discounted_returns(rewards, 0.5, torch.tensor([[1.0, 1.0, 1.0], [1.0, 0.0, 1.0]]))
    assert torch.allclose(ended[1], torch.tensor([3.0, 4.0, 2.0]))  # nothing after the terminal step counts


def test_horizon_command_writes_the_report_and_refuses_episodes_too_short(tmp_path, tiny_checkpoints, capsys):
    cfg = load_config("tiny")
    cfg.collect.episodes, cfg.collect.max_steps = 2, 30
    assert collect(cfg, tmp_path / "data", progress=False).complete
    vae, _ = tiny_checkpoints
    args = ["horizon", "--preset", "tiny", str(tmp_path / "data"), "--model", str(vae.parent),
            "--context", "5", "--stride", "2", "--out", str(tmp_path / "h")]
    assert main([*args, "--horizon", "6"]) == 0
    record = json.loads((tmp_path / "h" / "horizon.json").read_text())
    assert record["horizon"] == 6 and record["episodes"] == 2 and record["precision"] in ("float32", "bfloat16", "int8")
    groups = record["groups"]
    assert groups["all"]["windows"] == 2 * len(range(5, 30 - 6 + 1, 2))
    speed_bins = ("slow", "medium", "fast")
    assert sum(g["windows"] for name, g in groups.items() if name in speed_bins) == groups["all"]["windows"]  # labelled
    assert groups["all"]["value_bias"] is None  # the tiny MDRNN has no value head
    assert (tmp_path / "h" / "horizon.png").stat().st_size > 0
    assert "| all |" in capsys.readouterr().out
    assert main([*args, "--horizon", "40"]) == 2
    assert "no episode is longer than context + horizon = 45 steps" in capsys.readouterr().err
    with pytest.raises(ConfigError):
        horizon_samples(WorldModel(ConvVAE(4), MDRNN(4, 8, 2)), [], stride=0)
