"""Quaternion and SO(3) algebra for the navigation filter, vectorised over leading axes.

Conventions (Sola 2017, "Quaternion kinematics for the error-state Kalman filter", §2-§4):
Hamilton quaternions, scalar first, q = [w, x, y, z]; ``q`` is q_{I←B}, so v_I = R(q) v_B with
R(q) = C_{B←I}ᵀ. Rotation vectors θ map to rotations by the exponential Exp(θ) (Sola eq. 77,
101); Log is its inverse on |θ| < π.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-8


def _bilinear(coefficients: dict[tuple[int, int], dict[int, float]], m: int) -> np.ndarray:
    """T (16, m) with out_i = Σ_jk T[4j + k, i] p_j q_k for {(j, k): {i: coefficient}}."""
    out = np.zeros((16, m))
    for (j, k), terms in coefficients.items():
        for i, c in terms.items():
            out[4 * j + k, i] = c
    return out


#: p ⊗ q (Sola eq. 12) and R(q) (Sola eq. 115) as bilinear forms of the quaternions' components,
#: so that a stack of them is one outer product and one matrix product.
_QMUL = _bilinear({(0, 0): {0: 1}, (1, 1): {0: -1}, (2, 2): {0: -1}, (3, 3): {0: -1},
                   (0, 1): {1: 1}, (1, 0): {1: 1}, (2, 3): {1: 1}, (3, 2): {1: -1},
                   (0, 2): {2: 1}, (1, 3): {2: -1}, (2, 0): {2: 1}, (3, 1): {2: 1},
                   (0, 3): {3: 1}, (1, 2): {3: 1}, (2, 1): {3: -1}, (3, 0): {3: 1}}, 4)
_QDCM = _bilinear({(0, 0): {0: 1, 4: 1, 8: 1}, (1, 1): {0: 1, 4: -1, 8: -1},
                   (2, 2): {0: -1, 4: 1, 8: -1}, (3, 3): {0: -1, 4: -1, 8: 1},
                   (1, 2): {1: 2, 3: 2}, (0, 3): {1: -2, 3: 2},
                   (1, 3): {2: 2, 6: 2}, (0, 2): {2: 2, 6: -2},
                   (2, 3): {5: 2, 7: 2}, (0, 1): {5: -2, 7: 2}}, 9)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊗ q (Sola eq. 12), shape (..., 4)."""
    pq = np.asarray(p, dtype=float)[..., :, None] * np.asarray(q, dtype=float)[..., None, :]
    return pq.reshape(pq.shape[:-2] + (16,)) @ _QMUL


def _sum3(a: np.ndarray) -> np.ndarray:
    """Σ over the last axis (length 3) of a, keeping it (..., 1)."""
    return a @ _ONES3


_ONES3 = np.ones((3, 1))
_TINY = 1e-300


def quat_exp(theta: np.ndarray) -> np.ndarray:
    """q{θ} = [cos(|θ|/2), sin(|θ|/2) θ/|θ|] (Sola eq. 101), shape (..., 4); sin(|θ|/2)/|θ| is
    exact in floating point down to |θ| = 0, where it multiplies θ = 0."""
    theta = np.asarray(theta, dtype=float)
    angle = np.sqrt(_sum3(theta * theta))
    half = 0.5 * angle
    return np.concatenate([np.cos(half), np.sin(half) / np.maximum(angle, _TINY) * theta], -1)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector θ of a unit quaternion (Sola eq. 105), the shorter rotation (|θ| ≤ π)."""
    q = np.asarray(q, dtype=float)
    q = q * np.copysign(1.0, q[..., :1])
    w, v = q[..., :1], q[..., 1:]
    s = np.sqrt(_sum3(v * v))
    return (2.0 * np.arctan2(s, w) / np.maximum(s, _TINY)) * v


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """R(q) of a unit quaternion (Sola eq. 115): for q_{I←B}, R = R_{I←B} = C_{B←I}ᵀ."""
    q = np.asarray(q, dtype=float)
    qq = q[..., :, None] * q[..., None, :]
    return (qq.reshape(q.shape[:-1] + (16,)) @ _QDCM).reshape(q.shape[:-1] + (3, 3))


def dcm_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion q with R(q) = r, w ≥ 0 (Shepperd's method; Markley & Crassidis 2014,
    "Fundamentals of Spacecraft Attitude Determination and Control", §2.9.3), one matrix."""
    r = np.asarray(r, dtype=float)
    tr = np.trace(r)
    cand = np.array([tr, r[0, 0], r[1, 1], r[2, 2]])
    i = int(np.argmax(cand))
    if i == 0:
        w = 0.5 * np.sqrt(1.0 + tr)
        q = np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                      (r[1, 0] - r[0, 1]) / (4 * w)])
    else:
        j, k = (i % 3) + 1, ((i + 1) % 3) + 1
        a = i - 1
        b, c = j - 1, k - 1
        s = 0.5 * np.sqrt(1.0 + r[a, a] - r[b, b] - r[c, c])
        q = np.empty(4)
        q[i] = s
        q[0] = (r[c, b] - r[b, c]) / (4 * s)
        q[j] = (r[b, a] + r[a, b]) / (4 * s)
        q[k] = (r[c, a] + r[a, c]) / (4 * s)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0.0 else q


def so3_exp(theta: np.ndarray) -> np.ndarray:
    """Exp(θ) = I + sin|θ| [u]_× + (1 − cos|θ|) [u]_×² (Rodrigues, Sola eq. 77), (..., 3, 3)."""
    return quat_to_dcm(quat_exp(theta))


def so3_log(r: np.ndarray) -> np.ndarray:
    """Log(R): rotation vector of one rotation matrix (inverse of :func:`so3_exp`)."""
    return quat_log(dcm_to_quat(r))


def skew(a: np.ndarray) -> np.ndarray:
    """[a]_× (..., 3, 3) of vectors a (..., 3): [a]_× b = a × b."""
    a = np.asarray(a, dtype=float)
    return (a @ _SKEW).reshape(a.shape[:-1] + (3, 3))


#: [a]_× = (a @ _SKEW) as a row-major 3×3: entry (i, j) is ε_ikj a_k.
_SKEW = np.zeros((3, 9))
_SKEW[2, 1], _SKEW[1, 2], _SKEW[2, 3], _SKEW[0, 5], _SKEW[1, 6], _SKEW[0, 7] = -1, 1, 1, -1, -1, 1


def right_jacobian(theta: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3): Exp(θ + δθ) ≈ Exp(θ) Exp(J_r(θ) δθ) (Sola eq. 183),
    J_r = I − a [θ]_× + b [θ]_×² with a = (1 − cos|θ|)/|θ|² = ½ (sin(|θ|/2)/(|θ|/2))²,
    b = (|θ| − sin|θ|)/|θ|³, and [θ]_×² = θθᵀ − |θ|² I; shape (..., 3, 3) of θ (..., 3). In
    these forms a has no cancellation and b's (absolute error 1e-16/|θ|²) multiplies |θ|², so
    no series is needed; at θ = 0 both multiply zero."""
    theta = np.asarray(theta, dtype=float)
    n2 = _sum3(theta * theta)[..., None]
    n = np.sqrt(n2)
    sh = np.sin(0.5 * n) / np.maximum(0.5 * n, _TINY)
    b = (n - np.sin(n)) / np.maximum(n2 * n, _TINY)
    return ((1.0 - b * n2) * np.eye(3) - (0.5 * sh * sh) * skew(theta)
            + b * (theta[..., :, None] * theta[..., None, :]))


# -- single-vector fast paths for the filter's per-tick work (numpy's per-call overhead, not
# -- arithmetic, dominates 3- and 4-vectors; same formulas as the vectorised functions above)

def quat_multiply1(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p ⊗ q of two single quaternions (Sola eq. 12)."""
    pw, px, py, pz = p.tolist()
    qw, qx, qy, qz = q.tolist()
    return np.array([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw])


def quat_exp1(theta: np.ndarray) -> np.ndarray:
    """q{θ} of a single rotation vector (Sola eq. 101)."""
    x, y, z = theta.tolist()
    a = (x * x + y * y + z * z) ** 0.5
    k = np.sin(0.5 * a) / a if a > _SMALL else 0.5 - a * a / 48.0
    return np.array([np.cos(0.5 * a), k * x, k * y, k * z])


def quat_to_dcm1(q: np.ndarray) -> np.ndarray:
    """R(q) of a single unit quaternion (Sola eq. 115)."""
    w, x, y, z = q.tolist()
    return np.array([[w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
                     [2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x)],
                     [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z]])


def skew1(a: np.ndarray) -> np.ndarray:
    """[a]_× of a single vector."""
    x, y, z = a.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
