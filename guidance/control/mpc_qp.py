"""The LTV MPC problem shared by funnel-MPC (3.87) and standard MPC (3.88), as a sparse SOCP.

Over a horizon of N steps of length h from the current time t_0 (grid t_i = t_0 + i h), in the
error coordinates η_i = x_i − x̄_i, ξ_i = u_i − ū_i about the reference, both problems read

    min  Σ_{i=1}^{N} ‖G_i η_i‖² + Σ_{i=0}^{M} ‖(u_i − u_{i−1}) / s_u‖²_{w_u} (+ ρ σ)
    s.t. η_{i+1} = A_i η_i + B⁻_i ξ_i + B⁺_i ξ_{i+1} + c_i,  η_0 = x_0 − x̄_0 given
         the Table 4.2 constraints (§3.3) on x_i (i = 1..N) and u_i (i = 0..M),
         the rate limits (3.17) between consecutive u_i and from the control now applied u_{−1},
         the terminal constraint on η_N (an ellipsoid ‖L⁻¹ η_N‖ ≤ 1 (+ σ), or a polytope
         H η_N ≤ h (+ σ)), softened by σ ≥ 0 with the exact penalty ρ σ when asked.

The state constraints may be softened too (``soft_states``): one slack s_x ≥ 0, in the units of
the variable scales (100 kg, 1 m/s, 10 m, 0.1 rad, 0.05 rad/s), relaxes every state row, with the
exact penalty ρ_x s_x, so that a measured state at or beyond a limit (a start far outside the
funnel, a gust) still has a solution; s_x = 0 whenever the hard problem is feasible (for ρ_x
large enough). Input constraints and the rate limits stay hard: the control now applied always
satisfies them, so the softened problem is always feasible.

Funnel-MPC (3.87): G_i = L_i⁻¹ (Q_i = L_i L_iᵀ, the funnel), G_N = √w_N L_N⁻¹, terminal ellipsoid
ε_Q(t_N). Standard MPC (3.88): G_i = W_X^{1/2}, G_N = P^{1/2} (DARE), terminal polytope X_N.
With the first-order-hold discretisation M = N (controls at the N + 1 grid points, linear in
between); with forward Euler B⁺ = 0 and M = N − 1 (the thesis's sums). W_U is diagonal with
s_u = (F_max, F_max, F_max, τ_max, τ_max, τ_max): each input normalised by its range.

Constraints at x = x̄ + η, u = ū + ξ (the convex forms of §3.3; what is not convex is replaced):
mass m ≥ m_dry (3.10); optionally an altitude floor r_z,i − R ‖(φ_i, θ_i)‖ ≥ z_floor,i (the landing
altitude up to t_f, on the lowest foot of legs of radius R: the feet must not reach the ground
before the final time, see ``floor``; an SOC) and, with it, the
recoverability of the floor after the horizon: with τ = t_f − t_N > 0 left and at most the jerk j
upwards relative to the reference (the throttle-rate margin (Ḟ_max − dF̄_z/dt)/m̄), the
vertical error (e_z, e_v, e_a = ξ_z/m̄) at t_N must still reach e_z(t_f) ≥ z_floor − r̄_z(t_f):
e_z + τ e_v + τ²/2 e_a + j τ³/6 ≥ z_floor − r̄_z(t_f) (linear; the floor itself at τ = 0), both
softened by their own slack s_f (m, penalty ρ_f s_f); approach cone r_z ≥ ‖r‖ cos γ_max (3.11, an SOC); tilt (3.12) by the
inner SOC ‖(φ, θ)‖ ≤ θ_max (cos φ cos θ ≥ cos ‖(φ, θ)‖, so it implies (3.12)); speed ‖v‖ ≤ v_max
and |ω_j| ≤ ω_max (3.13); ‖F‖ ≤ F_max and the lower bound linearised about the reference thrust,
F_min ≤ F̄ᵀF / ‖F̄‖ (3.15); gimbal cone ‖F_xy‖ ≤ tan δ_max F_z (3.16); |τ_j| ≤ τ_max (3.18);
rates (3.17) over an interval of length Δt: |ΔF_z| ≤ Ḟ_max Δt and ‖ΔF_xy‖ ≤ δ̇_max Δt F_z with F_z
at both ends of the interval (as the planner and the actuator model impose it).

:class:`LTVMPC` fixes the structure (variables, the term pattern of every row, cones) once;
:meth:`LTVMPC.solve` writes the numbers of one horizon. Clarabel (KKT pattern, symbolic
factorisation) is built at the first solve; later solves only pass the new coefficients,
constants and cost to ``DefaultSolver.update``. The cost is Clarabel's ½ zᵀPz + qᵀz itself: a
dense block D_X G_iᵀ G_i D_X per η_i and the tridiagonal of the increments per input in P, their
cross term with the reference's increments in q (no auxiliary variables). No modelling layer is
involved.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp

from guidance.conic import NONNEG, SOC, ZERO, _CscPattern, default_settings
from guidance.params import Constraints

NX, NU = 13, 6
#: Variable scales: the solver sees η / D_X and ξ / D_U (units kg, m, m/s, rad, rad/s; N, N·m).
D_X = np.array([100.0, 10.0, 10.0, 10.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05])
D_U = np.array([1e4, 1e4, 1e4, 1e3, 1e3, 1e3])


@dataclass(frozen=True)
class MPCLimits:
    """The Table 4.2 limits in SI units and radians (``None`` = constraint disabled)."""

    dry_mass: float
    thrust_min: float
    thrust_max: float
    torque_max: float
    gimbal_max: float | None
    tilt_max: float | None
    speed_max: float | None
    omega_max: float | None
    approach_max: float | None
    throttle_rate_max: float | None
    gimbal_rate_max: float | None

    @classmethod
    def from_constraints(cls, c: Constraints, dry_mass: float) -> MPCLimits:
        """Limits from the scenario's ``[constraints]`` table (§3.3) and the vehicle's dry mass."""
        rad = (lambda v: None if v is None else math.radians(v))
        return cls(dry_mass=dry_mass, thrust_min=c.thrust_min, thrust_max=c.thrust_max,
                   torque_max=c.torque_max, gimbal_max=rad(c.gimbal_max_deg),
                   tilt_max=rad(c.tilt_max_deg), speed_max=c.speed_max,
                   omega_max=rad(c.omega_max_deg), approach_max=rad(c.approach_angle_max_deg),
                   throttle_rate_max=c.throttle_rate_max,
                   gimbal_rate_max=rad(c.gimbal_rate_max_deg))


@dataclass(frozen=True)
class Horizon:
    """The numbers of one MPC problem (see the module docstring for the symbols).

    Attributes
    ----------
    eta0 : (13,) x_0 − x̄_0
    x_ref : (N+1, 13) x̄_i;  u_ref : (M+1, 6) ū_i
    A : (N, 13, 13);  Bm, Bp : (N, 13, 6) (Bp ignored for Euler);  c : (N, 13) defects
    G : (N, 13, 13) stage-cost factors of η_1 … η_N (G_N carries the terminal weight)
    h : step, s;  hold_s : interval over which u_0 follows u_prev (the control sample), s
    u_prev : (6,) the control now applied, or None (no rate limit from it)
    terminal_L_inv : (13, 13) ellipsoid ‖L⁻¹η_N‖ ≤ 1, or None
    terminal_H, terminal_h : (p, 13), (p,) polytope H η_N ≤ h, or None
    z_floor : (N,) altitude floor of x_1 … x_N, m (−inf: none at that point), or None (none);
        used by a problem built with ``floor=True``
    recover : (τ, j, e_f) of the floor-recoverability row, or None (row inactive): time left
        after t_N, s; upward jerk margin, m/s³; least error z_floor − r̄_z(t_f) at t_f, m
    """

    eta0: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    A: np.ndarray
    Bm: np.ndarray
    Bp: np.ndarray
    c: np.ndarray
    G: np.ndarray
    h: float
    hold_s: float
    u_prev: np.ndarray | None = None
    terminal_L_inv: np.ndarray | None = None
    terminal_H: np.ndarray | None = None
    terminal_h: np.ndarray | None = None
    z_floor: np.ndarray | None = None
    recover: tuple[float, float, float] | None = None


#: Largest margin written into an altitude-floor row, m (an inactive floor: −inf).
_FLOOR_FREE_M = 1.0e4


@dataclass(frozen=True)
class MPCSolution:
    """Outcome of one solve: Clarabel status, controls u_0 … u_M at the grid, predicted x_0 … x_N,
    cost, terminal slack σ (0 for a hard terminal constraint), iterations, times, and the state
    slack s_x (0 for hard state constraints)."""

    status: str
    u: np.ndarray
    x: np.ndarray
    cost: float
    slack: float
    iterations: int
    solve_time_s: float  # Clarabel
    assembly_time_s: float  # writing the numbers
    state_slack: float = 0.0  # s_x of the softened state constraints
    floor_slack: float = 0.0  # s_f of the altitude floor, m

    @property
    def ok(self) -> bool:
        return self.status in ("Solved", "AlmostSolved")


class _Block:
    """Rows of one cone: term indices (m, t) fixed at construction; numbers written per solve."""

    __slots__ = ("cone", "dim", "idx", "keep", "scale")

    def __init__(self, cone: str, idx: np.ndarray, dim: int | None = None):
        self.cone = cone
        self.idx = np.atleast_2d(np.asarray(idx, dtype=np.int64))
        self.dim = self.idx.shape[0] if dim is None else dim
        self.keep = self.idx >= 0
        self.scale: np.ndarray | None = None


class LTVMPC:
    """The fixed-structure LTV MPC problem of the module docstring.

    The variables, the term pattern of every row and the cones are fixed at construction. The
    first :meth:`solve` also fixes a positive scale per row (per cone for an SOC: the cone is
    unchanged), from the largest coefficient of the row as :class:`guidance.conic.ConicProgram`
    does, and builds the Clarabel solver; every later solve only writes the new coefficients
    and constants and the cost (``DefaultSolver.update(P=..., q=..., A=..., b=...)``).

    Parameters
    ----------
    n_steps : N
    limits : MPCLimits
    euler : forward-Euler structure (B⁺ = 0, M = N − 1) instead of the first-order hold (M = N)
    terminal : ``"ellipsoid"``, ``"polytope"`` or ``None``
    n_facets : rows of the terminal polytope (fixes the structure)
    soft : soften the terminal constraint with σ ≥ 0, penalty ``penalty`` σ
    floor : add the altitude-floor rows r_z,i ≥ z_floor,i (i = 1..N; :attr:`Horizon.z_floor`)
        and the recoverability row (:attr:`Horizon.recover`), always softened by their own slack
        s_f ≥ 0 in metres with the exact penalty ``floor_penalty`` s_f (they can be out of
        reach under the rate limits; they must outweigh the terminal cone's penalty)
    leg_radius : R, m: the floor is on the lowest foot, r_z − R ‖(φ, θ)‖ ≥ z_floor (an SOC;
        a tilt of δ lowers the lowest of the feet by about R δ), 0: on the centre of mass
    input_weight : w_u
    tol_gap, tol_feas, max_iterations, time_limit_s : Clarabel settings
    """

    def __init__(self, n_steps: int, limits: MPCLimits, *, euler: bool = False,
                 terminal: str | None = "ellipsoid", n_facets: int = 0, soft: bool = True,
                 penalty: float = 1e3, soft_states: bool = True, state_penalty: float = 1e3,
                 input_weight: float = 1.0, tol_gap: float = 1e-6,
                 tol_feas: float = 1e-6, max_iterations: int = 50,
                 time_limit_s: float | None = None, floor: bool = False,
                 floor_penalty: float = 1e4, leg_radius: float = 0.0):
        if terminal not in ("ellipsoid", "polytope", None):
            raise ValueError(f"unknown terminal constraint {terminal!r}")
        self.N = N = int(n_steps)
        self.M = M = N - 1 if euler else N
        self.euler = euler
        self.limits = lim = limits
        self.terminal = terminal
        self.n_facets = int(n_facets)
        self.soft = soft and terminal is not None
        self.penalty = float(penalty)
        self.soft_states = bool(soft_states)
        self.floor = bool(floor)
        self.floor_penalty = float(floor_penalty)
        self.leg_radius = float(leg_radius)
        self.state_penalty = float(state_penalty)
        self.input_weight = float(input_weight)
        tq = limits.torque_max if limits.torque_max > 0 else 1.0
        self.s_u = np.array([limits.thrust_max] * 3 + [tq] * 3)
        settings = default_settings()
        # the rows are equilibrated here and the variables scaled by D_X, D_U: Clarabel's own
        # equilibration only costs iterations (16 → 11 on the thesis case)
        settings.equilibrate_enable = False
        # no iterative refinement of the KKT solves: on this small, scaled problem the same
        # solutions (objective to 1e-10) in 17 % less time
        settings.iterative_refinement_enable = False
        settings.tol_gap_abs = settings.tol_gap_rel = tol_gap
        settings.tol_feas = tol_feas
        settings.max_iter = int(max_iterations)
        if time_limit_s is not None:
            settings.time_limit = float(time_limit_s)
        self.settings = settings
        self._solver = None

        # ---- variables
        n = 0

        def var(*shape):
            nonlocal n
            size = int(np.prod(shape))
            out = np.arange(n, n + size).reshape(shape)
            n += size
            return out

        self.xi = xi = var(M + 1, NU)  # ξ_i / D_U, i = 0..M
        self.eta = eta = var(N, NX)  # η_i / D_X, i = 1..N (row i-1)
        self.sig = var(1) if self.soft else None
        self.sx = var(1) if self.soft_states else None
        self.sf = var(1) if self.floor else None
        self.n = n
        # the cost ½ zᵀPz + qᵀz (module docstring) without auxiliary variables: P holds a dense
        # upper triangle per η_i (D_X G_iᵀ G_i D_X, written per solve) and, per input, the
        # tridiagonal of the increments; q the increments' cross term with Δū (per solve)
        iu, ju = np.triu_indices(NX)
        self._tri = (iu, ju)
        rows = [eta[:, iu].ravel()]
        cols = [eta[:, ju].ravel()]
        rows.append(xi.ravel())
        cols.append(xi.ravel())
        if M > 0:
            rows.append(xi[:-1].ravel())
            cols.append(xi[1:].ravel())
        self._p_pattern = _CscPattern(np.concatenate(rows), np.concatenate(cols), n, n)
        k2 = 2.0 * self.input_weight * (D_U / self.s_u) ** 2
        diag = np.where(np.arange(M + 1)[:, None] < M, 2.0, 1.0) * k2[None, :]
        self._p_inputs = np.concatenate([diag.ravel(), -np.tile(k2, M)])
        self._q = np.zeros(n)
        if self.sig is not None:
            self._q[self.sig] = self.penalty
        if self.sx is not None:
            self._q[self.sx] = self.state_penalty
        if self.sf is not None:
            self._q[self.sf] = self.floor_penalty

        # ---- rows (order = order of numbers())
        B = self.blocks = []
        neg = lambda k: np.full((k, 1), -1)
        if self.sig is not None:
            B.append(_Block(NONNEG, self.sig[:, None]))
        for i in range(N):  # dynamics
            cols = [eta[i][:, None], np.broadcast_to(eta[i - 1] if i > 0 else -1, (NX, NX)),
                    np.broadcast_to(xi[i], (NX, NU))]
            if not euler:
                cols.append(np.broadcast_to(xi[i + 1], (NX, NU)))
            B.append(_Block(ZERO, np.hstack(cols)))
        # state constraints on x_1..x_N (each row relaxed by s_x ≥ 0 when soft_states)
        if self.sx is not None:
            B.append(_Block(NONNEG, self.sx[:, None]))

        def state(cone, idx, dim=None):
            if self.sx is not None:  # slack on the rows that bound (NONNEG) or the SOC heads
                head = np.ones(idx.shape[0], bool) if cone == NONNEG else \
                    (np.arange(idx.shape[0]) % dim == 0)
                idx = np.hstack([idx, np.where(head, self.sx[0], -1)[:, None]])
            B.append(_Block(cone, idx, dim))

        state(NONNEG, eta[:, 0:1])  # mass
        if self.floor:  # altitude floor, and e_z + τ e_v + τ²/2 ξ_z/m̄ at t_N: reachable by t_f
            sf = self.sf[0]
            B.append(_Block(NONNEG, self.sf[:, None]))
            # lowest foot: (r_z − z_floor + s_f) / R ≥ ‖(φ, θ)‖ (an SOC; R = 0: r_z ≥ z_floor)
            head = np.column_stack([eta[:, 3], np.full(N, sf)])
            B.append(_Block(SOC, np.stack([head, np.column_stack([eta[:, 7], np.full(N, -1)]),
                                           np.column_stack([eta[:, 8], np.full(N, -1)])],
                                          axis=1).reshape(-1, 2), 3))
            B.append(_Block(NONNEG, np.array([[eta[N - 1][3], eta[N - 1][6], xi[M][2], sf]])))
        if lim.speed_max is not None:
            state(SOC, np.column_stack([neg(N), eta[:, 4:7]]).reshape(-1, 1), 4)
        if lim.approach_max is not None:
            state(SOC, np.column_stack([eta[:, 3:4], eta[:, 1:4]]).reshape(-1, 1), 4)
        if lim.tilt_max is not None:
            state(SOC, np.column_stack([neg(N), eta[:, 7:9]]).reshape(-1, 1), 3)
        if lim.omega_max is not None:
            state(NONNEG, np.concatenate([eta[:, 10:13], eta[:, 10:13]]).reshape(-1, 1))
        # input constraints on u_0..u_M
        f_idx = xi[:, 0:3]
        B.append(_Block(SOC, np.column_stack([neg(M + 1), f_idx]).reshape(-1, 1), 4))  # F_max
        B.append(_Block(NONNEG, f_idx))  # F_min (3.15)
        if lim.gimbal_max is not None:
            B.append(_Block(SOC, f_idx[:, [2, 0, 1]].reshape(-1, 1), 3))
        B.append(_Block(NONNEG, np.concatenate([xi[:, 3:6], xi[:, 3:6]]).reshape(-1, 1)))
        # rates: intervals (u_prev → u_0), (u_i → u_{i+1})
        self._has_rates = lim.throttle_rate_max is not None or lim.gimbal_rate_max is not None
        if self._has_rates:
            to = xi[0:M + 1]
            frm = np.vstack([np.full((1, NU), -1), xi[0:M]])
            self._pair_to, self._pair_from = to, frm
            if lim.throttle_rate_max is not None:
                ia = np.column_stack([to[:, 2], frm[:, 2]])
                B.append(_Block(NONNEG, np.concatenate([ia, ia])))
            if lim.gimbal_rate_max is not None:
                ix = np.column_stack([to[:, 0], frm[:, 0]])
                iy = np.column_stack([to[:, 1], frm[:, 1]])
                for fz in (frm[:, 2], to[:, 2]):
                    head = np.column_stack([fz, np.full(M + 1, -1)])
                    B.append(_Block(SOC, np.stack([head, ix, iy], axis=1).reshape(-1, 2), 3))
        eta_n = eta[N - 1]
        if terminal == "ellipsoid":
            head = np.full((1, NX + 1), -1)
            if self.sig is not None:
                head[0, 0] = self.sig[0]
            body = np.hstack([neg(NX), np.broadcast_to(eta_n, (NX, NX))])
            B.append(_Block(SOC, np.vstack([head, body]), NX + 1))
        elif terminal == "polytope":
            idx = np.broadcast_to(eta_n, (self.n_facets, NX))
            if self.sig is not None:
                idx = np.hstack([idx, np.full((self.n_facets, 1), self.sig[0])])
            B.append(_Block(NONNEG, idx))
        self._rows_m = sum(b.idx.shape[0] for b in B)

    # ------------------------------------------------------------------ numbers
    def numbers(self, hz: Horizon) -> list[tuple[np.ndarray, np.ndarray]]:
        """(coef (m, t), const (m,)) of every block, in the order of :attr:`blocks`; each row
        is e = Σ coef z + const, constrained to its cone."""
        N, M, lim = self.N, self.M, self.limits
        xr, ur = hz.x_ref[1:], hz.u_ref
        out: list[tuple[np.ndarray, np.ndarray]] = []
        if self.sig is not None:
            out.append((np.ones((1, 1)), np.zeros(1)))
        u_prev = ur[0] if hz.u_prev is None else np.asarray(hz.u_prev, float)
        ad = -hz.A * D_X[None, None, :]
        bm = -hz.Bm * D_U[None, None, :]
        bp = -hz.Bp * D_U[None, None, :]
        c0 = -hz.c.copy()
        c0[0] -= hz.A[0] @ hz.eta0
        dcol = D_X[:, None]
        for i in range(N):
            cols = [dcol, ad[i], bm[i]]
            if not self.euler:
                cols.append(bp[i])
            out.append((np.hstack(cols), c0[i]))
        # state constraints (slack s_x in units of D_X: 100 kg, 1 m/s, 10 m, 0.1 rad, 0.05 rad/s)
        dx = D_X
        if self.sx is not None:
            out.append((np.ones((1, 1)), np.zeros(1)))

        def state(coef, const, unit, dim=None):
            if self.sx is not None:
                head = np.ones(coef.shape[0], bool) if dim is None else \
                    (np.arange(coef.shape[0]) % dim == 0)
                coef = np.hstack([coef, np.where(head, unit, 0.0)[:, None]])
            out.append((coef, const))

        state(np.full((N, 1), dx[0]), xr[:, 0] - lim.dry_mass, dx[0])
        if self.floor:  # slack s_f in metres
            out.append((np.ones((1, 1)), np.zeros(1)))
            zf = np.full(N, -np.inf) if hz.z_floor is None else np.asarray(hz.z_floor, float)
            rl = self.leg_radius
            if rl > 0.0:
                hc = np.column_stack([np.full(N, dx[3] / rl), np.full(N, 1.0 / rl)])
                hk = np.minimum(xr[:, 3] - zf, _FLOOR_FREE_M) / rl
                ang = [np.column_stack([np.full(N, dx[j]), np.zeros(N)]) for j in (7, 8)]
                coef = np.stack([hc] + ang, axis=1).reshape(-1, 2)
                const = np.column_stack([hk, xr[:, 7], xr[:, 8]]).ravel()
            else:  # the SOC with a zero body: a cone of dimension 3 with (head, 0, 0)
                coef = np.stack([np.column_stack([np.full(N, dx[3]), np.ones(N)]),
                                 np.zeros((N, 2)), np.zeros((N, 2))], axis=1).reshape(-1, 2)
                const = np.column_stack([np.minimum(xr[:, 3] - zf, _FLOOR_FREE_M),
                                         np.zeros(N), np.zeros(N)]).ravel()
            out.append((coef, const))
            if hz.recover is None:
                coef, const = np.array([[0.0, 0.0, 0.0, 1.0]]), np.array([_FLOOR_FREE_M])
            else:
                tau, jerk, e_f = (float(v) for v in hz.recover)
                m_n = float(xr[-1, 0])
                coef = np.array([[dx[3], tau * dx[6], 0.5 * tau**2 / m_n * D_U[2], 1.0]])
                const = np.array([min(jerk * tau**3 / 6.0 - e_f, _FLOOR_FREE_M)])
            out.append((coef, const))
        if lim.speed_max is not None:
            coef = np.column_stack([np.zeros(N), np.broadcast_to(dx[4:7], (N, 3))])
            const = np.column_stack([np.full(N, lim.speed_max), xr[:, 4:7]])
            state(coef.reshape(-1, 1), const.ravel(), dx[4], 4)
        if lim.approach_max is not None:
            ca = math.cos(lim.approach_max)
            coef = np.column_stack([np.full(N, dx[3] / ca), np.broadcast_to(dx[1:4], (N, 3))])
            const = np.column_stack([xr[:, 3] / ca, xr[:, 1:4]])
            state(coef.reshape(-1, 1), const.ravel(), dx[1], 4)
        if lim.tilt_max is not None:
            coef = np.column_stack([np.zeros(N), np.broadcast_to(dx[7:9], (N, 2))])
            const = np.column_stack([np.full(N, lim.tilt_max), xr[:, 7:9]])
            state(coef.reshape(-1, 1), const.ravel(), dx[7], 3)
        if lim.omega_max is not None:
            coef = np.concatenate([np.broadcast_to(-dx[10:13], (N, 3)),
                                   np.broadcast_to(dx[10:13], (N, 3))]).reshape(-1, 1)
            const = np.concatenate([lim.omega_max - xr[:, 10:13],
                                    lim.omega_max + xr[:, 10:13]]).ravel()
            state(coef, const, dx[10])
        # inputs
        n = M + 1
        fc = np.broadcast_to(D_U[0:3], (n, 3))
        coef = np.column_stack([np.zeros(n), fc]).reshape(-1, 1)
        const = np.column_stack([np.full(n, lim.thrust_max), ur[:, 0:3]]).ravel()
        out.append((coef, const))
        nrm = np.linalg.norm(ur[:, 0:3], axis=1, keepdims=True)
        nbar = np.where(nrm > 0, ur[:, 0:3] / np.maximum(nrm, 1e-12), [0.0, 0.0, 1.0])
        out.append((nbar * fc, np.sum(nbar * ur[:, 0:3], axis=1) - lim.thrust_min))
        if lim.gimbal_max is not None:
            g3 = np.array([math.tan(lim.gimbal_max), 1.0, 1.0])
            out.append(((fc[:, [2, 0, 1]] * g3).reshape(-1, 1), (ur[:, [2, 0, 1]] * g3).ravel()))
        tc = np.broadcast_to(D_U[3:6], (n, 3))
        out.append((np.concatenate([-tc, tc]).reshape(-1, 1),
                    np.concatenate([lim.torque_max - ur[:, 3:6],
                                    lim.torque_max + ur[:, 3:6]]).ravel()))
        if self._has_rates:
            u_from = np.vstack([u_prev, ur[:M]])
            cst = ur[:, 0:3] - u_from[:, 0:3]  # ΔF at ξ = 0
            dts = np.concatenate([[hz.hold_s], np.full(M, hz.h)])
            big = np.zeros(n)
            if hz.u_prev is None:  # no control applied yet: the first interval is not limited
                big[0] = lim.thrust_max
            sgn = np.array([1.0, -1.0])
            has_from = np.ones((n, 2))
            has_from[0, 1] = 0.0
            if lim.throttle_rate_max is not None:
                step = lim.throttle_rate_max * dts + big
                cz = D_U[2] * sgn * has_from
                out.append((np.concatenate([-cz, cz]),
                            np.concatenate([step - cst[:, 2], step + cst[:, 2]])))
            if lim.gimbal_rate_max is not None:
                kg = lim.gimbal_rate_max * dts
                cx, cy = D_U[0] * sgn * has_from, D_U[1] * sgn * has_from
                for end, fz_const in ((0, u_from[:, 2]), (1, ur[:, 2])):
                    hc = np.column_stack([kg * D_U[2], np.zeros(n)])
                    if end == 0:
                        hc[0, 0] = 0.0  # F_z of u_prev is a number
                    coef = np.stack([hc, cx, cy], axis=1).reshape(-1, 2)
                    const = np.column_stack([kg * fz_const + big, cst[:, 0], cst[:, 1]]).ravel()
                    out.append((coef, const))
        if self.terminal == "ellipsoid":
            head = np.zeros((1, NX + 1))
            if self.sig is not None:
                head[0, 0] = 1.0
            body = np.hstack([np.zeros((NX, 1)), hz.terminal_L_inv * D_X[None, :]])
            out.append((np.vstack([head, body]), np.concatenate([[1.0], np.zeros(NX)])))
        elif self.terminal == "polytope":
            H = np.asarray(hz.terminal_H, float)
            hv = np.asarray(hz.terminal_h, float)
            if H.shape != (self.n_facets, NX):
                raise ValueError(f"terminal polytope must have {self.n_facets} facets")
            # each facet with a unit normal in the solver's variables, so σ is comparable
            hd = H * D_X[None, :]
            nrm = np.maximum(np.linalg.norm(hd, axis=1), 1e-300)
            coef = -hd / nrm[:, None]
            if self.sig is not None:
                coef = np.hstack([coef, np.ones((len(hv), 1))])
            out.append((coef, hv / nrm))
        return out

    # ------------------------------------------------------------------ solve
    def _setup(self, nums) -> None:
        rows, cols, cones = [], [], []
        r0 = 0
        for blk, (coef, _) in zip(self.blocks, nums):
            m, t = blk.idx.shape
            size = np.max(np.abs(coef) * blk.keep, axis=1)
            if blk.cone == SOC:
                size = np.repeat(np.max(size.reshape(-1, blk.dim), axis=1), blk.dim)
            blk.scale = 1.0 / np.where(size > 0.0, size, 1.0)
            rows.append(np.broadcast_to(np.arange(r0, r0 + m)[:, None], (m, t))[blk.keep])
            cols.append(blk.idx[blk.keep])
            r0 += m
            if blk.cone == ZERO:
                cones.append(clarabel.ZeroConeT(m))
            elif blk.cone == NONNEG:
                cones.append(clarabel.NonnegativeConeT(m))
            else:
                cones.extend(clarabel.SecondOrderConeT(blk.dim) for _ in range(m // blk.dim))
        self._pattern = _CscPattern(np.concatenate(rows), np.concatenate(cols), r0, self.n)
        self._cones = cones

    def _data(self, nums) -> tuple[np.ndarray, np.ndarray]:
        vals = np.concatenate([-(coef * blk.scale[:, None])[blk.keep]
                               for blk, (coef, _) in zip(self.blocks, nums)])
        b = np.concatenate([const * blk.scale for blk, (_, const) in zip(self.blocks, nums)])
        return self._pattern.data(vals), b

    def cost(self, hz: Horizon) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P values in the pattern's CSC order, q, δ): the cost of ``hz`` in the solver's
        variables, ½ zᵀPz + qᵀz + w_u Σ‖δ_i‖², with δ_i = (ū_i − ū_{i−1}) / s_u (ū_{−1} = the
        control now applied) the increments at ξ = 0."""
        iu, ju = self._tri
        gd = hz.G * D_X[None, None, :]
        h = 2.0 * np.einsum("nki,nkj->nij", gd, gd)
        pv = self._p_pattern.data(np.concatenate([h[:, iu, ju].ravel(), self._p_inputs]))
        u_prev = hz.u_ref[0] if hz.u_prev is None else np.asarray(hz.u_prev, float)
        delta = np.diff(np.vstack([u_prev, hz.u_ref]), axis=0) / self.s_u
        kd = 2.0 * self.input_weight * (D_U / self.s_u)[None, :] * delta
        q = self._q.copy()
        q[self.xi] = kd - np.vstack([kd[1:], np.zeros((1, NU))])
        return pv, q, delta

    def solve(self, hz: Horizon) -> MPCSolution:
        """Write the numbers of ``hz`` and solve (Clarabel built at the first solve only)."""
        t0 = time.perf_counter()
        nums = self.numbers(hz)
        if self._solver is None:
            self._setup(nums)
        data, b = self._data(nums)
        pv, q, delta = self.cost(hz)
        t1 = time.perf_counter()
        if self._solver is None:
            A = sp.csc_matrix((data, self._pattern.indices, self._pattern.indptr),
                              shape=self._pattern.shape)
            P = sp.csc_matrix((pv, self._p_pattern.indices, self._p_pattern.indptr),
                              shape=self._p_pattern.shape)
            self._solver = clarabel.DefaultSolver(P, q, A, b, self._cones, self.settings)
        else:
            self._solver.update(P=pv, q=q, A=data, b=b)
        sol = self._solver.solve()
        t2 = time.perf_counter()
        status = str(sol.status).split(".")[-1]
        z = np.asarray(sol.x)
        if z.size != self.n or not np.all(np.isfinite(z)):
            z = np.zeros(self.n)
        u = hz.u_ref + z[self.xi] * D_U
        eta = z[self.eta] * D_X
        x = np.vstack([hz.x_ref[0] + hz.eta0, hz.x_ref[1:] + eta])
        slack = float(z[self.sig][0]) if self.sig is not None else 0.0
        s_x = float(z[self.sx][0]) if self.sx is not None else 0.0
        s_f = float(z[self.sf][0]) if self.sf is not None else 0.0
        xi = z[self.xi]
        d = delta + (D_U / self.s_u) * np.diff(np.vstack([np.zeros((1, NU)), xi]), axis=0)
        cost = float(np.sum(np.einsum("nij,nj->ni", hz.G, eta) ** 2)
                     + self.input_weight * np.sum(d**2) + self.penalty * max(slack, 0.0)
                     + self.state_penalty * max(s_x, 0.0) + self.floor_penalty * max(s_f, 0.0))
        return MPCSolution(status, u, x, cost, slack, int(sol.iterations), t2 - t1, t1 - t0,
                           s_x, s_f)


__all__ = ["D_U", "D_X", "LTVMPC", "Horizon", "MPCLimits", "MPCSolution"]
