"""Successive convexification (SCvx), thesis §3.4: the generic method, apart from any problem.

A free-final-time optimal control problem is handed over as an object satisfying
:class:`SCvxProblem`: its dynamics and Jacobians, the affine scaling of eq. (3.33), a first guess,
and a hook that writes its convexified constraints and cost into a :class:`~guidance.conic.ConicProgram`
in scaled variables. Everything that is SCvx itself lives here:

* propagation step: FOH discretisation about the reference (eqs. 3.21-3.29,
  :mod:`guidance.discretize`);
* parameter update step: virtual control ν (3.30) with its ℓ1 penalty (3.31), the quadratic
  trust-region penalty (3.32), all in the scaled variables of (3.33) — the dynamics residual and
  the virtual control are in scaled units too;
* solve step: one SOCP per iteration, assembled as sparse conic data and solved by Clarabel;
* stopping rule (3.36), together with a small virtual-control norm.

Adaptation (beyond the thesis' fixed initial weights; it makes convergence fast and robust):

* trust region, from the linearisation error e = max |P_x⁻¹ defect(new) + ν̂| — the part of
  the nonlinear defect of the new iterate that the linear model did not predict. Since the step
  scales like 1/w_tr and e like the step squared, w_tr ← w_tr √(e / e_target) (growing by at
  most ``tr_weight_factor`` and shrinking by at most ``tr_weight_shrink`` per iteration, and
  not at all while e_target ≤ e ≤ e_high);
  iterates with e > ``defect_reject`` are rejected.
* closing: once an iterate is dynamically consistent (defects below e_target, ν̂ negligible)
  and improves the cost by less than ``cost_stall`` with a negligible trust region
  (w_tr ≤ ``tr_weight_free``), further iterations cannot pay: w_tr is then multiplied by
  ``tr_weight_stall`` at every iteration, the steps shrink and (3.36) ends the loop. This also
  damps the 2-cycles a nearly free trust region can fall into along flat directions.
* w_ν may grow by ``vc_weight_growth`` after iterations that still need virtual control (1 by
  default: the thesis' fixed w_ν), and a numerically failed subproblem is retried once with
  w_tr × ``tr_weight_retry``.
* the trust-region term of s is counted N times (s is part of every z_k in (3.32)).

Speed (the thesis case in ~0.15 s, ``tools/bench_planner.py``):

* virtual control on demand: each subproblem is first solved without ν (the KKT system
  shrinks from ~3550 to ~2050 rows and columns); ν and its penalty are added only after an
  infeasible subproblem or a rejected step (without ν the trust region cannot shorten a step
  the linearised dynamics force), and dropped again once an iteration no longer uses them;
* intermediate subproblems are solved to Clarabel gap 1e-5 / feasibility 1e-6 without
  iterative refinement; the closing iterations, any retry and the final solution at the full
  default accuracy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from guidance.conic import (
    NONNEG,
    ZERO,
    ClarabelSession,
    ConicProgram,
    ConicSolution,
    loose_settings,
)
from guidance.discretize import Discretization, foh_discretize


@dataclass(frozen=True)
class Scaling:
    """Affine scaling of eq. (3.33): x = P_x x̂ + p_x, u = P_u û + p_u, s = p_s ŝ.

    P_x and P_u are diagonal, stored as vectors.
    """

    Px: np.ndarray
    px: np.ndarray
    Pu: np.ndarray
    pu: np.ndarray
    ps: float

    def x_hat(self, x: np.ndarray) -> np.ndarray:
        """x̂ = P_x⁻¹ (x - p_x)."""
        return (np.asarray(x) - self.px) / self.Px

    def u_hat(self, u: np.ndarray) -> np.ndarray:
        """û = P_u⁻¹ (u - p_u)."""
        return (np.asarray(u) - self.pu) / self.Pu

    def x(self, x_hat: np.ndarray) -> np.ndarray:
        return self.Px * np.asarray(x_hat) + self.px

    def u(self, u_hat: np.ndarray) -> np.ndarray:
        return self.Pu * np.asarray(u_hat) + self.pu


@dataclass(frozen=True)
class Trajectory:
    """States (N, nx), FOH controls (N, nu) and dilation factor s = t_f - t_0 (physical units)."""

    x: np.ndarray
    u: np.ndarray
    s: float

    @property
    def t(self) -> np.ndarray:
        """Node times t_k = s τ_k, τ_k = (k-1)/(N-1)."""
        return self.s * np.linspace(0.0, 1.0, self.x.shape[0])


@dataclass(frozen=True)
class Variables:
    """Indices of the scaled decision variables of one convex subproblem."""

    x: np.ndarray  # (N, nx)
    u: np.ndarray  # (N, nu)
    s: int
    nu: np.ndarray | None  # (N-1, nx) virtual control ν̂, eq. (3.30); None: subproblem without ν


class SCvxProblem(Protocol):
    """What a problem must provide to be solved by :func:`scvx`."""

    nodes: int
    scaling: Scaling

    def dynamics(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ẋ = f(x, u), vectorised over a leading axis."""

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(∂f/∂x, ∂f/∂u), vectorised over a leading axis."""

    def initial_guess(self) -> Trajectory:
        """First reference trajectory."""

    def cost(self, traj: Trajectory) -> float:
        """The problem's own cost of a trajectory, in the units of the linear cost that
        :meth:`convexify` writes (scaled)."""

    def convexify(self, program: ConicProgram, var: Variables, ref: Trajectory) -> None:
        """Add the boundary conditions, the (linearised) constraints and the problem cost to
        ``program`` in the scaled variables ``var``, linearised about ``ref``."""


@dataclass(frozen=True)
class SCvxSettings:
    """Parameters of the SCvx loop (thesis §4.1 values as defaults where the thesis gives them).

    Attributes
    ----------
    max_iterations : int
    tolerance : float
        δx_tol of the stopping rule (3.36), scaled state units.
    vc_tolerance : float
        Largest Σ_k ||ν̂_k||_1 accepted at convergence (scaled units).
    vc_weight, tr_weight : float
        Initial w_ν of (3.31) and w_tr of (3.32).
    vc_weight_growth, vc_weight_max : float
        w_ν ← min(w_ν × growth, max) after an iteration whose ν is above ``vc_tolerance``.
    tr_weight_retry : float
        Factor on w_tr for the one retry of a numerically failed subproblem.
    tr_weight_min, tr_weight_max, tr_weight_factor, tr_weight_shrink : float
        Bounds of w_tr and the largest factors by which it grows / shrinks in one iteration
        (a fast shrink, 100: while the trust region binds far below the linearisation-error
        target the steps are needlessly short; a too long step is caught by ``defect_reject``).
    adaptation : {"defect", "ratio", "none"}
        Trust-region rule: linearisation error (default, module docstring), the classical
        ratio test with thresholds ``rho_reject``, ``rho_low``, ``rho_high``, or fixed w_tr.
    defect_reject, defect_target, defect_high : float
        Linearisation-error levels (scaled state units) of the "defect" rule.
    cost_stall, tr_weight_free, tr_weight_stall : float
        Closing rule: a cost gain below ``cost_stall`` (problem cost units) with
        w_tr ≤ ``tr_weight_free`` starts multiplying w_tr by ``tr_weight_stall`` per iteration.
    substeps : int
        RK4 steps per interval in the discretisation.
    virtual_control : {"on demand", "always"}
        "always": every subproblem carries ν and its penalty (3.30)-(3.31). "on demand": a
        subproblem is first solved without ν (a smaller KKT system, ~40 % cheaper); only when it
        is infeasible (artificial infeasibility, the reason for ν) is it solved again with ν, and
        ν is kept until an iteration no longer needs it. With an exact penalty w_ν both give the
        same iterates whenever the subproblem without ν is feasible.
    loose_gap, loose_feas : float
        Clarabel gap / feasibility tolerances of the intermediate subproblems, solved without
        iterative refinement (``loose_gap = 0``: always the tight defaults). The subproblems of
        the closing phase, retries of numerical failures, and any subproblem whose loose
        solution meets the stopping rule are solved with the tight defaults, so the returned
        trajectory has full solver accuracy.
    """

    max_iterations: int = 30
    tolerance: float = 1e-3
    vc_tolerance: float = 1e-5
    vc_weight: float = 1.0e3
    tr_weight: float = 10.0
    vc_weight_growth: float = 1.0
    vc_weight_max: float = 1.0e6
    tr_weight_retry: float = 10.0
    tr_weight_min: float = 1e-3
    tr_weight_max: float = 1e3
    tr_weight_factor: float = 10.0
    tr_weight_shrink: float = 100.0
    rho_reject: float = 0.0
    rho_low: float = 0.25
    rho_high: float = 0.7
    adaptation: str = "defect"
    defect_reject: float = 3e-1
    defect_target: float = 3e-2
    defect_high: float = 1e-1
    cost_stall: float = 1e-3
    tr_weight_free: float = 1e-2
    tr_weight_stall: float = 1000.0
    substeps: int = 2
    virtual_control: str = "on demand"
    loose_gap: float = 1e-5
    loose_feas: float = 1e-6


@dataclass(frozen=True)
class IterationRecord:
    """Diagnostics of one SCvx iteration (scaled units)."""

    step: float  # max_k ||x̂_k - x̄̂_k||_2, eq. (3.36)
    virtual_control: float  # Σ_k ||ν̂_k||_1
    defect: float  # max |P_x⁻¹ (x(τ_{k+1}) - x̄_{k+1})| of the reference, before the solve
    new_defect: float  # linearisation error max |P_x⁻¹ defect(new) + ν̂| (unpredicted defect)
    cost: float  # problem cost of the new solution (without penalties)
    rho: float  # actual / predicted decrease of the penalised cost
    tr_weight: float  # w_tr used
    accepted: bool
    solver_status: str
    solver_iterations: int
    solver_time_s: float


@dataclass(frozen=True)
class SCvxResult:
    """Outcome of :func:`scvx`.

    ``status`` is ``"converged"``, ``"iteration limit"`` or
    ``"subproblem <Clarabel status>"`` (e.g. ``"subproblem PrimalInfeasible"``).
    """

    trajectory: Trajectory
    converged: bool
    status: str
    iterations: int
    solve_time_s: float
    history: list[IterationRecord] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)  # wall time per part, s


def add_dynamics(program: ConicProgram, var: Variables, disc: Discretization, sc: Scaling) -> None:
    """Scaled discrete dynamics with virtual control, eqs. (3.30) and (3.33).

    x̂_{k+1} = Â_k x̂_k + B̂⁻_k û_k + B̂⁺_k û_{k+1} + Ŝ_k ŝ + R̂_k + ν̂_k with
    Â = P_x⁻¹ A P_x, B̂± = P_x⁻¹ B± P_u, Ŝ = P_x⁻¹ S p_s and
    R̂ = P_x⁻¹ (A p_x + B⁻ p_u + B⁺ p_u + R - p_x). Without ν (``var.nu is None``) the
    scaled dynamics are imposed exactly.
    """
    K, nx, nu = disc.Bm.shape
    inv = (1.0 / sc.Px)[None, :, None]
    a_hat = inv * disc.A * sc.Px[None, None, :]
    bm_hat = inv * disc.Bm * sc.Pu[None, None, :]
    bp_hat = inv * disc.Bp * sc.Pu[None, None, :]
    s_hat = disc.S * sc.ps / sc.Px
    r_hat = (
        np.einsum("kij,j->ki", disc.A, sc.px)
        + np.einsum("kij,j->ki", disc.Bm + disc.Bp, sc.pu)
        + disc.R
        - sc.px
    ) / sc.Px
    rows = K * nx
    idx = np.concatenate(
        [
            var.x[1:].reshape(rows, 1),
            np.repeat(var.x[:-1], nx, axis=0),
            np.repeat(var.u[:-1], nx, axis=0),
            np.repeat(var.u[1:], nx, axis=0),
            np.full((rows, 1), var.s),
        ]
        + ([] if var.nu is None else [var.nu.reshape(rows, 1)]),
        axis=1,
    )
    coef = np.concatenate(
        [
            -np.ones((rows, 1)),
            a_hat.reshape(rows, nx),
            bm_hat.reshape(rows, nu),
            bp_hat.reshape(rows, nu),
            s_hat.reshape(rows, 1),
        ]
        + ([] if var.nu is None else [np.ones((rows, 1))]),
        axis=1,
    )
    program.add(ZERO, idx, coef, r_hat.reshape(rows))


def _add_virtual_control_penalty(program: ConicProgram, var: Variables, weight: float) -> np.ndarray:
    """w_ν Σ_k ||ν̂_k||_1, eq. (3.31), through an epigraph t ≥ |ν̂|."""
    t = program.variable(*var.nu.shape)
    n = t.size
    ti, vi = t.reshape(n, 1), var.nu.reshape(n, 1)
    program.add(NONNEG, np.hstack([ti, vi]), np.array([[1.0, -1.0]]), np.zeros(n))
    program.add(NONNEG, np.hstack([ti, vi]), np.array([[1.0, 1.0]]), np.zeros(n))
    program.add_linear(t, weight)
    return t


def _add_trust_region(program: ConicProgram, var: Variables, ref_hat: tuple, weight: float) -> None:
    """w_tr Σ_k ||ẑ_k - z̄̂_k||², eq. (3.32), with z_k = (s, x_k, u_k) in scaled units.

    s belongs to every z_k, so its term is counted N times: W_tr = w_tr diag(N, I, I). Counted
    once, a change of the flight time would be N times cheaper than the same change of every
    node and the first iterations would fix the inconsistency of the guess mostly through s.
    """
    xh, uh, sh = ref_hat
    n = var.x.shape[0]
    for idx, val, w in ((var.x, xh, weight), (var.u, uh, weight),
                        (np.array([var.s]), np.array([sh]), weight * n)):
        program.add_quadratic(idx, w)
        program.add_linear(idx, -2.0 * w * np.ravel(val))


def _subproblem(problem: SCvxProblem, ref: Trajectory, disc: Discretization, w_vc: float, w_tr: float,
                virtual_control: bool = True):
    """The convex subproblem about ``ref``: scaled variables, dynamics (3.30), penalties (3.31)
    and (3.32), and the problem's own constraints and cost; without ν and (3.31) if
    ``virtual_control`` is False."""
    sc = problem.scaling
    n, nx = ref.x.shape
    nu = ref.u.shape[1]
    program = ConicProgram()
    var = Variables(
        x=program.variable(n, nx), u=program.variable(n, nu), s=int(program.variable()),
        nu=program.variable(n - 1, nx) if virtual_control else None,
    )
    add_dynamics(program, var, disc, sc)
    if virtual_control:
        _add_virtual_control_penalty(program, var, w_vc)
    _add_trust_region(program, var, (sc.x_hat(ref.x), sc.u_hat(ref.u), ref.s / sc.ps), w_tr)
    problem.convexify(program, var, ref)
    return program, var


def scvx(problem: SCvxProblem, settings: SCvxSettings = SCvxSettings()) -> SCvxResult:
    """Run SCvx from the problem's initial guess (thesis §3.4, Fig. 3.2).

    Each iteration: discretise about the reference (propagation step), build the scaled SOCP with
    virtual control and trust region (parameter update step), solve it with Clarabel (solve
    step), and stop when max_k ||x̂_k - x̄̂_k||_2 < δx_tol (3.36) and Σ ||ν̂_k||_1 is below
    ``vc_tolerance``.

    The trust-region weight and the closing rule are adapted as described in the module
    docstring; the ratio ρ of the actual to the predicted decrease of the penalised cost
    J = cost + w_ν Σ ||P_x⁻¹ defect||_1 is recorded for diagnostics (``adaptation="ratio"``
    uses it instead: the classical SCvx ratio test).

    Parameters
    ----------
    problem : SCvxProblem
    settings : SCvxSettings

    Returns
    -------
    SCvxResult
        The last accepted solution and the outcome.
    """
    t_start = time.perf_counter()
    sc = problem.scaling
    cfg = settings

    timing = {"discretize": 0.0, "assembly": 0.0, "solver": 0.0}
    if cfg.virtual_control not in ("on demand", "always"):
        raise ValueError(f"virtual_control must be 'on demand' or 'always', not {cfg.virtual_control!r}")
    # one solver per subproblem structure (with / without ν), updated in place between iterations
    loose = loose_settings(cfg.loose_gap, cfg.loose_feas) if cfg.loose_gap > 0.0 else None
    sessions = {False: ClarabelSession(loose_settings=loose), True: ClarabelSession(loose_settings=loose)}
    use_vc = cfg.virtual_control == "always"

    def solve(w_tr: float, tight: bool) -> tuple[ConicSolution, Variables]:
        """The subproblem, without ν first when on demand; with ν if that one fails."""
        nonlocal use_vc
        if not use_vc:
            sol, var = _solve_iteration(problem, ref, disc, w_vc, w_tr, timing, sessions[False], False,
                                        not tight)
            if sol.ok:
                return sol, var
            use_vc = True
        sol, var = _solve_iteration(problem, ref, disc, w_vc, w_tr, timing, sessions[True], True,
                                    not tight)
        if (sol.ok and cfg.virtual_control == "on demand"
                and float(np.sum(np.abs(sol.z[var.nu]))) < cfg.vc_tolerance):
            use_vc = False  # ν no longer needed: try without it next time
        return sol, var

    def propagate(traj: Trajectory) -> tuple[Discretization, np.ndarray]:
        t0 = time.perf_counter()
        disc = foh_discretize(traj.x, traj.u, traj.s, problem.dynamics, problem.jacobians, cfg.substeps)
        timing["discretize"] += time.perf_counter() - t0
        return disc, disc.defect(traj.x) / sc.Px

    ref = problem.initial_guess()
    disc, defect = propagate(ref)
    defect_l1, defect_max = float(np.sum(np.abs(defect))), float(np.max(np.abs(defect)))
    w_vc, w_tr = cfg.vc_weight, cfg.tr_weight
    history: list[IterationRecord] = []
    status, converged, it = "iteration limit", False, 0
    closing = False
    for it in range(1, cfg.max_iterations + 1):
        tight = closing or loose is None
        sol, var = solve(w_tr, tight)
        if not sol.ok and sol.status not in ("PrimalInfeasible", "DualInfeasible"):
            w_tr *= cfg.tr_weight_retry
            tight = True  # a numerical failure is retried at full accuracy, stiffer
            sol, var = solve(w_tr, tight)
        if sol.ok and not tight and _meets_stopping_rule(sol, var, ref, sc, cfg):
            tight = True
            sol, var = solve(w_tr, tight)  # the final solution at full accuracy
        if not sol.ok:
            status = f"subproblem {sol.status}"
            history.append(IterationRecord(np.nan, np.nan, defect_max, np.nan, np.nan, np.nan, w_tr,
                                           False, sol.status, sol.iterations, sol.solve_time_s))
            break
        z = sol.z
        x_hat, u_hat = z[var.x], z[var.u]
        new = Trajectory(x=sc.x(x_hat), u=sc.u(u_hat), s=float(z[var.s]) * sc.ps)
        step = float(np.max(np.linalg.norm(x_hat - sc.x_hat(ref.x), axis=1)))
        nu_hat = z[var.nu] if var.nu is not None else np.zeros_like(defect)
        vc = float(np.sum(np.abs(nu_hat)))
        cost_new = problem.cost(new)
        if step < cfg.tolerance and vc < cfg.vc_tolerance:
            history.append(IterationRecord(step, vc, defect_max, np.nan, cost_new, 1.0, w_tr, True,
                                           sol.status, sol.iterations, sol.solve_time_s))
            ref, converged, status = new, True, "converged"
            break
        disc_new, defect_new = propagate(new)
        l1_new, max_new = float(np.sum(np.abs(defect_new))), float(np.max(np.abs(defect_new)))
        # linearisation error: the defect the linear model did not predict (it predicted -ν̂)
        lin_err = float(np.max(np.abs(defect_new + nu_hat)))
        j_ref = problem.cost(ref) + w_vc * defect_l1
        predicted = j_ref - (cost_new + w_vc * vc)
        actual = j_ref - (cost_new + w_vc * l1_new)
        rho = actual / predicted if predicted > 1e-12 * max(1.0, abs(j_ref)) else 1.0
        if cfg.adaptation == "ratio":
            accepted = rho >= cfg.rho_reject
            if rho < cfg.rho_low:
                w_tr_next = w_tr * cfg.tr_weight_factor
            elif rho > cfg.rho_high:
                w_tr_next = w_tr / cfg.tr_weight_factor
            else:
                w_tr_next = w_tr
        elif cfg.adaptation == "defect":
            accepted = lin_err <= cfg.defect_reject
            # step ∝ 1/w_tr and linearisation error ∝ step², so aim at defect_target
            ratio = math.sqrt(max(lin_err, 1e-16) / cfg.defect_target)
            if cfg.defect_target <= lin_err <= cfg.defect_high:
                ratio = 1.0
            w_tr_next = w_tr * min(max(ratio, 1.0 / cfg.tr_weight_shrink), cfg.tr_weight_factor)
        else:
            accepted, w_tr_next = True, w_tr
        consistent = max(defect_max, max_new) < cfg.defect_target and vc < cfg.vc_tolerance
        if accepted and consistent and problem.cost(ref) - cost_new < cfg.cost_stall:
            if w_tr <= cfg.tr_weight_free:
                closing = True  # stopped paying with a negligible trust region: close out
            else:
                w_tr_next = min(w_tr_next, w_tr / cfg.tr_weight_factor)  # let it take larger steps
        if closing:
            w_tr_next = max(w_tr_next, w_tr * cfg.tr_weight_stall)
        history.append(IterationRecord(step, vc, defect_max, lin_err, cost_new, rho, w_tr, accepted,
                                       sol.status, sol.iterations, sol.solve_time_s))
        w_tr = min(max(w_tr_next, cfg.tr_weight_min), cfg.tr_weight_max)
        if accepted:
            ref, disc, defect_l1, defect_max = new, disc_new, l1_new, max_new
        elif var.nu is None:
            use_vc = True  # without ν the trust region cannot shorten a step the dynamics force
        if vc >= cfg.vc_tolerance:
            w_vc = min(w_vc * cfg.vc_weight_growth, cfg.vc_weight_max)
    return SCvxResult(ref, converged, status, it, time.perf_counter() - t_start, history, timing)


def _meets_stopping_rule(sol: ConicSolution, var: Variables, ref: Trajectory, sc: Scaling,
                         cfg: SCvxSettings) -> bool:
    """Stopping rule (3.36) with negligible virtual control, for a subproblem solution."""
    step = float(np.max(np.linalg.norm(sol.z[var.x] - sc.x_hat(ref.x), axis=1)))
    vc = float(np.sum(np.abs(sol.z[var.nu]))) if var.nu is not None else 0.0
    return step < cfg.tolerance and vc < cfg.vc_tolerance


def _solve_iteration(problem, ref, disc, w_vc, w_tr, timing, session,
                     virtual_control: bool = True, loose: bool = False) -> tuple[ConicSolution, Variables]:
    t0 = time.perf_counter()
    program, var = _subproblem(problem, ref, disc, w_vc, w_tr, virtual_control)
    timing["assembly"] += time.perf_counter() - t0
    sol = session.solve(program, loose)
    timing["assembly"] += sol.assembly_time_s
    timing["solver"] += sol.solve_time_s
    return sol, var
