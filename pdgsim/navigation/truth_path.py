"""The true motion between two control samples, at the IMU ticks inside the interval.

The run loop hands the navigation the plant state at the control rate and the true inertial
acceleration v̇_I there; the IMU samples faster. Between samples a and b (interval T, fraction
s ∈ [0, 1]) the truth is taken as the cubic Hermite interpolants

    r(s) = h00 r_a + h10 T v_a + h01 r_b + h11 T v_b
    v(s) = h00 v_a + h10 T a_a + h01 v_b + h11 T a_b
    q(s) = q_a ⊗ q{φ(s)},  φ(s) = h10 T ω_a + h01 Log(q_a⁻¹ ⊗ q_b) + h11 T ω_b

(h00 = 2s³ − 3s² + 1, h10 = s³ − 2s² + s, h01 = −2s³ + 3s², h11 = s³ − s²), exact at both ends,
with the end velocities, accelerations and body rates (the last to first order in |φ|). The IMU
model measures this path, so the filter sees motion consistent with the plant's at every sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pdgsim.navigation.rotations import quat_exp, quat_log, quat_multiply

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


@dataclass(frozen=True)
class TruthPath:
    """True motion at times ``t`` (n + 1,): row 0 the previous control sample, row n this one.

    Attributes
    ----------
    t : ndarray, shape (n + 1,)
    r, v : ndarray, shape (n + 1, 3)
        Inertial position and velocity.
    q : ndarray, shape (n + 1, 4)
        Attitude quaternion q_{I←B} (scalar first).
    omega : ndarray, shape (n + 1, 3)
        Body rate ω_B, linear in time between the samples.
    """

    t: np.ndarray
    r: np.ndarray
    v: np.ndarray
    q: np.ndarray
    omega: np.ndarray


def quat_from_euler(euler: np.ndarray) -> np.ndarray:
    """q_{I←B} of Euler 3-2-1 angles, the quaternion of C_{B←I}(Θ)ᵀ (thesis eq. 3.2), with
    w ≥ 0: R_{I←B} = R3(ψ)ᵀ R2(θ)ᵀ R1(φ)ᵀ, rotations about z, y, x by ψ, θ, φ, so
    q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ) multiplied out (one vector)."""
    phi, theta, psi = (0.5 * float(a) for a in euler)
    sp, cp, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    ss, cs = math.sin(psi), math.cos(psi)
    q = np.array([cp * ct * cs + sp * st * ss, sp * ct * cs - cp * st * ss,
                  cp * st * cs + sp * ct * ss, cp * ct * ss - sp * st * cs])
    return -q if q[0] < 0.0 else q


def _basis(n: int) -> np.ndarray:
    """[h00, h10, h01, h11, 1 − s, s] (n + 1, 6) at s = 0, 1/n, …, 1 (cached per n)."""
    out = _BASES.get(n)
    if out is None:
        s = np.linspace(0.0, 1.0, n + 1)
        s2, s3 = s * s, s * s * s
        out = np.stack([2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2,
                        1.0 - s, s], 1)
        out.flags.writeable = False
        _BASES[n] = out
    return out


_BASES: dict[int, np.ndarray] = {}


def interpolate_truth(t_a: float, t_b: float, state_a: tuple, state_b: tuple,
                      n: int) -> TruthPath:
    """Truth at the n + 1 equally spaced times from t_a to t_b (module docstring equations).

    Parameters
    ----------
    t_a, t_b : float
        Times of the two control samples, s.
    state_a, state_b : tuple of ndarray
        (r_I, v_I, q_{I←B}, ω_B, a_I) at t_a and t_b; a_I = v̇_I, the true acceleration.
    n : int
        IMU intervals in [t_a, t_b].
    """
    r_a, v_a, q_a, w_a, acc_a = state_a
    r_b, v_b, q_b, w_b, acc_b = state_b
    T = t_b - t_a
    delta = quat_log(quat_multiply(q_a * _CONJ, q_b))
    zero = np.zeros(3)
    # rows: the coefficients of h00, h10, h01, h11, 1 − s, s; columns: r, v, φ, ω
    coef = np.concatenate([np.concatenate([r_a, v_a, zero, zero]),
                           T * np.concatenate([v_a, acc_a, w_a, zero]),
                           np.concatenate([r_b, v_b, delta, zero]),
                           T * np.concatenate([v_b, acc_b, w_b, zero]),
                           np.concatenate([zero, zero, zero, w_a]),
                           np.concatenate([zero, zero, zero, w_b])]).reshape(6, 12)
    basis = _basis(n)
    out = basis @ coef
    q = quat_multiply(q_a, quat_exp(out[:, 6:9]))
    q[0], q[-1] = q_a, q_b  # exact ends (rounding of Exp∘Log)
    return TruthPath(t=t_a + T * basis[:, 5], r=out[:, 0:3], v=out[:, 3:6], q=q,
                     omega=out[:, 9:12])
