"""Terminal set X_N of the standard MPC, eq. (3.88): the MPI polytope at the last reference node.

In error coordinates η = x − x̄_N, δu = u − ū_N, with the funnel gain δu = K_N η, the closed loop
at the terminal node is η⁺ = (A_N + B_N K_N) η, and X_N is its maximal positively invariant set
(:func:`guidance.control.invariant_set.maximal_invariant_set`) in the polyhedral constraint set

    X = {η : S η + R K_N η ≤ h},

where S η + R δu ≤ h (:func:`linear_constraints`) is an *inner* polyhedral approximation of the
Table 4.2 constraints (3.10)-(3.18) at (x̄_N, ū_N): every (η, δu) it admits satisfies the exact
constraint. Row by row (P = ``sides``, the polygon size):

* (3.10) mass m ≥ m_dry: exact, one row.
* (3.11) approach cone ‖r_xy‖ ≤ tan γ_max r_z: the cone over the regular P-gon circumscribed about
  the circle of radius tan γ_max cos(π/P) r_z, whose vertices lie on the circle of radius
  tan γ_max r_z (P rows; γ_max ≥ 90°: r_z ≥ 0).
* (3.12) tilt cos φ cos θ ≥ cos θ_max: the set is convex on |φ|, |θ| < π/2 (log cos φ + log cos θ
  is concave), so the P-gon with its vertices on the boundary curve is inside it (P rows).
* (3.13) speed ‖v‖ ≤ v_max: the cuboctahedron |v_i| ≤ a, |v_x| + |v_y| + |v_z| ≤ 2a with
  a = v_max/√2, whose vertices (±a, ±a, 0) lie on the sphere (14 rows; inscribed radius 0.71 v_max).
* (3.13) ω box |ω_i| ≤ ω_max: exact, 6 rows.
* (3.14) upper thrust ‖F‖ ≤ F_max with (3.16) gimbal cone ‖F_xy‖ ≤ tan δ_max F_z: the gimbal cone by
  the P-gon cone as for (3.11), and F_z ≤ F_max cos δ_max, which inside the cone gives
  ‖F‖ ≤ F_z / cos δ_max ≤ F_max (P + 1 rows). Without a gimbal limit: the cuboctahedron of
  radius F_max (14 rows).
* (3.15) lower thrust ‖F‖ ≥ F_min: linearised about ū_N, F̂ᵀF ≥ F_min with F̂ = F̄/‖F̄‖ — inner,
  since F̂ᵀF ≤ ‖F‖ (1 row).
* (3.18) torque box |τ_i| ≤ τ_max: exact, 6 rows.

The rate limits (3.17) are not state-input constraints of one node and are not included.

The mass error. The mass row of the linearised dynamics is ṁ = −α F̂ᵀ δF: the mass is not fed
back by anything but the thrust, so the closed-loop mass mode has an eigenvalue at (or just
below) 1, and the mass itself keeps falling along the reference (x̄_N is not an equilibrium), so
an invariant mass box does not exist physically. ``mass="reduced"`` (the default) computes the MPI
set of the 12-state subsystem (r, v, Θ, ω) — A_cl without its mass row and column, i.e. with
η_m ≡ 0 in the prediction — and returns X_N = {η : η_m ≥ m_dry − m̄_N} × O_∞¹²: the mass keeps
only its own (3.10) bound, and the mass error's effect on the other states (∂v̇/∂m = −F_I/m²,
≈ 4·10⁻⁴ m/s² per kg at the thesis terminal node) is neglected. ``mass="full"`` runs the 13-state
iteration with the mass error boxed to [max(−mass_box, m_dry − m̄_N), mass_box]; it is finitely
determined only when the closed-loop mass mode is strictly stable and then typically needs many
iterations (``converged`` says whether it finished).

Stability. The iteration is finitely determined only for a stable A_N + B_N K_N (spectral radius
< 1 on the coordinates used); otherwise O_∞ lies in the stable subspace and has no interior, and
:func:`terminal_set` raises :class:`UnstableClosedLoop`. On the thesis plan the funnel gain K_N is
not stabilising at the last nodes even in continuous time (frozen-time eigenvalues of A + B K with
real parts up to +0.49 1/s at the last three of 30 nodes; the funnel is invariant as a time-varying
system over [t_0, t_f], which does not make its frozen terminal loop stable). :func:`lqr_gain`
gives the discrete LQR gain of the same DARE as the terminal cost P of (3.88), the textbook
stabilising choice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from guidance.control.invariant_set import InvariantSet, Polytope, maximal_invariant_set
from guidance.params import Constraints, Vehicle

NX, NU = 13, 6
_M, _R, _V, _TH, _W = 0, slice(1, 4), slice(4, 7), slice(7, 10), slice(10, 13)
_F, _TAU = slice(0, 3), slice(3, 6)


class UnstableClosedLoop(ValueError):
    """A_N + B_N K_N is not stable: the MPI set is not finitely determined (no interior)."""


def lqr_gain(a: np.ndarray, b: np.ndarray, w_x: np.ndarray, w_u: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR gain and DARE solution, for δu = K η (the sign convention of this module).

    P solves the DARE P = Aᵀ P A − Aᵀ P B (W_U + Bᵀ P B)⁻¹ Bᵀ P A + W_X
    (``scipy.linalg.solve_discrete_are``, the terminal cost of eq. (3.88)) and
    K = −(W_U + Bᵀ P B)⁻¹ Bᵀ P A, so that A + B K is stable.

    Returns
    -------
    K : (nu, nx);  P : (nx, nx)
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    w_x, w_u = np.asarray(w_x, float), np.asarray(w_u, float)
    p = sla.solve_discrete_are(a, b, w_x, w_u)
    k = -np.linalg.solve(w_u + b.T @ p @ b, b.T @ p @ a)
    return k, p


def _require_stable(a_cl: np.ndarray, what: str) -> None:
    rho = float(np.abs(np.linalg.eigvals(a_cl)).max())
    if rho >= 1.0:
        raise UnstableClosedLoop(
            f"A_N + B_N K_N ({what}) has spectral radius {rho:.4f} >= 1: its MPI set is not "
            "finitely determined (it lies in the stable subspace); pass a stabilising gain, "
            "e.g. lqr_gain(...)")


@dataclass(frozen=True)
class LinearConstraints:
    """S η + R δu ≤ h, an inner polyhedral approximation of (3.10)-(3.18) at one node.

    Attributes
    ----------
    S : (m, 13);  R : (m, 6);  h : (m,)
    names : tuple of str, the constraint each row belongs to (e.g. ``"speed (3.13)"``)
    """

    S: np.ndarray
    R: np.ndarray
    h: np.ndarray
    names: tuple[str, ...]

    def closed_loop(self, k: np.ndarray) -> Polytope:
        """The constraint set in η under δu = K η: {(S + R K) η ≤ h}."""
        return Polytope(self.S + self.R @ np.asarray(k, float), self.h)

    def violation(self, eta: np.ndarray, du: np.ndarray) -> np.ndarray:
        """S η + R δu − h (≤ 0 where satisfied), for arrays with a trailing axis of 13 and 6."""
        return np.asarray(eta) @ self.S.T + np.asarray(du) @ self.R.T - self.h


def _polygon_normals(sides: int) -> np.ndarray:
    """Unit outward normals (sides, 2) of a regular polygon."""
    ang = 2.0 * np.pi * np.arange(sides) / sides
    return np.column_stack([np.cos(ang), np.sin(ang)])


def _cuboctahedron() -> tuple[np.ndarray, np.ndarray]:
    """Rows (14, 3) and bounds (14,) of the cuboctahedron inscribed in the unit sphere."""
    a = 1.0 / math.sqrt(2.0)
    eye = np.eye(3)
    signs = np.array([[i, j, k] for i in (1, -1) for j in (1, -1) for k in (1, -1)], float)
    rows = np.vstack([eye, -eye, signs])
    return rows, np.concatenate([np.full(6, a), np.full(8, 2.0 * a)])


def tilt_polygon(tilt_max_deg: float, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows (sides, 2) and bounds of a polygon inside {cos φ cos θ ≥ cos θ_max}, eq. (3.12).

    Its vertices lie on the boundary curve, in the directions 2πj/sides of the (φ, θ) plane
    (radius by bisection); the set is convex, so the polygon is inside it.
    """
    c = math.cos(math.radians(tilt_max_deg))
    ang = 2.0 * np.pi * np.arange(sides) / sides
    d = np.column_stack([np.cos(ang), np.sin(ang)])
    lo, hi = np.zeros(sides), np.full(sides, math.radians(tilt_max_deg) * math.sqrt(2.0))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = np.cos(mid * d[:, 0]) * np.cos(mid * d[:, 1]) >= c
        lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
    vert = lo[:, None] * d
    edge = np.roll(vert, -1, axis=0) - vert
    normal = np.column_stack([edge[:, 1], -edge[:, 0]])  # outward for counter-clockwise vertices
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return normal, np.einsum("ij,ij->i", normal, vert)


def linear_constraints(x_ref: np.ndarray, u_ref: np.ndarray, vehicle: Vehicle,
                       constraints: Constraints, *, sides: int = 8) -> LinearConstraints:
    """Inner polyhedral approximation S η + R δu ≤ h of (3.10)-(3.18) at (x̄, ū) (module doc).

    Parameters
    ----------
    x_ref : (13,) reference state x̄;  u_ref : (6,) reference control ū
    vehicle : Vehicle (dry mass);  constraints : Constraints (Table 4.2)
    sides : int
        Polygon size P for the approach cone, tilt and gimbal cone (≥ 3).

    Returns
    -------
    LinearConstraints
    """
    if sides < 3:
        raise ValueError("sides must be at least 3")
    x_ref, u_ref = np.asarray(x_ref, float), np.asarray(u_ref, float)
    c = constraints
    s_rows: list[np.ndarray] = []
    r_rows: list[np.ndarray] = []
    h_rows: list[np.ndarray] = []
    names: list[str] = []

    def add(name: str, idx: slice | int, rows: np.ndarray, bound: np.ndarray, on_u: bool) -> None:
        """Rows ``rows · z ≤ bound`` on the absolute variable z = ref[idx] + error[idx]."""
        rows = np.atleast_2d(rows)
        ref = (u_ref if on_u else x_ref)[idx]
        full = np.zeros((rows.shape[0], NU if on_u else NX))
        full[:, idx] = rows
        (r_rows if on_u else s_rows).append(full)
        (s_rows if on_u else r_rows).append(np.zeros((rows.shape[0], NX if on_u else NU)))
        h_rows.append(np.asarray(bound, float) - rows @ np.atleast_1d(ref))
        names.extend([name] * rows.shape[0])

    nrm = _polygon_normals(sides)
    shrink = math.cos(math.pi / sides)
    add("mass (3.10)", slice(0, 1), np.array([[-1.0]]), np.array([-vehicle.dry_mass]), False)
    if c.approach_angle_max_deg is not None:
        if c.approach_angle_max_deg >= 90.0 - 1e-9:
            add("approach (3.11)", _R, np.array([[0.0, 0.0, -1.0]]), np.zeros(1), False)
        else:
            tg = math.tan(math.radians(c.approach_angle_max_deg)) * shrink
            add("approach (3.11)", _R, np.column_stack([nrm, np.full(sides, -tg)]),
                np.zeros(sides), False)
    if c.tilt_max_deg is not None:
        rows, bound = tilt_polygon(c.tilt_max_deg, sides)
        add("tilt (3.12)", slice(7, 9), rows, bound, False)
    cubo, cubo_b = _cuboctahedron()
    if c.speed_max is not None:
        add("speed (3.13)", _V, cubo, c.speed_max * cubo_b, False)
    if c.omega_max_deg is not None:
        wmax = math.radians(c.omega_max_deg)
        add("omega (3.13)", _W, np.vstack([np.eye(3), -np.eye(3)]), np.full(6, wmax), False)
    if c.gimbal_max_deg is not None:
        td = math.tan(math.radians(c.gimbal_max_deg)) * shrink
        add("gimbal (3.16)", _F, np.column_stack([nrm, np.full(sides, -td)]),
            np.zeros(sides), True)
        add("thrust max (3.14)", _F, np.array([[0.0, 0.0, 1.0]]),
            np.array([c.thrust_max * math.cos(math.radians(c.gimbal_max_deg))]), True)
    else:
        add("thrust max (3.14)", _F, cubo, c.thrust_max * cubo_b, True)
    f_ref = u_ref[_F]
    fn = float(np.linalg.norm(f_ref))
    f_hat = f_ref / fn if fn > 1e-9 else np.array([0.0, 0.0, 1.0])
    add("thrust min (3.15)", _F, -f_hat[None, :], np.array([-c.thrust_min]), True)
    add("torque (3.18)", _TAU, np.vstack([np.eye(3), -np.eye(3)]),
        np.full(6, max(c.torque_max, 0.0)), True)
    return LinearConstraints(S=np.vstack(s_rows), R=np.vstack(r_rows), h=np.concatenate(h_rows),
                             names=tuple(names))


def terminal_set(
    a_n: np.ndarray,
    b_n: np.ndarray,
    k_n: np.ndarray,
    x_ref_n: np.ndarray,
    u_ref_n: np.ndarray,
    vehicle: Vehicle,
    constraints: Constraints,
    *,
    mass: str = "reduced",
    mass_box: float = 100.0,
    sides: int = 8,
    max_iterations: int = 200,
    tol: float = 1e-9,
) -> InvariantSet:
    """X_N of eq. (3.88): the MPI set of η⁺ = (A_N + B_N K_N) η in the Table 4.2 constraints.

    Parameters
    ----------
    a_n : (13, 13), b_n : (13, 6)
        Discrete-time error dynamics at the terminal node (FOH or forward Euler; with FOH pass
        B⁻ + B⁺ for a control held at K_N η over the step).
    k_n : (6, 13)
        Funnel gain at the terminal node, K_N = Y_N Q_N⁻¹.
    x_ref_n : (13,), u_ref_n : (6,)
        Terminal reference node x̄_N, ū_N.
    vehicle, constraints
        Dry mass and the Table 4.2 limits.
    mass : {"reduced", "full"}
        How the (nearly) uncontrolled mass error is handled (module docstring).
    mass_box : float
        |η_m| bound of ``mass="full"``, kg.
    sides : int
        Polygon size of the cone and tilt approximations.
    max_iterations, tol
        Of :func:`maximal_invariant_set`.

    Returns
    -------
    InvariantSet
        ``polytope`` in the 13 error coordinates η = x − x̄_N.

    Raises
    ------
    UnstableClosedLoop
        When A_N + B_N K_N is not stable (on the 12 states without the mass for ``"reduced"``).
    ValueError
        When the reference node violates its own constraint set (0 ∉ X) or ``mass`` is unknown.
    """
    a_n, b_n, k_n = (np.asarray(a, float) for a in (a_n, b_n, k_n))
    lin = linear_constraints(x_ref_n, u_ref_n, vehicle, constraints, sides=sides)
    if np.any(lin.h < 0.0):
        bad = sorted({n for n, hv in zip(lin.names, lin.h) if hv < 0.0})
        raise ValueError(f"the terminal reference violates its constraints: {', '.join(bad)}")
    x_set = lin.closed_loop(k_n)
    a_cl = a_n + b_n @ k_n
    mass_lo = -(float(x_ref_n[_M]) - vehicle.dry_mass)
    if mass == "reduced":
        mass_rows = lin.names.index("mass (3.10)")
        keep = np.array([i != mass_rows for i in range(x_set.n_facets)])
        # the η_m column of the other rows is dropped with the mass state (η_m ≡ 0)
        sub = Polytope(x_set.A[keep][:, 1:], x_set.b[keep])
        _require_stable(a_cl[1:, 1:], "12 states without the mass")
        res = maximal_invariant_set(a_cl[1:, 1:], sub, max_iterations=max_iterations, tol=tol)
        p = res.polytope
        rows = np.vstack([np.eye(1, NX, 0) * -1.0, np.column_stack([np.zeros(p.n_facets), p.A])])
        full = Polytope(rows, np.concatenate([[-mass_lo], p.b]))
        return InvariantSet(polytope=full, iterations=res.iterations, converged=res.converged,
                            solve_time_s=res.solve_time_s, lps=res.lps)
    if mass == "full":
        box = Polytope(np.vstack([np.eye(1, NX, 0), -np.eye(1, NX, 0)]),
                       np.array([mass_box, min(mass_box, -mass_lo)]))
        _require_stable(a_cl, "13 states")
        return maximal_invariant_set(a_cl, x_set.intersect(box), max_iterations=max_iterations,
                                     tol=tol)
    raise ValueError(f"mass must be 'reduced' or 'full', not {mass!r}")
