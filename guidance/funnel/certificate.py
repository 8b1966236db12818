"""Independent numerical check of a funnel solution: every LMI of (3.77)/(3.86) re-assembled
from (Q̂, Ŷ, ν, τ, γ) with plain matrix algebra (not from the solver's conic data) and its extreme
eigenvalue computed.

Each matrix S that must be ⪰ 0 (or -S for ⪯ 0) is rescaled by its spectral norm; the margin of
the constraint is λ_min(S)/||S||₂. The funnel passes when the worst margin is ≥ -tol (1e-7).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from guidance.dynamics import V
from guidance.funnel.lmi import SDPSolution
from guidance.funnel.multipliers import Multipliers, gamma_scales


@dataclass(frozen=True)
class Certificate:
    """Outcome of :func:`check_certificate`.

    Attributes
    ----------
    worst_margin : min over all constraints of λ_min(S)/||S||₂
    worst_constraint : name of the constraint attaining it
    passed : worst_margin ≥ -tol
    margins : dict name -> margin (every constraint)
    """

    worst_margin: float
    worst_constraint: str
    passed: bool
    margins: dict


def _margin(S: np.ndarray) -> float:
    if S.shape == (1, 1):  # a scalar condition, already relative (the coupling of γ)
        return float(S[0, 0])
    S = 0.5 * (S + S.T)
    w = np.linalg.eigvalsh(S)
    scale = max(abs(w[0]), abs(w[-1]), 1e-300)
    return float(w[0] / scale)


def lmi_matrices(t, sol: SDPSolution, gamma, A, B, R_max, q_bound, mult: Multipliers | None,
                 alpha: float, disturbance: np.ndarray | None = None,
                 lambda_w: float = 0.01,
                 speed_bound: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Every constraint matrix S (to be ⪰ 0) of the funnel SDP at a solution, scaled units.

    The invariance LMIs (3.77) with the multiplier structure of :mod:`guidance.funnel.lmi`, and
    for every interval and input group the coupling 1 - τ_g Σ_o ρ_og²/ν_o ≥ 0 (a 1×1 matrix):
    together they imply F - Q̇ + Σ_o ν_o E_o E_oᵀ + Σ_g c_g G_gᵀ G_g ⪯ 0 with
    c_g = Σ_{o∋g} γ_o²/ν_o, the S-procedure condition of (3.53) with one multiplier per output
    group; and every ν_o ≥ 0 (``nu{o}@int{j}``: 1 if ν_o ≥ 0, else ν_o, a 1×1 matrix).

    Parameters
    ----------
    t : (N,);  sol : SDPSolution (Q, Y, ν, τ);  gamma : (N, n_o) node Lipschitz constants
    A, B : node Jacobians (scaled);  R_max, q_bound : feasibility bounds (scaled)
    mult : multiplier structure on the active inputs (None: channel-free);  alpha : decay rate
    disturbance, lambda_w : robust condition (3.86)
    speed_bound : (N, 3, 3) scaled speed bounds of the velocity block, or None

    Returns
    -------
    dict name -> S
    """
    Q, Y = sol.Q, sol.Y
    N, n = Q.shape[0], Q.shape[1]
    if mult is None:
        E, L_all, row_group, pairs = (), np.zeros((0, n + Y.shape[1])), np.zeros(0, int), ()
    else:
        E, L_all, row_group, pairs = mult.E, mult.L_all, mult.input_rows, mult.pairs
    L_x, L_u = L_all[:, :n], L_all[:, n:]
    r = L_x.shape[0]
    gamma = np.asarray(gamma, float).reshape(N, -1)
    if mult is not None:
        gbar, rho = gamma_scales(gamma, mult)
    a_eff = alpha + (lambda_w if disturbance is not None else 0.0)
    c_w = disturbance @ disturbance.T / lambda_w if disturbance is not None else np.zeros((n, n))
    out = {}

    def F(i, j):  # F_ij of (3.78): Q_i with A_j, B_j
        BY = B[j] @ Y[i]
        return Q[i] @ A[j].T + A[j] @ Q[i] + BY + BY.T + a_eff * Q[i]

    def G(i):
        return L_x @ Q[i] + L_u @ Y[i]

    for j in range(N - 1):
        i, k = j, j + 1
        qd = (Q[k] - Q[i]) / (t[k] - t[i])
        ee = sum((sol.nu[j, o] * Eo @ Eo.T for o, Eo in enumerate(E)), np.zeros((n, n)))
        T = np.diag(sol.tau[j][row_group]) if r else np.zeros((0, 0))
        Gs = gbar[j][row_group][:, None] if r else 1.0
        for name, tl, g, f in (
            (f"node{i}@int{j}", F(i, i) - qd + ee + c_w, Gs * G(i), 1.0),
            (f"node{k}@int{j}", F(k, k) - qd + ee + c_w, Gs * G(k), 1.0),
            (f"cross@int{j}", F(i, k) + F(k, i) - 2 * qd + 2 * ee + 2 * c_w,
             Gs * (G(i) + G(k)), 2.0),
        ):
            Lm = np.zeros((n + r, n + r))
            Lm[:n, :n] = tl
            Lm[n:, :n] = g
            Lm[:n, n:] = g.T
            Lm[n:, n:] = -f * T
            out[name] = -Lm
        for o in range(len(E)):  # multipliers are nonnegative (the S-procedure's λ ≥ 0)
            out[f"nu{o}@int{j}"] = np.array([[1.0 if sol.nu[j, o] >= 0.0 else sol.nu[j, o]]])
        for g_ in range(len(mult.L) if mult is not None else 0):
            c_g = sum(rho[j, k] ** 2 / sol.nu[j, o] if sol.nu[j, o] > 0 else math.inf
                      for k, (o, gg) in enumerate(pairs) if gg == g_ and rho[j, k] > 0)
            out[f"coupling{g_}@int{j}"] = np.array([[1.0 - sol.tau[j, g_] * c_g
                                                     if c_g < math.inf else -math.inf]])
    for i in range(N):
        out[f"Qbound{i}"] = q_bound[i] - Q[i]
        m = Y.shape[1]
        S = np.zeros((n + m, n + m))
        S[:n, :n] = Q[i]
        S[n:, :n] = Y[i]
        S[:n, n:] = Y[i].T
        S[n:, n:] = R_max[i]
        out[f"input{i}"] = S
        out[f"Qpos{i}"] = Q[i]
        if speed_bound is not None:
            out[f"speed{i}"] = speed_bound[i] - Q[i][V, V]
    return out


def check_certificate(matrices: dict[str, np.ndarray], tol: float = 1e-7) -> Certificate:
    """Worst rescaled minimum eigenvalue over all constraint matrices (each must be ⪰ 0)."""
    margins = {name: _margin(S) for name, S in matrices.items()}
    worst = min(margins, key=margins.get)
    return Certificate(worst_margin=margins[worst], worst_constraint=worst,
                       passed=margins[worst] >= -tol, margins=margins)
