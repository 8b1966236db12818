"""The decay condition (3.43) on the funnel boundary, checked on the nonlinear model by sampling.

The LMIs (3.77) impose V̇ ≤ -αV, eq. (3.48), for the difference dynamics (3.40) with a channel
term bounded by the Lipschitz estimates γ. This module checks the condition itself, without the
multiplier relaxation: at points η of the boundary V = ηᵀQ⁻¹η = 1 with the funnel's feedback
ξ = K η,

    V̇ = 2 ηᵀ Q⁻¹ η̇ - ηᵀ Q⁻¹ Q̇ Q⁻¹ η,   η̇ = f(x̄ + η, ū + ξ) - f(x̄, ū)   (nonlinear, (3.37)),

with Q(t), Y(t) linear between nodes (Q̇ of the interval). The 1-level set is invariant where
V̇ ≤ 0 on it, and (3.43) holds there where V̇ + α ≤ 0. The check samples each node's window as
the γ estimate does (:mod:`guidance.funnel.lipschitz`) and searches on from the worst sample of
every node; a positive maximum is a point where the trajectory through it leaves the funnel
(:mod:`pdgsim.studies.funnel_decay` flies from there). Like the sampled γ (3.72) it is evidence, not a
proof, and on the boundary only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.dynamics import dynamics
from guidance.funnel.lipschitz import (
    funnel_points,
    node_windows,
    remainder,
    sample_times,
    sphere_search,
)
from guidance.funnel.reference import DenseReference
from guidance.funnel.scaling import Scaling
from guidance.params import ModelParams


@dataclass(frozen=True)
class DecayCheck:
    """Result of :func:`decay_check`.

    Attributes
    ----------
    vdot : (N,) largest V̇ found on the boundary in each node's window (invariance: ≤ 0)
    t_worst : (N,) time of it;  s_worst : (N, 13) its unit direction, η = F(t) s scaled
    (:func:`~guidance.funnel.lipschitz.funnel_points`)
    alpha : decay rate of (3.43);  samples : sample count (before the local search)
    """

    vdot: np.ndarray
    t_worst: np.ndarray
    s_worst: np.ndarray
    alpha: float
    samples: int

    @property
    def worst_vdot(self) -> float:
        """Largest V̇ on the boundary."""
        return float(self.vdot.max())

    @property
    def worst_decay(self) -> float:
        """Largest V̇ + αV on the boundary, eq. (3.43) (≤ 0 where it holds)."""
        return self.worst_vdot + self.alpha

    @property
    def invariant(self) -> bool:
        """V̇ ≤ 0 at every boundary point found (no trajectory through them leaves the funnel)."""
        return self.worst_vdot <= 0.0


def closed_loop_points(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray,
                       scaling: Scaling, mask: np.ndarray, p: ModelParams, tt: np.ndarray,
                       ss: np.ndarray):
    """The funnel points η = F(t) s (:func:`~guidance.funnel.lipschitz.funnel_points`) at times
    ``tt`` and, on the nonlinear model under the law u = ū + K(t)(x − x̄), their scaled error
    rate η̂̇; with the interval index k of every time, its length Δt (M, 1, 1) and Q̂̇ of the
    interval (Q̂ linear between nodes).

    Returns
    -------
    (pts, eta_dot_h, k, dt, q_dot) : :func:`~guidance.funnel.lipschitz.funnel_points`' result,
    (M, 13), (M,), (M, 1, 1), (M, 13, 13)
    """
    t_nodes = ref.t_nodes
    pts = funnel_points(ref, Q_hat, Y_hat, scaling, mask, tt, ss)
    xr, ur = ref.x(tt), ref.u(tt)
    eta_dot_h = (dynamics(xr + pts.eta, ur + pts.xi, p) - dynamics(xr, ur, p)) / scaling.sx
    k = np.clip(np.searchsorted(t_nodes, tt, side="right") - 1, 0, len(t_nodes) - 2)
    dt = np.diff(t_nodes)[k, None, None]
    return pts, eta_dot_h, k, dt, (Q_hat[k + 1] - Q_hat[k]) / dt


def boundary_vdot(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray, scaling: Scaling,
                  mask: np.ndarray, p: ModelParams, tt: np.ndarray,
                  ss: np.ndarray) -> np.ndarray:
    """V̇ at the funnel points η = F(t) s, on the nonlinear model (module docstring).

    Parameters
    ----------
    ref : dense reference;  Q_hat, Y_hat : (N, 13, 13), (N, nu, 13) scaled funnel
    scaling : state/input scaling;  mask : (6,) the inputs the funnel controls
    p : model parameters;  tt : (M,) times;  ss : (M, 13) unit directions (V = |s|²)

    Returns
    -------
    (M,) V̇ = dV/dt along the closed loop u = ū + K(t)(x - x̄), 1/s
    """
    pts, eta_dot, _, _, q_dot = closed_loop_points(ref, Q_hat, Y_hat, scaling, mask, p, tt, ss)
    return lyapunov_rate(pts.p_eta_h, eta_dot, q_dot)


def lyapunov_rate(g: np.ndarray, eta_dot: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """V̇ = 2 gᵀ η̇ - gᵀ Q̂̇ g with g = Q̂⁻¹ η̂ (eq. (3.48) before the LMI relaxation).

    Parameters
    ----------
    g : (M, 13);  eta_dot : (M, 13) scaled error rate;  q_dot : (M, 13, 13) Q̂̇

    Returns
    -------
    (M,)
    """
    return 2.0 * np.einsum("mi,mi->m", g, eta_dot) - np.einsum("mi,mij,mj->m", g, q_dot, g)


def decay_check(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray, scaling: Scaling,
                p: ModelParams, alpha: float, samples_per_node: int, rng: np.random.Generator,
                input_mask: np.ndarray | None = None, search_rounds: int = 12, seeds: int = 4,
                chunk: int = 20000) -> DecayCheck:
    """Largest V̇ on the funnel boundary per node window, by sampling and local search.

    The result is a lower bound of the true maximum: on the γ = 0 funnel of the thesis case,
    seeds 0-2 give +0.79 to +0.87 1/s for the largest V̇, on the funnel of
    ``validity = "decay"`` -0.062 to -0.068. The worst points tend to lie just before a node
    time, where Q̇ of the interval ends (Q(t) is linear between nodes).

    Parameters
    ----------
    ref : dense reference;  Q_hat, Y_hat : (N, 13, 13), (N, nu, 13) scaled funnel
    scaling : state/input scaling;  p : model parameters;  alpha : decay rate α of (3.43)
    samples_per_node : boundary samples per node;  rng : seeded generator
    input_mask : (6,) bool, the inputs the funnel controls (default all)
    search_rounds : rounds of :func:`~guidance.funnel.lipschitz.sphere_search` from the
        ``seeds`` worst samples of every node

    Returns
    -------
    DecayCheck
    """
    t_nodes = ref.t_nodes
    N, n = Q_hat.shape[0], Q_hat.shape[1]
    mask = np.ones(6, bool) if input_mask is None else np.asarray(input_mask, bool)

    def vdot(tt: np.ndarray, ss: np.ndarray, _seed=None) -> np.ndarray:
        return boundary_vdot(ref, Q_hat, Y_hat, scaling, mask, p, tt, ss)

    ts = sample_times(t_nodes, samples_per_node, rng).ravel()
    s = rng.standard_normal((len(ts), n))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    vd = np.concatenate([vdot(ts[a:a + chunk], s[a:a + chunk]) for a in range(0, len(ts), chunk)])
    vd = vd.reshape(N, samples_per_node)
    k = min(seeds, samples_per_node)
    top = np.argsort(vd, axis=1)[:, -k:]  # (N, k) the k worst samples of every node
    best = (np.arange(N)[:, None] * samples_per_node + top).ravel()
    lo, hi = (np.repeat(w, k) for w in node_windows(t_nodes))
    value, t_w, s_w = sphere_search(vdot, vd.ravel()[best], ts[best], s[best], lo, hi,
                                    search_rounds, rng)
    j = value.reshape(N, k).argmax(axis=1) + np.arange(N) * k  # the best seed of every node
    return DecayCheck(vdot=value[j], t_worst=t_w[j], s_worst=s_w[j], alpha=float(alpha),
                      samples=len(ts))


#: State groups of :func:`remainder_split`: (name, rows).
GROUPS = (("m", slice(0, 1)), ("r", slice(1, 4)), ("v", slice(4, 7)), ("Θ", slice(7, 10)),
          ("ω", slice(10, 13)))


def remainder_split(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray,
                    scaling: Scaling, mask: np.ndarray, p: ModelParams, A: np.ndarray,
                    B: np.ndarray, tt: np.ndarray, ss: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Which channel breaks the decay: V̇ at the funnel points split into the linear closed
    loop's part and the nonlinear remainder's, per state group (:data:`GROUPS`).

    With r = f(x̄ + η, ū + ξ) - f(x̄, ū) - A(t) η - B(t) ξ, the remainder the channels of
    (3.40) carry (A, B interpolated between the node Jacobians, as the LMIs use them),

        V̇ = [2 pᵀ (A η + B ξ) - pᵀ Q̂̇ p] + Σ_groups 2 p_gᵀ r_g,   p = Q̂⁻¹ η (scaled),

    so the group whose term is positive and large is the channel whose sector bound matters.

    Parameters
    ----------
    ref, Q_hat, Y_hat, scaling, mask, p : as :func:`boundary_vdot`
    A, B : (N, 13, 13), (N, 13, 6) physical node Jacobians of the reference
    tt : (M,) times;  ss : (M, 13) unit directions (e.g. ``DecayCheck.t_worst, s_worst``)

    Returns
    -------
    (linear (M,), remainder (M, 5)) in 1/s, the columns in the order of :data:`GROUPS`
    """
    pts, eta_dot, _, _, q_dot = closed_loop_points(ref, Q_hat, Y_hat, scaling, mask, p, tt, ss)
    r = remainder(ref, A, B, p, tt, pts.eta, pts.xi) / scaling.sx
    g = pts.p_eta_h
    linear = (2.0 * np.einsum("mi,mi->m", g, eta_dot - r)
              - np.einsum("mi,mij,mj->m", g, q_dot, g))
    return linear, np.column_stack([2.0 * np.einsum("mi,mi->m", g[:, sl], r[:, sl])
                                    for _, sl in GROUPS])


def boundary_state(ref: DenseReference, Q_hat: np.ndarray, Y_hat: np.ndarray, scaling: Scaling,
                   mask: np.ndarray, t: float, s: np.ndarray) -> np.ndarray:
    """The state x̄(t) + η on the funnel boundary in direction s (a start for a flight)."""
    s = np.asarray(s, float) / np.linalg.norm(s)
    pts = funnel_points(ref, Q_hat, Y_hat, scaling, mask, np.array([t]), s[None])
    return ref.x(np.array([t]))[0] + pts.eta[0]
