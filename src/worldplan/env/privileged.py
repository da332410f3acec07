"""Read-only privileged simulator state: track geometry and car pose.

Only the expert driver (``worldplan.policies.expert``) and scenario tests may import this module;
the agent's own code (``worldplan.planning``, ``worldplan.models``, ``worldplan.training``) must
not, and ``tests/test_architecture.py`` fails if it does. Everything returned is a frozen
snapshot whose arrays are marked read-only, so reading state can never change the game.

Angles follow the game's convention: heading ``theta`` means the car's nose points along
``(-sin theta, cos theta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worldplan.env.car_racing import TRACK_HALF_WIDTH, CarRacingEnv, StartableCarRacing


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array)
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class TrackGeometry:
    """The track of the current episode, tile 0 being the start tile."""

    centre: np.ndarray  # (N, 2) centre-line points, one per tile, in driving order
    heading: np.ndarray  # (N,) direction of travel at each point (radians, game convention)
    half_width: float  # distance from the centre line to the road edge

    @property
    def n_tiles(self) -> int:
        return len(self.centre)


@dataclass(frozen=True)
class CarState:
    """The car at the current step."""

    position: np.ndarray  # (2,) world coordinates of the hull
    heading: float  # radians, game convention
    velocity: np.ndarray  # (2,) world units per second
    speed: float  # |velocity|
    angular_velocity: float  # radians per second, counter-clockwise positive
    wheels_on_grass: np.ndarray  # (4,) bool: front-left, front-right, rear-left, rear-right
    tiles_visited: np.ndarray  # (N,) bool, indexed like TrackGeometry.centre

    @property
    def forward(self) -> np.ndarray:
        """(2,) unit vector along the car's nose."""
        return np.array([-np.sin(self.heading), np.cos(self.heading)])


class PrivilegedView:
    """Reads the simulator behind a :class:`CarRacingEnv`; holds no state of its own."""

    def __init__(self, env: CarRacingEnv):
        game = env.unwrapped
        if not isinstance(game, StartableCarRacing):
            raise TypeError(f"expected a worldplan CarRacingEnv, got {type(env).__name__}")
        self._game = game

    def track(self) -> TrackGeometry:
        points = self._game.track  # list of (alpha, beta, x, y)
        return TrackGeometry(
            centre=_frozen([(p[2], p[3]) for p in points]),
            heading=_frozen([p[1] for p in points]),
            half_width=TRACK_HALF_WIDTH,
        )

    def car(self) -> CarState:
        car = self._game.car
        velocity = np.array(car.hull.linearVelocity, dtype=np.float64)
        return CarState(
            position=_frozen(np.array(car.hull.position, dtype=np.float64)),
            heading=float(car.hull.angle),
            velocity=_frozen(velocity),
            speed=float(np.linalg.norm(velocity)),
            angular_velocity=float(car.hull.angularVelocity),
            wheels_on_grass=_frozen([len(w.tiles) == 0 for w in car.wheels]),
            tiles_visited=_frozen([t.road_visited for t in self._game.road]),
        )


PROBE_LABELS = ("speed", "grass_wheels", "angle", "offset")


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angles in radians mapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def all_on_grass(grass_wheels: np.ndarray | float) -> np.ndarray:
    """Whether all four wheels are off the road, from the count of wheels on the grass (the
    ``grass_wheels`` label, or ``CarState.wheels_on_grass.sum()``): the one meaning of "on the
    grass" in the records, the probes and the horizon's splits."""
    return np.asarray(grass_wheels) >= 4


def wrong_way(angle: np.ndarray, on_grass: np.ndarray) -> np.ndarray:
    """(T,) bool: the steps on the road (``on_grass`` (T,) bool false: at least one wheel on it)
    heading more than 90 degrees against the track's direction (``angle`` (T,), the label of
    :class:`DriveLabels`): the car drives tiles it has already driven, which pay nothing."""
    return (np.abs(np.asarray(angle)) > np.pi / 2) & ~np.asarray(on_grass, dtype=bool)


class DriveLabels:
    """The probe's labels of the current step, read from the simulator: for measuring only (they
    are recorded beside each episode; nothing the agent learns from may read them).

    ``speed``: |velocity| in world units per second; ``grass_wheels``: 0-4 wheels off the road;
    ``angle``: the car's heading minus the road's at the nearest centre-line point, in [-pi, pi)
    (0: along the road, +-pi: backwards); ``offset``: the signed distance from that point across
    the road, in road half-widths (> 0: left of the centre line, |offset| > 1: off the road).
    """

    names = PROBE_LABELS

    def __init__(self, view: PrivilegedView):
        self.view = view
        self._track: TrackGeometry | None = None

    def reset(self) -> None:
        """Read the new episode's track (call after every ``env.reset``)."""
        self._track = self.view.track()

    def __call__(self) -> np.ndarray:
        """(4,) float32 in the order of :data:`PROBE_LABELS`."""
        assert self._track is not None, "DriveLabels.reset() after env.reset()"
        car, track = self.view.car(), self._track
        nearest = int(np.argmin(np.linalg.norm(track.centre - car.position, axis=1)))
        road = track.heading[nearest]
        left = np.array([-np.cos(road), -np.sin(road)])  # the road's direction turned 90 degrees left
        offset = float((car.position - track.centre[nearest]) @ left) / track.half_width
        angle = float(wrap_angle(car.heading - road))
        return np.array([car.speed, car.wheels_on_grass.sum(), angle, offset], dtype=np.float32)
