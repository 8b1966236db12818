"""The ``standard-mpc`` controller: the thesis's comparison MPC, eq. (3.88).

Cost Σ_{i=1}^{N-1} η_iᵀ W_X η_i + η_Nᵀ P η_N + Σ Δu_iᵀ W_U Δu_i, with W_X = diag(``[mpc]
state_weights``), W_U as for funnel-MPC, and P the solution of the discrete-time algebraic Riccati
equation (``scipy.linalg.solve_discrete_are``) of the error dynamics (A_N, B_N) at the horizon's
terminal node (the plan node nearest to t_N), with weights W_X and W_U (B_N = B⁻ + B⁺ for the
first-order hold: a control held over the step). The terminal set is X_N, the maximal positively
invariant polytope of
η⁺ = (A_N + B_N K_N) η in the Table 4.2 constraints with the funnel gain K_N
(:func:`guidance.control.terminal_set.terminal_set`, Gilbert–Tan), x_N − x̄_N ∈ X_N. Where
A_N + B_N K_N is not stable (on the thesis plan the last three nodes: spectral radius 1.3, so no
full-dimensional invariant set exists, docs/terminal_set.md) X_N is computed for the LQR gain of
the same DARE instead (``terminal_gain`` on ``/pdg/solver``: ``"funnel"``, ``"lqr"`` or
``"none"``). X_N is computed once, at the plan's final node (the thesis's "terminal node"; one
X_N per node would cost ≈ 1.2 s each, docs/terminal_set.md) and imposed on the horizon's
terminal error x_N − x̄(t_N); P is computed per plan node. Both are cached for the process (a
campaign computes them once).

The thesis imposes X_N as a hard constraint, and its standard MPC goes infeasible in the last
seconds (Table 4.3: 0/20); ``[mpc] terminal = "hard"`` reproduces that (with ``fallback =
"previous"``), the default ``"soft"`` relaxes it as for funnel-MPC. When
``guidance.control.terminal_set`` is not available, or X_N cannot be computed at a node (its
reference violates the polyhedral constraints, or the iteration does not converge), the horizon
ending there has no terminal set (``terminal_set`` = false on ``/pdg/solver``).
"""

from __future__ import annotations

import hashlib
import math
from typing import Any

import numpy as np
import scipy.linalg

from guidance.control.mpc_model import horizon_model
from guidance.control.mpc_qp import LTVMPC, NX, Horizon
from pdgsim.controllers.mpc_base import RK4_STEP_S, MPCController

#: X_N and P per (plan, node, discretisation, step): computed once per process.
_TERMINAL_CACHE: dict[tuple, tuple[np.ndarray, Any]] = {}


def _terminal_set_fn():
    try:
        from guidance.control.terminal_set import terminal_set
    except ImportError:  # the MPI module is not there: no X_N
        return None
    return terminal_set


class StandardMPCController(MPCController):
    """Standard MPC (3.88) on a plan with a funnel; horizon N = 10 unless ``[mpc] horizon``."""

    name = "standard-mpc"
    default_horizon = 10
    terminal_kind = "polytope"

    def __init__(self, plan, scenario, rate_limits=None, **options):
        self._vehicle = scenario.vehicle
        self._problems: dict[int, LTVMPC] = {}
        self._xn_fn = _terminal_set_fn()
        key = hashlib.sha1(np.ascontiguousarray(plan.x).tobytes()
                           + np.ascontiguousarray(plan.Q).tobytes()).hexdigest()
        self._plan_key = key
        self._plan = plan
        super().__init__(plan, scenario, rate_limits=rate_limits, **options)
        self.w_x = np.asarray(self.settings.state_weights, float)
        su = self.problem.s_u
        self.w_u = self.settings.input_weight / su**2

    def _make_problem(self) -> LTVMPC:
        return self._problem_for(-1)

    def _problem_for(self, n_facets: int) -> LTVMPC:
        """The problem with an X_N of ``n_facets`` rows (-1: no terminal set)."""
        if n_facets not in self._problems:
            self._problems[n_facets] = self._ltv("polytope" if n_facets >= 0 else None,
                                                 max(n_facets, 0))
        return self._problems[n_facets]

    def _node_model(self, k: int, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A, B⁻ + B⁺) of the step h from plan node k."""
        tg = self.t_nodes[k] + h * np.arange(2)
        m = horizon_model(self.ref.x(tg), self.ref.u(tg), h, self.p, self.method,
                          substeps=max(1, math.ceil(h / RK4_STEP_S)))
        return m.A[0], m.Bm[0] + m.Bp[0]

    def _dare(self, a_n: np.ndarray, b_n: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """P of the DARE with W_X, W_U and its LQR gain (P = W_X, None without a solution)."""
        try:
            P = scipy.linalg.solve_discrete_are(a_n, b_n, np.diag(self.w_x), np.diag(self.w_u))
            P = 0.5 * (P + P.T)
            np.linalg.cholesky(P)
        except (np.linalg.LinAlgError, ValueError):
            return np.diag(self.w_x), None
        k_lqr = -np.linalg.solve(np.diag(self.w_u) + b_n.T @ P @ b_n, b_n.T @ P @ a_n)
        return P, k_lqr

    def _key(self, k: int, h: float) -> tuple:
        return (self._plan_key, k, self.method, round(h, 9), tuple(self.w_x),
                float(self.settings.input_weight))

    def terminal_set_data(self) -> tuple[Any, str]:
        """(X_N polytope or None, gain) at the plan's final node for the step h; gain =
        ``"funnel"`` (K_N), ``"lqr"`` (the DARE's gain) or ``"none"`` (no X_N)."""
        k = len(self.t_nodes) - 1
        key = ("X_N",) + self._key(k, self.h)
        if key in _TERMINAL_CACHE:
            return _TERMINAL_CACHE[key]
        out: tuple[Any, str] = (None, "none")
        if self._xn_fn is not None:
            a_n, b_n = self._node_model(k, self.h)
            _, k_lqr = self._dare(a_n, b_n)
            # the funnel gain K_N (thesis); where A_N + B_N K_N is not stable (the last nodes of
            # the thesis plan: no full-dimensional X_N exists) the LQR gain of the DARE
            for gain, k_gain in (("funnel", np.asarray(self._plan.K[k], float)), ("lqr", k_lqr)):
                if k_gain is None:
                    continue
                try:
                    res = self._xn_fn(a_n, b_n, k_gain, self._plan.x[k], self._plan.u[k],
                                      self._vehicle, self.constraints)
                except ValueError:  # UnstableClosedLoop, or the reference violates X
                    continue
                if res.converged:
                    out = (res.polytope, gain)
                    break
        _TERMINAL_CACHE[key] = out
        return out

    def terminal_data(self, t_n: float, h: float) -> tuple[np.ndarray, Any]:
        """(P, (X_N or None, gain)): P of the DARE at the plan node nearest to ``t_n`` for step
        ``h``, X_N of :meth:`terminal_set_data`."""
        k = int(np.argmin(np.abs(self.t_nodes - min(t_n, self.t_f))))
        key = ("P",) + self._key(k, h)
        if key not in _TERMINAL_CACHE:
            _TERMINAL_CACHE[key] = self._dare(*self._node_model(k, h))[0]
        return _TERMINAL_CACHE[key], self.terminal_set_data()

    def horizon(self, t: float, x: np.ndarray) -> Horizon:
        h = self.step_at(t)
        P, (poly, gain) = self.terminal_data(t + self.N * h, h)
        self.problem = self._problem_for(poly.A.shape[0] if poly is not None else -1)
        self._terminal = (P, poly)
        self.terminal_gain = gain
        return super().horizon(t, x)

    def _cost_and_terminal(self, t_grid: np.ndarray) -> dict[str, np.ndarray | None]:
        P, poly = self._terminal
        G = np.broadcast_to(np.diag(np.sqrt(self.w_x)), (self.N, NX, NX)).copy()
        G[-1] = np.linalg.cholesky(P).T  # ‖G_N η‖² = ηᵀPη
        out: dict[str, np.ndarray | None] = {"G": G}
        if poly is not None:
            out["terminal_H"] = np.asarray(poly.A, float)
            out["terminal_h"] = np.asarray(poly.b, float)
        return out
