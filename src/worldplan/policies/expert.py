"""Expert driver on privileged simulator state (it exists only to make data).

Steering is pure pursuit: aim at the centre-line point ``lookahead + lookahead_per_speed * speed``
ahead of the car and steer in proportion to the angle to it. Speed follows a profile from the
curvature ahead: each centre-line point ``j`` at distance ``d_j`` allows ``v_j =
sqrt(lateral_accel / curvature_j)``; to be able to slow to it in time, the car may go at most
``min_j sqrt(v_j^2 + 2 * brake_accel * d_j)`` now, so it brakes before corners, not in them.
Off the road or badly misaligned it slows to ``recovery_speed`` until it is back.

The noisy variant adds smoothed steering noise and, now and then, a drift-out (hard steer at
full gas for ``drift_steps`` steps) after which the same controller recovers: the data then shows
mistakes and recoveries, not only perfect driving.

With ``speed_change_prob > 0`` (either variant) the driver now and then draws a new speed cap
(sometimes a stop) and new gas and brake strengths, so the data holds the same road driven at
many speeds, with gas, coasting and braking each followed by what they do.

With ``turn_prob > 0`` (either variant) the driver now and then turns round and drives the track
the wrong way for ``turn_steps`` steps, then turns back: the road behind it is road it has
driven, drawn flat and paying nothing, and the turns are the way back to the road that pays.
"""

from __future__ import annotations

import numpy as np

from worldplan.config import ExpertConfig
from worldplan.env.privileged import PrivilegedView, wrap_angle

_NEAREST_BEHIND, _NEAREST_AHEAD = 5, 40  # tiles searched around the last known position
_TURN_SPEED = 20.0  # the speed of a turn round (world units per second): about 60 steps at full lock
_DRIVEN_BEHIND = 20  # tiles behind the car that must be driven before it turns round


class ExpertDriver:
    """Pure pursuit with a curvature speed profile; ``noisy=True`` adds mistakes and recoveries
    (drift-outs, some ending in a stall on the spot). With ``overspeed_prob`` > 0 either driver
    has reckless stretches that take corners at full gas and brake only once off the road; with
    ``turn_prob`` > 0, stretches the wrong way round (``direction`` -1)."""

    def __init__(self, view: PrivilegedView, cfg: ExpertConfig, noisy: bool = False):
        self.view = view
        self.cfg = cfg
        self.noisy = noisy
        self.name = "noisy_expert" if noisy else "expert"
        self._rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        self._rng = rng
        track = self.view.track()
        self._centre = track.centre
        self._half_width = track.half_width
        n = track.n_tiles
        gaps = np.linalg.norm(np.roll(track.centre, -1, axis=0) - track.centre, axis=1)
        self._spacing = float(gaps.mean())
        w = self.cfg.curvature_window
        turn = np.abs(wrap_angle(np.roll(track.heading, -w) - np.roll(track.heading, w)))
        curvature = turn / (2 * w * self._spacing)  # (N,) 1 / radius, centred on each point
        self._corner_speed = np.minimum(self.cfg.max_speed,
                                        np.sqrt(self.cfg.lateral_accel / np.maximum(curvature, 1e-6)))
        self._n = n
        self._index = 0
        self._noise = 0.0
        self._drift_left = 0
        self._drift_steer = 0.0
        self._lost = False
        self._stall_left = 0
        self._reckless_left = 0
        self.direction = 1  # +1: the track's way round; -1: turned round
        self._turned_left = 0
        self._turning = False  # turning round (either way) until it faces its target again
        self._turn_side = 0.0  # the side of the turn in progress, kept so the lock never flips at +-180 degrees
        self._speed_cap = self.cfg.max_speed
        self._gas, self._brake = self.cfg.gas, self.cfg.brake
        if self.cfg.speed_change_prob > 0:  # start in a drawn regime too: sometimes standing still
            self._vary_speed()

    def _vary_speed(self) -> None:
        """Draw a new speed cap (a stop with probability ``stop_prob``) and pedal strengths."""
        stop = self._rng.random() < self.cfg.stop_prob
        self._speed_cap = 0.0 if stop else float(self._rng.uniform(5.0, self.cfg.max_speed))
        self._gas = float(self._rng.uniform(0.2, 1.0))
        self._brake = float(self._rng.uniform(0.2, 1.0))

    def _nearest(self, position: np.ndarray) -> int:
        window = (self._index + self.direction * np.arange(-_NEAREST_BEHIND, _NEAREST_AHEAD)) % self._n
        dist = np.linalg.norm(self._centre[window] - position, axis=1)
        if dist.min() < 3 * self._half_width:
            return int(window[np.argmin(dist)])
        return int(np.argmin(np.linalg.norm(self._centre - position, axis=1)))  # far off: search all

    def _target_speed(self, index: int, speed: float) -> float:
        reach = speed * speed / (2 * self.cfg.brake_accel) + 2 * self._spacing
        ahead = np.arange(1, int(reach / self._spacing) + 2)
        distance = ahead * self._spacing
        allowed = np.sqrt(self._corner_speed[(index + self.direction * ahead) % self._n] ** 2
                          + 2 * self.cfg.brake_accel * distance)
        return float(min(allowed.min(), self._corner_speed[index]))

    def clean_action(self) -> np.ndarray:
        """The expert's action for the current state, without noise: (3,) float32."""
        car = self.view.car()
        self._index = self._nearest(car.position)
        off_centre = float(np.linalg.norm(self._centre[self._index] - car.position))
        # aim further ahead when far from the road, so the way back is a gentle arc, not an orbit
        lookahead = self.cfg.lookahead + self.cfg.lookahead_per_speed * car.speed + off_centre
        ahead = self.direction * max(1, round(lookahead / self._spacing))
        target = self._centre[(self._index + ahead) % self._n]
        dx, dy = target - car.position
        alpha = float(wrap_angle(np.arctan2(-dx, dy) - car.heading))  # > 0: target is to the left
        # steer on the angle expected a moment from now, which damps spins and overshoot
        steer = float(np.clip(-self.cfg.steer_gain * (alpha - self.cfg.yaw_damping * car.angular_velocity),
                              -1.0, 1.0))
        reckless = self._reckless_left > 0
        target_speed = self._speed_cap if reckless else min(self._target_speed(self._index, car.speed), self._speed_cap)
        self._lost = off_centre > self._half_width or abs(alpha) > 0.6
        if self._lost:  # slow down until back on the road and aligned
            target_speed = min(target_speed, self.cfg.recovery_speed)
        self._turning = self._turning and abs(alpha) > 0.6
        if self._turning:  # a tight turn at full lock on one side, at a crawl
            self._turn_side = self._turn_side or float(np.sign(alpha) or 1.0)
            steer = -self._turn_side
            target_speed = min(target_speed, _TURN_SPEED)
        else:
            self._turn_side = 0.0
        gas = brake = 0.0
        if car.speed < target_speed:
            pedal = 1.0 if reckless and not self._lost else self._gas
            gas = pedal * (1.0 - 0.5 * abs(steer))  # rear-wheel drive: less gas when turning
        elif car.speed > target_speed + 2.0:
            brake = self._brake
        return np.array([steer, gas, brake], dtype=np.float32)

    def _turn(self) -> None:
        """Turn round now and then (``turn_prob``), and back after ``turn_steps`` steps."""
        if self._turned_left > 0:
            self._turned_left -= 1
            if self._turned_left == 0:
                self.direction, self._turning = 1, True
        elif self.cfg.turn_prob > 0 and self._rng.random() < self.cfg.turn_prob and self._behind_driven():
            self.direction, self._turned_left, self._turning = -1, self.cfg.turn_steps, True

    def _behind_driven(self) -> bool:
        """Whether the road behind the car is road it has driven (so the way back pays nothing)."""
        behind = (self._index - np.arange(1, _DRIVEN_BEHIND + 1)) % self._n
        return bool(self.view.car().tiles_visited[behind].all())

    def act(self, frame: np.ndarray) -> np.ndarray:
        if self.cfg.speed_change_prob > 0 and self._rng.random() < self.cfg.speed_change_prob:
            self._vary_speed()
        if self._reckless_left > 0:
            self._reckless_left -= 1
        elif self.cfg.overspeed_prob > 0 and self._rng.random() < self.cfg.overspeed_prob:
            self._reckless_left = self.cfg.overspeed_steps
        self._turn()
        action = self.clean_action()
        if not self.noisy:
            return action
        if self._stall_left > 0:  # standing where the drift-out left the car
            self._stall_left -= 1
            return np.array([0.0, 0.0, 1.0], dtype=np.float32)
        if self._drift_left == 0 and not self._lost and self._rng.random() < self.cfg.drift_prob:
            self._drift_left = self.cfg.drift_steps
            self._drift_steer = float(self._rng.choice([-1.0, 1.0]) * self._rng.uniform(0.6, 1.0))
        if self._drift_left > 0:
            self._drift_left -= 1
            if self._drift_left == 0 and self.cfg.stall_prob > 0 and self._rng.random() < self.cfg.stall_prob:
                self._stall_left = self.cfg.stall_steps
            return np.array([self._drift_steer, 1.0, 0.0], dtype=np.float32)
        self._noise = 0.9 * self._noise + np.sqrt(1 - 0.9 ** 2) * self.cfg.steer_noise * self._rng.standard_normal()
        action[0] = np.clip(action[0] + self._noise, -1.0, 1.0)
        return action
