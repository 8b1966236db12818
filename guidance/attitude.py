"""Euler 3-2-1 attitude kinematics: eqs. (3.2) and (3.8), vectorised over leading axes.

Θ = (φ, θ, ψ); C_{B←I}(Θ) = R1(φ) R2(θ) R3(ψ) exactly as eq. (3.2). Every function takes
arrays of shape (..., 3) and returns (..., 3, 3) or (..., 3, 3, 3).
"""

from __future__ import annotations

import numpy as np


def _r1(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, s], -1), np.stack([z, -s, c], -1)], -2)


def _r2(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, -s], -1), np.stack([z, o, z], -1), np.stack([s, z, c], -1)], -2)


def _r3(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _dr1(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z = np.zeros_like(a)
    return np.stack([np.stack([z, z, z], -1), np.stack([z, -s, c], -1), np.stack([z, -c, -s], -1)], -2)


def _dr2(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z = np.zeros_like(a)
    return np.stack([np.stack([-s, z, -c], -1), np.stack([z, z, z], -1), np.stack([c, z, -s], -1)], -2)


def _dr3(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z = np.zeros_like(a)
    return np.stack([np.stack([-s, c, z], -1), np.stack([-c, -s, z], -1), np.stack([z, z, z], -1)], -2)


def dcm_body_from_inertial(euler: np.ndarray) -> np.ndarray:
    """C_{B←I}(Θ) = R1(φ) R2(θ) R3(ψ), eq. (3.2).

    Parameters
    ----------
    euler : ndarray, shape (..., 3)
        Euler 3-2-1 angles (φ, θ, ψ), rad.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    euler = np.asarray(euler, dtype=float)
    return _r1(euler[..., 0]) @ _r2(euler[..., 1]) @ _r3(euler[..., 2])


def dcm_body_from_inertial_jac(euler: np.ndarray) -> np.ndarray:
    """∂C_{B←I}/∂Θ_j of eq. (3.2), stacked on the last axis.

    Returns
    -------
    ndarray, shape (..., 3, 3, 3)
        ``out[..., :, :, j]`` is the derivative with respect to Θ_j.
    """
    euler = np.asarray(euler, dtype=float)
    r1, r2, r3 = _r1(euler[..., 0]), _r2(euler[..., 1]), _r3(euler[..., 2])
    d1 = _dr1(euler[..., 0]) @ r2 @ r3
    d2 = r1 @ _dr2(euler[..., 1]) @ r3
    d3 = r1 @ r2 @ _dr3(euler[..., 2])
    return np.stack([d1, d2, d3], -1)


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
    tt, sec = np.tan(euler[..., 1]), 1.0 / np.cos(euler[..., 1])
    o, z = np.ones_like(sp), np.zeros_like(sp)
    return np.stack(
        [
            np.stack([o, sp * tt, cp * tt], -1),
            np.stack([z, cp, -sp], -1),
            np.stack([z, sp * sec, cp * sec], -1),
        ],
        -2,
    )


def euler_rates_matrix_jac(euler: np.ndarray) -> np.ndarray:
    """∂Ω/∂Θ_j of eq. (3.8), stacked on the last axis: shape (..., 3, 3, 3)."""
    euler = np.asarray(euler, dtype=float)
    sp, cp = np.sin(euler[..., 0]), np.cos(euler[..., 0])
    tt, sec = np.tan(euler[..., 1]), 1.0 / np.cos(euler[..., 1])
    z = np.zeros_like(sp)
    d_phi = np.stack(
        [np.stack([z, cp * tt, -sp * tt], -1), np.stack([z, -sp, -cp], -1),
         np.stack([z, cp * sec, -sp * sec], -1)], -2)
    sec2 = sec * sec
    d_theta = np.stack(
        [np.stack([z, sp * sec2, cp * sec2], -1), np.stack([z, z, z], -1),
         np.stack([z, sp * sec * tt, cp * sec * tt], -1)], -2)
    d_psi = np.zeros_like(d_phi)
    return np.stack([d_phi, d_theta, d_psi], -1)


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
