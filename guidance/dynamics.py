"""The analytic 6-DOF model, eqs. (3.4)-(3.9), its disturbed form (4.5) and analytic Jacobians.

This is the one place the equations of motion are written. Everything is vectorised over leading
axes: ``x`` of shape (..., 13) and ``u`` of shape (..., 6) give ``f`` of shape (..., 13) and
Jacobians of shape (..., 13, 13) and (..., 13, 6).

State  x = [m, r_I(3), v_I(3), Θ(3), ω_B(3)];  control u = [F_B(3), τ_B(3)]  (DESIGN.md).
"""

from __future__ import annotations

import numpy as np

from guidance.attitude import (
    dcm_body_from_inertial,
    dcm_body_from_inertial_jac,
    euler_rates_matrix,
    euler_rates_matrix_jac,
)
from guidance.params import ModelParams

NX, NU = 13, 6
#: Index slices of the state vector.
M, R, V, TH, W = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 13)
#: Index slices of the control vector.
F, TAU = slice(0, 3), slice(3, 6)

_EPS = 1e-9


_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (np.cross's argument handling dominates for single vectors)."""
    return a[..., _I1] * b[..., _I2] - a[..., _I2] * b[..., _I1]


def _skew(a: np.ndarray) -> np.ndarray:
    """[a]_x such that [a]_x b = a × b, shape (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    out = np.zeros(a.shape + (3,))
    out[..., 0, 1], out[..., 0, 2] = -a[..., 2], a[..., 1]
    out[..., 1, 0], out[..., 1, 2] = a[..., 2], -a[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -a[..., 1], a[..., 0]
    return out


def _matvec(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a @ b[..., None])[..., 0]


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt((a * a).sum(axis=-1))


def _dmatvec(d: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Σ_k d[..., i, k, j] v[..., k] -> (..., i, j): a derivative stack (..., 3, 3, 3), its
    last axis the variable, applied to v (einsum "...ikj,...k->...ij", as a matmul)."""
    return (np.swapaxes(d, -1, -2) @ v[..., None, :, None])[..., 0]


def _drag(v_air: np.ndarray, c_bi: np.ndarray, p: ModelParams) -> np.ndarray:
    return (-p.k_drag * _norm(v_air))[..., None] * p.C_A * _matvec(c_bi, v_air)


def aerodynamic_force(x: np.ndarray, p: ModelParams, wind: np.ndarray | None = None) -> np.ndarray:
    """Aerodynamic force in the body frame, eq. (3.7).

    A_B = -½ ρ A ||v|| C_A C_{B←I} v, with v the air-relative velocity v_I - wind
    (the thesis uses ``wind = 0``).

    Parameters
    ----------
    x : ndarray, shape (..., 13)
    p : ModelParams
    wind : ndarray, shape (..., 3), optional
        Air velocity in I, m/s.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    x = np.asarray(x, dtype=float)
    v = x[..., V] if wind is None else x[..., V] - wind
    return _drag(v, dcm_body_from_inertial(x[..., TH]), p)


def dynamics(x: np.ndarray, u: np.ndarray, p: ModelParams, w: np.ndarray | None = None) -> np.ndarray:
    """ẋ = f(x, u) of eq. (3.9), or the disturbed model (4.5) when ``w`` is given.

    Parameters
    ----------
    x : ndarray, shape (..., 13)
        State [m, r_I, v_I, Θ, ω_B].
    u : ndarray, shape (..., 6)
        Control [F_B, τ_B].
    p : ModelParams
    w : ndarray, shape (..., 13), optional
        Additive disturbance of eq. (4.5), added row by row to ẋ.

    Returns
    -------
    ndarray, shape (..., 13)
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    m = x[..., M]
    th, om = x[..., TH], x[..., W]
    f_b, tau = u[..., F], u[..., TAU]
    c_bi = dcm_body_from_inertial(th)
    a_b = _drag(x[..., V], c_bi, p)

    xdot = np.empty(np.broadcast_shapes(x.shape, u.shape[:-1] + (NX,)))
    xdot[..., M] = -p.alpha * _norm(f_b) - p.beta
    xdot[..., R] = x[..., V]
    xdot[..., V] = _matvec(np.swapaxes(c_bi, -1, -2), f_b + a_b) / m[..., None] + p.g
    xdot[..., TH] = _matvec(euler_rates_matrix(th), om)
    moment = tau + _matvec(p.r_T_cross, f_b) + _matvec(p.r_cp_cross, a_b) - _cross(om, p.J * om)
    xdot[..., W] = moment / p.J
    if w is not None:
        xdot = xdot + w
    return xdot


def jacobians(x: np.ndarray, u: np.ndarray, p: ModelParams) -> tuple[np.ndarray, np.ndarray]:
    """Analytic A = ∂f/∂x and B = ∂f/∂u of eq. (3.9) (the same for (4.5): w is additive).

    Parameters
    ----------
    x : ndarray, shape (..., 13)
    u : ndarray, shape (..., 6)
    p : ModelParams

    Returns
    -------
    A : ndarray, shape (..., 13, 13)
    B : ndarray, shape (..., 13, 6)
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    shape = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    x = np.broadcast_to(x, shape + (NX,))
    u = np.broadcast_to(u, shape + (NU,))
    m = x[..., M][..., None, None]
    v, th, om = x[..., V], x[..., TH], x[..., W]
    f_b = u[..., F]

    c_bi = dcm_body_from_inertial(th)
    c_ib = np.swapaxes(c_bi, -1, -2)
    dc_bi = dcm_body_from_inertial_jac(th)  # (...,3,3,3), last axis = Θ_j
    speed = _norm(v)[..., None]
    c_v = _matvec(c_bi, v)  # C_BI v
    a_b = -p.k_drag * speed * p.C_A * c_v

    # ∂A_B/∂v = -k C_A (C_BI v v^T/||v|| + ||v|| C_BI), eq. (3.7)
    v_hat = v / np.maximum(speed, _EPS)
    da_dv = -p.k_drag * p.C_A[:, None] * (
        c_v[..., :, None] * v_hat[..., None, :] + speed[..., None] * c_bi
    )
    # ∂A_B/∂Θ_j = -k ||v|| C_A (∂C_BI/∂Θ_j) v
    da_dth = -p.k_drag * speed[..., None] * p.C_A[:, None] * _dmatvec(dc_bi, v)

    A = np.zeros(shape + (NX, NX))
    B = np.zeros(shape + (NX, NU))

    # mass, eq. (3.4)
    fn = _norm(f_b)[..., None]
    B[..., M, F] = -p.alpha * f_b / np.maximum(fn, _EPS)

    # position
    A[..., R, V] = np.eye(3)

    # velocity, eq. (3.6)
    total = f_b + a_b
    A[..., V, M] = -_matvec(c_ib, total) / m[..., 0] ** 2
    A[..., V, V] = c_ib @ da_dv / m
    # (∂C_BI/∂Θ_j)^T (F + A): Σ_k dc_bi[k, i, j] total_k
    dcib_total = (np.moveaxis(dc_bi, -3, -1) @ total[..., None, :, None])[..., 0]
    A[..., V, TH] = (dcib_total + c_ib @ da_dth) / m
    B[..., V, F] = c_ib / m

    # attitude kinematics, eq. (3.8)
    A[..., TH, TH] = _dmatvec(euler_rates_matrix_jac(th), om)
    A[..., TH, W] = euler_rates_matrix(th)

    # rotational dynamics, eq. (3.8)
    j_inv = (1.0 / p.J)[:, None]
    A[..., W, V] = j_inv * (p.r_cp_cross @ da_dv)
    A[..., W, TH] = j_inv * (p.r_cp_cross @ da_dth)
    A[..., W, W] = -j_inv * (_skew(om) * p.J - _skew(p.J * om))
    B[..., W, F] = j_inv * p.r_T_cross
    B[..., W, TAU] = np.diag(1.0 / p.J)
    return A, B
