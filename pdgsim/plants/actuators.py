"""Actuator model of a physical plant: what the engine and the RCS deliver for a commanded u.

The commanded thrust F_B is limited in magnitude to [F_min, F_max] (eq. 3.14), its direction to the
gimbal cone δ ≤ δ_max (eq. 3.16) and, from one output update to the next, in magnitude rate
(throttle rate Ḟ_max) and in direction rate (gimbal rate δ̇_max), the physical limits that the
thesis approximates convexly in eq. (3.17). The RCS torque saturates per axis at τ_max (eq. 3.18).
An optional first-order lag (time constant ``lag_s``) acts on the limited command before the rate
limits. The engine is lit from reset until :meth:`Actuators.cut`; a cut engine delivers no thrust.

Outputs are piecewise constant over the update interval ``h`` given to :meth:`Actuators.update`;
the rate limits act over that interval, so a zero-order-hold command that respects Ḟ_max and
δ̇_max over the control sample passes through unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.params import Constraints

_EZ = np.array([0.0, 0.0, 1.0])
_EPS = 1e-9


@dataclass(frozen=True)
class ActuatorLimits:
    """Limits of the engine and the RCS (SI units, angles in rad; ``None`` = unlimited)."""

    thrust_min: float
    thrust_max: float
    gimbal_max: float | None
    throttle_rate_max: float | None
    gimbal_rate_max: float | None
    torque_max: float
    lag_s: float = 0.0

    @classmethod
    def from_constraints(cls, c: Constraints, lag_s: float = 0.0) -> "ActuatorLimits":
        """Actuator limits from the thesis constraint table (§3.3, eqs. 3.14-3.18)."""
        rad = (lambda v: None if v is None else math.radians(v))
        return cls(
            thrust_min=c.thrust_min, thrust_max=c.thrust_max, gimbal_max=rad(c.gimbal_max_deg),
            throttle_rate_max=c.throttle_rate_max, gimbal_rate_max=rad(c.gimbal_rate_max_deg),
            torque_max=c.torque_max, lag_s=lag_s,
        )


def _limit_cone(d: np.ndarray, half_angle: float | None) -> np.ndarray:
    """Unit vector d moved onto the cone of ``half_angle`` about z_B if outside it, eq. (3.16)."""
    if half_angle is None or d[2] >= math.cos(half_angle):
        return d
    lateral = math.hypot(d[0], d[1])
    if lateral < _EPS:  # pointing straight down: no preferred azimuth, use +x
        return np.array([math.sin(half_angle), 0.0, math.cos(half_angle)])
    s = math.sin(half_angle) / lateral
    return np.array([d[0] * s, d[1] * s, math.cos(half_angle)])


def _rotate_towards(d0: np.ndarray, d1: np.ndarray, max_angle: float) -> np.ndarray:
    """Unit vector from d0 towards d1 by at most ``max_angle`` (great-circle interpolation)."""
    cosang = float(np.clip(d0 @ d1, -1.0, 1.0))
    angle = math.acos(cosang)
    if angle <= max_angle:
        return d1
    perp = d1 - cosang * d0
    n = np.linalg.norm(perp)
    if n < _EPS:  # opposite directions: any perpendicular will do
        perp = np.cross(d0, _EZ if abs(d0[2]) < 0.9 else np.array([1.0, 0.0, 0.0]))
        n = np.linalg.norm(perp)
    return math.cos(max_angle) * d0 + math.sin(max_angle) * perp / n


class Actuators:
    """Stateful engine + RCS model: commanded u (6,) → delivered [F_B, τ_B] (6,)."""

    def __init__(self, limits: ActuatorLimits):
        self.limits = limits
        self.reset()

    def reset(self) -> None:
        """Engine lit, no output history: the first command passes without rate limiting."""
        self.engine_on = True
        self.force = np.zeros(3)
        self.torque = np.zeros(3)
        self._started = False

    def cut(self) -> None:
        """Shut the engine down (touchdown, fuel exhaustion); it stays off until reset."""
        self.engine_on = False
        self.force = np.zeros(3)

    def _engine_target(self, f_cmd: np.ndarray) -> np.ndarray:
        lim = self.limits
        mag = float(np.linalg.norm(f_cmd))
        if mag > _EPS:
            d = f_cmd / mag
        else:
            fn = float(np.linalg.norm(self.force))
            d = self.force / fn if fn > _EPS else _EZ
        d = _limit_cone(d, lim.gimbal_max)
        return min(max(mag, lim.thrust_min), lim.thrust_max) * d

    def update(self, u: np.ndarray, h: float) -> np.ndarray:
        """Advance the actuators by an output interval ``h`` under command ``u``.

        Parameters
        ----------
        u : ndarray, shape (6,)
            Commanded [F_B, τ_B].
        h : float
            Length of the interval over which the returned output is held, s.

        Returns
        -------
        ndarray, shape (6,)
            Delivered [F_B, τ_B] for this interval (also in ``self.force``, ``self.torque``).
        """
        lim = self.limits
        u = np.asarray(u, dtype=float)
        tau = np.clip(u[3:6], -lim.torque_max, lim.torque_max)
        target = self._engine_target(u[0:3]) if self.engine_on else np.zeros(3)
        if not self._started:
            self._started = True
            self.force, self.torque = target, tau
            return np.concatenate([self.force, self.torque])
        if lim.lag_s > 0.0:
            k = -math.expm1(-h / lim.lag_s)
            tau = self.torque + k * (tau - self.torque)
            if self.engine_on:
                target = self.force + k * (target - self.force)
        if self.engine_on:
            target = self._rate_limited(target, h)
        self.force, self.torque = target, tau
        return np.concatenate([self.force, self.torque])

    def _rate_limited(self, target: np.ndarray, h: float) -> np.ndarray:
        """Throttle-rate and gimbal-rate limits from the previous output to ``target``."""
        lim = self.limits
        mag0 = float(np.linalg.norm(self.force))
        mag = float(np.linalg.norm(target))
        if mag0 < _EPS or mag < _EPS:
            return target
        mag = min(max(mag, lim.thrust_min), lim.thrust_max)
        if lim.throttle_rate_max is not None:
            step = lim.throttle_rate_max * h
            mag = min(max(mag, mag0 - step), mag0 + step)
        d = target / np.linalg.norm(target)
        if lim.gimbal_rate_max is not None:
            d = _rotate_towards(self.force / mag0, d, lim.gimbal_rate_max * h)
        return mag * _limit_cone(d, lim.gimbal_max)
