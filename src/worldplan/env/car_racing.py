"""The CarRacing-v3 layer: seeded tracks, chosen start tiles, the zoom frames, 64x64 frames.

Two pieces:

* :class:`StartableCarRacing` is gymnasium's ``CarRacing`` with two additions: the episode may
  begin on any road tile, and with ``draw_frames`` False its steps return no frame (None) instead
  of drawing one. After the parent builds a track, the track and its tiles are rotated
  so that the chosen tile becomes tile 0, and the car is created there by the parent's own
  ``reset``. Tile indices, the lap-completion rule (touch tile 0 after 95% of the tiles) and the
  +1000/N reward therefore work exactly as in an episode that starts at the game's own start.
  With ``renderer="fast"`` the road and grass are drawn by :mod:`worldplan.env.render`: the same
  pixels, a fraction of the time.
* :class:`CarRacingEnv` is a ``gymnasium.Wrapper`` that runs the camera's zoom-in on purpose and
  turns the 96x96 render into the observation the agent sees.

The zoom frames. For its first second (50 frames) the game's camera zooms in from far away, so
those frames look unlike every later frame. We run them inside ``reset()`` with the no-op action
(the car stands still while the camera settles), so that an agent, a policy and a dataset only
ever see settled frames; only the last of them is drawn (drawing changes nothing in the game).
The game still charges -0.1 per zoom frame, and those frames count towards its 1000-frame limit:
``score`` and the time limit include them, so a score here is the game's own score for the whole
episode.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d.car_racing import TRACK_WIDTH, CarRacing
from PIL import Image

from worldplan.config import START_MODES, EnvConfig
from worldplan.env.render import RoadRenderer

NO_OP = np.zeros(3, dtype=np.float32)
ACTION_LOW = np.array([-1.0, 0.0, 0.0], dtype=np.float32)
ACTION_HIGH = np.array([1.0, 1.0, 1.0], dtype=np.float32)
RAW_SIZE = 96
TRACK_HALF_WIDTH = TRACK_WIDTH  # the game's TRACK_WIDTH is the distance from the centre line to the road edge


def resize_frame(raw: np.ndarray, size: int) -> np.ndarray:
    """(96, 96, 3) uint8 render -> (size, size, 3) uint8 observation (bilinear, antialiased)."""
    if raw.shape[0] == size:
        return raw
    return np.array(Image.fromarray(raw).resize((size, size), Image.Resampling.BILINEAR))


def heading_change(headings: np.ndarray, span: int) -> np.ndarray:
    """(N,) absolute change of direction (radians) from each tile to the tile ``span`` ahead."""
    return np.abs(np.angle(np.exp(1j * (np.roll(headings, -span) - headings))))


def corner_tiles(headings: np.ndarray, turn: float, span: int) -> np.ndarray:
    """Indices where a corner begins: the heading changes by more than ``turn`` radians over the
    next ``span`` tiles, and did not already from the tile before. ``headings``: (N,) radians."""
    sharp = heading_change(headings, span) > turn
    return np.flatnonzero(sharp & ~np.roll(sharp, 1))


class StartableCarRacing(CarRacing):
    """``CarRacing`` (continuous actions) whose episodes can start on a chosen road tile.

    ``reset(options={"start": s})`` with ``s`` one of ``"default"`` (the game's start),
    ``"random"`` (a uniformly drawn tile), ``"corner"`` (``corner_lead`` tiles before a randomly
    chosen corner), ``"grass"`` (beside a random tile, off the road, facing any way) or an
    ``int`` tile index. Draws use the env's seeded ``np_random``, so a seed and a start mode
    always give the same start.
    """

    def __init__(self, corner_turn: float = 0.7, corner_span: int = 12, corner_lead: int = 10,
                 render_mode: str | None = None, renderer: str = "stock"):
        super().__init__(render_mode=render_mode, continuous=True)
        self.corner_turn = corner_turn
        self.corner_span = corner_span
        self.corner_lead = corner_lead
        self.start_tile = 0
        self._start_request: str | int = "default"
        self._lent_start: tuple | None = None  # track[0] while a grass start lends it the car's pose
        if renderer not in ("stock", "fast"):
            raise ValueError(f"renderer must be 'stock' or 'fast', got {renderer!r}")
        self._road_renderer = RoadRenderer() if renderer == "fast" else None
        self.draw_frames = True  # False: steps return no frame (the zoom frames nobody sees)

    def _render(self, mode: str):
        if mode == "state_pixels" and not self.draw_frames:  # drawing changes nothing in the game
            return None
        return super()._render(mode)

    def _render_road(self, zoom, translation, angle):
        if self._road_renderer is None:
            return super()._render_road(zoom, translation, angle)
        self._road_renderer.draw(self, zoom, translation, angle)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = dict(options or {})
        start = options.pop("start", "default")
        if not (isinstance(start, (int, np.integer)) or start in START_MODES):
            raise ValueError(f"start must be one of {', '.join(START_MODES)} or a tile index, got {start!r}")
        self._start_request = start
        try:
            return super().reset(seed=seed, options=options)
        finally:  # a grass start lent track[0] the car's pose for the parent's Car(...): give it back
            if self._lent_start is not None:
                self.track[0], self._lent_start = self._lent_start, None

    def _grass_pose(self) -> tuple[float, float, float]:
        """(heading, x, y) off the road beside the start tile: 1.5 to 4 road half-widths from the
        centre line to a side drawn at random, at least 1.5 half-widths from every centre-line
        point (the best of 20 tries if none is), heading drawn uniformly."""
        centre = np.array([(t[2], t[3]) for t in self.track])
        beta = self.track[0][1]
        across = np.array([np.cos(beta), np.sin(beta)])  # perpendicular to the road at the start tile
        best, clearance = centre[0], -1.0
        for _ in range(20):
            side = self.np_random.choice([-1.0, 1.0])
            spot = centre[0] + side * self.np_random.uniform(1.5, 4.0) * TRACK_HALF_WIDTH * across
            gap = float(np.linalg.norm(centre - spot, axis=1).min())
            if gap > clearance:
                best, clearance = spot, gap
            if gap > 1.5 * TRACK_HALF_WIDTH:
                break
        return float(self.np_random.uniform(-np.pi, np.pi)), float(best[0]), float(best[1])

    def _choose_start(self, n_tiles: int) -> int:
        start = self._start_request
        if isinstance(start, (int, np.integer)):
            return int(start) % n_tiles
        if start in ("random", "grass"):
            return int(self.np_random.integers(n_tiles))
        if start == "corner":
            headings = np.array([t[1] for t in self.track])
            corners = corner_tiles(headings, self.corner_turn, self.corner_span)
            if corners.size == 0:  # no corner as sharp as asked: take the sharpest there is
                corners = np.array([int(np.argmax(heading_change(headings, self.corner_span)))])
            corner = int(corners[self.np_random.integers(corners.size)])
            return (corner - self.corner_lead) % n_tiles
        return 0

    def _create_track(self) -> bool:
        if not super()._create_track():
            return False
        k = self._choose_start(len(self.track))
        if k:
            self.track = self.track[k:] + self.track[:k]
            self.road = self.road[k:] + self.road[:k]
            for i, tile in enumerate(self.road):
                tile.idx = i
        self.start_tile = k
        if self._start_request == "grass":  # the parent creates the car from track[0][1:4]
            heading, x, y = self._grass_pose()
            self._lent_start, self.track[0] = self.track[0], (self.track[0][0], heading, x, y)
        return True


class CarRacingEnv(gym.Wrapper):
    """CarRacing-v3 as the agent sees it: settled (size, size, 3) uint8 frames, seeded tracks.

    ``reset(seed=s, options={"start": ...})`` builds the track of seed ``s`` (see
    :class:`StartableCarRacing` for the start modes) and runs the zoom frames. ``step`` takes
    ``(steer, gas, brake)``, clipped to the action bounds, and returns gymnasium's 5-tuple. The
    raw 96x96 render of the last step stays available as :attr:`raw_frame` (for videos).
    """

    def __init__(self, cfg: EnvConfig, render_mode: str | None = None):
        super().__init__(StartableCarRacing(cfg.corner_turn, cfg.corner_span, cfg.corner_lead,
                                            render_mode=render_mode, renderer=cfg.renderer))
        self.cfg = cfg
        self.observation_space = gym.spaces.Box(0, 255, (cfg.frame_size, cfg.frame_size, 3), np.uint8)
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self.raw_frame = np.zeros((RAW_SIZE, RAW_SIZE, 3), np.uint8)
        self.score = 0.0
        self.frames = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        game, zoom = self.env.unwrapped, self.cfg.zoom_frames
        game.draw_frames = zoom == 0  # only the last zoom frame is seen: the others are not drawn
        try:
            raw, _ = self.env.reset(seed=seed, options=options)
            self.score, self.frames = 0.0, 0
            for i in range(zoom):
                game.draw_frames = i == zoom - 1
                raw, reward, _, _, _ = self.env.step(NO_OP)
                self.score += float(reward)
                self.frames += 1
        finally:
            game.draw_frames = True
        self.raw_frame = raw
        info = {"start_tile": game.start_tile, "zoom_reward": self.score}
        return resize_frame(raw, self.cfg.frame_size), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (3,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 3 finite numbers (steer, gas, brake), got {action!r}")
        raw, reward, terminated, truncated, info = self.env.step(np.clip(action, ACTION_LOW, ACTION_HIGH))
        self.raw_frame = raw
        self.score += float(reward)
        self.frames += 1
        if self.frames >= self.cfg.time_limit and not terminated:
            truncated = True
        return resize_frame(raw, self.cfg.frame_size), float(reward), bool(terminated), bool(truncated), info

    def step_undrawn(self, action: Any) -> tuple[float, bool]:
        """Play ``action`` (3,) without drawing a frame: the same game step as :meth:`step` (drawing
        changes nothing in the game) at a fraction of the cost, for replays that read only the
        rewards -> (reward, terminated). The frame count and score advance as in :meth:`step`."""
        game = self.env.unwrapped
        game.draw_frames = False
        try:
            _, reward, terminated, _, _ = self.env.step(np.clip(np.asarray(action, dtype=np.float32),
                                                                ACTION_LOW, ACTION_HIGH))
        finally:
            game.draw_frames = True
        self.score += float(reward)
        self.frames += 1
        return float(reward), bool(terminated)

    @property
    def tiles(self) -> tuple[int, int]:
        """(tiles visited, tiles on the track): the progress the score is made of."""
        game = self.env.unwrapped
        return int(game.tile_visited_count), len(game.track)


def make_env(cfg: EnvConfig, render_mode: str | None = None) -> CarRacingEnv:
    """The environment every command uses."""
    return CarRacingEnv(cfg, render_mode=render_mode)

