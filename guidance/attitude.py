"""Euler 3-2-1 attitude kinematics: eqs. (3.2) and (3.8), vectorised over leading axes.

Θ = (φ, θ, ψ); C_{B←I}(Θ) = R1(φ) R2(θ) R3(ψ) exactly as eq. (3.2). Every function takes
arrays of shape (..., 3) and returns (..., 3, 3) or (..., 3, 3, 3).
"""

from __future__ import annotations

import numpy as np


def dcm_body_from_inertial(euler: np.ndarray) -> np.ndarray:
    """C_{B←I}(Θ) = R1(φ) R2(θ) R3(ψ), eq. (3.2), multiplied out.

    Parameters
    ----------
    euler : ndarray, shape (..., 3)
        Euler 3-2-1 angles (φ, θ, ψ), rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    euler = np.asarray(euler, dtype=float)
    s, c = np.sin(euler), np.cos(euler)
    sp, st, ss = s[..., 0], s[..., 1], s[..., 2]
    cp, ct, cs = c[..., 0], c[..., 1], c[..., 2]
    out = np.empty(euler.shape[:-1] + (3, 3))
    out[..., 0, 0] = ct * cs
    out[..., 0, 1] = ct * ss
    out[..., 0, 2] = -st
    out[..., 1, 0] = sp * st * cs - cp * ss
    out[..., 1, 1] = sp * st * ss + cp * cs
    out[..., 1, 2] = sp * ct
    out[..., 2, 0] = cp * st * cs + sp * ss
    out[..., 2, 1] = cp * st * ss - sp * cs
    out[..., 2, 2] = cp * ct
    return out


def dcm_body_from_inertial_jac(euler: np.ndarray) -> np.ndarray:
    """∂C_{B←I}/∂Θ_j of eq. (3.2), stacked on the last axis.

    Returns
    -------
    ndarray, shape (..., 3, 3, 3)
        ``out[..., :, :, j]`` is the derivative with respect to Θ_j.
    """
    euler = np.asarray(euler, dtype=float)
    s, c = np.sin(euler), np.cos(euler)
    sp, st, ss = s[..., 0], s[..., 1], s[..., 2]
    cp, ct, cs = c[..., 0], c[..., 1], c[..., 2]
    out = np.zeros(euler.shape[:-1] + (3, 3, 3))
    # d/dφ: row 0 vanishes, row 1 becomes row 2 of C, row 2 becomes -row 1
    out[..., 1, 0, 0] = cp * st * cs + sp * ss
    out[..., 1, 1, 0] = cp * st * ss - sp * cs
    out[..., 1, 2, 0] = cp * ct
    out[..., 2, 0, 0] = -sp * st * cs + cp * ss
    out[..., 2, 1, 0] = -sp * st * ss - cp * cs
    out[..., 2, 2, 0] = -sp * ct
    # d/dθ
    out[..., 0, 0, 1] = -st * cs
    out[..., 0, 1, 1] = -st * ss
    out[..., 0, 2, 1] = -ct
    out[..., 1, 0, 1] = sp * ct * cs
    out[..., 1, 1, 1] = sp * ct * ss
    out[..., 1, 2, 1] = -sp * st
    out[..., 2, 0, 1] = cp * ct * cs
    out[..., 2, 1, 1] = cp * ct * ss
    out[..., 2, 2, 1] = -cp * st
    # d/dψ: column 2 vanishes
    out[..., 0, 0, 2] = -ct * ss
    out[..., 0, 1, 2] = ct * cs
    out[..., 1, 0, 2] = -sp * st * ss - cp * cs
    out[..., 1, 1, 2] = sp * st * cs - cp * ss
    out[..., 2, 0, 2] = -cp * st * ss + sp * cs
    out[..., 2, 1, 2] = cp * st * cs + sp * ss
    return out


def euler_rates_matrix(euler: np.ndarray) -> np.ndarray:
    """Ω(Θ) of eq. (3.8): Θ̇ = Ω(Θ) ω_B.

    Parameters
    ----------
    euler : ndarray, shape (..., 3)

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    euler = np.asarray(euler, dtype=float)
    sp, cp = np.sin(euler[..., 0]), np.cos(euler[..., 0])
    ct = np.cos(euler[..., 1])
    tt, sec = np.sin(euler[..., 1]) / ct, 1.0 / ct
    out = np.zeros(euler.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0
    out[..., 0, 1] = sp * tt
    out[..., 0, 2] = cp * tt
    out[..., 1, 1] = cp
    out[..., 1, 2] = -sp
    out[..., 2, 1] = sp * sec
    out[..., 2, 2] = cp * sec
    return out


def euler_rates_matrix_jac(euler: np.ndarray) -> np.ndarray:
    """∂Ω/∂Θ_j of eq. (3.8), stacked on the last axis: shape (..., 3, 3, 3) (∂/∂ψ = 0)."""
    euler = np.asarray(euler, dtype=float)
    sp, cp = np.sin(euler[..., 0]), np.cos(euler[..., 0])
    ct = np.cos(euler[..., 1])
    sec = 1.0 / ct
    tt = np.sin(euler[..., 1]) * sec
    sec2 = sec * sec
    out = np.zeros(euler.shape[:-1] + (3, 3, 3))
    out[..., 0, 1, 0] = cp * tt
    out[..., 0, 2, 0] = -sp * tt
    out[..., 1, 1, 0] = -sp
    out[..., 1, 2, 0] = -cp
    out[..., 2, 1, 0] = cp * sec
    out[..., 2, 2, 0] = -sp * sec
    out[..., 0, 1, 1] = sp * sec2
    out[..., 0, 2, 1] = cp * sec2
    out[..., 2, 1, 1] = sp * sec * tt
    out[..., 2, 2, 1] = cp * sec * tt
    return out


def euler_from_dcm(c_bi: np.ndarray) -> np.ndarray:
    """Invert eq. (3.2): Euler 3-2-1 angles from C_{B←I}.

    Parameters
    ----------
    c_bi : ndarray, shape (..., 3, 3)
        Direction cosine matrix from inertial to body frame.

    Returns
    -------
    ndarray, shape (..., 3)
        (φ, θ, ψ) with θ in [-π/2, π/2].
    """
    c = np.asarray(c_bi, dtype=float)
    phi = np.arctan2(c[..., 1, 2], c[..., 2, 2])
    theta = -np.arcsin(np.clip(c[..., 0, 2], -1.0, 1.0))
    psi = np.arctan2(c[..., 0, 1], c[..., 0, 0])
    return np.stack([phi, theta, psi], -1)


def tilt_angle(euler: np.ndarray) -> np.ndarray:
    """Angle between z_B and z_I (the tilt of eq. 3.12), rad: acos(cos φ cos θ)."""
    euler = np.asarray(euler, dtype=float)
    return np.arccos(np.clip(np.cos(euler[..., 0]) * np.cos(euler[..., 1]), -1.0, 1.0))
