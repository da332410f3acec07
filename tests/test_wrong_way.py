"""benchmarks/analyses/wrong_way.py: a benchmark trial replayed step by step, and its wrong-way stretches."""


import numpy as np
from script_loader import load_script

wrong_way = load_script("wrong_way")

TINY_PLANNER = """
[planner]
name = "rhea"
horizon = 3
population = 4
generations = 1
exclusive_gas_brake = true
value_weight = 0.0
"""


def test_stretches_are_the_runs_at_least_min_steps_long():
    mask = np.array([0, 1, 1, 1, 0, 1, 0, 1, 1], dtype=bool)
    assert wrong_way.stretches(mask, 2) == [(1, 4), (7, 9)]
    assert wrong_way.stretches(mask, 1) == [(1, 4), (5, 6), (7, 9)]
    assert wrong_way.stretches(mask, 4) == []


def test_probe_plans_lock_the_steer_and_hold_half_the_gas():
    genomes = wrong_way.probe_genomes(5)
    assert genomes.shape == (3, 5, 2)
    assert genomes[:, :, 0].tolist() == [[-1.0] * 5, [1.0] * 5, [0.0] * 5]
    assert (genomes[:, :, 1] == 0.5).all()


def _log(angle, grass, tiles):
    n = len(angle)
    return {"log": {"speed": np.linspace(10, 40, n).tolist(), "grass_wheels": grass, "angle": angle,
                    "offset": [0.0] * n, "yaw_rate": [0.0] * n, "tiles": tiles, "value": [5.0] * n,
                    "played_fitness": [1.0] * n, "probe_fitness": [[1.0, 2.0, 3.0]] * n,
                    "probe_rewards": [[1.0, 2.0, 3.0]] * n, "action": [[0.0, 0.1, 0.0]] * n}}


def test_a_spin_off_the_road_then_driving_back_is_one_stretch_with_its_lead_in():
    # 10 steps forward, 3 on the grass spinning, 12 the wrong way on the road, 2 forward again
    angle = [0.1] * 10 + [1.0, 2.0, 3.0] + [3.1] * 12 + [0.0] * 2
    grass = [0] * 8 + [2, 2] + [4, 4, 4] + [0] * 14
    tiles = list(range(10)) + [10] * 15 + [11, 12]
    summary = wrong_way.summarise(_log(angle, grass, tiles), min_steps=5, before=6)
    assert summary["backwards_steps"] == 12  # the grass steps facing backwards do not count
    assert summary["grass_steps"] == 3
    (event,) = summary["stretches"]
    assert (event["start"], event["steps"], event["tiles_gained"]) == (13, 12, 0)
    assert event["grass_steps_before"] == 3 and event["any_wheel_off_before"] == 5


def test_a_replay_logs_every_step_and_repeats_itself(tmp_path, tiny_checkpoints):
    config = tmp_path / "planner.toml"
    config.write_text(TINY_PLANNER)
    vae, _ = tiny_checkpoints  # their folder holds vae.pt and mdrnn.pt: a model directory
    runs = [wrong_way.replay(config, [], vae.parent, seed=3, trial=1, steps=6) for _ in range(2)]
    log = runs[0]["log"]
    assert runs[0]["steps"] == 6 and all(len(v) == 6 for v in log.values())
    assert np.array(log["probe_rewards"]).shape == (6, 3)
    assert log["value"] == [None] * 6  # the tiny MDRNN has no value head
    assert runs[0]["log"] == runs[1]["log"] and runs[0]["score"] == runs[1]["score"]
    summary = wrong_way.summarise(runs[0], min_steps=2, before=3)
    assert summary["backwards_steps"] == 0 and summary["stretches"] == []
