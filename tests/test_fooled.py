"""worldplan fooled: imagined against real returns of the planner's plans, replayed from real states."""

import json

import numpy as np
import pytest

from worldplan.cli import main
from worldplan.config import ConfigError
from worldplan.env.privileged import PrivilegedView
from worldplan.evaluation.fooled import (
    ReplayMismatch,
    Setting,
    rank_correlation,
    read_rows,
    real_returns,
    sampled_frames,
    summarise,
)


def test_rank_correlation_averages_ties_and_is_nan_without_an_order():
    assert rank_correlation(np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0])) == pytest.approx(1.0)
    assert rank_correlation(np.array([1.0, 2.0, 3.0]), np.array([3.0, 2.0, 1.0])) == pytest.approx(-1.0)
    # real returns often tie (the same tiles, the same frames): the tied plans share their rank, so the
    # order in which they happen to be listed changes nothing
    a = rank_correlation(np.array([3.0, 2.0, 1.0, 0.0]), np.array([5.0, 5.0, 1.0, 0.0]))
    b = rank_correlation(np.array([2.0, 3.0, 1.0, 0.0]), np.array([5.0, 5.0, 1.0, 0.0]))
    assert a == pytest.approx(b) and 0.9 < a < 1.0
    assert np.isnan(rank_correlation(np.array([1.0, 2.0]), np.array([4.0, 4.0])))


def test_a_plan_replayed_from_a_real_state_pays_what_the_game_paid_there(env):
    rng = np.random.default_rng(0)
    played = rng.uniform([-1, 0, 0], [1, 1, 0.2], (40, 3)).astype(np.float32)
    plan = rng.uniform([-1, 0, 0], [1, 1, 0.2], (6, 3)).astype(np.float32)  # each action held 2 frames
    full_brake = np.tile(np.array([0.0, 0.0, 1.0], np.float32), (6, 1))  # a second plan of the population

    def drive(then: np.ndarray) -> tuple[np.ndarray, float]:
        env.reset(seed=3)
        for action in played:
            env.step(action)
        position = PrivilegedView(env).car().position
        return position, sum(env.step(action)[1] for action in np.repeat(then, 2, axis=0))

    position, paid = drive(plan)
    _, paid_braking = drive(full_brake)
    returns, frames = real_returns(env, 3, "default", played, position, np.stack([plan, full_brake]), repeat=2)
    assert returns.tolist() == pytest.approx([paid, paid_braking], abs=1e-9) and frames.tolist() == [12, 12]
    with pytest.raises(ReplayMismatch, match="after replaying 40 actions"):
        real_returns(env, 3, "default", played, position + 0.5, plan[None], repeat=2)


def test_the_chosen_plan_seen_is_the_head_read_along_its_replays_real_frames(env):
    """seen_replay: the plan replayed from the real state with drawing, its frames encoded and the
    MDRNN stepped along them from the decision's state, as the agent would follow them; the latents
    of every frame it led to come back for the dream to be held against."""
    import torch

    from worldplan.evaluation.fooled import seen_replay
    from worldplan.models.mdrnn import MDRNN
    from worldplan.models.vae import ConvVAE
    from worldplan.models.world_model import WorldModel
    from worldplan.planning.simulated_env import LatentState

    torch.manual_seed(0)
    world = WorldModel(ConvVAE(16).eval(), MDRNN(16, 8, 2).eval())
    rng = np.random.default_rng(1)
    played = rng.uniform([-1, 0, 0], [1, 1, 0.2], (30, 3)).astype(np.float32)
    plan = rng.uniform([-1, 0, 0], [1, 1, 0.2], (3, 3)).astype(np.float32)  # each action held 2 frames
    root = LatentState(torch.randn(1, 16), torch.randn(1, 8) * 0.1, torch.randn(1, 8) * 0.1)
    env.reset(seed=3)
    for action in played:
        env.step(action)
    frames = [env.step(action)[0] for action in np.repeat(plan, 2, axis=0)]
    with torch.no_grad():
        z, state, paid = root.z, (root.h, root.c), 0.0
        for t, action in enumerate(np.repeat(plan, 2, axis=0)):
            out, state = world.mdrnn.step(z, torch.from_numpy(action)[None], state)
            paid += float(out.reward)
            z = world.vae.encode_frames(torch.from_numpy(frames[t][None]))[0]  # the frame this step led to
    seen, latents = seen_replay(env, world, 3, "default", played, plan, 2, root)
    assert seen == pytest.approx(paid, abs=1e-4)
    with torch.no_grad():
        expected = world.vae.encode_frames(torch.from_numpy(np.stack(frames)))[0]
    assert latents.shape == (6, 16) and torch.allclose(latents, expected, atol=1e-5)


def test_the_dream_against_the_replay_is_the_share_of_the_real_motion_and_the_error_against_z_held():
    import torch

    from worldplan.evaluation.fooled import dream_motion

    start = torch.zeros(2)
    real = torch.tensor([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    half = dream_motion(real[:2] * 0.5, real, start)  # a dream two frames long, half as far
    assert half == {"dot": [0.5, 2.0], "real": [1.0, 4.0], "error": [0.25, 1.0]}
    rows = [{"setting": "s", "precision": "float32", "decisions": [
        {"imagined": [1.0], "real": [0.0], "fitness": [1.0], "dream_motion": half},
        {"imagined": [1.0], "real": [0.0], "fitness": [1.0], "dream_motion": dream_motion(real, real, start)}]}]
    motion = summarise(rows)["s"]["dream_motion"]
    assert motion["gain"] == [0.75, 0.75, 1.0] and motion["error_x_held"] == [0.125, 0.125, 0.0]
    assert motion["decisions"] == [2, 2, 1]
    assert "dream_motion" not in summarise([{**rows[0], "decisions": [{"imagined": [1.0], "real": [0.0],
                                                                        "fitness": [1.0]}]}])["s"]


def test_the_sampled_frames_are_decisions():
    assert sampled_frames(950, 50, 1) == list(range(25, 950, 50))
    assert sampled_frames(100, 25, 2) == [12, 36, 62, 86]  # with held actions, the frame that planned it


def test_a_setting_names_planner_overrides_only():
    assert Setting.parse("gas0.5:planner.gas_cap=0.5, planner.brake_cap=0.3") == \
        Setting("gas0.5", ("planner.gas_cap=0.5", "planner.brake_cap=0.3"))
    assert Setting.parse("shipped") == Setting("shipped")
    for bad in ("", "a b", "x:env.zoom_frames=3", "x:planner.gas_cap"):
        with pytest.raises(ConfigError):
            Setting.parse(bad)


def test_the_summary_is_the_rows_numbers():
    decision = {"imagined": [5.0, 4.0, 1.0], "real": [2.0, 3.0, 1.0], "fitness": [5.0, 4.0, 1.0]}
    rows = [{"setting": "s", "precision": "float32", "decisions": [decision, decision]},
            {"setting": "s", "precision": "float32",
             "decisions": [{"imagined": [1.0, 0.0, 0.0], "real": [1.0, 0.0, 0.0], "fitness": [1.0, 0.0, 0.0]}]}]
    s = summarise(rows)["s"]
    assert (s["tracks"], s["decisions"]) == (2, 3)
    assert s["optimism"]["mean"] == pytest.approx((3 + 3 + 0) / 3)
    assert s["optimism"]["se"] == pytest.approx(np.std([3.0, 0.0], ddof=1) / np.sqrt(2), abs=1e-3)
    assert s["plan_spread"]["real"] == pytest.approx((2 * np.std([2.0, 3.0, 1.0]) + np.std([1.0, 0, 0])) / 3, abs=1e-3)
    assert s["plan_spread"]["imagined"] == pytest.approx((2 * np.std([5.0, 4.0, 1.0]) + np.std([1.0, 0, 0])) / 3,
                                                         abs=1e-3)
    assert s["gain"]["mean"] == pytest.approx((0 + 0 + 2 / 3) / 3, abs=1e-3)
    assert s["spearman"]["mean"] == pytest.approx((0.5 + 0.5 + rank_correlation(np.array([1.0, 0, 0]),
                                                                                 np.array([1.0, 0, 0]))) / 3, abs=1e-3)
    assert s["imagination_error"]["mean"] is None  # rows without "seen" (records before the split)
    split = summarise([{"setting": "s", "precision": "float32", "decisions": [decision | {"seen": 4.0}]}])["s"]
    assert split["imagination_error"]["mean"] == pytest.approx(1.0) and split["reading_error"]["mean"] == 2.0


@pytest.mark.slow
def test_fooled_measures_settings_resumes_and_refuses_a_changed_one(tiny_checkpoints, tmp_path):
    vae, _ = tiny_checkpoints
    out = tmp_path / "fooled"
    argv = ["fooled", "--preset", "tiny", "--model", str(vae.parent), "--trials", "2", "--steps",
            "40", "--every", "20", "--workers", "1", "--no-progress", "--out", str(out),
            "--set", "planner.precision='float32'", "--setting", "base", "--setting", "gas:planner.gas_cap=0.6"]
    assert main(argv) == 0
    rows = read_rows(out / "fooled.jsonl")
    assert sorted((r["setting"], r["seed"]) for r in rows) == [("base", 8000), ("base", 8001), ("gas", 8000),
                                                               ("gas", 8001)]
    for row in rows:
        assert [d["frame"] for d in row["decisions"]] == [10, 30]
        for d in row["decisions"]:
            # no value weighed in (the tiny preset): the fitness the planner chose by is the imagined return
            assert d["imagined"] == pytest.approx(d["fitness"], abs=2e-3)
            assert d["imagined"][0] == max(d["fitness"]) or d["fitness"][0] == max(d["fitness"])
            assert len(d["real"]) == len(d["imagined"]) == 8 and d["real_frames"] == [10] * 8
            assert isinstance(d["seen"], float)
    gas = {r["seed"]: r["planner"]["gas_cap"] for r in rows if r["setting"] == "gas"}
    assert gas == {8000: 0.6, 8001: 0.6}
    record = json.loads((out / "summary.json").read_text())
    assert record["summary"] == summarise(rows) and record["settings"] == {"base": [], "gas": ["planner.gas_cap=0.6"]}
    assert (out / "fooled.png").stat().st_size > 0 and "| gas | 2 | 4 |" in (out / "fooled.md").read_text()

    before = (out / "fooled.jsonl").read_bytes()
    assert main(argv) == 0  # nothing left to measure
    assert (out / "fooled.jsonl").read_bytes() == before
    changed = [a if a != "gas:planner.gas_cap=0.6" else "gas:planner.gas_cap=0.5" for a in argv]
    assert main(changed) == 2
    assert (out / "fooled.jsonl").read_bytes() == before


@pytest.mark.slow
def test_with_an_ensemble_each_plan_keeps_its_disagreement_and_the_summary_relates_it_to_the_error(tiny_checkpoints,
                                                                                                  tmp_path):
    import shutil

    from worldplan.models.checkpoint import load_model, save_model
    from worldplan.models.world_model import write_manifest

    vae, mdrnn = tiny_checkpoints
    folder = tmp_path / "model"
    folder.mkdir()
    shutil.copy(vae, folder / "vae.pt")
    save_model(folder / "mdrnn.pt", load_model(mdrnn, "mdrnn").with_ensemble(3))
    write_manifest(folder, folder / "vae.pt", folder / "mdrnn.pt")
    out = tmp_path / "fooled"
    assert main(["fooled", "--preset", "tiny", "--model", str(folder), "--trials", "1", "--steps", "40", "--every",
                 "20", "--workers", "1", "--no-progress", "--out", str(out), "--set", "planner.precision='float32'",
                 "--setting", "pessimistic:planner.pessimism=1.0"]) == 0
    (row,) = read_rows(out / "fooled.jsonl")
    for d in row["decisions"]:
        assert len(d["disagreement"]) == len(d["latent_disagreement"]) == len(d["real"])
        assert min(d["disagreement"]) > 0
    agreement = summarise([row])["pessimistic"]["ensemble"]
    assert agreement["plans"] == 2 * 8
    assert -1 <= agreement["reward_disagreement_vs_error_size"] <= 1
    assert "reward disagreement ~ optimism" in (out / "fooled.md").read_text()
