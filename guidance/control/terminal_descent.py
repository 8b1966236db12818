"""Terminal descent: from the plan's final time to touchdown at a constant descent rate.

The thesis's plan ends at t_f at the target (eq. 4.1), the CoM ``r_f`` at touchdown height with
``v_f`` = (0, 0, −1) m/s; what happens after t_f is not part of it. A lander flies a terminal
descent there (Apollo's P66 rate-of-descent mode): upright, at a constant descent rate, the
horizontal velocity nulled, until its feet touch. Here that is an LQR law about a reference that
moves at v_f from where the vehicle is at the switch:

    x̄(τ) = [m_0 + ṁ τ, r_0 + v_f τ, v_f, 0, 0],   τ = t − t_0,
    ū(τ) = (0, 0, F_h(τ), 0, 0, 0),  F_h = m̄(τ)|g| − D_z(v_f)   (zero vertical acceleration
    in eq. (3.9), drag (3.7) included),
    u = ū(τ) + K (x − x̄(τ)),

with K the discrete LQR gain (:func:`guidance.control.terminal_set.lqr_gain`) of the analytic
model (3.9) linearised at the hover point x̄(0), ū(0) (:func:`guidance.dynamics.jacobians`) and
held zero-order over the control period. Its weights follow Bryson's rule from the largest
acceptable errors (:class:`DescentWeights`). The mass is left out of the LQR state (nothing but
thrust feeds back on it, and a weight on it would make the mass mode undetectable); its column of
K is zero. The reference starts at the measured position: the descent rate is what is tracked
(an altitude error at t_f only changes when the feet touch), and a horizontal error at t_f is
held, not chased (flying back to the pad in the last metres is what puts horizontal speed into a
touchdown; §4.5 has judged the position at t_f).

A plan whose final thrust is about twice the weight (the thesis's: u(t_f) is free) cannot be
continued this way: the throttle-rate limit (3.17) needs seconds to bring the thrust down to the
weight, and the vehicle climbs meanwhile. Plan with ``terminal_hover``
(:attr:`guidance.landing.LandingProblem.terminal_hover`) for a descent to follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from guidance.control.terminal_set import lqr_gain
from guidance.dynamics import dynamics, jacobians
from guidance.params import ModelParams

#: Index of the mass, the 12 states the LQR weighs, the vertical velocity.
_M, _REST, _VZ = 0, slice(1, 13), 6


@dataclass(frozen=True)
class DescentWeights:
    """Bryson's-rule scales of the descent LQR: W = diag(1 / scale²) per state and input.

    Attributes
    ----------
    position_m : horizontal and vertical position error, m
    velocity_mps : velocity error, m/s
    attitude_deg : Euler angle error, deg
    omega_degps : angular rate error, deg/s
    thrust_fraction : axial thrust change, as a fraction of the hover thrust
    gimbal_deg : lateral thrust, as the gimbal angle of the hover thrust, deg (the engine sits
        below the CoM: lateral thrust is both a horizontal force and the pitch/yaw torque)
    torque_fraction : RCS torque per axis, as a fraction of ``torque_max``
    """

    position_m: float = 1.0
    velocity_mps: float = 0.25
    attitude_deg: float = 2.0
    omega_degps: float = 2.0
    thrust_fraction: float = 0.2
    gimbal_deg: float = 2.0
    torque_fraction: float = 1.0


def hover_control(x: np.ndarray, p: ModelParams) -> np.ndarray:
    """ū of an upright vehicle at state ``x``: the body-axis thrust that cancels its vertical
    acceleration in eq. (3.9) (weight less the drag (3.7) at its velocity), no torque.

    Parameters
    ----------
    x : (13,) upright state (Θ = 0)
    p : ModelParams

    Returns
    -------
    (6,) [F_B, τ_B]
    """
    u = np.zeros(6)
    a_free = dynamics(x, u, p)[_VZ]  # vertical acceleration without thrust: gravity + drag / m
    u[2] = -float(x[_M]) * a_free
    return u


@dataclass(frozen=True)
class DescentLaw:
    """The terminal descent law from its switch time ``t0`` (module docstring).

    Attributes
    ----------
    t0 : switch time, s
    x0_ref : (13,) x̄(t0): the measured mass and position, the target's velocity, upright,
        ω = 0
    mdot : ṁ of the hover at t0, kg/s
    K : (6, 13) gain (zero mass column)
    params : ModelParams (the hover thrust along the reference)
    """

    t0: float
    x0_ref: np.ndarray
    mdot: float
    K: np.ndarray
    params: ModelParams

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """x̄(t), ū(t): the reference moved down at the descent rate, its hover thrust."""
        tau = max(0.0, float(t) - self.t0)
        x = self.x0_ref.copy()
        x[_M] += self.mdot * tau
        x[1:4] += x[4:7] * tau
        return x, hover_control(x, self.params)

    def control(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """u = ū(t) + K (x − x̄(t)) before any limiter; also x̄(t), ū(t)."""
        x_ref, u_ref = self.reference(t)
        return u_ref + self.K @ (np.asarray(x, float) - x_ref), x_ref, u_ref


def descent_law(t0: float, x: np.ndarray, target_velocity: np.ndarray, p: ModelParams,
                period: float, torque_max: float,
                weights: DescentWeights = DescentWeights()) -> DescentLaw:
    """The terminal descent law switched on at ``t0`` from measured state ``x``.

    Parameters
    ----------
    t0 : switch time (the plan's t_f), s
    x : (13,) state at the switch (its mass and position start the reference)
    target_velocity : v_f of eq. (4.1), the descent velocity
    p : ModelParams of the analytic model (3.9)
    period : control period the command is held over, s (the ZOH discretisation of the LQR)
    torque_max : RCS torque limit (the torque scale; 0 without RCS), N m
    weights : DescentWeights

    Returns
    -------
    DescentLaw
    """
    x = np.asarray(x, float)
    ref = np.zeros(13)
    ref[_M] = x[_M]
    ref[1:4] = x[1:4]
    ref[4:7] = np.asarray(target_velocity, float)
    u_h = hover_control(ref, p)
    a_c, b_c = jacobians(ref, u_h, p)
    a_d, b_d = _zoh(a_c[_REST, _REST], b_c[_REST], period)
    w = weights
    scale_x = np.concatenate([np.full(3, w.position_m), np.full(3, w.velocity_mps),
                              np.full(3, np.radians(w.attitude_deg)),
                              np.full(3, np.radians(w.omega_degps))])
    lateral = np.sin(np.radians(w.gimbal_deg)) * u_h[2]
    scale_u = np.concatenate([[lateral, lateral, w.thrust_fraction * u_h[2]],
                              np.full(3, w.torque_fraction * max(torque_max, 1.0))])
    k12, _ = lqr_gain(a_d, b_d, np.diag(scale_x ** -2.0), np.diag(scale_u ** -2.0))
    gain = np.zeros((6, 13))
    gain[:, _REST] = k12
    mdot = float(dynamics(ref, u_h, p)[_M])
    return DescentLaw(t0=float(t0), x0_ref=ref, mdot=mdot, K=gain, params=p)


def _zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation: expm([[A, B], [0, 0]] T) = [[A_d, B_d], [0, I]]."""
    n, m = b.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n], blk[:n, n:] = a, b
    e = sla.expm(blk * period)
    return e[:n, :n], e[:n, n:]


__all__ = ["DescentLaw", "DescentWeights", "descent_law", "hover_control"]
