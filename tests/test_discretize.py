"""FOH discretisation, eqs. (3.27)-(3.29): exactness on LTI systems, finite differences,
vectorisation over intervals, RK4 convergence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from guidance.discretize import foh_discretize
from guidance.dynamics import dynamics, jacobians
from guidance.params import Environment, Vehicle, model_params

P = model_params(Vehicle(), Environment())


def _f(x, u):
    return dynamics(x, u, P)


def _jac(x, u):
    return jacobians(x, u, P)


def _reference(n=6, seed=1):
    """A smooth, non-trivial reference on n nodes (thesis vehicle, tilted, rotating, thrusting)."""
    rng = np.random.default_rng(seed)
    tau = np.linspace(0.0, 1.0, n)[:, None]
    x0 = np.array([40000.0, 100.0, -50.0, 300.0, -8.0, 3.0, -20.0, 0.05, -0.1, 0.02, 0.01, -0.02, 0.005])
    x = x0 + tau * np.array([-2000.0, -90.0, 40.0, -250.0, 6.0, -2.0, 15.0, -0.05, 0.12, -0.02, 0.0, 0.03, 0.0])
    x = x + 0.01 * rng.standard_normal(x.shape) * np.abs(x0 + 1.0)
    u = np.column_stack([
        rng.uniform(-5e4, 5e4, n), rng.uniform(-5e4, 5e4, n), rng.uniform(4e5, 8e5, n),
        rng.uniform(-5e3, 5e3, (n, 3)),
    ])
    return x, u, 12.0


def test_exact_for_lti_system():
    """For x' = s (F x + G u), FOH discretisation has a closed form via one matrix exponential."""
    rng = np.random.default_rng(0)
    nx, nu, n, s = 4, 2, 5, 3.0
    F = rng.standard_normal((nx, nx)) * 0.5
    G = rng.standard_normal((nx, nu))

    def f(x, u):
        return x @ F.T + u @ G.T

    def jac(x, u):
        k = x.shape[:-1]
        return np.broadcast_to(F, k + (nx, nx)), np.broadcast_to(G, k + (nx, nu))

    x = rng.standard_normal((n, nx))
    u = rng.standard_normal((n, nu))
    d = foh_discretize(x, u, s, f, jac, substeps=32)
    h = 1.0 / (n - 1)
    # u(σ) = u_k + σ (u_{k+1} - u_k), σ = τ / h: augment with w1 = u(σ), w2 = u_{k+1} - u_k
    def exact(s_):
        M = np.zeros((nx + 2 * nu, nx + 2 * nu))
        M[:nx, :nx] = s_ * F * h
        M[:nx, nx:nx + nu] = s_ * G * h
        M[nx:nx + nu, nx + nu:] = np.eye(nu)
        E = expm(M)
        ad, bw1, bw2 = E[:nx, :nx], E[:nx, nx:nx + nu], E[:nx, nx + nu:]
        # w1(0) = u_k, w2 = u_{k+1} - u_k  ->  x+ = Ad x + Bw1 u_k + Bw2 (u_{k+1} - u_k)
        return ad, bw1 - bw2, bw2

    Ad, Bm, Bp = exact(s)
    for k in range(n - 1):
        np.testing.assert_allclose(d.A[k], Ad, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(d.Bm[k], Bm, rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(d.Bp[k], Bp, rtol=1e-7, atol=1e-8)
        x_next = Ad @ x[k] + Bm @ u[k] + Bp @ u[k + 1]
        np.testing.assert_allclose(d.x_next[k], x_next, rtol=1e-7, atol=1e-8)
        # S = ∂x_{k+1}/∂s (central difference of the exact map); for LTI R = -S s
        ds = 1e-5
        (a1, m1, p1), (a2, m2, p2) = exact(s + ds), exact(s - ds)
        fd = ((a1 - a2) @ x[k] + (m1 - m2) @ u[k] + (p1 - p2) @ u[k + 1]) / (2 * ds)
        np.testing.assert_allclose(d.S[k], fd, rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(d.R[k], -d.S[k] * s, rtol=1e-6, atol=1e-8)


def test_remainder_is_the_integral_of_eq_3_29():
    """R_k = A_k ∫ φ⁻¹(τ, τ_k) R(τ) dτ (3.29) by a second method: scipy's DOP853 at tight
    tolerance on the forward form r' = A(τ) r + R(τ), r(τ_k) = 0, with x̄(τ) integrated alongside,
    A = s̄ ∂f/∂x, B = s̄ ∂f/∂u and R(τ) = F(z̄) - A x̄ - B ū - S s̄ = -A x̄ - B ū, the first-order
    Taylor remainder of (3.22) (F = s f is homogeneous in s, so S s̄ = F(z̄)). The implementation
    obtains R_k instead as what is left of x(τ_{k+1}) after the other terms of (3.28); the two
    agree only if A_k, B±_k, S_k and x(τ_{k+1}) are all right."""
    x, u, s = _reference(n=4)
    d = foh_discretize(x, u, s, _f, _jac, substeps=64)  # RK4 error ~1e-7 relative
    h = 1.0 / (len(x) - 1)
    for k in range(len(x) - 1):
        def rhs(tau, z, k=k):
            lam = (tau - k * h) / h
            ub = (1.0 - lam) * u[k] + lam * u[k + 1]
            xb, r = z[:13], z[13:]
            a_c, b_c = _jac(xb, ub)
            a, b = s * a_c, s * b_c
            return np.concatenate([s * _f(xb, ub), a @ r - a @ xb - b @ ub])

        sol = solve_ivp(rhs, (k * h, (k + 1) * h), np.concatenate([x[k], np.zeros(13)]),
                        method="DOP853", rtol=1e-12, atol=1e-9)
        assert sol.success
        x_end, r_end = sol.y[:13, -1], sol.y[13:, -1]
        scale = np.abs(r_end) + np.abs(x_end) * 1e-6 + 1e-9
        assert np.max(np.abs(d.R[k] - r_end) / scale) < 2e-6, k
        assert np.max(np.abs(d.x_next[k] - x_end) / (np.abs(x_end) + 1.0)) < 1e-7, k


def test_matrices_are_derivatives_of_the_propagation():
    """A_k, B±_k, S_k against central finite differences of the nonlinear interval map.

    Both sides carry the RK4 quadrature error (4th order); 16 steps make it < 1e-4 relative."""
    x, u, s = _reference(n=4)
    d = foh_discretize(x, u, s, _f, _jac, substeps=16)
    k = 1

    def x_next(xk, uk, uk1, sk):
        xs, us = x.copy(), u.copy()
        xs[k], us[k], us[k + 1] = xk, uk, uk1
        return foh_discretize(xs, us, sk, _f, _jac, substeps=16).x_next[k]

    xs = np.array([100.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1, 1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4])
    us = np.array([1e2, 1e2, 1e2, 10.0, 10.0, 10.0])
    for j in range(13):
        e = np.zeros(13)
        e[j] = xs[j]
        fd = (x_next(x[k] + e, u[k], u[k + 1], s) - x_next(x[k] - e, u[k], u[k + 1], s)) / (2 * xs[j])
        np.testing.assert_allclose(d.A[k][:, j], fd, rtol=1e-3, atol=1e-3 * np.max(np.abs(fd)) + 1e-12)
    for j in range(6):
        e = np.zeros(6)
        e[j] = us[j]
        fdm = (x_next(x[k], u[k] + e, u[k + 1], s) - x_next(x[k], u[k] - e, u[k + 1], s)) / (2 * us[j])
        fdp = (x_next(x[k], u[k], u[k + 1] + e, s) - x_next(x[k], u[k], u[k + 1] - e, s)) / (2 * us[j])
        np.testing.assert_allclose(d.Bm[k][:, j], fdm, rtol=1e-3, atol=1e-3 * np.max(np.abs(fdm)) + 1e-15)
        np.testing.assert_allclose(d.Bp[k][:, j], fdp, rtol=1e-3, atol=1e-3 * np.max(np.abs(fdp)) + 1e-15)
    ds = 1e-3
    fds = (x_next(x[k], u[k], u[k + 1], s + ds) - x_next(x[k], u[k], u[k + 1], s - ds)) / (2 * ds)
    np.testing.assert_allclose(d.S[k], fds, rtol=1e-3, atol=1e-3 * np.max(np.abs(fds)))


def test_all_intervals_at_once_equals_one_interval_at_a_time():
    x, u, s = _reference(n=7)
    d = foh_discretize(x, u, s, _f, _jac, substeps=3)
    h = s / (len(x) - 1)
    for k in range(len(x) - 1):
        # one interval alone is a 2-node problem with dilation h
        dk = foh_discretize(x[k:k + 2], u[k:k + 2], h, _f, _jac, substeps=3)
        np.testing.assert_allclose(d.A[k], dk.A[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(d.Bm[k], dk.Bm[0], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(d.x_next[k], dk.x_next[0], rtol=1e-12)
        # S is per unit of s: the 2-node S is per unit of h = s / (N-1)
        np.testing.assert_allclose(d.S[k], dk.S[0] / (len(x) - 1), rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("coarse", [1, 2])
def test_rk4_converges_with_fourth_order(coarse):
    x, u, s = _reference()
    ref = foh_discretize(x, u, s, _f, _jac, substeps=64)
    e1 = np.max(np.abs(foh_discretize(x, u, s, _f, _jac, substeps=coarse).A - ref.A))
    e2 = np.max(np.abs(foh_discretize(x, u, s, _f, _jac, substeps=2 * coarse).A - ref.A))
    assert e2 < e1 / 10.0  # 2^4 = 16 in the asymptotic regime
