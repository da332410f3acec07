import numpy as np
import pytest

from worldplan.config import EnvConfig, load_config
from worldplan.env import make_env
from worldplan.env.car_racing import corner_tiles
from worldplan.env.privileged import PrivilegedView
from worldplan.policies import make_policy


def _drive(env, actions):
    out = []
    for a in actions:
        frame, reward, term, trunc, _ = env.step(a)
        out.append((frame, reward, term, trunc))
    return out


def test_same_seed_same_frames_and_rewards(env):
    actions = [np.array([0.3 * np.sin(t / 7), 0.5, 0.0]) for t in range(40)]
    first, _ = env.reset(seed=7, options={"start": "random"})
    run1 = _drive(env, actions)
    again, _ = env.reset(seed=7, options={"start": "random"})
    run2 = _drive(env, actions)
    assert np.array_equal(first, again)
    for (f1, r1, *_), (f2, r2, *_) in zip(run1, run2, strict=False):
        assert np.array_equal(f1, f2) and r1 == r2
    other, _ = env.reset(seed=8)
    assert not np.array_equal(first, other)


def test_frames_are_64_or_raw_96():
    small = make_env(EnvConfig())
    frame, _ = small.reset(seed=1)
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert small.raw_frame.shape == (96, 96, 3)
    raw = make_env(EnvConfig(frame_size=96))
    frame96, _ = raw.reset(seed=1)
    assert frame96.shape == (96, 96, 3)
    assert np.array_equal(frame96, raw.raw_frame)


def test_zoom_frames_run_inside_reset_and_count_towards_score_and_time_limit():
    env = make_env(EnvConfig(zoom_frames=50, time_limit=60))
    _, info = env.reset(seed=3)
    assert env.frames == 50
    # -0.1 per zoom frame, plus the start tiles the car stands on (+1000/N each)
    visited, total = env.tiles
    assert info["zoom_reward"] == pytest.approx(-5.0 + visited * 1000 / total, abs=1e-6)
    steps = 0
    while True:
        *_, term, trunc, _ = env.step(np.zeros(3))
        steps += 1
        if term or trunc:
            break
    assert trunc and steps == 10  # 60-frame limit includes the 50 zoom frames


@pytest.mark.parametrize("renderer", ["fast", "stock"])
def test_the_zoom_frames_left_undrawn_leave_the_settled_frame_and_the_game_as_drawing_them_does(renderer):
    from worldplan.env.car_racing import NO_OP, StartableCarRacing

    env = make_env(EnvConfig(zoom_frames=50, renderer=renderer))
    frame, _ = env.reset(seed=4, options={"start": "random"})
    game = StartableCarRacing(renderer=renderer)  # every zoom frame drawn, as the game itself does
    game.reset(seed=4, options={"start": "random"})
    drawn = [game.step(NO_OP)[0] for _ in range(50)]
    assert all(f is not None for f in drawn) and np.array_equal(env.raw_frame, drawn[-1])
    for _ in range(5):
        assert np.array_equal(env.env.step(np.array([0.3, 0.5, 0.0]))[0], game.step(np.array([0.3, 0.5, 0.0]))[0])
    assert frame.shape == (64, 64, 3) and env.env.unwrapped.draw_frames


def test_settled_frame_differs_from_unsettled():
    zoomed = make_env(EnvConfig(zoom_frames=0))
    settled = make_env(EnvConfig(zoom_frames=50))
    early, _ = zoomed.reset(seed=2)
    late, _ = settled.reset(seed=2)
    # the first frame of the zoom shows the track from far away, the settled one up close
    assert np.abs(early.astype(int) - late.astype(int)).mean() > 10


@pytest.mark.parametrize("seed", [0, 5, 11])
def test_random_start_lands_on_road_and_tiles_are_counted(seed):
    env = make_env(EnvConfig())
    view = PrivilegedView(env)
    _, info = env.reset(seed=seed, options={"start": "random"})
    track, car = view.track(), view.car()
    n = track.n_tiles
    assert 0 <= info["start_tile"] < n
    # the car stands on the (rotated) tile 0, on the road, facing along the track
    assert np.linalg.norm(car.position - track.centre[0]) < 1.0
    assert not car.wheels_on_grass.any()
    assert abs(np.angle(np.exp(1j * (car.heading - track.heading[0])))) < 0.05
    game = env.unwrapped
    assert [t.idx for t in game.road] == list(range(n))
    # driving on: each new tile pays 1000/N and is counted once, in track order from the start
    policy = make_policy("expert", load_config(), env)
    policy.reset(np.random.default_rng(0))
    frame = None
    visited_before, _ = env.tiles
    total_reward = 0.0
    for _ in range(120):
        frame, reward, term, trunc, _ = env.step(policy.act(frame))
        total_reward += reward
    visited_after, _ = env.tiles
    gained = visited_after - visited_before
    assert gained > 20
    assert total_reward == pytest.approx(gained * 1000 / n - 0.1 * 120, abs=1e-3)
    visited = view.car().tiles_visited
    assert visited[: visited_after - 2].all()  # a contiguous stretch from the start tile
    assert not visited[n // 2]


@pytest.mark.slow
def test_expert_completes_a_lap_from_a_random_start():
    env = make_env(EnvConfig(time_limit=1500))  # room to finish: this tests the lap rule, not speed
    policy = make_policy("expert", load_config(), env)
    _, info = env.reset(seed=21, options={"start": "random"})
    assert info["start_tile"] > 0
    policy.reset(np.random.default_rng(0))
    frame, term, trunc, last_info = None, False, False, {}
    while not (term or trunc):
        frame, _, term, trunc, last_info = env.step(policy.act(frame))
    visited, total = env.tiles
    assert term and last_info.get("lap_finished") is True  # the lap rule works from any start
    assert visited / total > 0.95
    assert env.frames < 1500


def test_corner_start_is_before_a_corner():
    cfg = EnvConfig()
    env = make_env(cfg)
    view = PrivilegedView(env)
    for seed in range(4):
        env.reset(seed=seed, options={"start": "corner"})
        heading = view.track().heading
        corners = corner_tiles(heading, cfg.corner_turn, cfg.corner_span)
        assert cfg.corner_lead in corners  # start tile 0 lies corner_lead tiles before a corner
        assert cfg.corner_lead - 1 not in corners


def test_explicit_start_tile_and_bad_start():
    env = make_env(EnvConfig())
    _, info = env.reset(seed=4, options={"start": 42})
    assert info["start_tile"] == 42
    with pytest.raises(ValueError, match="start must be"):
        env.reset(seed=4, options={"start": "sky"})


def test_actions_are_checked_and_clipped(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step([0.0, 1.0])
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step([np.nan, 0.0, 0.0])
    env.step([5.0, 2.0, -1.0])  # out of bounds: clipped, not an error


def test_privileged_state_is_read_only(env):
    env.reset(seed=0)
    view = PrivilegedView(env)
    car, track = view.car(), view.track()
    with pytest.raises(ValueError):
        car.position[0] = 0.0
    with pytest.raises(ValueError):
        track.centre[0, 0] = 0.0
    with pytest.raises(AttributeError):
        car.speed = 3.0


def test_the_fast_rotation_is_pygames_to_the_bit():
    import math

    import pygame

    from worldplan.env.render import rotation

    rng = np.random.default_rng(0)
    right = [k * math.pi / 2 + d for k in range(-8, 9) for d in (0.0, 1e-7, -1e-7, 1e-5)]
    for angle in list(rng.uniform(-20, 20, 2000)) + right:
        cos, sin = rotation(float(angle))
        for x, y in rng.normal(0, 300, (3, 2)):
            v = pygame.math.Vector2(float(x), float(y)).rotate_rad(float(angle))
            assert (cos * x - sin * y, sin * x + cos * y) == (v[0], v[1]), angle


def _raw_frames(renderer, seed, start, policy, steps):
    cfg = load_config()
    cfg.env.renderer = renderer
    env = make_env(cfg.env)
    driver = make_policy(policy, cfg, env)
    frame, _ = env.reset(seed=seed, options={"start": start})
    driver.reset(np.random.default_rng(seed))
    frames = [env.raw_frame.copy()]
    for _ in range(steps):
        frame, _, term, trunc, _ = env.step(driver.act(frame))
        frames.append(env.raw_frame.copy())
        if term or trunc:
            break
    env.close()
    return np.stack(frames)


@pytest.mark.parametrize("seed, start, policy, steps", [(5, "random", "brownian", 120),
                                                        (11, "corner", "noisy_expert", 120)])
def test_the_fast_renderer_draws_the_stock_games_frames(seed, start, policy, steps):
    fast = _raw_frames("fast", seed, start, policy, steps)
    assert np.array_equal(fast, _raw_frames("stock", seed, start, policy, steps))


def test_the_fast_renderer_matches_over_resets_of_one_env():
    """The collector's case: one env, track after track (the road's vertices are restacked)."""
    cfg = load_config()
    envs = {}
    for renderer in ("fast", "stock"):
        cfg.env.renderer = renderer
        envs[renderer] = make_env(cfg.env)
    for seed, start in ((21, "grass"), (22, "random"), (21, "default")):
        for env in envs.values():
            env.reset(seed=seed, options={"start": start})
            for _ in range(15):
                env.step(np.array([0.4, 0.6, 0.0], dtype=np.float32))
        assert np.array_equal(envs["fast"].raw_frame, envs["stock"].raw_frame), (seed, start)


@pytest.mark.slow
@pytest.mark.parametrize("seed, start, policy", [(2, "default", "expert"), (9, "random", "brownian"),
                                                 (13, "corner", "noisy_expert")])
def test_the_fast_renderer_draws_the_stock_games_frames_over_whole_episodes(seed, start, policy):
    fast = _raw_frames("fast", seed, start, policy, 2000)
    assert len(fast) == 1000 - 50 + 1 or policy == "expert"  # the time limit ends them (the expert may finish)
    assert np.array_equal(fast, _raw_frames("stock", seed, start, policy, 2000))


def test_a_grass_start_puts_the_car_off_the_road_facing_any_way(env):
    from worldplan.env.privileged import DriveLabels

    labels = DriveLabels(PrivilegedView(env))
    headings = []
    for seed in range(6):
        frame, info = env.reset(seed=seed, options={"start": "grass"})
        labels.reset()
        speed, grass, angle, offset = labels()
        assert grass == 4 and abs(offset) > 1.4 and speed < 1, (seed, grass, offset)
        assert env.tiles[0] == 0 and info["zoom_reward"] == pytest.approx(-0.1 * env.cfg.zoom_frames)  # no tile
        headings.append(angle)
        env.step(np.array([0.0, 1.0, 0.0], dtype=np.float32))  # it drives like any car
    again, _ = env.reset(seed=0, options={"start": "grass"})
    labels.reset()
    assert labels()[2] == headings[0]  # the same seed, the same start
    assert np.ptp(headings) > 2.0  # facing every way, not along the road
