"""Independent numerical check of a funnel solution: every LMI of (3.77)/(3.86) re-assembled
from (Q̂, Ŷ, ν, γ) with plain matrix algebra (not from the solver's conic data) and its extreme
eigenvalue computed.

Each matrix S that must be ⪰ 0 (or -S for ⪯ 0) is rescaled by its spectral norm; the margin of
the constraint is λ_min(S)/||S||₂. The funnel passes when the worst margin is ≥ -tol (1e-7).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.funnel.channels import ChannelMatrices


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
    S = 0.5 * (S + S.T)
    w = np.linalg.eigvalsh(S)
    scale = max(abs(w[0]), abs(w[-1]), 1e-300)
    return float(w[0] / scale)


def lmi_matrices(t, Q, Y, nu, gamma, A, B, R_max, q_bound, ch: ChannelMatrices, alpha: float,
                 L_u: np.ndarray | None = None, disturbance: np.ndarray | None = None,
                 lambda_w: float = 0.01) -> dict[str, np.ndarray]:
    """Every constraint matrix S (to be ⪰ 0) of the funnel SDP at a solution, scaled units.

    Parameters
    ----------
    t : (N,);  Q : (N, n, n);  Y : (N, m, n);  nu : (N-1,);  gamma : (N,)
    A, B : node Jacobians (scaled);  R_max, q_bound : feasibility bounds (scaled)
    ch : channel factors;  alpha : decay rate;  L_u : input part of L for the active inputs
    disturbance, lambda_w : robust condition (3.86)

    Returns
    -------
    dict name -> S
    """
    N, n = Q.shape[0], Q.shape[1]
    E_c, L_x = ch.E_c, ch.L_x
    L_u = ch.L_u if L_u is None else L_u
    r = L_x.shape[0]
    a_eff = alpha + (lambda_w if disturbance is not None else 0.0)
    c_w = disturbance @ disturbance.T / lambda_w if disturbance is not None else np.zeros((n, n))
    ee = E_c @ E_c.T
    out = {}

    def F(i, j):  # F_ij of (3.78): Q_i with A_j, B_j
        BY = B[j] @ Y[i]
        return Q[i] @ A[j].T + A[j] @ Q[i] + BY + BY.T + a_eff * Q[i]

    def G(i):
        return L_x @ Q[i] + L_u @ Y[i]

    for j in range(N - 1):
        i, k = j, j + 1
        qd = (Q[k] - Q[i]) / (t[k] - t[i])
        for name, tl, g, f in (
            (f"node{i}@int{j}", F(i, i) - qd + nu[j] * ee + c_w, gamma[i] * G(i), 1.0),
            (f"node{k}@int{j}", F(k, k) - qd + nu[j] * ee + c_w, gamma[k] * G(k), 1.0),
            (f"cross@int{j}", F(i, k) + F(k, i) - 2 * qd + 2 * nu[j] * ee + 2 * c_w,
             gamma[i] * G(i) + gamma[k] * G(k), 2.0),
        ):
            Lm = np.zeros((n + r, n + r))
            Lm[:n, :n] = tl
            Lm[n:, :n] = g
            Lm[:n, n:] = g.T
            Lm[n:, n:] = -f * nu[j] * np.eye(r)
            out[name] = -Lm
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
    return out


def check_certificate(matrices: dict[str, np.ndarray], tol: float = 1e-7) -> Certificate:
    """Worst rescaled minimum eigenvalue over all constraint matrices (each must be ⪰ 0)."""
    margins = {name: _margin(S) for name, S in matrices.items()}
    worst = min(margins, key=margins.get)
    return Certificate(worst_margin=margins[worst], worst_constraint=worst,
                       passed=margins[worst] >= -tol, margins=margins)
