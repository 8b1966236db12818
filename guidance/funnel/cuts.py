"""Decay cuts: the decay condition (3.43) at boundary points, linearised into rows of the SDP (3.77).

The sector bound of the multipliers (3.67) charges every boundary point with the worst direction
of the channel term; the decay check (:mod:`guidance.funnel.decay`) shows where the nonlinear
model actually breaks (3.43). A cut asks the funnel to keep (3.43) at such a point. With the
direction p = Q̂(t)⁻¹ η̂ of a boundary point (V = pᵀ Q̂(t) p = 1) held fixed, the point of the new
funnel is η̂ = Q̂(t) p, ξ̂ = Ŷ(t) p, and (3.43) with V̇ from (3.48) reads

    h(Q̂, Ŷ) = 2 pᵀ η̂̇(Q̂(t) p, Ŷ(t) p) - pᵀ Q̂̇ p + α pᵀ Q̂(t) p ≤ 0,

η̂̇ the scaled error rate on the nonlinear model (3.37). Linearised about the current funnel
(Q̂₀, Ŷ₀), with Â, B̂ the scaled Jacobians at the point (x̄ + η, ū + ξ) itself,

    h ≈ h₀ + ⟨G, Q̂(t) - Q̂₀(t)⟩ + ⟨H, Ŷ(t) - Ŷ₀(t)⟩ - ⟨p pᵀ, Q̂̇ - Q̂̇₀⟩,
    G = Âᵀp pᵀ + p pᵀÂ + α p pᵀ,   H = 2 B̂ᵀ p pᵀ,

linear in the node variables of the point's interval (Q̂(t), Ŷ(t) linear between the nodes,
Q̂̇ = (Q̂_k - Q̂_i)/Δt). The cut is that linearisation ≤ -δ (``CUT_MARGIN``). The γ = 0 LMIs
(3.77) stay: they hold the linear part at every point, the cuts add the nonlinear remainder where
it was found. Cut, solve, check again: a cutting-plane loop (:func:`guidance.funnel.synthesis`,
validity ``"cuts"``), evidence by sampling like the decay check itself, not a proof.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from guidance.dynamics import jacobians
from guidance.funnel.decay import closed_loop_points, lyapunov_rate
from guidance.funnel.lmi import FunnelSDP, svec_indices
from guidance.funnel.reference import DenseReference
from guidance.funnel.scaling import Scaling
from guidance.params import ModelParams

#: Required decay margin δ of a cut, 1/s: the linearisation must keep V̇ + αV ≤ -δ.
CUT_MARGIN = 0.05
#: Cuts per node window and round: the worst boundary samples with V̇ + αV > -δ.
CUT_TOP = 10
#: A cut whose slack at the latest funnel exceeds this (1/s) is dropped from the pool.
CUT_PRUNE = 0.1
#: Margin (1/s) by which a round's check on new samples must meet (3.43) to end the loop.
CUT_STOP = 0.01
#: Rounds of the cutting-plane loop at most.
CUT_ROUNDS = 60


def decay_cuts(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray, scaling: Scaling,
               mask: np.ndarray, p: ModelParams, alpha: float, tt: np.ndarray, ss: np.ndarray,
               sdp: FunnelSDP, margin: float = CUT_MARGIN) -> tuple[sp.csr_matrix, np.ndarray]:
    """Rows A_c z ≤ b_c of the linearised decay condition (3.43) at boundary points (module
    docstring).

    Parameters
    ----------
    ref : dense reference;  Q_hat, Y_hat : (N, 13, 13), (N, nu, 13) scaled funnel (the
        linearisation point);  scaling, mask, p : as in
        :func:`~guidance.funnel.decay.boundary_vdot`;  alpha : decay rate of (3.43)
    tt : (M,) times;  ss : (M, 13) unit directions of the points (η = F(t) s, V = 1)
    sdp : the SDP whose variables z the rows act on (its ``q_idx``, ``y_idx``)
    margin : δ, 1/s

    Returns
    -------
    A_c : (M, sdp.nvar) sparse;  b_c : (M,)
    """
    n = Q_hat.shape[-1]
    pts, eta_dot, k, dt, q_dot = closed_loop_points(ref, Q_hat, Y_hat, scaling, mask, p, tt, ss)
    h = lyapunov_rate(pts.p_eta_h, eta_dot, q_dot) + alpha
    dt = dt[:, 0, 0]
    lam = (tt - ref.t_nodes[k]) / dt
    A, B = jacobians(ref.x(tt) + pts.eta, ref.u(tt) + pts.xi, p)
    Ah = scaling.a_to_scaled(A)
    Bh = scaling.b_to_scaled(B)[:, :, mask]
    pv = pts.p_eta_h
    PP = np.einsum("ma,mb->mab", pv, pv)
    gq = np.einsum("mab,ma->mb", Ah, pv)  # Âᵀ p
    G = np.einsum("ma,mb->mab", gq, pv)
    G = G + np.swapaxes(G, -1, -2) + alpha * PP
    H = 2.0 * np.einsum("mab,ma,mc->mbc", Bh, pv, pv)  # 2 B̂ᵀ p pᵀ
    ii, jj, _ = svec_indices(n)
    off = (ii != jj).astype(float)

    def q_coef(M):  # ⟨Q̂, M⟩ per variable of Q̂ (entry (i, j) stands for both triangles)
        return M[:, ii, jj] + off * M[:, jj, ii]

    l1, lm = lam[:, None, None], (1.0 - lam)[:, None, None]
    pd = PP / dt[:, None, None]
    blocks = ((q_coef(lm * G + pd), sdp.q_idx[k]), (q_coef(l1 * G - pd), sdp.q_idx[k + 1]),
              ((lm * H).reshape(len(tt), -1), sdp.y_idx[k]),
              ((l1 * H).reshape(len(tt), -1), sdp.y_idx[k + 1]))
    rows = np.arange(len(tt))
    A_c = sp.csr_matrix((np.concatenate([b.ravel() for b, _ in blocks]),
                         (np.concatenate([np.repeat(rows, b.shape[1]) for b, _ in blocks]),
                          np.concatenate([c.ravel() for _, c in blocks]))),
                        shape=(len(tt), sdp.nvar))
    return A_c, A_c @ sdp.node_vector(Q_hat, Y_hat) - h - margin

