import numpy as np
import pytest

from worldplan.config import BrownianConfig, load_config
from worldplan.env import ACTION_HIGH, ACTION_LOW
from worldplan.env.privileged import PrivilegedView
from worldplan.policies import make_policy
from worldplan.policies.brownian import BrownianPolicy

FRAME = np.zeros((64, 64, 3), np.uint8)


def _actions(policy, n, seed=0):
    policy.reset(np.random.default_rng(seed))
    return np.array([policy.act(FRAME) for _ in range(n)])


@pytest.mark.parametrize("exclusive", [False, True])
def test_brownian_stays_in_bounds_and_is_autocorrelated(exclusive):
    actions = _actions(BrownianPolicy(BrownianConfig(dt=0.05, exclusive_gas_brake=exclusive)), 5000)
    assert (actions >= ACTION_LOW).all() and (actions <= ACTION_HIGH).all()
    steer = actions[:, 0]
    lag1 = np.corrcoef(steer[:-1], steer[1:])[0, 1]
    assert lag1 > 0.9  # a random walk: each action is close to the previous one
    steps = np.abs(np.diff(steer))
    assert np.median(steps) < 0.3  # sqrt(0.05) ~ 0.22 per step before clipping
    assert steer.std() > 0.2  # and it does wander over the range


def test_brownian_step_size_follows_dt():
    small = np.abs(np.diff(_actions(BrownianPolicy(BrownianConfig(dt=0.001)), 2000)[:, 0])).mean()
    large = np.abs(np.diff(_actions(BrownianPolicy(BrownianConfig(dt=0.1)), 2000)[:, 0])).mean()
    assert large > 5 * small


def test_exclusive_gas_brake_never_presses_both():
    actions = _actions(BrownianPolicy(BrownianConfig(dt=0.1, exclusive_gas_brake=True)), 5000)
    assert not ((actions[:, 1] > 0) & (actions[:, 2] > 0)).any()
    assert (actions[:, 1] > 0).any() and (actions[:, 2] > 0).any()
    both = _actions(BrownianPolicy(BrownianConfig(dt=0.1, exclusive_gas_brake=False)), 5000)
    assert ((both[:, 1] > 0) & (both[:, 2] > 0)).any()


def test_a_pedal_bias_reads_the_same_walk_higher_and_stays_exclusive():
    plain, biased = (_actions(BrownianPolicy(BrownianConfig(dt=0.1, exclusive_gas_brake=True, pedal_bias=bias)), 3000,
                              seed=3) for bias in (0.0, 0.4))
    assert np.array_equal(plain[:, 0], biased[:, 0])  # the same walk: steering untouched
    pedal = plain[:, 1] - plain[:, 2]
    assert np.allclose(biased[:, 1] - biased[:, 2], np.clip(pedal + 0.4, -1, 1), atol=1e-6)
    assert biased[:, 1].mean() > plain[:, 1].mean() + 0.1 and biased[:, 2].mean() < plain[:, 2].mean()
    assert not ((biased[:, 1] > 0) & (biased[:, 2] > 0)).any() and biased.max() <= 1.0


def test_same_rng_same_actions():
    policy = BrownianPolicy(BrownianConfig())
    assert np.array_equal(_actions(policy, 100, seed=3), _actions(policy, 100, seed=3))
    assert not np.array_equal(_actions(policy, 100, seed=3), _actions(policy, 100, seed=4))


def _drive(env, name, seed, steps, start="default"):
    policy = make_policy(name, load_config(), env)
    view = PrivilegedView(env)
    frame, _ = env.reset(seed=seed, options={"start": start})
    policy.reset(np.random.default_rng(seed))
    off_road, speeds = 0, []
    for _ in range(steps):
        frame, *_ = env.step(policy.act(frame))
        car = view.car()
        off_road += bool(car.wheels_on_grass.any())
        speeds.append(car.speed)
    return off_road, np.array(speeds)


@pytest.mark.parametrize("start", ["default", "corner"])
def test_expert_drives_a_segment_without_leaving_the_road(env, start):
    off_road, speeds = _drive(env, "expert", seed=31, steps=250, start=start)
    assert off_road == 0
    assert speeds.max() > 40  # it really drives, not creeps


@pytest.mark.slow
def test_noisy_expert_makes_mistakes_and_recovers():
    cfg = load_config(overrides=["expert.drift_prob=0.01"])
    from worldplan.env import make_env

    env = make_env(cfg.env)
    policy = make_policy("noisy_expert", cfg, env)
    view = PrivilegedView(env)
    frame, _ = env.reset(seed=12)
    policy.reset(np.random.default_rng(1))
    on_grass = []
    for _ in range(600):
        frame, *_ = env.step(policy.act(frame))
        on_grass.append(bool(view.car().wheels_on_grass.all()))
    on_grass = np.array(on_grass)
    first_off = int(np.argmax(on_grass))
    assert on_grass.any()  # it makes mistakes ...
    back_on_road = np.convolve(~on_grass[first_off:], np.ones(50), "valid") == 50
    assert back_on_road.any()  # ... and recovers: 50 steps in a row on the road after leaving it
    assert env.tiles[0] > 80


@pytest.mark.slow
def test_expert_with_speed_changes_drives_stops_and_varies_its_pedals():
    from worldplan.env import make_env

    cfg = load_config(overrides=["expert.speed_change_prob=0.03", "expert.stop_prob=0.5"])
    env = make_env(cfg.env)
    policy = make_policy("expert", cfg, env)
    view = PrivilegedView(env)
    frame, _ = env.reset(seed=12)
    policy.reset(np.random.default_rng(2))
    speeds, actions = [], []
    for _ in range(600):
        action = policy.act(frame)
        frame, *_ = env.step(action)
        speeds.append(view.car().speed)
        actions.append(action)
    speeds, actions = np.array(speeds), np.array(actions)
    assert speeds.max() > 30 and (speeds < 2).mean() > 0.05  # it drives and it stops
    brakes = np.unique(actions[actions[:, 2] > 0, 2])
    assert len(brakes) >= 3  # brake strengths vary, not one fixed level
    assert not (actions[:, 1] * actions[:, 2]).any()  # never gas and brake at once


def _expert_run(overrides, policy, seed, steps, rng_seed=1):
    from worldplan.env import make_env

    cfg = load_config(overrides=overrides)
    env = make_env(cfg.env)
    driver, view = make_policy(policy, cfg, env), PrivilegedView(env)
    frame, _ = env.reset(seed=seed)
    driver.reset(np.random.default_rng(rng_seed))
    speeds, grass = [], []
    for _ in range(steps):
        frame, *_ = env.step(driver.act(frame))
        speeds.append(view.car().speed)
        grass.append(bool(view.car().wheels_on_grass.all()))
    return np.array(speeds), np.array(grass), env.tiles[0]


@pytest.mark.slow
def test_a_reckless_expert_enters_corners_too_fast_and_brakes_back_onto_the_road():
    _, careful_grass, _ = _expert_run([], "expert", seed=12, steps=500)
    speeds, grass, tiles = _expert_run(["expert.overspeed_prob=0.05"], "expert", seed=12, steps=500)
    assert not careful_grass.any() and grass.any()  # the same expert, reckless, leaves the road
    first_off = int(np.argmax(grass))
    assert (np.convolve(~grass[first_off:], np.ones(50), "valid") == 50).any()  # and gets back on it
    assert tiles > 80


@pytest.mark.slow
def test_a_drift_out_can_end_in_a_stall_and_the_noisy_expert_drives_on():
    speeds, grass, tiles = _expert_run(["expert.drift_prob=0.02", "expert.stall_prob=1", "expert.stall_steps=60"],
                                       "noisy_expert", seed=12, steps=600)
    still = np.convolve(speeds < 1, np.ones(30), "valid") == 30
    assert still.any()  # a stall of 30 steps or more ...
    assert speeds[int(np.argmax(still)) + 90:].max() > 20 and tiles > 50  # ... and then it drives again


def test_passive_stands_still(env):
    off_road, speeds = _drive(env, "passive", seed=0, steps=50)
    assert speeds.max() < 1e-3


@pytest.mark.slow
def test_a_turning_expert_drives_back_over_its_own_road_and_turns_forward_again():
    from worldplan.env import make_env
    from worldplan.env.privileged import DriveLabels

    cfg = load_config(overrides=["expert.turn_prob=0.01", "expert.turn_steps=150"])
    env = make_env(cfg.env)
    driver, view = make_policy("expert", cfg, env), PrivilegedView(env)
    labels = DriveLabels(view)
    frame, _ = env.reset(seed=12)
    labels.reset()
    driver.reset(np.random.default_rng(1))
    direction, backwards, tiles = [], [], []
    for _ in range(700):
        frame, *_ = env.step(driver.act(frame))
        _, grass_wheels, angle, _ = labels()
        direction.append(driver.direction)
        backwards.append(abs(angle) > np.pi / 2 and grass_wheels < 4)
        tiles.append(env.tiles[0])
    direction, backwards, tiles = np.array(direction), np.array(backwards), np.array(tiles)
    turned = int(np.argmax(direction < 0))
    assert turned > 20 and backwards.sum() > 100  # it drove forward first, then the wrong way round
    # heading back along its own road, no new tile: the road behind it had been driven
    step = np.arange(len(tiles))
    first_turn = (step >= turned) & (step < turned + 120)  # before the turn back, at 150
    new_tiles = np.diff(tiles, prepend=tiles[0])
    assert backwards[first_turn].sum() > 25 and new_tiles[first_turn & backwards].sum() == 0
    assert (direction[turned:] > 0).any() and tiles[-1] > tiles[turned] + 20  # it turned back and drove on


def test_without_turns_the_expert_never_turns_round():
    from worldplan.env import make_env

    cfg = load_config()
    env = make_env(cfg.env)
    driver = make_policy("noisy_expert", cfg, env)
    frame, _ = env.reset(seed=5)
    driver.reset(np.random.default_rng(0))
    for _ in range(50):
        frame, *_ = env.step(driver.act(frame))
        assert driver.direction == 1


def _agent_policy(tiny_checkpoints, excursions: float, noise: float = 0.1):
    from worldplan.models.world_model import ModelFiles
    from worldplan.policies.agent import AgentPolicy

    vae, mdrnn = tiny_checkpoints
    cfg = load_config(preset="tiny", overrides=["planner.population=4", "planner.generations=1"])
    return AgentPolicy(ModelFiles(vae, mdrnn), cfg.planner, noise, excursions, excursion_steps=6)


def test_agent_excursions_hold_a_random_action_sync_the_model_with_it_and_are_recorded(tiny_checkpoints):
    import torch

    policy = _agent_policy(tiny_checkpoints, excursions=0.05)
    policy.reset(np.random.default_rng(3))
    frames = np.random.default_rng(4).integers(0, 256, (300, 64, 64, 3), dtype=np.uint8)
    actions, follows_played = [], []
    for frame in frames:
        actions.append(policy.act(frame))
        played = policy.model.observe(policy.agent.state, torch.from_numpy(actions[-1])[None])
        follows_played.append(torch.equal(played.h, policy.agent.h))
    actions = np.array(actions)
    excursions = policy.episode_meta()["excursions"]
    assert len(excursions) >= 3
    inside = np.zeros(len(frames), bool)
    for first, steps in excursions:
        held = actions[first:first + steps]
        assert steps == 6 or first + steps == len(frames)
        assert (held == held[0]).all() and held[0, 2] == 0.0 and -1 <= held[0, 0] <= 1 and 0 <= held[0, 1] <= 1
        inside[first:first + steps] = True
    assert all(np.array(follows_played)[inside])  # the agent's model saw the action the car played
    assert not inside.all() and np.all(actions >= ACTION_LOW) and np.all(actions <= ACTION_HIGH)
    assert 0.1 < inside.mean() < 0.6  # a chance of 0.05 a step to begin 6 steps: about a fifth of the steps


def test_without_excursions_the_agent_policy_draws_as_before_and_records_none(tiny_checkpoints):
    frames = np.random.default_rng(5).integers(0, 256, (40, 64, 64, 3), dtype=np.uint8)
    policy = _agent_policy(tiny_checkpoints, excursions=0.0)
    rng = np.random.default_rng(7)
    policy.reset(rng)
    played = [policy.act(frame) for frame in frames]
    assert policy.episode_meta() == {}
    again = _agent_policy(tiny_checkpoints, excursions=0.0, noise=0.0)  # the planner's own actions, same seeds
    again.reset(np.random.default_rng(7))
    noise = np.random.default_rng(7)
    noise.integers(2**63), noise.integers(2**63)  # what reset drew for the planner and the model
    for frame, action in zip(frames, played, strict=True):
        planned = again.act(frame)
        expected = np.clip(planned + 0.1 * noise.standard_normal(3), ACTION_LOW, ACTION_HIGH)
        np.testing.assert_allclose(action, expected, rtol=0, atol=1e-6)


def test_an_episode_records_the_excursions_its_agent_played(env, tiny_checkpoints):
    from worldplan.data.rollout import rollout

    policy = _agent_policy(tiny_checkpoints, excursions=0.1)
    episode = rollout(env, policy, seed=11, start="default", max_steps=60, rng=np.random.default_rng(0))
    assert episode.meta["policy"] == "agent" and episode.meta["excursions"] == policy.episode_meta()["excursions"]
    for first, steps in episode.meta["excursions"]:
        assert (episode.actions[first:first + steps] == episode.actions[first]).all()
