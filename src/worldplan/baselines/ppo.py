"""``worldplan train-ppo``: PPO from stable-baselines3 with rl-baselines3-zoo's CarRacing-v3
hyperparameters (:class:`~worldplan.config.PPOConfig`), trained on the project's own game layer
and counted in the game's frames, resumable and checkpointed.

A run directory holds:

* ``latest.zip`` (the model, its decisions and game frames so far and its training seconds, saved
  after every rollout) and ``reward_norm.pkl`` (the running reward scale): a killed run loses at
  most the rollout in flight, and the same command goes on from there;
* ``checkpoints/ppo-<F>.zip``: the model at the first rollout's end at or past each of the asked
  milestones F (real frames), listed with its exact frames, hours and sha256 in
  ``checkpoints.jsonl``;
* ``progress.jsonl`` (one line a rollout: frames, decisions, episodes, the mean return of the last
  episodes, seconds) and ``training.png`` (that return against the frames).

Frames are the game frames the policy played, the held (skipped) ones included, after each
episode's zoom frames (as a dataset's frames are counted), so a PPO checkpoint and a world model
stand on the same axis. The learning rate falls linearly to 0 at ``ppo.schedule_frames`` (the
zoo's 4 million decisions), wherever the run stops, so every checkpoint lies on the zoo's own
schedule. A resumed run is the same recipe, not the same bits: the games restart on new tracks.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from tqdm import tqdm

from worldplan.baselines import MissingBaselines
from worldplan.baselines.observation import SkipGray
from worldplan.config import Config, ConfigError, EnvConfig
from worldplan.files import JsonLinesWriter, read_json_lines, sha256_file, write_atomic
from worldplan.runs import check_and_write_run_config
from worldplan.tracks import refuse_test_range
from worldplan.training.figures import save_figure

LATEST = "latest.zip"
REWARD_NORM = "reward_norm.pkl"
CHECKPOINTS = "checkpoints.jsonl"
PROGRESS = "progress.jsonl"
DEFAULT_MILESTONES = (250_000, 500_000, 1_000_000, 2_000_000)


def require_sb3():
    """The stable_baselines3 module, or a one-line hint to install the extra."""
    try:
        import stable_baselines3
    except ImportError:
        raise MissingBaselines("PPO needs stable-baselines3: pip install -e '.[baselines]'") from None
    return stable_baselines3


class LinearSchedule:
    """A learning rate falling linearly from ``initial`` (progress remaining 1) to 0 (progress 0)."""

    def __init__(self, initial: float):
        self.initial = initial

    def __call__(self, progress_remaining: float) -> float:
        return progress_remaining * self.initial


def zoo_ppo_class():
    """stable-baselines3's PPO whose progress (the learning rate's schedule) runs over a fixed
    ``schedule_decisions`` instead of each ``learn`` call's total, and which carries the game frames
    and episodes it played and the seconds it trained (saved in its zip)."""
    from stable_baselines3 import PPO

    class ZooPPO(PPO):
        schedule_decisions: int = 1
        game_frames: int = 0
        game_episodes: int = 0
        train_seconds: float = 0.0
        frame_skip: int = 2
        frame_stack: int = 2

        def _update_current_progress_remaining(self, num_timesteps: int, total_timesteps: int) -> None:
            super()._update_current_progress_remaining(num_timesteps, self.schedule_decisions)

    return ZooPPO


def _make_game(env_cfg: EnvConfig, skip: int):
    from stable_baselines3.common.monitor import Monitor

    from worldplan.env.car_racing import make_env

    return lambda: Monitor(SkipGray(make_env(env_cfg), skip))


def training_games(cfg: Config, decisions_done: int, processes: bool = True):
    """``ppo.envs`` games (each in its own process, or all in this one), stacked and with the
    reward scaled as the zoo does, their first tracks seeds ``first_track + decisions_done + i``."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack, VecNormalize

    p = cfg.ppo
    first = p.first_track + decisions_done
    refuse_test_range(first, p.envs, "training PPO")
    games = [_make_game(cfg.env, p.frame_skip) for _ in range(p.envs)]
    vec = SubprocVecEnv(games) if processes and p.envs > 1 else DummyVecEnv(games)
    vec.seed(first)
    vec = VecFrameStack(vec, p.frame_stack, channels_order="first")
    return VecNormalize(vec, norm_obs=False, norm_reward=p.normalize_reward, gamma=p.gamma)


def new_model(cfg: Config, games):
    import torch

    p = cfg.ppo
    model = zoo_ppo_class()(
        "CnnPolicy", games, learning_rate=LinearSchedule(p.lr), n_steps=p.n_steps, batch_size=p.batch_size,
        n_epochs=p.epochs, gamma=p.gamma, gae_lambda=p.gae_lambda, clip_range=p.clip_range, ent_coef=p.ent_coef,
        vf_coef=p.vf_coef, max_grad_norm=p.max_grad_norm, use_sde=True, sde_sample_freq=p.sde_sample_freq,
        policy_kwargs={"log_std_init": p.log_std_init, "ortho_init": False, "activation_fn": torch.nn.GELU,
                       "net_arch": {"pi": [p.hidden], "vf": [p.hidden]}},
        seed=p.seed, device="auto", verbose=0)
    model.schedule_decisions = max(1, p.schedule_frames // p.frame_skip)
    model.frame_skip, model.frame_stack = p.frame_skip, p.frame_stack
    return model


def stop_games(games) -> None:
    """End the games' worker processes at once. After an interrupt a step may be cut short between
    its request and its replies, and a polite close would wait for replies that never come."""
    inner = games.unwrapped
    processes = getattr(inner, "processes", [])
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(10)
    inner.closed = True


def check_milestones(frames: int, milestones: tuple[int, ...]) -> tuple[int, ...]:
    if frames < 1:
        raise ConfigError(f"--frames must be 1 or more, got {frames}")
    bad = [m for m in milestones if not 0 < m <= frames]
    if bad:
        raise ConfigError(f"checkpoint milestones must lie in 1..{frames:,} (--frames), got {bad[0]:,}")
    return tuple(sorted(set(milestones)))


def _save(model, games, out: Path) -> bytes:
    """The reward scale, then the model (each written whole under a temporary name first); returns
    the model's bytes (what a checkpoint copies)."""
    import io
    import pickle

    write_atomic(out / REWARD_NORM, pickle.dumps(games.ret_rms))
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomic(out / LATEST, buffer.getvalue())
    return buffer.getvalue()


def _resume(saved, out: Path, games):
    """The saved model (loaded without games) on ``games``, with its reward scale."""
    import pickle

    saved.set_env(games)
    if (out / REWARD_NORM).exists():
        games.ret_rms = pickle.loads((out / REWARD_NORM).read_bytes())
    return saved


def train_ppo(cfg: Config, out: Path, frames: int, milestones: tuple[int, ...] = DEFAULT_MILESTONES,
              progress: bool = True, processes: bool = True) -> list[dict]:
    """Train (or go on training) until ``frames`` real frames; returns the checkpoints' list."""
    require_sb3()
    from stable_baselines3.common.callbacks import BaseCallback

    class CountFrames(BaseCallback):
        def _on_step(self) -> bool:
            self.model.game_frames += sum(int(info.get("frames", 0)) for info in self.locals["infos"])
            self.model.game_episodes += int(np.sum(self.locals["dones"]))
            return True

    out = Path(out)
    milestones = check_milestones(frames, milestones)
    check_and_write_run_config(out, cfg, ("env", "ppo"), resumable=("env.renderer",))
    (out / "checkpoints").mkdir(exist_ok=True)
    saved = zoo_ppo_class().load(out / LATEST, device="auto") if (out / LATEST).exists() else None
    games = training_games(cfg, int(saved.num_timesteps) if saved is not None else 0, processes)
    try:
        model = _resume(saved, out, games) if saved is not None else new_model(cfg, games)
        done = {c["milestone"] for c in read_json_lines(out / CHECKPOINTS)}
        rollout = cfg.ppo.n_steps * cfg.ppo.envs
        bar = tqdm(total=frames, initial=min(frames, model.game_frames), unit="frame", unit_scale=True,
                   disable=not progress, desc=f"train-ppo -> {out}")
        with JsonLinesWriter(out / PROGRESS) as log, JsonLinesWriter(out / CHECKPOINTS) as listed:
            while model.game_frames < frames:
                before, began = model.game_frames, time.perf_counter()
                model.learn(rollout, callback=CountFrames(), reset_num_timesteps=False)
                model.train_seconds += time.perf_counter() - began
                latest = _save(model, games, out)
                returns = [e["r"] for e in model.ep_info_buffer]
                log.add({"frames": model.game_frames, "decisions": model.num_timesteps,
                         "episodes": model.game_episodes, "seconds": round(model.train_seconds, 1),
                         "mean_return": round(float(np.mean(returns)), 2) if returns else None,
                         "returns_of": len(returns)})
                for milestone in milestones:
                    if milestone in done or model.game_frames < milestone:
                        continue
                    path = out / "checkpoints" / f"ppo-{milestone}.zip"
                    write_atomic(path, latest)
                    listed.add({"milestone": milestone, "frames": model.game_frames,
                                "decisions": model.num_timesteps, "episodes": model.game_episodes,
                                "hours": round(model.train_seconds / 3600, 3), "file": str(path.relative_to(out)),
                                "sha256": sha256_file(path)})
                    done.add(milestone)
                bar.update(min(frames, model.game_frames) - min(frames, before))
                bar.set_postfix_str(f"mean return {np.mean(returns):.0f}" if returns else "")
        bar.close()
    except BaseException:  # Ctrl-C, SIGTERM or an error: the last whole rollout is saved, the games end now
        stop_games(games)
        raise
    else:
        games.close()
    finally:  # the figure of the rollouts done, an interrupted run's too
        plot_progress(read_json_lines(out / PROGRESS), out / "training.png")
    return read_json_lines(out / CHECKPOINTS)


def plot_progress(lines: list[dict], path: Path) -> Path | None:
    """The mean return of the last episodes (raw game rewards, after the zoom) against the frames."""
    points = [(line["frames"], line["mean_return"]) for line in lines if line.get("mean_return") is not None]
    if not points:
        return None
    fig = Figure(figsize=(6, 3.5))
    ax = fig.add_subplot()
    ax.plot(*zip(*points, strict=True), color="tab:green")
    ax.set_xlabel("real frames (skipped ones included)")
    ax.set_ylabel("mean return, last 100 episodes")
    ax.set_title(f"PPO training: {points[-1][0]:,} frames, {lines[-1]['seconds'] / 3600:.2f} h", fontsize=9)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)
