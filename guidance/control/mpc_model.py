"""The LTV error dynamics of the MPC horizon: linearised about the reference and discretised.

On the grid t_i = t_0 + i h (i = 0..N) along the reference (x̄(t), ū(t)) the error dynamics of
(3.87)/(3.88) are η_{i+1} = A_i η_i + B⁻_i ξ_i + B⁺_i ξ_{i+1} + c_i, by one of

- ``"euler"`` (the thesis, §3.6): forward Euler of the linearisation (3.22) at the grid point,
  A_i = I + h ∂f/∂x(x̄_i, ū_i), B⁻_i = h ∂f/∂u(x̄_i, ū_i), B⁺_i = 0, c_i = 0 (the controls are held
  over a step);
- ``"foh"``: the exact first-order-hold discretisation of the planner, eqs. (3.27)-(3.29)
  (:func:`guidance.discretize.foh_discretize`, RK4 along the reference), with the controls linear
  between grid points; c_i = x(t_{i+1}; x̄_i) − x̄_{i+1} is the defect of the linear interpolation
  of ū against the reference's own FOH (zero unless a plan node falls inside a step).

:func:`extend_reference` continues a plan past its final time as a steady descent (hover thrust),
so that a horizon reaching beyond t_f keeps its structure (the reference still satisfies the
dynamics; the controllers shrink the step near t_f, so only short horizons reach past it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.discretize import foh_discretize
from guidance.dynamics import dynamics, jacobians
from guidance.params import ModelParams


@dataclass(frozen=True)
class HorizonModel:
    """x̄_i (N+1, 13), ū_i (N+1, 6) and the matrices of the error dynamics (N intervals)."""

    x_ref: np.ndarray
    u_ref: np.ndarray
    A: np.ndarray
    Bm: np.ndarray
    Bp: np.ndarray
    c: np.ndarray


def horizon_model(x_ref: np.ndarray, u_ref: np.ndarray, h: float, p: ModelParams,
                  method: str = "foh", substeps: int = 2, x_lin: np.ndarray | None = None,
                  u_lin: np.ndarray | None = None) -> HorizonModel:
    """Error dynamics about the reference samples ``x_ref``, ``u_ref`` on a grid of step ``h``.

    The dynamics are linearised about (``x_lin``, ``u_lin``) when given (e.g. the previous MPC
    solution, shifted to this grid: a real-time iteration), else about the reference itself.
    The error coordinates stay η = x − x̄, ξ = u − ū: with x̂, û the linearisation point,

        η_{i+1} = A_i η_i + B⁻_i ξ_i + B⁺_i ξ_{i+1} + c_i,
        c_i = F_i(x̂_i, û) − x̄_{i+1} − A_i (x̂_i − x̄_i) − B⁻_i (û_i − ū_i) − B⁺_i (û_{i+1} − ū_{i+1}),

    with A, B the Jacobians of the step map F_i at (x̂, û) (FOH: the nonlinear state reached
    from x̂_i under the FOH of û; Euler: x̂_i + h f(x̂_i, û_i), taken relative to the reference's
    own Euler step so that c = 0 at x̂ = x̄ as in the thesis). The linearisation along the
    reference is exact for small errors only: from the thesis (4.4) entry its prediction of a
    5 s horizon lands 1.4 m lower than the nonlinear model does (docs/mpc).

    Parameters
    ----------
    x_ref, u_ref : (N+1, 13), (N+1, 6) reference at t_0 … t_N
    h : step, s
    p : ModelParams
    method : ``"foh"`` or ``"euler"`` (module docstring)
    substeps : RK4 steps per interval of the FOH discretisation
    x_lin, u_lin : (N+1, 13), (N+1, 6) linearisation point, or None (the reference)

    Returns
    -------
    HorizonModel
    """
    x_ref = np.asarray(x_ref, float)
    u_ref = np.asarray(u_ref, float)
    about = x_lin is not None
    x_hat = np.asarray(x_lin, float) if about else x_ref
    u_hat = np.asarray(u_lin, float) if about else u_ref
    n = x_ref.shape[0] - 1
    if method == "euler":
        a_c, b_c = jacobians(x_hat[:-1], u_hat[:-1], p)
        A = np.eye(x_ref.shape[1]) + h * a_c
        Bm = h * b_c
        c = np.zeros((n, x_ref.shape[1]))
        if about:
            step = x_hat[:-1] + h * dynamics(x_hat[:-1], u_hat[:-1], p)
            step_ref = x_ref[:-1] + h * dynamics(x_ref[:-1], u_ref[:-1], p)
            c = (step - step_ref - np.einsum("nij,nj->ni", A, x_hat[:-1] - x_ref[:-1])
                 - np.einsum("nij,nj->ni", Bm, u_hat[:-1] - u_ref[:-1]))
        return HorizonModel(x_ref, u_ref, A, Bm, np.zeros_like(Bm), c)
    if method != "foh":
        raise ValueError(f"unknown discretisation {method!r}")
    disc = foh_discretize(x_hat, u_hat, n * h, lambda x, u: dynamics(x, u, p),
                          lambda x, u: jacobians(x, u, p), substeps=substeps)
    c = disc.x_next - x_ref[1:]
    if about:
        du = u_hat - u_ref
        c = c - (np.einsum("nij,nj->ni", disc.A, x_hat[:-1] - x_ref[:-1])
                 + np.einsum("nij,nj->ni", disc.Bm, du[:-1])
                 + np.einsum("nij,nj->ni", disc.Bp, du[1:]))
    return HorizonModel(x_ref, u_ref, disc.A, disc.Bm, disc.Bp, c)


def extend_reference(t: np.ndarray, x: np.ndarray, u: np.ndarray, duration: float, step: float,
                     p: ModelParams, jump_s: float = 1e-3
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plan nodes followed by nodes every ``step`` over ``duration`` past t_f: a steady descent.

    Past t_f the reference keeps the terminal position rate r̄(t) = r̄_f + v̄_f (t − t_f) and
    velocity v̄_f, upright (Θ = 0) with ω = 0, under the thrust that cancels gravity, F_B = −m g
    (as a vector in I = B for Θ = 0), with no torque; the mass follows the hover burn of (3.5),
    ṁ = −α m g − β with g = ‖g‖: m(τ) = (m_f + β/(α g)) e^{−α g τ} − β/(α g). The drag of the
    terminal velocity is left out (the feedback takes it). The first added node comes
    ``jump_s`` (1 ms) after t_f, so the reference thrust steps down to hover at t_f and the
    reference integrated between nodes stays the steady descent: a vehicle still braking at t_f
    (about twice its weight at the end of the thesis plan, which the throttle-rate limit (3.17)
    cannot unwind in less than seconds) is asked to descend, not to climb; the MPC's error
    dynamics carry the step as a defect (c_i of :func:`horizon_model`).

    Returns
    -------
    t, x, u : the extended node arrays (the plan's nodes first, unchanged)
    """
    n_ext = max(1, int(np.ceil(duration / step - 1e-9)))
    tau = jump_s + step * np.arange(n_ext)
    x_f = np.asarray(x[-1], float)
    g = float(np.linalg.norm(p.g))
    k = p.alpha * g
    c = p.beta / k if k > 0.0 else 0.0
    mass = (x_f[0] + c) * np.exp(-k * tau) - c if k > 0.0 else x_f[0] - p.beta * tau
    x_ext = np.zeros((n_ext, x_f.size))
    x_ext[:, 0] = mass
    x_ext[:, 1:4] = x_f[1:4] + tau[:, None] * x_f[4:7]
    x_ext[:, 4:7] = x_f[4:7]
    u_ext = np.zeros((n_ext, np.asarray(u).shape[1]))
    u_ext[:, 0:3] = -mass[:, None] * np.asarray(p.g, float)[None, :]
    return (np.concatenate([t, t[-1] + tau]), np.vstack([x, x_ext]), np.vstack([u, u_ext]))
