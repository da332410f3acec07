"""Does the dream follow the steering: probes read where the car is, imagined against real."""

import json

import numpy as np
import pytest
import torch

from worldplan.cli import main
from worldplan.config import load_config
from worldplan.data.collector import collect
from worldplan.evaluation.steering import READ, SteeringSamples, episode_steering, steering_report, summarize
from worldplan.models.mdrnn import MDRNN
from worldplan.planning.simulated_env import SimulatedEnv


def _samples(real_change: np.ndarray, dream_change: np.ndarray, grass_truth: np.ndarray, grass_dream: np.ndarray,
             speed: np.ndarray) -> SteeringSamples:
    """S windows of H = 1 step from offset 0 on the road the track's way; grass_* (S,) at step 1."""
    s = len(real_change)
    zeros = np.zeros((s, 1))
    return SteeringSamples(
        imagined={"offset": dream_change[:, None], "angle": 0.5 * dream_change[:, None],
                  "on_grass": grass_dream[:, None]},
        real={"offset": real_change[:, None], "angle": 0.5 * real_change[:, None], "on_grass": grass_truth[:, None]},
        start={name: np.zeros(s) for name in READ},
        truth={"offset": np.hstack([zeros, 0.1 * real_change[:, None]]), "angle": np.zeros((s, 2)),
               "on_grass": np.hstack([zeros, grass_truth[:, None]])},
        speed=speed, latent_dot=(real_change * dream_change)[:, None], latent_real=(real_change ** 2)[:, None])


def test_a_dream_that_moves_the_car_half_as_far_has_gain_one_half_and_misses_what_it_never_leaves():
    real = np.array([1.0, -2.0, 0.5, 0.0])
    grass_truth = np.array([1.0, 1.0, 0.0, 0.0])  # two windows leave the road, two stay
    grass_dream = np.array([1.0, 0.0, 0.0, 1.0])  # the dream leaves it on one of the two, and once wrongly
    summary = summarize(_samples(real, 0.5 * real, grass_truth, grass_dream, np.array([10.0, 10.0, 50.0, 50.0])))
    assert summary["offset"]["gain"] == [pytest.approx(0.5)] and summary["offset"]["corr"] == [pytest.approx(1.0)]
    assert summary["angle"]["gain"] == [pytest.approx(0.5)] and summary["latent_gain"] == [pytest.approx(0.5)]
    assert summary["offset"]["real_change"] == [pytest.approx(0.875)]
    assert summary["offset"]["imagined_change"] == [pytest.approx(0.4375)]
    leaving = summary["leaving"]
    assert leaving["windows"] == [2] and leaving["recall"] == [0.5] and leaving["probe_recall"] == [1.0]
    assert leaving["false_alarm"] == [0.5]
    # a dream that holds the car where it was: gain 0, whatever the real car did
    assert summarize(_samples(real, 0 * real, grass_truth, grass_dream, np.zeros(4)))["offset"]["gain"] == [0.0]


def test_windows_that_leave_the_road_or_face_the_wrong_way_do_not_count_in_the_gain():
    samples = _samples(np.array([1.0, 2.0, 3.0, 4.0]), np.array([1.0, 2.0, 3.0, -30.0]), np.zeros(4), np.zeros(4),
                       np.array([10.0, 30.0, 60.0, 60.0]))
    samples.truth["angle"][3, 1] = 3.0  # the last window ends facing back down the road
    summary = summarize(samples)
    assert summary["offset"]["windows"] == [3] and summary["offset"]["gain"] == [pytest.approx(1.0)]
    assert summary["leaving"]["recall"] == [None]  # no window left the road
    report = steering_report(samples)
    assert set(report) == {"all"}  # no speed bin has three windows


def test_each_step_reads_the_imagined_latent_and_the_real_one_of_the_same_step():
    torch.manual_seed(0)
    mdrnn = MDRNN(6, 16, 3)
    g = torch.Generator().manual_seed(1)
    mu = torch.randn(31, 6, generator=g).cumsum(0) * 0.1
    actions = torch.rand(30, 3, generator=g) * 2 - 1
    readers = {name: (lambda x, d=d: x[:, d]) for d, name in enumerate(READ)}  # each reads one latent dimension
    truth = {name: np.zeros(31, np.float32) for name in (*READ, "speed")}
    samples = episode_steering(SimulatedEnv(mdrnn), readers, mu, actions, truth, horizon=4, stride=3, context=5)
    starts = np.arange(5, 30 - 4 + 1, 3)
    with torch.no_grad():
        pred, _ = mdrnn(mu[None, :-1], actions[None])
    one_step = pred.mu[0, torch.arange(30), pred.log_pi[0].argmax(-1)]  # (T, N_z) the likeliest next z
    for d, name in enumerate(READ):
        np.testing.assert_allclose(samples.imagined[name][:, 0], one_step[starts, d].numpy(), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(samples.real[name], mu[starts[:, None] + np.arange(1, 5), d].numpy())
        np.testing.assert_allclose(samples.start[name], mu[starts, d].numpy())
    dreamt0 = one_step[starts] - mu[starts]  # the first step's imagined motion, against the real one
    np.testing.assert_allclose(samples.latent_dot[:, 0], (dreamt0 * (mu[starts + 1] - mu[starts])).sum(-1).numpy(),
                               rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(samples.latent_real[:, 0], (mu[starts + 1] - mu[starts]).pow(2).sum(-1).numpy(),
                               rtol=1e-5)
    assert samples.truth["offset"].shape == (len(starts), 5)
    assert episode_steering(SimulatedEnv(mdrnn), readers, mu[:8], actions[:7], truth, 4, 1, 5) is None


def test_steering_command_writes_the_report_and_refuses_probes_that_saw_the_measured_frames(
        tmp_path, tiny_checkpoints, capsys):
    cfg = load_config("tiny")
    cfg.collect.episodes, cfg.collect.max_steps = 3, 40
    assert collect(cfg, tmp_path / "probe", progress=False).complete
    cfg.collect.seed, cfg.collect.episodes = cfg.collect.seed + 100, 2
    assert collect(cfg, tmp_path / "measured", progress=False).complete
    vae, _ = tiny_checkpoints
    args = ["steering", "--preset", "tiny", "--model", str(vae.parent), "--context", "5", "--stride", "2",
            "--horizon", "6", "--out", str(tmp_path / "s")]
    assert main([*args, str(tmp_path / "measured"), "--probe-data", str(tmp_path / "probe")]) == 0
    record = json.loads((tmp_path / "s" / "steering.json").read_text())
    assert record["episodes"] == 2 and record["probe_episodes"] == 3 and "samples" not in record
    assert record["groups"]["all"]["windows"] == 2 * len(range(5, 40 - 6 + 1, 2))
    assert len(record["groups"]["all"]["offset"]["gain"]) == 6
    assert set(record["probe_scores"]) == set(READ)
    assert (tmp_path / "s" / "steering.png").stat().st_size > 0
    assert "| all |" in capsys.readouterr().out
    assert main([*args, str(tmp_path / "measured"), "--probe-data", str(tmp_path / "measured")]) == 2
    assert "both probe data and measured" in capsys.readouterr().err
