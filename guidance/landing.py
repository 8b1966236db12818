"""The 6-DOF powered-descent landing problem as an SCvx problem (thesis §3.3, §3.4, §4.1).

Free final time, maximise the final mass, subject to the model (3.9) and the constraints
(3.10)-(3.18), with the boundary conditions of eq. (4.1) (final mass free). This module only
*defines* the problem — the scaling (3.33), the straight-line first guess, and the convexified
constraints and cost at one reference — the iterations are :func:`guidance.scvx.scvx`.

Constraint handling (at the nodes, in scaled variables):

* (3.10) m ≥ m_dry, (3.13) ||ω||∞ ≤ ω_max, (3.18) ||τ||∞ ≤ τ_max: linear (τ = 0 if τ_max = 0);
* (3.11) approach cone ||r_xy|| ≤ tan γ_max r_z, (3.13) ||v|| ≤ v_max, (3.14) ||F|| ≤ F_max,
  (3.16) gimbal cone ||F_xy|| ≤ tan δ_max F_z: second-order cones (exact);
* (3.15) F_min ≤ F̄ᵀF / ||F̄||: the linearised (and conservative) thrust lower bound;
* (3.12) tilt cos θ_max ≤ z_Iᵀ z_B = cos φ cos θ: linearised about the reference (3.35);
* (3.17) rates with Ḟ ≈ (F_{k+1} - F_k) / Δt_k and Δt_k = s Δτ: the throttle rate
  |ΔF_z| ≤ Ḟ_z,max Δτ s is linear in s and exact; the gimbal rate ||ΔF_xy|| ≤ δ̇_max Δτ s F_z
  has the bilinear s F_z, linearised as s̄ F_z + F̄_z s - s̄ F̄_z about the reference, and imposed
  with F_z at both ends of the interval.

State path constraints are imposed on the interior nodes: the end nodes are fixed by the
boundary conditions (the mass bound and input constraints are imposed at every node).

Planner margins (room for feedback, ``[planner]`` ``speed_margin``, ``throttle_rate_margin``,
``gimbal_rate_margin``): the subproblem imposes (3.13) speed and (3.17) rates at (1 − margin) ×
limit (:func:`planning_constraints`); :func:`constraint_violations` judges a plan against the true
limits of :attr:`LandingProblem.constraints`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from guidance.conic import NONNEG, SOC, ZERO, ConicProgram
from guidance.dynamics import NU, NX, dynamics, jacobians
from guidance.params import Constraints, Environment, ModelParams, Vehicle, model_params
from guidance.scvx import Scaling, Trajectory, Variables

_M, _RX, _RY, _RZ, _VX, _VZ, _PHI, _THETA, _W0 = 0, 1, 2, 3, 4, 6, 7, 8, 10
_FX, _FY, _FZ, _TAU0 = 0, 1, 2, 3

#: Largest accepted planner margin (a fraction of the limit).
MARGIN_MAX = 0.9


def planning_constraints(
    constraints: Constraints,
    speed_margin: float = 0.0,
    throttle_rate_margin: float = 0.0,
    gimbal_rate_margin: float = 0.0,
) -> Constraints:
    """The limits the planner imposes: (1 − margin) × the speed (3.13) and rate (3.17) limits.

    The margins are the room reserved for feedback (funnel, MPC): a reference planned to 90 % of
    ``speed_max`` leaves a feedback controller 10 % before the true limit. Disabled constraints
    (``None``) stay disabled; every other limit is returned unchanged. Zero margins return
    ``constraints`` itself.

    Parameters
    ----------
    constraints : Constraints
        The true limits (Table 4.2).
    speed_margin, throttle_rate_margin, gimbal_rate_margin : float
        Fractions in [0, :data:`MARGIN_MAX`] of ``speed_max``, ``throttle_rate_max`` and
        ``gimbal_rate_max_deg``.

    Raises
    ------
    ValueError
        A margin outside [0, MARGIN_MAX].
    """
    margins = {"speed_max": speed_margin, "throttle_rate_max": throttle_rate_margin,
               "gimbal_rate_max_deg": gimbal_rate_margin}
    for name, margin in margins.items():
        if not 0.0 <= margin <= MARGIN_MAX:
            raise ValueError(f"planner margin of {name} must be in [0, {MARGIN_MAX}] (got {margin})")
    tightened = {name: (1.0 - margin) * getattr(constraints, name)
                 for name, margin in margins.items()
                 if margin > 0.0 and getattr(constraints, name) is not None}
    return dataclasses.replace(constraints, **tightened) if tightened else constraints


@dataclass(frozen=True)
class LandingProblem:
    """A powered-descent landing problem ready for :func:`guidance.scvx.scvx`.

    Build it with :func:`landing_problem`.

    Attributes
    ----------
    params : ModelParams
    vehicle : Vehicle
    constraints : Constraints
        The true limits: what :func:`constraint_violations` judges a plan by.
    x0 : ndarray (13,)
        Initial state.
    xf : ndarray (13,)
        Terminal state; element 0 (mass) is ignored (free, maximised).
    nodes : int
    scaling : Scaling
        Eq. (3.33).
    tf_guess : float
        Final time of the straight-line guess, s.
    cost_weight : float
        Weight of the cost -m̂_N (scaled final mass); 1 by default.
    planned : Constraints or None
        The limits the subproblem imposes (:func:`planning_constraints`: the true limits less
        the planner margins); ``None`` means ``constraints``.
    guess : Trajectory or None
        Warm start: when set, :meth:`initial_guess` returns it instead of the straight line
        (e.g. the tail of the current reference from node i on, with ``nodes`` = N − i, for a
        re-plan from a state on it). It must have ``nodes`` nodes; its s is the tail's duration.
    terminal_hover : bool
        End in hover: the final thrust holds the final weight, F(t_f) = (0, 0, m_N |g|), and
        τ(t_f) = 0 (:meth:`_add_terminal_hover`). The thesis leaves u(t_f) free, and its plan
        ends braking at about twice its weight, which the throttle-rate limit (3.17) cannot
        unwind in less than seconds; a plan that ends in hover can be continued by a
        terminal descent (:mod:`guidance.control.terminal_descent`).
    """

    params: ModelParams
    vehicle: Vehicle
    constraints: Constraints
    x0: np.ndarray
    xf: np.ndarray
    nodes: int
    scaling: Scaling
    tf_guess: float
    cost_weight: float = 1.0
    planned: Constraints | None = None
    guess: Trajectory | None = None
    terminal_hover: bool = False
    #: rows of :meth:`convexify` that do not depend on the reference, per variable layout
    _static_blocks: dict = dataclasses.field(default_factory=dict, init=False, repr=False,
                                             compare=False)

    @property
    def planned_constraints(self) -> Constraints:
        """The limits :meth:`convexify` imposes (``constraints`` less the planner margins)."""
        return self.constraints if self.planned is None else self.planned

    # ------------------------------------------------------------------ model
    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Eq. (3.9)."""
        return dynamics(x, u, self.params)

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Analytic Jacobians of eq. (3.9)."""
        return jacobians(x, u, self.params)

    def cost(self, traj: Trajectory) -> float:
        """Problem cost: minus the final mass, scaled (-m̂_N), as written by :meth:`convexify`."""
        return -self.cost_weight * float(self.scaling.x_hat(traj.x[-1])[_M])

    # ------------------------------------------------------------------ guess
    def initial_guess(self) -> Trajectory:
        """Straight-line initialisation (thesis §3.4.3).

        States are interpolated linearly between x0 and xf, nodes equally spaced; the final mass
        is the initial mass less the propellant of a hover for ``tf_guess``; thrust is vertical
        in the body frame with the magnitude a constant acceleration from v0 to vf needs, clipped
        to [F_min, F_max]; τ = 0. A warm start (:attr:`guess`) is returned as it is.
        """
        if self.guess is not None:
            if self.guess.x.shape[0] != self.nodes:
                raise ValueError(f"guess has {self.guess.x.shape[0]} nodes, the problem {self.nodes}")
            return self.guess
        n, c, p = self.nodes, self.constraints, self.params
        lam = np.linspace(0.0, 1.0, n)[:, None]
        xf = self.xf.copy()
        m0 = self.x0[_M]
        g = float(np.linalg.norm(p.g))
        xf[_M] = max(self.vehicle.dry_mass, m0 - (p.alpha * m0 * g + p.beta) * self.tf_guess)
        x = (1.0 - lam) * self.x0 + lam * xf
        acc = (self.xf[4:7] - self.x0[4:7]) / self.tf_guess - p.g
        thrust = np.clip(x[:, _M] * np.linalg.norm(acc), c.thrust_min, c.thrust_max)
        u = np.zeros((n, NU))
        u[:, _FZ] = thrust
        return Trajectory(x=x, u=u, s=self.tf_guess)

    def nonconvex_violation(self, traj: Trajectory) -> float:
        """Σ over nodes of the exact violation of the constraints :meth:`convexify` linearises
        without a conservative bound, in scaled units: tilt (3.12) (in units of cos, interior
        nodes) and the gimbal rate (3.17) (its bilinear s F_z, over F_max, both interval ends).

        SCvx adds it to the penalised nonlinear cost of its ratio test (the thrust lower bound
        (3.15) is linearised conservatively, a convex iterate never violates it).
        """
        c, n = self.planned_constraints, self.nodes
        total = 0.0
        if c.tilt_max_deg is not None:
            x = traj.x[1:-1]
            tilt = np.cos(x[:, _PHI]) * np.cos(x[:, _THETA])
            total += float(np.sum(np.maximum(0.0, math.cos(math.radians(c.tilt_max_deg)) - tilt)))
        if c.gimbal_rate_max_deg is not None:
            f = traj.u[:, :3]
            dxy = np.linalg.norm(np.diff(f[:, :2], axis=0), axis=1)
            gr = math.radians(c.gimbal_rate_max_deg) * traj.s / (n - 1)
            for fz in (f[:-1, _FZ], f[1:, _FZ]):
                total += float(np.sum(np.maximum(0.0, dxy - gr * fz))) / self.scaling.Pu[_FZ]
        return total

    # ------------------------------------------------------------------ convexification
    def convexify(self, program: ConicProgram, var: Variables, ref: Trajectory) -> None:
        """Boundary conditions, constraints (3.10)-(3.18) about ``ref`` and the cost.

        The limits are :attr:`planned_constraints` (speed and rates less the planner margins).
        The blocks that do not depend on the reference are built once per variable layout
        (:meth:`_ScaledRows.static`).
        """
        rows = _ScaledRows(program, var, self.scaling, self._static_blocks)
        c = self.planned_constraints
        rows.static("boundary, mass, approach", lambda: self._add_boundary_mass_approach(rows, c))
        if self.terminal_hover:
            rows.static("terminal hover", lambda: self._add_terminal_hover(rows))
        self._add_tilt(rows, c, ref)
        rows.static("speed, rate, thrust", lambda: self._add_speed_rate_thrust(rows, c))
        self._add_thrust_min(rows, c, ref)
        rows.static("gimbal, throttle rate", lambda: self._add_gimbal_throttle_rate(rows, c))
        self._add_gimbal_rate(rows, c, ref)
        rows.static("torque, dilation", lambda: self._add_torque_dilation(rows, c))
        # cost: maximise the final mass (scaled)
        program.add_linear([var.x[-1, _M]], -self.cost_weight)

    def _add_boundary_mass_approach(self, rows: _ScaledRows, c: Constraints) -> None:
        """Boundary conditions (4.1), the dry mass (3.10) and the approach cone (3.11)."""
        program, var, sc = rows.program, rows.var, self.scaling
        n = self.nodes
        inner, every = np.arange(1, n - 1), np.arange(n)
        # boundary conditions (4.1): x(0) = x0; x(1) = xf except the (free) mass
        x0h, xfh = sc.x_hat(self.x0), sc.x_hat(np.nan_to_num(self.xf))
        program.add(ZERO, var.x[0][:, None], 1.0, -x0h)
        program.add(ZERO, var.x[-1, 1:][:, None], 1.0, -xfh[1:])
        # (3.10) m >= m_dry
        i, a, b = rows.x(every[1:], _M)
        program.add(NONNEG, i[:, None], a[:, None], b - self.vehicle.dry_mass)
        # (3.11) approach cone, as ||r_xy|| <= tan(gamma_max) r_z
        if c.approach_angle_max_deg is not None:
            if c.approach_angle_max_deg >= 90.0 - 1e-9:
                i, a, b = rows.x(inner, _RZ)
                program.add(NONNEG, i[:, None], a[:, None], b)
            else:
                tg = math.tan(math.radians(c.approach_angle_max_deg))
                rows.soc([rows.x(inner, _RZ, tg), rows.x(inner, _RX), rows.x(inner, _RY)])

    def _add_terminal_hover(self, rows: _ScaledRows) -> None:
        """F_x = F_y = 0, F_z = |g| m and τ = 0 at the last node (upright by (4.1), so the body
        thrust is vertical): the vehicle ends in hover. The drag at the terminal speed is left
        out (at the thesis's 1 m/s, ½ ρ v² C_A A ≈ 5 N against a weight of 3.5e5 N)."""
        program, last = rows.program, [self.nodes - 1]
        g = float(np.linalg.norm(self.params.g))
        for j in (_FX, _FY, _TAU0, _TAU0 + 1, _TAU0 + 2):
            i, a, b = rows.u(last, j)
            program.add(ZERO, i[:, None], a[:, None], b)
        i_f, a_f, b_f = rows.u(last, _FZ)
        i_m, a_m, b_m = rows.x(last, _M, -g)
        program.add(ZERO, np.stack([i_f, i_m], 1), np.stack([a_f, a_m], 1), b_f + b_m)

    def _add_tilt(self, rows: _ScaledRows, c: Constraints, ref: Trajectory) -> None:
        """(3.12) tilt, linearised (3.35): cos φ cos θ >= cos θ_max."""
        if c.tilt_max_deg is None:
            return
        inner = np.arange(1, self.nodes - 1)
        phi, th = ref.x[inner, _PHI], ref.x[inner, _THETA]
        val = np.cos(phi) * np.cos(th)
        gphi, gth = -np.sin(phi) * np.cos(th), -np.cos(phi) * np.sin(th)
        i1, a1, b1 = rows.x(inner, _PHI, gphi)
        i2, a2, b2 = rows.x(inner, _THETA, gth)
        const = val - gphi * phi - gth * th - math.cos(math.radians(c.tilt_max_deg)) + b1 + b2
        rows.program.add(NONNEG, rows.fixed("tilt idx", np.stack([i1, i2], 1)),
                         np.stack([a1, a2], 1), const)

    def _add_speed_rate_thrust(self, rows: _ScaledRows, c: Constraints) -> None:
        """(3.13) speed and angular rate, (3.14) the upper thrust bound."""
        n = self.nodes
        inner, every = np.arange(1, n - 1), np.arange(n)
        if c.speed_max is not None:
            vmax = np.full(inner.size, c.speed_max)
            rows.soc([(np.full(inner.size, -1), np.zeros(inner.size), vmax)]
                     + [rows.x(inner, _VX + j) for j in range(3)])
        if c.omega_max_deg is not None:
            wmax = math.radians(c.omega_max_deg)
            for j in range(3):
                for sign in (1.0, -1.0):
                    i, a, b = rows.x(inner, _W0 + j, -sign)
                    rows.program.add(NONNEG, i[:, None], a[:, None], b + wmax)
        fmax = np.full(n, c.thrust_max)
        rows.soc([(np.full(n, -1), np.zeros(n), fmax)] + [rows.u(every, j) for j in range(3)])

    def _add_thrust_min(self, rows: _ScaledRows, c: Constraints, ref: Trajectory) -> None:
        """(3.15) the lower thrust bound, linearised about the reference's thrust direction."""
        every = np.arange(self.nodes)
        f_ref = ref.u[:, :3]
        fn = np.linalg.norm(f_ref, axis=1)
        dirs = np.where(fn[:, None] > 1e-9, f_ref / np.maximum(fn, 1e-9)[:, None], [0.0, 0.0, 1.0])
        parts = [rows.u(every, j, dirs[:, j]) for j in range(3)]
        rows.program.add(
            NONNEG,
            rows.fixed("thrust min idx", np.stack([p[0] for p in parts], 1)),
            np.stack([p[1] for p in parts], 1),
            sum(p[2] for p in parts) - c.thrust_min,
        )

    def _add_gimbal_throttle_rate(self, rows: _ScaledRows, c: Constraints) -> None:
        """(3.16) the gimbal cone, (3.17) the throttle rate over each interval, Δt_k = s Δτ."""
        n, sc = self.nodes, self.scaling
        every = np.arange(n)
        k0, k1 = every[:-1], every[1:]
        s_col = np.full(n - 1, rows.var.s)
        # (3.16) gimbal cone, as ||F_xy|| <= tan(delta_max) F_z
        if c.gimbal_max_deg is not None:
            td = math.tan(math.radians(c.gimbal_max_deg))
            rows.soc([rows.u(every, _FZ, td), rows.u(every, _FX), rows.u(every, _FY)])
        # (3.17) throttle rate over each interval, Δt_k = s Δτ
        if c.throttle_rate_max is not None:
            rate = c.throttle_rate_max * (1.0 / (n - 1)) * sc.ps
            for sign in (1.0, -1.0):
                ia, aa, ba = rows.u(k1, _FZ, -sign)
                ib, ab, bb = rows.u(k0, _FZ, sign)
                rows.program.add(
                    NONNEG,
                    np.stack([s_col, ia, ib], 1),
                    np.stack([np.full(n - 1, rate), aa, ab], 1),
                    ba + bb,
                )

    def _add_gimbal_rate(self, rows: _ScaledRows, c: Constraints, ref: Trajectory) -> None:
        """(3.17) gimbal rate, with the bilinear s F_z linearised about the reference."""
        if c.gimbal_rate_max_deg is None:
            return
        n, sc = self.nodes, self.scaling
        every = np.arange(n)
        k0, k1 = every[:-1], every[1:]
        s_col = np.full(n - 1, rows.var.s)
        gr = math.radians(c.gimbal_rate_max_deg) * (1.0 / (n - 1))
        for kk in (k0, k1):
            fz_bar = ref.u[kk, _FZ]
            # δ̇ Δτ (s̄ F_z + F̄_z s - s̄ F̄_z)
            iz, az, bz = rows.u(kk, _FZ, gr * ref.s)
            head_idx = np.stack([iz, s_col], 1)
            head_coef = np.stack([az, gr * fz_bar * sc.ps], 1)
            head_const = bz - gr * ref.s * fz_bar
            rows_idx, rows_coef, rows_const = [head_idx], [head_coef], [head_const]
            for j in (_FX, _FY):
                ia, aa, ba = rows.u(k1, j)
                ib, ab, bb = rows.u(k0, j, -1.0)
                rows_idx.append(np.stack([ia, ib], 1))
                rows_coef.append(np.stack([aa, ab], 1))
                rows_const.append(ba + bb)
            rows.program.add(
                SOC,
                rows.fixed(("gimbal rate idx", kk is k0), np.stack(rows_idx, 1).reshape(-1, 2)),
                np.stack(rows_coef, 1).reshape(-1, 2),
                np.stack(rows_const, 1).reshape(-1),
                dim=3,
            )

    def _add_torque_dilation(self, rows: _ScaledRows, c: Constraints) -> None:
        """(3.18) the RCS torque box (τ = 0 without RCS); the dilation factor stays positive."""
        program, every = rows.program, np.arange(self.nodes)
        for j in range(3):
            i, a, b = rows.u(every, _TAU0 + j)
            if c.torque_max <= 0.0:
                program.add(ZERO, i[:, None], a[:, None], b)
            else:
                for sign in (1.0, -1.0):
                    program.add(NONNEG, i[:, None], -sign * a[:, None], c.torque_max - sign * b)
        program.add(NONNEG, [[rows.var.s]], 1.0, -0.05)


class _ScaledRows:
    """Terms of constraint rows on the scaled variables of one subproblem, and the blocks of
    :meth:`LandingProblem.convexify` kept per variable layout in ``cache``."""

    def __init__(self, program: ConicProgram, var: Variables, sc: Scaling, cache: dict) -> None:
        self.program, self.var, self.sc, self.cache = program, var, sc, cache
        self.key = (var.x.tobytes(), var.u.tobytes(), int(var.s))

    def x(self, ks, j: int, gain=1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Term columns (idx, coef) and constant of gain * x_j at nodes ks."""
        ks = np.asarray(ks)
        g = np.broadcast_to(np.asarray(gain, float), ks.shape)
        return self.var.x[ks, j], g * self.sc.Px[j], g * self.sc.px[j]

    def u(self, ks, j: int, gain=1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Term columns (idx, coef) and constant of gain * u_j at nodes ks."""
        ks = np.asarray(ks)
        g = np.broadcast_to(np.asarray(gain, float), ks.shape)
        return self.var.u[ks, j], g * self.sc.Pu[j], g * self.sc.pu[j]

    def soc(self, parts: list[tuple]) -> None:
        """Interleave per-node cone components [(idx, coef, const), ...] into SOC rows."""
        idx = np.stack([p[0] for p in parts], 1).reshape(-1, 1)
        coef = np.stack([p[1] for p in parts], 1).reshape(-1, 1)
        const = np.stack([p[2] for p in parts], 1).reshape(-1)
        self.program.add(SOC, idx, coef, const, dim=len(parts))

    def static(self, name: str, build: Callable[[], None]) -> None:
        """Blocks that do not depend on the reference: built once per variable layout, then
        re-used (the same rows in the same order, so the solver structure is unchanged)."""
        blocks = self.cache.get((self.key, name))
        if blocks is None:
            start = len(self.program.blocks)
            build()
            self.cache[(self.key, name)] = self.program.blocks[start:]
        else:
            self.program.blocks.extend(blocks)

    def fixed(self, name, idx) -> np.ndarray:
        """The index array of a reference-dependent block, kept from the first build for
        this variable layout (the same object each time: the Clarabel session then knows
        the structure is unchanged without comparing it)."""
        held = self.cache.get((self.key, name))
        if held is None or held.shape != np.shape(idx) or not np.array_equal(held, idx):
            held = np.asarray(idx, dtype=np.int64)
            self.cache[(self.key, name)] = held
        return held


def straight_line_time(x0: np.ndarray, xf: np.ndarray) -> float:
    """Flight time of a constant-acceleration straight line from (r0, v0) to (rf, vf), s.

    With constant acceleration, rf - r0 = (v0 + vf) T / 2; T is the least-squares solution,
    bounded below by 1 s.
    """
    dr = xf[1:4] - x0[1:4]
    vbar = 0.5 * (x0[4:7] + xf[4:7])
    denom = float(vbar @ vbar)
    t = float(dr @ vbar) / denom if denom > 1e-9 else 0.0
    if not np.isfinite(t) or t < 1.0:
        t = max(1.0, float(np.linalg.norm(dr)) / 10.0)
    return t


def coast_burn_time(x0: np.ndarray, xf: np.ndarray, accel: float, g: float) -> float:
    """Flight time of a vertical coast-then-burn descent, the first guess of t_f, s.

    Free fall from height h = r0_z - rf_z at vertical speed v0_z, then a constant net deceleration
    ``accel`` down to vf_z (a 1-D caricature of the fuel-optimal descent). Falls back to
    :func:`straight_line_time` when the vertical problem is not a descent or cannot be stopped.
    """
    h = float(x0[_RZ] - xf[_RZ])
    v0, vf = -float(x0[_VZ]), -float(xf[_VZ])  # descent speeds, positive down
    if h <= 0.0 or accel <= 0.0 or vf < 0.0:
        return straight_line_time(x0, xf)
    h_burn = (v0 * abs(v0) + 2.0 * g * h - vf**2) / (2.0 * (accel + g))
    if h_burn <= 0.0:
        return straight_line_time(x0, xf)
    h_burn = min(h_burn, h)
    v_burn = math.sqrt(vf**2 + 2.0 * accel * h_burn)
    t_coast = max(0.0, (v_burn - v0) / g)
    return max(1.0, t_coast + (v_burn - vf) / accel)


def landing_problem(
    vehicle: Vehicle,
    environment: Environment,
    constraints: Constraints,
    x0: np.ndarray,
    xf: np.ndarray,
    nodes: int,
    *,
    speed_margin: float = 0.0,
    throttle_rate_margin: float = 0.0,
    gimbal_rate_margin: float = 0.0,
    terminal_hover: bool = False,
) -> LandingProblem:
    """Build the landing problem and its scaling (3.33).

    Scaling: mass m = m_dry + (m_wet - m_dry) m̂; position and velocity by the largest boundary
    magnitude (at least 1); Euler angles by θ_max (1 rad if disabled); ω by ω_max (1 rad/s if
    disabled); thrust by F_max; torque by τ_max (1 N m without RCS); s by the guessed flight time
    (:func:`coast_burn_time` at mid-range thrust). Every scaled variable is then O(1).

    Parameters
    ----------
    vehicle, environment, constraints
        Parameter tables.
    x0 : (13,) initial state
    xf : (13,) terminal state (mass ignored)
    nodes : int
        N.
    speed_margin, throttle_rate_margin, gimbal_rate_margin : float
        Room reserved for feedback (funnel, MPC): the subproblem imposes (1 − margin) × the
        speed limit (3.13) and the throttle and gimbal rate limits (3.17)
        (:func:`planning_constraints`); the problem's ``constraints`` stay the true limits.
        The scaling uses the true limits, so zero margins give exactly the unmargined problem.
    terminal_hover : bool
        End in hover (:attr:`LandingProblem.terminal_hover`).
    """
    x0 = np.asarray(x0, dtype=float)
    xf = np.asarray(xf, dtype=float)
    c = constraints
    r_scale = max(np.max(np.abs(x0[1:4])), np.max(np.abs(xf[1:4])), 1.0)
    v_scale = max(np.linalg.norm(x0[4:7]), np.linalg.norm(xf[4:7]), 1.0)
    th_scale = math.radians(c.tilt_max_deg) if c.tilt_max_deg is not None else 1.0
    w_scale = math.radians(c.omega_max_deg) if c.omega_max_deg is not None else 1.0
    Px = np.concatenate(
        [[vehicle.wet_mass - vehicle.dry_mass], np.full(3, r_scale), np.full(3, v_scale),
         np.full(3, th_scale), np.full(3, w_scale)]
    )
    px = np.zeros(NX)
    px[_M] = vehicle.dry_mass
    Pu = np.concatenate([np.full(3, c.thrust_max), np.full(3, c.torque_max if c.torque_max > 0 else 1.0)])
    g = float(np.linalg.norm(environment.gravity))
    accel = 0.5 * (c.thrust_min + c.thrust_max) / x0[_M] - g
    tf = coast_burn_time(x0, xf, accel, g)
    scaling = Scaling(Px=Px, px=px, Pu=Pu, pu=np.zeros(NU), ps=tf)
    return LandingProblem(
        params=model_params(vehicle, environment),
        vehicle=vehicle,
        constraints=constraints,
        x0=x0,
        xf=xf,
        nodes=int(nodes),
        scaling=scaling,
        tf_guess=tf,
        planned=planning_constraints(constraints, speed_margin, throttle_rate_margin,
                                     gimbal_rate_margin),
        terminal_hover=terminal_hover,
    )


def tail_problem(problem: LandingProblem, reference: Trajectory, i: int,
                 x0: np.ndarray | None = None) -> LandingProblem:
    """The re-plan from node i of a reference, warm-started with the reference's tail.

    Same vehicle, limits, target and scaling P_x, P_u; N − i nodes; x0 the reference's state at
    node i (or ``x0``, a measured state near it); :attr:`LandingProblem.guess` the nodes
    i..N-1 of the reference with s = the tail's duration, which also scales s (3.33). By the
    principle of optimality the tail is (nearly) optimal for the re-plan from x̄_i, so SCvx
    starts at its answer: what recomputation needs.
    """
    n = reference.x.shape[0]
    if not 0 <= i <= n - 3:
        raise ValueError(f"tail from node {i} of {n}: at least 3 nodes must remain")
    s_tail = reference.s * (n - 1 - i) / (n - 1)
    start = reference.x[i] if x0 is None else np.asarray(x0, dtype=float)
    gx = reference.x[i:].copy()
    gx[0] = start
    guess = Trajectory(x=gx, u=reference.u[i:].copy(), s=s_tail)
    return dataclasses.replace(problem, x0=start.copy(), nodes=n - i, guess=guess,
                               tf_guess=s_tail,
                               scaling=dataclasses.replace(problem.scaling, ps=s_tail))


def constraint_violations(problem: LandingProblem, traj: Trajectory) -> dict[str, float]:
    """Largest violation of each constraint (3.10)-(3.18) at the nodes, in its natural unit.

    Uses the exact (nonconvex) forms: (3.12) tilt and (3.14) thrust lower bound without
    linearisation, (3.17) with Δt_k = t_{k+1} - t_k and the smaller F_z of the interval.
    A value ≤ 0 means satisfied. Units: kg, m (approach: eq. (3.11) as written), rad, m/s, rad/s,
    N, N/s, rad/s, N m.

    Parameters
    ----------
    problem : LandingProblem
    traj : Trajectory

    Returns
    -------
    dict
        constraint name → max violation (``-inf`` when the constraint is disabled).
    """
    c = problem.constraints
    x, u = traj.x, traj.u
    f = u[:, :3]
    fn = np.linalg.norm(f, axis=1)
    dt = np.diff(traj.t)
    out: dict[str, float] = {"mass (3.10)": float(np.max(problem.vehicle.dry_mass - x[:, _M]))}
    ninf = -np.inf
    r = x[:, 1:4]
    if c.approach_angle_max_deg is not None:
        # eq. (3.11) as written, in metres: well conditioned at the cone's apex (a target at the
        # pad origin), where the angle of a round-off-sized r is noise
        cos_g = math.cos(math.radians(c.approach_angle_max_deg))
        out["approach (3.11)"] = float(np.max(np.linalg.norm(r, axis=1) * cos_g - r[:, 2]))
    else:
        out["approach (3.11)"] = ninf
    tilt = np.arccos(np.clip(np.cos(x[:, _PHI]) * np.cos(x[:, _THETA]), -1.0, 1.0))
    out["tilt (3.12)"] = float(np.max(tilt - math.radians(c.tilt_max_deg))) if c.tilt_max_deg is not None else ninf
    out["speed (3.13)"] = (
        float(np.max(np.linalg.norm(x[:, 4:7], axis=1) - c.speed_max)) if c.speed_max is not None else ninf
    )
    out["omega (3.13)"] = (
        float(np.max(np.abs(x[:, 10:13]) - math.radians(c.omega_max_deg))) if c.omega_max_deg is not None else ninf
    )
    out["thrust min (3.14)"] = float(np.max(c.thrust_min - fn))
    out["thrust max (3.14)"] = float(np.max(fn - c.thrust_max))
    if c.gimbal_max_deg is not None:
        gimbal = np.arctan2(np.linalg.norm(f[:, :2], axis=1), f[:, 2])
        out["gimbal (3.16)"] = float(np.max(gimbal - math.radians(c.gimbal_max_deg)))
    else:
        out["gimbal (3.16)"] = ninf
    df = np.diff(f, axis=0)
    out["throttle rate (3.17)"] = (
        float(np.max(np.abs(df[:, 2]) / dt - c.throttle_rate_max)) if c.throttle_rate_max is not None else ninf
    )
    if c.gimbal_rate_max_deg is not None:
        fz = np.minimum(f[:-1, 2], f[1:, 2])
        rate = np.linalg.norm(df[:, :2], axis=1) / dt
        out["gimbal rate (3.17)"] = float(np.max(rate - math.radians(c.gimbal_rate_max_deg) * fz))
    else:
        out["gimbal rate (3.17)"] = ninf
    out["torque (3.18)"] = float(np.max(np.abs(u[:, 3:]) - c.torque_max))
    return out


def constraint_tolerances(problem: LandingProblem) -> dict[str, float]:
    """Acceptable numerical violation of each entry of :func:`constraint_violations`.

    About 1e-6 of each constraint's scale (solver accuracy); the two linearised constraints
    (tilt, gimbal rate) get 1e-4 of theirs (second-order linearisation error at convergence).
    """
    c = problem.constraints
    fmax = c.thrust_max
    return {
        "mass (3.10)": 1e-3,
        "approach (3.11)": 1e-5,  # m
        "tilt (3.12)": 1e-4,
        "speed (3.13)": 1e-5,
        "omega (3.13)": 1e-6,
        "thrust min (3.14)": 1e-6 * fmax,
        "thrust max (3.14)": 1e-6 * fmax,
        "gimbal (3.16)": 1e-6,
        "throttle rate (3.17)": 1e-6 * (c.throttle_rate_max or 1.0),
        "gimbal rate (3.17)": 1e-4 * fmax,
        "torque (3.18)": 1e-6 * max(c.torque_max, 1.0),
    }
