import json

import pytest
import torch

from worldplan.cli import main
from worldplan.config import EnvConfig
from worldplan.env import make_env
from worldplan.evaluation.model_test import RANK_ORDERS, SCENARIOS, cost_checks, rank_checks
from worldplan.evaluation.scenarios import find_starts, play_actions, scripted
from worldplan.models.checkpoint import save_model
from worldplan.models.mdrnn import MDRNN
from worldplan.models.vae import ConvVAE


def test_thirteen_scenarios_and_eight_rank_orders():
    assert len(SCENARIOS) == 14 and len(RANK_ORDERS) == 8


def test_rank_checks_on_hand_made_numbers():
    totals = {name: 0.0 for name in SCENARIOS}
    totals |= {"forward_fast": 30, "forward_medium": 20, "forward_slow": 10, "still": -5, "grass": 1}
    totals |= {"perfect_left": 5, "failed_left": 1, "perfect_right": 2, "failed_right": 3,
               "perfect_u": 1, "failed_u": 1, "perfect_s": 4, "failed_s": -2}
    checks = {(c.better, c.worse): c.holds for c in rank_checks(totals)}
    assert checks[("forward_fast", "forward_medium")] and checks[("forward_medium", "grass")]
    assert not checks[("perfect_right", "failed_right")]
    assert not checks[("perfect_u", "failed_u")]  # a tie is not "better"
    assert sum(checks.values()) == 6


def test_cost_checks_ask_that_standing_and_the_grass_cost_where_slow_driving_pays():
    game = {"still": -15.0, "grass": -3.9, "forward_slow": 36.9}  # the real rewards over 150 steps
    assert all(c.holds for c in cost_checks(game))
    model2 = {"still": -10.5, "grass": -9.9, "forward_slow": -10.2}  # costs, but slow driving costs more than grass
    assert [str(c) for c in cost_checks(model2)] == ["0 >= still: kept", "0 >= grass: kept",
                                                     "forward_slow > still: kept", "forward_slow > grass: BROKEN"]
    model1 = {"still": 37.3, "grass": 35.3, "forward_slow": 58.9}  # standing still pays
    assert [c.holds for c in cost_checks(model1)] == [False, False, True, True]
    spun = game | {"spin": 7.2}  # the game: the tiles driven at speed before the spin, then grass
    assert [str(c) for c in cost_checks(spun)][-1] == "forward_slow > spin: kept"
    assert not cost_checks(spun | {"spin": 40.0})[-1].holds  # a model that thinks the spin pays


@pytest.mark.slow
def test_starts_are_fixed_and_the_real_game_keeps_the_forward_orders():
    starts = find_starts(EnvConfig())
    assert starts == find_starts(EnvConfig())
    env = make_env(EnvConfig())
    real = {k: play_actions(env, starts["straight"], scripted(k, 150))[0]
            for k in ("still", "slow", "fast", "grass", "spin")}
    assert real["fast"] > real["slow"] > real["still"] and real["slow"] > real["grass"] - 10
    named = {"forward_slow" if k == "slow" else k: v for k, v in real.items()}
    assert all(c.holds for c in cost_checks(named))  # the game keeps every cost, the spin's too


@pytest.mark.slow
def test_test_model_command_writes_results_and_gates_by_exit_code(tmp_path):
    torch.manual_seed(0)
    save_model(tmp_path / "vae.pt", ConvVAE(32))
    save_model(tmp_path / "mdrnn.pt", MDRNN(32, 16, 3))
    code = main(["test-model", "--model", str(tmp_path), "--steps", "30", "--out", str(tmp_path / "mt")])
    result = json.loads((tmp_path / "mt/model_test.json").read_text())
    assert set(result["scenarios"]) == set(SCENARIOS) and result["of"] == 8
    assert len(result["costs"]) == 5 and isinstance(result["costs_kept"], bool)
    assert code == (0 if result["passed"] else 1)
    assert all(isinstance(r["teacher_forced"], float) for r in result["scenarios"].values())
    assert 0 <= result["teacher_forced_kept"] <= 8 and len(result["teacher_forced_costs"]) == 5
    assert (tmp_path / "mt/model_test.png").is_file() and (tmp_path / "mt/scenario_perfect_u.png").is_file()


def test_with_an_ensemble_the_members_mean_reward_is_imagined_beside_the_heads():
    import numpy as np

    from worldplan.evaluation.model_test import imagine_rewards
    from worldplan.models.world_model import WorldModel
    from worldplan.planning.simulated_env import SimulatedEnv

    torch.manual_seed(0)
    vae, plain = ConvVAE(32), MDRNN(32, 16, 3)
    ensembled = plain.with_ensemble(3)
    with torch.no_grad():  # members that differ from the head, as trained ones do
        ensembled.ensemble_head.weight.normal_(0, 0.5)
    first = np.random.default_rng(0).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    actions = scripted("spin", 20)
    head, members, frames = imagine_rewards(WorldModel(vae, ensembled), first, actions, 5)
    assert imagine_rewards(WorldModel(vae, plain), first, actions, 5)[1] is None and frames.shape == (4, 64, 64, 3)
    model = SimulatedEnv(ensembled, 0.0, "float32")
    imagined = model.imagine(torch.from_numpy(actions)[None], model.initial_state(vae.encode_frame(first)))
    assert members == pytest.approx(float(imagined.member_reward.sum()), abs=1e-5) and members != pytest.approx(head)


def test_the_reward_read_with_the_real_frames_seen_is_the_agents_and_its_first_step_the_imagined_one():
    """teacher_forced_rewards follows the real frames as the agent does (MDRNN.step along their
    encodings); its first step sees only the first frame, as imagination does, so one step of
    each agrees, head and members alike, and later steps differ where the frames do."""
    import numpy as np

    from worldplan.evaluation.model_test import imagine_rewards, teacher_forced_rewards
    from worldplan.models.world_model import WorldModel

    torch.manual_seed(0)
    vae, mdrnn = ConvVAE(32), MDRNN(32, 16, 3).with_ensemble(3)
    with torch.no_grad():
        mdrnn.ensemble_head.weight.normal_(0, 0.5)
    world = WorldModel(vae, mdrnn)
    rng = np.random.default_rng(0)
    first, frames = (rng.integers(0, 256, shape, dtype=np.uint8) for shape in ((64, 64, 3), (6, 64, 64, 3)))
    actions = scripted("spin", 6)
    head, members = teacher_forced_rewards(world, first, frames, actions)
    with torch.no_grad():  # the agent's own sync, one step a frame
        z = vae.encode_frames(torch.from_numpy(np.concatenate([first[None], frames[:-1]])))[0]
        state, paid = mdrnn.initial_state(1), 0.0
        for t in range(6):
            out, state = mdrnn.step(z[t:t + 1], torch.from_numpy(actions[t:t + 1]).float(), state)
            paid += float(out.reward)
    assert head == pytest.approx(paid, abs=1e-4) and members is not None
    one = teacher_forced_rewards(world, first, frames[:1], actions[:1])
    imagined = imagine_rewards(world, first, actions[:1], 1)
    assert one[0] == pytest.approx(imagined[0], abs=1e-4) and one[1] == pytest.approx(imagined[1], abs=1e-4)
    assert teacher_forced_rewards(WorldModel(vae, MDRNN(32, 16, 3)), first, frames, actions)[1] is None
