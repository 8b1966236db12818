"""A sound infeasibility certificate for an initial state: the least tilt overshoot.

A vehicle tilted ζ0 from upright and rotating away from upright cannot stop that rotation at
once: the torques it has are bounded, so the tilt keeps growing for a while. If even the fastest
possible stop carries the tilt past the limit of (3.12), no landing from that state respects the
constraints of Table 4.2. This module computes a **lower bound** on the tilt reached, from an
**upper bound** on the torque, and says when that lower bound proves the start infeasible.

Constraints used (thesis §3.3, Table 4.2): the tilt limit (3.12) (what is certified violated),
the thrust bound ||F|| ≤ F_max and, for the node spacing only, F_min (3.14), the gimbal cone
(3.16), the RCS torque box (3.18), the mass bound (3.10); the model (3.9) with the inertia
J_B = diag(J_t, J_t, J_z) (axially symmetric: required, otherwise no certificate is given),
engine pivot r_T and centre of pressure r_cp. The speed limit (3.13) is *not* used (between the
nodes nothing bounds the speed; a bound of its own growth is used instead, below), nor the
throttle and gimbal rates (3.17): the initial control is free in the landing problem (only
x(0) = x0 is imposed, eq. (4.1)), so the largest gimbal torque is available from t = 0 and the
rate limits do not reduce the torque available to stop the rotation.

The argument (all norms Euclidean, vectors in the inertial frame):

1. Torque bound. The external torque about the centre of mass is
   T = C_IB (τ + r_T × F + r_cp × A)  (eq. 3.9). With r_T = (r_x, r_y, r_z):
   |r_T × F| ≤ |r_T,xy| F_max + |r_z| F_max sin δ_max (F_xy ≤ ||F|| sin δ_max by (3.16));
   |τ| ≤ √3 τ_max (3.18); |A| = k ||v|| ||C_A C_BI v|| ≤ k c_max ||v||² with k = ρ A / 2 and
   c_max the largest drag coefficient (eq. 3.7). Drag never increases the speed
   (vᵀA_I = -k ||v|| (C_BI v)ᵀ C_A (C_BI v) ≤ 0 for C_A diagonal ≥ 0), thrust and gravity
   change it by at most a_v = F_max / m_dry + ||g|| (m ≥ m_dry throughout: (3.10) at the last
   node and ṁ ≤ 0), so ||v(t)|| ≤ ||v0|| + a_v t and
   ||T(t)|| ≤ T(t) := T_0 + |r_cp| k c_max (||v0|| + a_v t)². Controls are first-order hold
   between nodes (3.24): a convex combination of node controls meets the convex bounds used
   here at every t, not only at the nodes.
2. Angular momentum. H = C_IB J_B ω obeys Ḣ = T (Euler's equation in the inertial frame), so
   ||H(t) - H0|| ≤ I(t) := ∫_0^t T. For J_B = diag(J_t, J_t, J_z) the body axis z_B moves as
   ż_B = (H / J_t) × z_B (the axial part of H drops out of the cross product). Write
   Ω = H / J_t; then ||Ω(t) - Ω0|| ≤ E(t) := I(t) / J_t.
3. Tilt rate. With cos ζ = z_Iᵀ z_B (3.12) and n = (z_I × z_B) / sin ζ, ζ̇ = Ωᵀ n. The axis n
   turns at ||ṅ|| ≤ ||ż_B|| / sin ζ ≤ (||Ω0|| + E) / sin ζ. While ζ ≥ ζ0 (and ζ ≤ π - ζ0),
   ||n(t) - n0|| ≤ D(t) := ∫_0^t (||Ω0|| + E) / sin ζ0, and therefore
   ζ̇(t) ≥ g(t) := q0 - ||Ω0|| D(t) - E(t),   q0 = Ω0ᵀ n0 (the initial rate away from upright).
   g is continuous, decreasing and concave (D and E are convex), and by continuity
   ζ(t) ≥ L(t) := ζ0 + ∫_0^t g for every t ≤ t* (the time L returns to ζ0), provided ζ stays
   below π - ζ0 there, which ζ(t) ≤ U(t) := ζ0 + ∫_0^t (||Ω0|| + E) < π - ζ0 guarantees.
4. Certificate. L is concave, so {t : L(t) > ζ_max} is an interval [t_a, t_b] (empty: no
   certificate). Continuous time (the thesis' problem, (3.12) at every t): the start is
   infeasible if it is not empty. Node problem (the planner's: (3.12) at the nodes
   t_k = k s / (N - 1) only): infeasible if t_b - t_a ≥ s_max / (N - 1), with s_max the longest
   possible flight: ṁ = -α ||F|| - β ≤ -(α F_min cos δ_max + β) (at every t: the axial thrust
   z_Bᵀ F ≥ ||F|| cos δ_max ≥ F_min cos δ_max at the nodes is linear in F, so it holds for
   the FOH in between), and m falls from m0 to no less than m_dry: s_max = (m0 - m_dry) /
   (α F_min cos δ_max + β). A node then falls in the window; it is interior (ζ0 ≤ ζ_max at
   t = 0, the target is upright at t_f), and its tilt exceeds the limit.

Numerics are conservative too: D and E are closed-form polynomials, and ∫g is summed by the
trapezoidal rule, which under-estimates the integral of a concave function, so the computed L
is ≤ the true L at the grid points, and (L concave) above ζ_max between two grid points where the
computed L is.

What it shows on the sweep families (``tools/scvx_sweep.py --report``, docs/planner.md): on the
3000 planned states it flags none of the landed ones (sound) and none of the 35 failures. With
the full gimbal torque available at t = 0 the thesis vehicle stops a 0.2 rad/s rotation within
2.8° of overshoot (the no-RCS vehicle within 3.5°), and the families tilt ≤ 30° against limits
of 45° and 70°: the largest bound reached is 31.9°. It is a necessary condition of feasibility,
not a sufficient one; what the failures run into is the speed limit (3.13) over several seconds,
which this bound does not see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.attitude import dcm_body_from_inertial
from guidance.params import Constraints, Environment, Vehicle, model_params


@dataclass(frozen=True)
class TiltOvershoot:
    """The lower bound of the tilt reached from an initial state (module docstring).

    Attributes
    ----------
    tilt0 : float
        Initial tilt ζ0, rad.
    rate_away : float
        q0 = Ω0ᵀ n0, the initial rate of the tilt, rad/s (≤ 0: rotating towards upright, no bound).
    peak : float
        Largest value of the lower bound L(t), rad: the tilt reaches at least this.
    window : tuple[float, float] | None
        [t_a, t_b], s, within which the tilt is provably above the limit (None: nowhere).
    max_node_spacing : float
        s_max / (N - 1) for the ``nodes`` given (inf: no node problem, or no bound on s), s.
    infeasible : bool
        True when the bound proves the start infeasible (continuous time without ``nodes``,
        the node problem with them).
    reason : str
        One line: why the start is infeasible, or why no certificate is given.
    """

    tilt0: float
    rate_away: float
    peak: float
    window: tuple[float, float] | None
    max_node_spacing: float
    infeasible: bool
    reason: str


def torque_bound(vehicle: Vehicle, environment: Environment, constraints: Constraints,
                 speed0: float) -> tuple[float, float, float]:
    """Coefficients of the torque bound T(t) = T_0 + c (||v0|| + a_v t)² (step 1 of the module
    docstring; eqs. (3.7), (3.9), (3.14), (3.16), (3.18)).

    Returns
    -------
    (T_0, c, a_v) : N m, N m s²/m², m/s²
    """
    p = model_params(vehicle, environment)
    fmax = constraints.thrust_max
    sin_d = (math.sin(math.radians(min(constraints.gimbal_max_deg, 90.0)))
             if constraints.gimbal_max_deg is not None else 1.0)
    r_t = np.asarray(vehicle.engine_offset, dtype=float)
    t0 = (math.hypot(r_t[0], r_t[1]) * fmax + abs(r_t[2]) * fmax * sin_d
          + math.sqrt(3.0) * max(constraints.torque_max, 0.0))
    c = float(np.linalg.norm(p.r_cp)) * p.k_drag * float(np.max(np.abs(p.C_A)))
    a_v = fmax / vehicle.dry_mass + float(np.linalg.norm(p.g))
    return t0, c, a_v


def max_flight_time(vehicle: Vehicle, environment: Environment, constraints: Constraints,
                    mass0: float) -> float:
    """s_max = (m0 - m_dry) / (α F_min cos δ_max + β): no flight respecting (3.10), (3.14) and
    (3.16) at the nodes (FOH between them) lasts longer (eq. (3.5); step 4). inf if unbounded."""
    p = model_params(vehicle, environment)
    cos_d = (math.cos(math.radians(constraints.gimbal_max_deg))
             if constraints.gimbal_max_deg is not None and constraints.gimbal_max_deg < 90.0
             else 0.0)
    burn = p.alpha * constraints.thrust_min * cos_d + p.beta
    return (mass0 - vehicle.dry_mass) / burn if burn > 0.0 else math.inf


def tilt_overshoot(x0: np.ndarray, vehicle: Vehicle, environment: Environment,
                   constraints: Constraints, nodes: int | None = None,
                   steps: int = 4000) -> TiltOvershoot:
    """Lower bound of the tilt (3.12) reached from x0, and whether it proves x0 infeasible.

    Parameters
    ----------
    x0 : ndarray (13,)
        Initial state [m, r, v, Θ, ω] (DESIGN.md convention, angles in rad).
    vehicle, environment, constraints
        The problem's tables (Table 4.1 / 4.2).
    nodes : int, optional
        N of the node problem: certify that (3.12) imposed at the nodes only cannot hold
        (a longer window is needed). None: (3.12) at every t (the continuous-time problem).
    steps : int
        Grid of the trapezoidal sum over the horizon (conservative for any number).

    Returns
    -------
    TiltOvershoot
    """
    x0 = np.asarray(x0, dtype=float)
    spacing = (max_flight_time(vehicle, environment, constraints, float(x0[0])) / (nodes - 1)
               if nodes is not None else 0.0)

    def none(reason: str, tilt0=math.nan, q0=math.nan, peak=math.nan) -> TiltOvershoot:
        return TiltOvershoot(tilt0, q0, peak, None, spacing if nodes else math.inf, False, reason)

    if constraints.tilt_max_deg is None:
        return none("no tilt limit (3.12)")
    zeta_max = math.radians(constraints.tilt_max_deg)
    jx, jy, _ = vehicle.inertia
    if not math.isclose(jx, jy, rel_tol=1e-12) or zeta_max >= 0.5 * math.pi:
        return none("needs J_x = J_y and a tilt limit below 90 deg")
    c_bi = dcm_body_from_inertial(x0[7:10])
    z_b = c_bi[2]  # z_B in the inertial frame: C_IB e_3 = third row of C_BI
    zeta0 = math.acos(min(1.0, max(-1.0, float(z_b[2]))))
    omega_big = c_bi.T @ (np.asarray(vehicle.inertia) * x0[10:13]) / jx  # Ω0 = H0 / J_t
    cross = np.cross([0.0, 0.0, 1.0], z_b)
    if math.sin(zeta0) < 1e-6:
        return none("upright start (no tilt axis)", zeta0)
    n0 = cross / np.linalg.norm(cross)
    q0 = float(omega_big @ n0)
    w0 = float(np.linalg.norm(omega_big))
    if q0 <= 0.0:
        return none("not rotating away from upright", zeta0, q0)
    t0, c, a_v = torque_bound(vehicle, environment, constraints,
                              float(np.linalg.norm(x0[4:7])))
    v0 = float(np.linalg.norm(x0[4:7]))
    sin0 = math.sin(zeta0)
    jt = jx

    # closed forms: I(t) = ∫T, ∫I; E = I / J_t; D = (||Ω0|| t + ∫E) / sin ζ0
    def integrals(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        vt = v0 + a_v * t
        i1 = t0 * t + c * (vt ** 3 - v0 ** 3) / (3.0 * a_v)
        i2 = (t0 * t ** 2 / 2.0
              + c * ((vt ** 4 - v0 ** 4) / (12.0 * a_v ** 2) - v0 ** 3 * t / (3.0 * a_v)))
        return i1, i2

    # horizon: g(t) ≤ q0 - E(t) ≤ q0 - T_0 t / J_t, so g < 0 after t_g = q0 J_t / T_0, and
    # L returns to ζ0 before 2 t_g (L concave, L(0) = ζ0)
    if t0 <= 0.0:
        return none("no torque bound", zeta0, q0)
    horizon = 2.0 * q0 * jt / t0
    t = np.linspace(0.0, horizon, steps + 1)
    i1, i2 = integrals(t)
    e = i1 / jt
    d = (w0 * t + i2 / jt) / sin0
    g = q0 - w0 * d - e
    lower = zeta0 + np.concatenate([[0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(t))])
    upper = zeta0 + w0 * t + i2 / jt
    valid = np.nonzero(lower < zeta0)[0]
    end = int(valid[0]) if valid.size else t.size  # grid points before L returns to ζ0
    peak = float(np.max(lower[:end]))
    if float(upper[end - 1]) >= math.pi - zeta0:
        return none("the bound leaves its domain (ζ ≤ π - ζ0)", zeta0, q0, peak)
    above = np.nonzero(lower[:end] > zeta_max)[0]
    window = (float(t[above[0]]), float(t[above[-1]])) if above.size else None
    if window is None:
        return TiltOvershoot(zeta0, q0, peak, None, spacing if nodes else math.inf, False,
                             f"tilt reaches at least {math.degrees(peak):.2f} deg "
                             f"(limit {constraints.tilt_max_deg:g}): no certificate")
    length = window[1] - window[0]
    if nodes is None:
        infeasible = True
        reason = (f"tilt provably above {constraints.tilt_max_deg:g} deg during "
                  f"[{window[0]:.3f}, {window[1]:.3f}] s (peak >= {math.degrees(peak):.2f} deg)")
    else:
        infeasible = length >= spacing
        reason = (f"tilt above {constraints.tilt_max_deg:g} deg for {length:.3f} s "
                  + (">=" if infeasible else "<")
                  + f" the longest node spacing {spacing:.3f} s")
    return TiltOvershoot(zeta0, q0, peak, window, spacing if nodes else math.inf, infeasible,
                         reason)
