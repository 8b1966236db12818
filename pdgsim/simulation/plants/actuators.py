"""Actuator model of a physical plant: what the engine and the RCS deliver for a commanded u.

The commanded thrust F_B is limited in magnitude to [F_min, F_max] (eq. 3.14), its direction to the
gimbal cone δ ≤ δ_max (eq. 3.16) and, from one output update to the next, by a throttle-rate and a
gimbal-rate limit in one of two forms (``ActuatorLimits.rate_form``):

- ``"thesis"`` (default): as the thesis defines them, eq. (3.17): the axial thrust rate
  |z_Bᵀ Ḟ| ≤ Ḟ_max and the lateral thrust rate ‖E_xy Ḟ‖ ≤ δ̇_max z_Bᵀ F. A plan that satisfies
  (3.17) is delivered unchanged, so the open-loop comparison with the analytic model is fair;
- ``"physical"``: the limits (3.17) approximates: the thrust magnitude rate |d‖F‖/dt| ≤ Ḟ_max and
  the angular rate of the thrust direction ≤ δ̇_max (a model-mismatch option: a plan that is
  feasible for (3.17) may be slowed down).

The RCS torque saturates per axis at τ_max (eq. 3.18).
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
#: Forms of the throttle- and gimbal-rate limits (module docstring).
RATE_FORMS = ("thesis", "physical")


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
    rate_form: str = "thesis"

    @classmethod
    def from_constraints(cls, c: Constraints, lag_s: float = 0.0,
                         rate_form: str = "thesis") -> ActuatorLimits:
        """Actuator limits from the thesis constraint table (§3.3, eqs. 3.14-3.18)."""
        rad = (lambda v: None if v is None else math.radians(v))
        return cls(
            thrust_min=c.thrust_min, thrust_max=c.thrust_max, gimbal_max=rad(c.gimbal_max_deg),
            throttle_rate_max=c.throttle_rate_max, gimbal_rate_max=rad(c.gimbal_rate_max_deg),
            torque_max=c.torque_max, lag_s=lag_s, rate_form=rate_form,
        )

    def __post_init__(self) -> None:
        if self.rate_form not in RATE_FORMS:
            raise ValueError(f"rate_form must be one of {RATE_FORMS} (got {self.rate_form!r})")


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
    n = float(np.linalg.norm(perp))
    if n < _EPS:  # opposite directions: any perpendicular will do
        perp = np.array([-d0[2], 0.0, d0[0]]) if abs(d0[1]) < 0.9 else np.array([0.0, d0[2], -d0[1]])
        n = float(np.linalg.norm(perp))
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
        """Throttle- and gimbal-rate limits over one interval, from the previous output."""
        if self.limits.rate_form == "physical":
            out = self._physical_rates(target, h)
        else:
            out = self._thesis_rates(target, h)
        lim = self.limits
        mag = float(np.linalg.norm(out))
        if mag < _EPS:
            return out
        clipped = min(max(mag, lim.thrust_min), lim.thrust_max)
        return clipped * _limit_cone(out / mag, lim.gimbal_max)

    def _thesis_rates(self, target: np.ndarray, h: float) -> np.ndarray:
        """Eq. (3.17) over one interval: axial change ≤ Ḟ_max h, lateral change ≤ δ̇_max F_z h."""
        lim = self.limits
        delta = target - self.force
        if lim.throttle_rate_max is not None:
            step = lim.throttle_rate_max * h * (1.0 + 1e-9)
            delta[2] = min(max(delta[2], -step), step)
        if lim.gimbal_rate_max is not None:
            # F_z at both ends of the interval, as the planner imposes (3.17) (guidance.landing)
            f_z = max(min(self.force[2], self.force[2] + delta[2]), 0.0)
            step = lim.gimbal_rate_max * f_z * h * (1.0 + 1e-9)
            lateral = math.hypot(delta[0], delta[1])
            if lateral > step:
                delta[0:2] *= step / lateral
        return self.force + delta

    def _physical_rates(self, target: np.ndarray, h: float) -> np.ndarray:
        """|Δ‖F‖| ≤ Ḟ_max h and the thrust direction turns by at most δ̇_max h."""
        lim = self.limits
        mag0 = float(np.linalg.norm(self.force))
        mag = float(np.linalg.norm(target))
        if mag0 < _EPS or mag < _EPS:
            return target
        if lim.throttle_rate_max is not None:
            step = lim.throttle_rate_max * h * (1.0 + 1e-9)
            mag = min(max(mag, mag0 - step), mag0 + step)
        d = target / float(np.linalg.norm(target))
        if lim.gimbal_rate_max is not None:
            d = _rotate_towards(self.force / mag0, d, lim.gimbal_rate_max * h * (1.0 + 1e-9))
        return mag * d
