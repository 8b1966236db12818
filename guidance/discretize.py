"""First-order-hold discretisation of the time-normalised dynamics, eqs. (3.21)-(3.29).

Given a reference trajectory (x̄_k, ū_k, s̄) on N nodes of normalised time τ_k = (k-1)/(N-1),
the linearised dynamics (3.22) with FOH controls (3.24) are turned into the discrete-time
affine system (3.28)

    x_{k+1} = A_k x_k + B⁻_k u_k + B⁺_k u_{k+1} + S_k s + R_k .

The state-transition matrix (3.27) and the four integrals of (3.29) are integrated together with
the nonlinear state by the classical RK4 method, for **all N-1 intervals at once**: every array
carries the interval index as its leading axis, so one RK4 step advances every interval.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

#: f(x, u) -> ẋ, vectorised over leading axes (e.g. ``guidance.dynamics.dynamics``).
DynamicsFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: (x, u) -> (∂f/∂x, ∂f/∂u), vectorised over leading axes (``guidance.dynamics.jacobians``).
JacobiansFn = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Discretization:
    """Matrices of the discrete-time system (3.28) for the N-1 intervals.

    Attributes
    ----------
    A : ndarray, shape (N-1, nx, nx)
        A_k = φ(τ_{k+1}, τ_k), eq. (3.29).
    Bm, Bp : ndarray, shape (N-1, nx, nu)
        B⁻_k and B⁺_k, eq. (3.29).
    S : ndarray, shape (N-1, nx)
        S_k, the sensitivity of x_{k+1} to the dilation factor s, eq. (3.29).
    R : ndarray, shape (N-1, nx)
        R_k, the affine remainder, eq. (3.29).
    x_next : ndarray, shape (N-1, nx)
        The nonlinear state reached at τ_{k+1} from x̄_k under the FOH reference control
        (the integral of (3.21)); ``x_next - x̄_{k+1}`` is the dynamics defect.
    """

    A: np.ndarray
    Bm: np.ndarray
    Bp: np.ndarray
    S: np.ndarray
    R: np.ndarray
    x_next: np.ndarray

    def defect(self, x_ref: np.ndarray) -> np.ndarray:
        """Nonlinear defect x(τ_{k+1}) - x̄_{k+1}, shape (N-1, nx)."""
        return self.x_next - np.asarray(x_ref)[1:]


def foh_discretize(
    x_ref: np.ndarray,
    u_ref: np.ndarray,
    s_ref: float,
    f: DynamicsFn,
    jac: JacobiansFn,
    substeps: int = 4,
) -> Discretization:
    """Discretise ``x' = s f(x, u)`` with FOH controls about a reference, eqs. (3.21)-(3.29).

    On each interval, starting from x̄_k, the following are integrated in normalised time τ
    (RK4, ``substeps`` steps per interval, all intervals at once):

    * the nonlinear state, x' = s̄ f(x, ū(τ))                          eq. (3.21)
    * the state-transition matrix, φ' = A(τ) φ, φ(τ_k) = I            eq. (3.27)
    * ∫ φ⁻¹ λ⁻ B,  ∫ φ⁻¹ λ⁺ B,  ∫ φ⁻¹ S,  ∫ φ⁻¹ R                     eq. (3.29)

    with A = s̄ ∂f/∂x, B = s̄ ∂f/∂u, S = f and R = -A x - B ū evaluated along the
    integrated state (eq. 3.23). The integrals are finally left-multiplied by A_k = φ(τ_{k+1}).

    Parameters
    ----------
    x_ref : ndarray, shape (N, nx)
        Reference states at the nodes.
    u_ref : ndarray, shape (N, nu)
        Reference controls at the nodes (FOH between them, eq. 3.24).
    s_ref : float
        Reference dilation factor s̄ = t_f - t_0 (τ runs over [0, 1]).
    f, jac : callables
        Dynamics and its Jacobians, vectorised over a leading axis.
    substeps : int
        RK4 steps per interval.

    Returns
    -------
    Discretization
    """
    x_ref = np.asarray(x_ref, dtype=float)
    u_ref = np.asarray(u_ref, dtype=float)
    n_nodes, nx = x_ref.shape
    nu = u_ref.shape[1]
    K = n_nodes - 1
    u0, u1 = u_ref[:-1], u_ref[1:]
    s = float(s_ref)
    eye = np.broadcast_to(np.eye(nx), (K, nx, nx))

    def rates(sigma: float, x, phi):
        """Derivatives w.r.t. τ at interval fraction ``sigma`` ∈ [0, 1]."""
        lam_m, lam_p = 1.0 - sigma, sigma  # λ⁻, λ⁺ of eq. (3.25)
        u = lam_m * u0 + lam_p * u1
        fx = f(x, u)
        a_c, b_c = jac(x, u)
        a = s * a_c
        b = s * b_c
        r = -np.einsum("kij,kj->ki", a, x) - np.einsum("kij,kj->ki", b, u)
        # φ⁻¹ [λ⁻B, λ⁺B, S, R] in one batched solve
        rhs = np.concatenate([lam_m * b, lam_p * b, fx[..., None], r[..., None]], axis=-1)
        integrand = np.linalg.solve(phi, rhs)
        return s * fx, a @ phi, integrand

    h = 1.0 / (K * substeps)  # step in τ
    x = x_ref[:-1].copy()
    phi = eye.copy()
    acc = np.zeros((K, nx, 2 * nu + 2))
    for i in range(substeps):
        sig0 = i / substeps
        dsig = 1.0 / substeps
        k1 = rates(sig0, x, phi)
        k2 = rates(sig0 + 0.5 * dsig, x + 0.5 * h * k1[0], phi + 0.5 * h * k1[1])
        k3 = rates(sig0 + 0.5 * dsig, x + 0.5 * h * k2[0], phi + 0.5 * h * k2[1])
        k4 = rates(sig0 + dsig, x + h * k3[0], phi + h * k3[1])
        x = x + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        phi = phi + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
        acc = acc + h / 6.0 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])

    out = phi @ acc  # A_k ∫ φ⁻¹ (...) dτ, eq. (3.29)
    return Discretization(
        A=phi,
        Bm=out[..., :nu],
        Bp=out[..., nu : 2 * nu],
        S=out[..., 2 * nu],
        R=out[..., 2 * nu + 1],
        x_next=x,
    )
