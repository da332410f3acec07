"""The road and grass of a CarRacing frame, drawn with the stock game's every pixel, faster.

The stock renderer (``CarRacing._render_road``) rotates, scales and moves the vertices of all
~1,000 polygons of the field in Python every frame (a ``pygame.math.Vector2`` per vertex), then
draws only the few dozen near the screen. Here the vertices of the grass squares and the road are
stacked once per track into one array, transformed for all polygons in a few vectorised float64
operations that repeat the stock arithmetic exactly (the same rotation as ``Vector2.rotate_rad``,
special cases at multiples of 90 degrees included, then ``* zoom + translation``), and the same
screen test picks the polygons to draw, which are handed to the same ``pygame.gfxdraw`` calls in
the same order with the same coordinates. So the frames are byte-identical to the stock game's
(``tests/test_env.py`` holds them equal over whole episodes) while the road costs a fraction of
the time.
"""

from __future__ import annotations

import math

import numpy as np
import pygame
from gymnasium.envs.box2d import car_racing as stock
from pygame import gfxdraw

_EPSILON = pygame.math.Vector2().epsilon  # Vector2.rotate_rad's tolerance for right angles


def rotation(angle: float) -> tuple[float, float]:
    """(cos, sin) exactly as ``pygame.math.Vector2.rotate_rad(angle)`` uses them: the angle taken
    into [0, 2 pi), exact values within its epsilon of a multiple of 90 degrees."""
    angle = math.fmod(angle, 2.0 * math.pi)
    if angle < 0:
        angle += 2.0 * math.pi
    if math.fmod(angle + _EPSILON, math.pi / 2) < 2 * _EPSILON:
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0))[int((angle + _EPSILON) / (math.pi / 2))]
    return math.cos(angle), math.sin(angle)


def _grass_polygons() -> list[list[tuple[float, float]]]:
    """The stock field's grass squares, vertex for vertex (the same float arithmetic)."""
    d = stock.GRASS_DIM
    return [[(d * x + d, d * y + 0), (d * x + 0, d * y + 0), (d * x + 0, d * y + d), (d * x + d, d * y + d)]
            for x in range(-20, 20, 2) for y in range(-20, 20, 2)]


class Polygons:
    """Polygons stacked for vectorised transforms: (V, 2) vertices and where each polygon starts."""

    def __init__(self, polygons: list):
        sizes = np.array([len(p) for p in polygons])
        self.starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.intp)
        self.ends = self.starts + sizes
        self.vertices = np.array([v for p in polygons for v in p], dtype=np.float64).reshape(-1, 2)

    def on_screen(self, zoom: float, translation: tuple[float, float], angle: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Screen coordinates (V,) x and y, and the indices of the polygons with a vertex inside
        the stock renderer's margin around the screen."""
        cos, sin = rotation(angle)
        x, y = self.vertices[:, 0], self.vertices[:, 1]
        sx = (cos * x - sin * y) * zoom + translation[0]
        sy = (sin * x + cos * y) * zoom + translation[1]
        margin = stock.MAX_SHAPE_DIM
        inside = (-margin <= sx) & (sx <= stock.WINDOW_W + margin) & (-margin <= sy) & (sy <= stock.WINDOW_H + margin)
        return sx, sy, np.flatnonzero(np.logical_or.reduceat(inside, self.starts))

    def draw(self, surface, colours, zoom: float, translation: tuple[float, float], angle: float) -> None:
        """Draw the polygons near the screen in order; ``colours(i)`` gives polygon i's colour."""
        sx, sy, visible = self.on_screen(zoom, translation, angle)
        for i in visible.tolist():
            a, b = self.starts[i], self.ends[i]
            points = list(zip(sx[a:b].tolist(), sy[a:b].tolist(), strict=True))
            colour = colours(i)
            gfxdraw.aapolygon(surface, points, colour)
            gfxdraw.filled_polygon(surface, points, colour)


class RoadRenderer:
    """Draws a game's field, grass and road as ``CarRacing._render_road`` does."""

    def __init__(self):
        self.grass = Polygons(_grass_polygons())
        self._road: Polygons | None = None
        self._road_of: list | None = None  # the game's road_poly list the stacked road was built from

    def draw(self, game, zoom: float, translation: tuple[float, float], angle: float) -> None:
        bounds = stock.PLAYFIELD  # the background: one polygon, drawn by the stock code
        field = [(bounds, bounds), (bounds, -bounds), (-bounds, -bounds), (-bounds, bounds)]
        game._draw_colored_polygon(game.surf, field, game.bg_color, zoom, translation, angle, clip=False)
        self.grass.draw(game.surf, lambda i: game.grass_color, zoom, translation, angle)
        if self._road_of is not game.road_poly or len(self._road.starts) != len(game.road_poly):  # a new track
            self._road = Polygons([poly for poly, _ in game.road_poly])
            self._road_of = game.road_poly
        road = game.road_poly
        self._road.draw(game.surf, lambda i: [int(c) for c in road[i][1]], zoom, translation, angle)
