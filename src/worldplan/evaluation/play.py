"""``worldplan play``: one real track driven by a planning agent, with a video and a track map.

The video shows the real frame beside the VAE's view of it, and under them the decoded frames the
model imagines along the plan the agent chose. The map shows the car's path on the track and, every
few steps, the plans of the final population dead-reckoned from the car's pose (the model predicts
no positions; the best plan is red), like thesis figure 5.16. Privileged state is read here for
these plots only, never by the agent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from PIL import Image, ImageDraw
from tqdm import tqdm

from worldplan.config import Config
from worldplan.env import make_env
from worldplan.env.privileged import PrivilegedView
from worldplan.evaluation.episode import EpisodeResult, run_episode
from worldplan.evaluation.video import write_video
from worldplan.files import write_json_atomic
from worldplan.models.world_model import ModelFiles
from worldplan.planning.agent import Agent, load_agent
from worldplan.planning.precision import cpu_summary, resolve
from worldplan.training.figures import save_figure

PLAN_EVERY = 10  # steps between the plans drawn on the map
DT = 1 / 50


def dead_reckon(plan: np.ndarray, position: np.ndarray, heading: float, speed: float) -> np.ndarray:
    """A rough kinematic path of ``plan`` (H, 3) from a pose, for drawing only: (H + 1, 2)."""
    points, pos, theta, v = [position.copy()], position.astype(float).copy(), heading, speed
    for steer, gas, brake in plan:
        v = max(0.0, v + (60.0 * gas - 80.0 * brake) * DT)
        theta -= steer * 0.1 * v * DT
        pos = pos + v * DT * np.array([-np.sin(theta), np.cos(theta)])
        points.append(pos)
    return np.array(points)


class Recorder:
    """Collects video frames and map data during an episode."""

    def __init__(self, agent: Agent, view: PrivilegedView, env, video: bool, window=None):
        self.agent, self.view, self.env, self.video, self.window = agent, view, env, video, window
        self.frames: list[np.ndarray] = []
        self.path: list[np.ndarray] = []
        self.plans: list[np.ndarray] = []  # dead-reckoned paths (P, H+1, 2), the chosen plan first

    def __call__(self, t: int, frame: np.ndarray, action: np.ndarray) -> None:
        car = self.view.car()
        self.path.append(car.position.copy())
        planner = self.agent.planner
        if t % PLAN_EVERY == 0 and planner.last_plans is not None:
            paths = np.stack([dead_reckon(p, car.position, car.heading, car.speed) for p in planner.last_plans])
            self.plans.append(paths)
        if self.video or self.window is not None:
            frame = self._compose(t, action)
            if self.video:
                self.frames.append(frame)
            if self.window is not None:
                self.window(frame)

    def _compose(self, t: int, action: np.ndarray) -> np.ndarray:
        real = Image.fromarray(self.env.raw_frame).resize((288, 288), Image.Resampling.NEAREST)
        seen = self.agent.vae.decode_frames(self.agent.z)[0]
        canvas = Image.new("RGB", (576, 288 + 80), (0, 0, 0))
        canvas.paste(real, (0, 0))
        canvas.paste(Image.fromarray(seen).resize((288, 288), Image.Resampling.NEAREST), (288, 0))
        plan = self.agent.planner.last_plan
        if plan is not None and len(plan):
            imagined = self.agent.imagine(plan)
            width = 576 // len(imagined)
            for i, f in enumerate(imagined):
                canvas.paste(Image.fromarray(f).resize((width, min(width, 64)), Image.Resampling.NEAREST),
                             (i * width, 288 + 14))
        draw = ImageDraw.Draw(canvas)
        draw.text((4, 4), f"real  t {t}  score {self.env.score:.1f}", fill=(255, 255, 255))
        draw.text((292, 4), "VAE view", fill=(255, 255, 255))
        draw.text((4, 290), f"imagined along the chosen plan   action steer {action[0]:+.2f} gas {action[1]:.2f} "
                            f"brake {action[2]:.2f}", fill=(255, 255, 255))
        return np.asarray(canvas)


def track_map(view: PrivilegedView, recorder: Recorder, result: EpisodeResult, path: Path, title: str) -> Path:
    track = view.track()
    fig = Figure(figsize=(7, 7))
    ax = fig.add_subplot(1, 1, 1)
    centre = np.vstack([track.centre, track.centre[:1]])
    ax.plot(centre[:, 0], centre[:, 1], color="0.6", lw=7, solid_capstyle="round", label="road")
    for paths in recorder.plans:
        for p in paths[1:]:
            ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.6, alpha=0.35)
        ax.plot(paths[0][:, 0], paths[0][:, 1], color="red", lw=1.2)
    car = np.array(recorder.path)
    ax.plot(car[:, 0], car[:, 1], color="black", lw=1.2, label="car")
    ax.plot([], [], color="tab:blue", lw=0.6, label="plans (dead-reckoned)")
    ax.plot([], [], color="red", lw=1.2, label="chosen plan")
    ax.scatter(*car[0], color="green", zorder=5, label="start")
    ax.set_aspect("equal")
    ax.set_title(f"{title}\nscore {result.score:.1f}, {result.tiles_visited}/{result.track_tiles} tiles, "
                 f"{result.steps} steps")
    ax.legend(loc="upper right", fontsize=7)
    save_figure(fig, path, dpi=110)
    return path


class LiveWindow:
    """Shows each composed frame in a pygame window (where a display exists)."""

    def __init__(self):
        import pygame

        self.pygame = pygame
        pygame.init()
        self.screen = None

    def __call__(self, frame: np.ndarray) -> None:
        pg = self.pygame
        if self.screen is None:
            self.screen = pg.display.set_mode((frame.shape[1], frame.shape[0]))
            pg.display.set_caption("worldplan play")
        pg.event.pump()
        self.screen.blit(pg.surfarray.make_surface(frame.swapaxes(0, 1)), (0, 0))
        pg.display.flip()

    def close(self) -> None:
        self.pygame.quit()


def play(cfg: Config, model: ModelFiles, seed: int, out: Path, max_steps: int | None = None,
         video: bool = True, live: bool = False, progress: bool = True) -> dict:
    """Drive the track of ``seed``; write ``play.mp4``, ``trajectory.png`` and ``result.json`` in
    ``out``; with ``live``, also show the video as it is made in a window; with ``progress``, a
    bar with the live score, tiles and ms per decision."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    agent = load_agent(model, cfg.planner)
    env = make_env(cfg.env)
    view = PrivilegedView(env)
    window = LiveWindow() if live else None
    recorder = Recorder(agent, view, env, video, window)
    steps = min(max_steps or cfg.env.time_limit, cfg.env.time_limit - cfg.env.zoom_frames)
    bar = tqdm(total=steps, unit="step", desc=f"track {seed}", disable=not progress, dynamic_ncols=True)

    def on_step(t: int, frame: np.ndarray, action: np.ndarray) -> None:
        recorder(t, frame, action)
        bar.update(1)
        if t % 10 == 0:
            visited, total = env.tiles
            bar.set_postfix_str(f"score {env.score:.0f}, tiles {visited}/{total}, "
                                f"{np.median(agent.decision_ms[-50:]):.0f} ms/decision")

    try:
        result = run_episode(env, agent, seed, max_steps, on_step=on_step)
    finally:
        bar.close()
        if window is not None:
            window.close()
    summary = result.summary() | {"planner": cfg.planner.name, "torch_threads": torch.get_num_threads(),
                                  "precision": resolve(cfg.planner.precision), "cpu": cpu_summary()}
    if video and recorder.frames:
        write_video(recorder.frames, out / "play.mp4", fps=25)
        summary["video"] = str(out / "play.mp4")
    summary["trajectory"] = str(track_map(view, recorder, result, out / "trajectory.png",
                                          f"{cfg.planner.name} on track seed {seed}"))
    write_json_atomic(out / "result.json", summary | {"config": cfg.to_dict()})
    env.close()
    return summary
