"""The LTV MPC problem shared by funnel-MPC (3.87) and standard MPC (3.88), as a sparse SOCP.

Over a horizon of N steps of length h from the current time t_0 (grid t_i = t_0 + i h), in the
error coordinates η_i = x_i − x̄_i, ξ_i = u_i − ū_i about the reference, both problems read

    min  Σ_{i=1}^{N} ‖G_i η_i‖² + Σ_{i=0}^{M} ‖(u_i − u_{i−1}) / s_u‖²_{w_u} (+ ρ σ)
    s.t. η_{i+1} = A_i η_i + B⁻_i ξ_i + B⁺_i ξ_{i+1} + c_i,  η_0 = x_0 − x̄_0 given
         the Table 4.2 constraints (§3.3) on x_i (i = 1..N) and u_i (i = 0..M),
         the rate limits (3.17) between consecutive u_i and from the control now applied u_{−1},
         the terminal constraint on η_N (an ellipsoid ‖L⁻¹ η_N‖ ≤ 1 (+ σ), or a polytope
         H η_N ≤ h (+ σ)), softened by σ ≥ 0 with the exact penalty ρ σ when asked.

Funnel-MPC (3.87): G_i = L_i⁻¹ (Q_i = L_i L_iᵀ, the funnel), G_N = √w_N L_N⁻¹, terminal ellipsoid
ε_Q(t_N). Standard MPC (3.88): G_i = W_X^{1/2}, G_N = P^{1/2} (DARE), terminal polytope X_N.
With the first-order-hold discretisation M = N (controls at the N + 1 grid points, linear in
between); with forward Euler B⁺ = 0 and M = N − 1 (the thesis's sums). W_U is diagonal with
s_u = (F_max, F_max, F_max, τ_max, τ_max, τ_max): each input normalised by its range.

Constraints at x = x̄ + η, u = ū + ξ (the convex forms of §3.3; what is not convex is replaced):
mass m ≥ m_dry (3.10); approach cone r_z ≥ ‖r‖ cos γ_max (3.11, an SOC); tilt (3.12) by the
inner SOC ‖(φ, θ)‖ ≤ θ_max (cos φ cos θ ≥ cos ‖(φ, θ)‖, so it implies (3.12)); speed ‖v‖ ≤ v_max
and |ω_j| ≤ ω_max (3.13); ‖F‖ ≤ F_max and the lower bound linearised about the reference thrust,
F_min ≤ F̄ᵀF / ‖F̄‖ (3.15); gimbal cone ‖F_xy‖ ≤ tan δ_max F_z (3.16); |τ_j| ≤ τ_max (3.18);
rates (3.17) over an interval of length Δt: |ΔF_z| ≤ Ḟ_max Δt and ‖ΔF_xy‖ ≤ δ̇_max Δt F_z with F_z
at both ends of the interval (as the planner and the actuator model impose it).

:class:`LTVMPC` fixes the structure (variables, rows, cones) once; :meth:`LTVMPC.solve` writes the
numbers of one horizon and solves it with Clarabel through
:class:`guidance.conic.ClarabelSession`, which builds the solver (KKT pattern, symbolic
factorisation) at the first solve and afterwards only passes the new coefficients to
``DefaultSolver.update``. No modelling layer is involved.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from guidance.conic import NONNEG, SOC, ZERO, ClarabelSession, ConicProgram, default_settings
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


@dataclass(frozen=True)
class MPCSolution:
    """Outcome of one solve: Clarabel status, controls u_0 … u_M at the grid, predicted x_0 … x_N,
    cost, terminal slack σ (0 for a hard terminal constraint), iterations and times."""

    status: str
    u: np.ndarray
    x: np.ndarray
    cost: float
    slack: float
    iterations: int
    solve_time_s: float  # Clarabel
    assembly_time_s: float  # writing the numbers

    @property
    def ok(self) -> bool:
        return self.status in ("Solved", "AlmostSolved")


def _rows(idx_blocks, coef_blocks):
    """Stack term slots of equal row counts side by side (helper for ConicProgram.add)."""
    return np.hstack(idx_blocks), np.hstack(coef_blocks)


class LTVMPC:
    """The fixed-structure LTV MPC problem of the module docstring.

    Parameters
    ----------
    n_steps : N
    limits : MPCLimits
    euler : forward-Euler structure (B⁺ = 0, M = N − 1) instead of the first-order hold (M = N)
    terminal : ``"ellipsoid"``, ``"polytope"`` or ``None``
    n_facets : rows of the terminal polytope (fixes the structure)
    soft : soften the terminal constraint with σ ≥ 0, penalty ``penalty`` σ
    input_weight : w_u
    tol_gap, tol_feas, max_iterations, time_limit_s : Clarabel settings
    """

    def __init__(self, n_steps: int, limits: MPCLimits, *, euler: bool = False,
                 terminal: str | None = "ellipsoid", n_facets: int = 0, soft: bool = True,
                 penalty: float = 1e3, input_weight: float = 1.0, tol_gap: float = 1e-6,
                 tol_feas: float = 1e-6, max_iterations: int = 50,
                 time_limit_s: float | None = None):
        if terminal not in ("ellipsoid", "polytope", None):
            raise ValueError(f"unknown terminal constraint {terminal!r}")
        self.N = int(n_steps)
        self.M = self.N - 1 if euler else self.N
        self.euler = euler
        self.limits = limits
        self.terminal = terminal
        self.n_facets = int(n_facets)
        self.soft = soft and terminal is not None
        self.penalty = float(penalty)
        self.input_weight = float(input_weight)
        tq = limits.torque_max if limits.torque_max > 0 else 1.0
        self.s_u = np.array([limits.thrust_max] * 3 + [tq] * 3)
        settings = default_settings()
        # the rows are equilibrated by ConicProgram and the variables scaled by D_X, D_U:
        # Clarabel's own equilibration only costs iterations here (16 → 11 on the thesis case)
        settings.equilibrate_enable = False
        settings.tol_gap_abs = settings.tol_gap_rel = tol_gap
        settings.tol_feas = tol_feas
        settings.max_iter = int(max_iterations)
        if time_limit_s is not None:
            settings.time_limit = float(time_limit_s)
        self._session = ClarabelSession(settings)

    # ------------------------------------------------------------------ assembly
    def program(self, hz: Horizon) -> tuple[ConicProgram, dict[str, np.ndarray]]:
        """The conic program of horizon ``hz`` and its variable indices."""
        N, M, lim = self.N, self.M, self.limits
        pr = ConicProgram()
        xi = pr.variable(M + 1, NU)  # ξ_i / D_U, i = 0..M
        eta = pr.variable(N, NX)  # η_i / D_X, i = 1..N (row i-1)
        w = pr.variable(N, NX)  # G_i η_i
        d = pr.variable(M + 1, NU)  # (u_i − u_{i−1}) / s_u
        sig = pr.variable(1) if self.soft else None
        xr, ur = hz.x_ref, hz.u_ref
        one = np.ones((1, 1))

        # cost
        pr.add_quadratic(w, 1.0)
        pr.add_quadratic(d, self.input_weight)
        if sig is not None:
            pr.add_linear(sig, self.penalty)
            pr.add(NONNEG, sig[:, None], one, [0.0])

        # w_i = G_i D_X η̃_i
        for i in range(N):
            gd = hz.G[i] * D_X[None, :]
            idx, coef = _rows([w[i][:, None], np.broadcast_to(eta[i], (NX, NX))],
                              [np.ones((NX, 1)), -gd])
            pr.add(ZERO, idx, coef, np.zeros(NX))

        # d_i = (ū_i + D_U ξ̃_i − ū_{i−1} − D_U ξ̃_{i−1}) / s_u, u_{−1} = u_prev (or ū_0)
        k = D_U / self.s_u
        u_prev = ur[0] if hz.u_prev is None else np.asarray(hz.u_prev, float)
        for i in range(M + 1):
            prev_idx = xi[i - 1][:, None] if i > 0 else np.full((NU, 1), -1)
            du_ref = (ur[i] - (ur[i - 1] if i > 0 else u_prev)) / self.s_u
            idx, coef = _rows([d[i][:, None], xi[i][:, None], prev_idx],
                              [np.ones((NU, 1)), -k[:, None], k[:, None]])
            pr.add(ZERO, idx, coef, -du_ref)

        # dynamics: D_X η̃_{i+1} − A_i D_X η̃_i − B⁻_i D_U ξ̃_i − B⁺_i D_U ξ̃_{i+1} = c_i (+ A_0 η_0)
        for i in range(N):
            blocks_i = [eta[i][:, None]]
            blocks_c = [D_X[:, None]]
            if i > 0:
                blocks_i.append(np.broadcast_to(eta[i - 1], (NX, NX)))
                blocks_c.append(-hz.A[i] * D_X[None, :])
            blocks_i.append(np.broadcast_to(xi[i], (NX, NU)))
            blocks_c.append(-hz.Bm[i] * D_U[None, :])
            if not self.euler:
                blocks_i.append(np.broadcast_to(xi[i + 1], (NX, NU)))
                blocks_c.append(-hz.Bp[i] * D_U[None, :])
            const = -hz.c[i] - (hz.A[0] @ hz.eta0 if i == 0 else 0.0)
            idx, coef = _rows(blocks_i, blocks_c)
            pr.add(ZERO, idx, coef, const)

        self._state_constraints(pr, eta, xr[1:])
        self._input_constraints(pr, xi, ur)
        self._rate_constraints(pr, xi, ur, hz, u_prev)
        self._terminal(pr, eta[N - 1], sig, hz)
        return pr, {"xi": xi, "eta": eta, "w": w, "d": d, "sig": sig}

    def _state_constraints(self, pr: ConicProgram, eta: np.ndarray, xr: np.ndarray) -> None:
        """(3.10)-(3.13) on x_1 … x_N, all steps in one block per constraint."""
        lim, N = self.limits, self.N

        def comp(j):  # (N, 1) index and coefficient of component j of x_i = x̄_i + D_X η̃_i
            return eta[:, j:j + 1], np.full((N, 1), D_X[j])

        def soc(head_const, head_term, parts):
            """Rows [head; parts...] per step, interleaved: (N·dim) rows, 1 term each."""
            dim = 1 + len(parts)
            idx = np.full((N, dim, 1), -1)
            coef = np.zeros((N, dim, 1))
            const = np.zeros((N, dim))
            const[:, 0] = head_const
            if head_term is not None:
                idx[:, 0], coef[:, 0] = head_term
            for r, (term, c0) in enumerate(parts, start=1):
                idx[:, r], coef[:, r] = term
                const[:, r] = c0
            pr.add(SOC, idx.reshape(N * dim, 1), coef.reshape(N * dim, 1),
                   const.ravel(), dim=dim)

        i_m, c_m = comp(0)
        pr.add(NONNEG, i_m, c_m, xr[:, 0] - lim.dry_mass)
        if lim.speed_max is not None:
            soc(lim.speed_max, None, [(comp(j), xr[:, j]) for j in (4, 5, 6)])
        if lim.approach_max is not None:
            ca = math.cos(lim.approach_max)
            iz, cz = comp(3)
            soc(xr[:, 3] / ca, (iz, cz / ca), [(comp(j), xr[:, j]) for j in (1, 2, 3)])
        if lim.tilt_max is not None:
            soc(lim.tilt_max, None, [(comp(j), xr[:, j]) for j in (7, 8)])
        if lim.omega_max is not None:
            idx = np.concatenate([eta[:, 10:13], eta[:, 10:13]]).reshape(-1, 1)
            coef = np.concatenate([np.broadcast_to(-D_X[10:13], (N, 3)),
                                   np.broadcast_to(D_X[10:13], (N, 3))]).reshape(-1, 1)
            const = np.concatenate([lim.omega_max - xr[:, 10:13],
                                    lim.omega_max + xr[:, 10:13]]).ravel()
            pr.add(NONNEG, idx, coef, const)

    def _input_constraints(self, pr: ConicProgram, xi: np.ndarray, ur: np.ndarray) -> None:
        """(3.14)-(3.16), (3.18) on u_0 … u_M."""
        lim, n = self.limits, self.M + 1
        f_idx = xi[:, 0:3]
        f_coef = np.broadcast_to(D_U[0:3], (n, 3))
        # ‖F‖ ≤ F_max: [F_max; F]
        idx = np.concatenate([np.full((n, 1), -1), f_idx], axis=1).reshape(-1, 1)
        coef = np.concatenate([np.zeros((n, 1)), f_coef], axis=1).reshape(-1, 1)
        const = np.concatenate([np.full((n, 1), lim.thrust_max), ur[:, 0:3]], axis=1).ravel()
        pr.add(SOC, idx, coef, const, dim=4)
        # F_min ≤ n̄ᵀF, n̄ = F̄ / ‖F̄‖ (3.15)
        nrm = np.linalg.norm(ur[:, 0:3], axis=1, keepdims=True)
        nbar = np.where(nrm > 0, ur[:, 0:3] / np.maximum(nrm, 1e-12), [0.0, 0.0, 1.0])
        pr.add(NONNEG, f_idx, nbar * f_coef, np.sum(nbar * ur[:, 0:3], axis=1) - lim.thrust_min)
        # gimbal: [tan δ F_z; F_x; F_y]
        if lim.gimbal_max is not None:
            tg = math.tan(lim.gimbal_max)
            idx = f_idx[:, [2, 0, 1]].reshape(-1, 1)
            coef = (f_coef[:, [2, 0, 1]] * np.array([tg, 1.0, 1.0])).reshape(-1, 1)
            const = (ur[:, [2, 0, 1]] * np.array([tg, 1.0, 1.0])).ravel()
            pr.add(SOC, idx, coef, const, dim=3)
        # |τ_j| ≤ τ_max
        t_idx = xi[:, 3:6]
        idx = np.concatenate([t_idx, t_idx]).reshape(-1, 1)
        coef = np.concatenate([np.broadcast_to(-D_U[3:6], (n, 3)),
                               np.broadcast_to(D_U[3:6], (n, 3))]).reshape(-1, 1)
        const = np.concatenate([lim.torque_max - ur[:, 3:6], lim.torque_max + ur[:, 3:6]]).ravel()
        pr.add(NONNEG, idx, coef, const)

    def _rate_constraints(self, pr: ConicProgram, xi: np.ndarray, ur: np.ndarray, hz: Horizon,
                          u_prev: np.ndarray) -> None:
        """(3.17) between consecutive controls (Δt = h) and from u_prev to u_0 (Δt = hold_s)."""
        lim, M = self.limits, self.M
        if lim.throttle_rate_max is None and lim.gimbal_rate_max is None:
            return
        # intervals: (from index or None for u_prev, to index, Δt)
        free = hz.u_prev is None
        pairs = [(None, 0, hz.hold_s)] + [(i, i + 1, hz.h) for i in range(M)]
        n = len(pairs)
        idx_a = np.full((n, 2), -1)  # Δ F_z terms: to, from
        idx_x = np.full((n, 2), -1)
        idx_y = np.full((n, 2), -1)
        cst = np.zeros((n, 3))  # constant part of ΔF (x, y, z)
        fz_idx = np.full((n, 2), -1)  # F_z at the two ends
        fz_cst = np.zeros((n, 2))
        dts = np.array([p[2] for p in pairs])
        for r, (a, b, _) in enumerate(pairs):
            ua = u_prev if a is None else ur[a]
            cst[r] = ur[b][0:3] - ua[0:3]
            idx_x[r, 0], idx_y[r, 0], idx_a[r, 0] = xi[b][0], xi[b][1], xi[b][2]
            fz_idx[r, 1], fz_cst[r, 1] = xi[b][2], ur[b][2]
            if a is not None:
                idx_x[r, 1], idx_y[r, 1], idx_a[r, 1] = xi[a][0], xi[a][1], xi[a][2]
                fz_idx[r, 0], fz_cst[r, 0] = xi[a][2], ur[a][2]
            else:
                fz_cst[r, 0] = u_prev[2]
        sgn = np.array([1.0, -1.0])
        big = np.zeros(n)
        if free:
            big[0] = lim.thrust_max  # no control applied yet: the first interval is not limited
        if lim.throttle_rate_max is not None:
            step = lim.throttle_rate_max * dts + big
            cz = D_U[2] * sgn * (idx_a >= 0)
            idx = np.concatenate([idx_a, idx_a])
            coef = np.concatenate([-cz, cz])
            const = np.concatenate([step - cst[:, 2], step + cst[:, 2]])
            pr.add(NONNEG, idx, coef, const)
        if lim.gimbal_rate_max is not None:
            for end in (0, 1):
                k = lim.gimbal_rate_max * dts
                head_i = np.stack([fz_idx[:, end], np.full(n, -1)], axis=1)
                head_c = np.stack([k * D_U[2] * (fz_idx[:, end] >= 0), np.zeros(n)], axis=1)
                cx = D_U[0] * sgn * (idx_x >= 0)
                cy = D_U[1] * sgn * (idx_y >= 0)
                idx = np.stack([head_i, idx_x, idx_y], axis=1).reshape(-1, 2)
                coef = np.stack([head_c, cx, cy], axis=1).reshape(-1, 2)
                const = np.stack([k * fz_cst[:, end] + big, cst[:, 0], cst[:, 1]],
                                 axis=1).ravel()
                pr.add(SOC, idx, coef, const, dim=3)

    def _terminal(self, pr: ConicProgram, eta_n: np.ndarray, sig, hz: Horizon) -> None:
        if self.terminal == "ellipsoid":
            li = hz.terminal_L_inv * D_X[None, :]
            head_i = np.full((1, NX + 1), -1)
            head_c = np.zeros((1, NX + 1))
            if sig is not None:
                head_i[0, 0], head_c[0, 0] = sig[0], 1.0
            body_i = np.concatenate([np.full((NX, 1), -1), np.broadcast_to(eta_n, (NX, NX))],
                                    axis=1)
            body_c = np.concatenate([np.zeros((NX, 1)), li], axis=1)
            pr.add(SOC, np.vstack([head_i, body_i]), np.vstack([head_c, body_c]),
                   np.concatenate([[1.0], np.zeros(NX)]), dim=NX + 1)
        elif self.terminal == "polytope":
            H = np.asarray(hz.terminal_H, float)
            hv = np.asarray(hz.terminal_h, float)
            if H.shape != (self.n_facets, NX):
                raise ValueError(f"terminal polytope must have {self.n_facets} facets")
            # scale each facet to a unit normal in the solver's variables, so σ is comparable
            hd = H * D_X[None, :]
            nrm = np.maximum(np.linalg.norm(hd, axis=1), 1e-300)
            idx = np.broadcast_to(eta_n, hd.shape)
            coef = -hd / nrm[:, None]
            if sig is not None:
                idx = np.concatenate([idx, np.full((len(hv), 1), sig[0])], axis=1)
                coef = np.concatenate([coef, np.ones((len(hv), 1))], axis=1)
            pr.add(NONNEG, idx, coef, hv / nrm)

    # ------------------------------------------------------------------ solve
    def solve(self, hz: Horizon) -> MPCSolution:
        """Write the numbers of ``hz`` and solve (structure reused after the first solve)."""
        t0 = time.perf_counter()
        pr, var = self.program(hz)
        t1 = time.perf_counter()
        sol = self._session.solve(pr)
        z = sol.z
        if z.size != pr.n or not np.all(np.isfinite(z)):
            z = np.zeros(pr.n)
        u = hz.u_ref + z[var["xi"]] * D_U
        x = np.vstack([hz.x_ref[0] + hz.eta0, hz.x_ref[1:] + z[var["eta"]] * D_X])
        slack = float(z[var["sig"]][0]) if var["sig"] is not None else 0.0
        cost = float(np.sum(z[var["w"]] ** 2) + self.input_weight * np.sum(z[var["d"]] ** 2)
                     + self.penalty * max(slack, 0.0))
        return MPCSolution(sol.status, u, x, cost, slack, sol.iterations, sol.solve_time_s,
                           (t1 - t0) + sol.assembly_time_s)


__all__ = ["D_U", "D_X", "Horizon", "LTVMPC", "MPCLimits", "MPCSolution"]
