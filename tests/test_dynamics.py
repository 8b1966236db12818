"""The analytic model: Jacobians against central differences, and physics it must obey."""

from __future__ import annotations

import numpy as np
import pytest

from guidance.attitude import (
    dcm_body_from_inertial,
    dcm_body_from_inertial_jac,
    euler_from_dcm,
    euler_rates_matrix,
    euler_rates_matrix_jac,
    tilt_angle,
)
from guidance.dynamics import NU, NX, aerodynamic_force, dynamics, jacobians
from guidance.params import Environment, Vehicle, model_params
from tests.conftest import random_states

P = model_params(Vehicle(), Environment())


def _central(fun, z: np.ndarray, j: int, h: float) -> np.ndarray:
    dz = np.zeros(z.shape[-1])
    dz[j] = h
    return (fun(z + dz) - fun(z - dz)) / (2.0 * h)


def _rel_err(analytic: np.ndarray, numeric: np.ndarray) -> float:
    """Largest error of each output row over the samples, relative to that row's magnitude.

    Rows whose entries are all (numerically) zero are compared in absolute terms."""
    scale = np.maximum(np.abs(analytic), np.abs(numeric)).max(axis=0)
    err = np.abs(analytic - numeric).max(axis=0)
    return float(np.max(np.where(scale > 1e-9, err / np.maximum(scale, 1e-300), err)))


@pytest.mark.parametrize("params", [P, model_params(Vehicle(cp_offset=(0.3, -0.2, 2.0)), Environment())])
def test_state_jacobian_matches_central_differences(params) -> None:
    x, u = random_states(np.random.default_rng(1), 200)
    A, _ = jacobians(x, u, params)
    for j in range(NX):
        h = 1e-5 * max(1.0, float(np.abs(x[:, j]).max()))
        num = _central(lambda z: dynamics(z, u, params), x, j, h)
        assert _rel_err(A[:, :, j], num) <= 1e-6, f"column {j}"


def test_control_jacobian_matches_central_differences() -> None:
    x, u = random_states(np.random.default_rng(2), 200)
    _, B = jacobians(x, u, P)
    for j in range(NU):
        num = _central(lambda z: dynamics(x, z, P), u, j, 1e-2)
        assert _rel_err(B[:, :, j], num) <= 1e-6, f"column {j}"


def test_jacobians_broadcast_like_single_evaluations() -> None:
    x, u = random_states(np.random.default_rng(3), 4)
    A, B = jacobians(x, u, P)
    for k in range(4):
        a, b = jacobians(x[k], u[k], P)
        np.testing.assert_allclose(A[k], a, rtol=1e-14, atol=0)
        np.testing.assert_allclose(B[k], b, rtol=1e-14, atol=0)
    assert jacobians(x.reshape(2, 2, NX), u.reshape(2, 2, NU), P)[0].shape == (2, 2, NX, NX)


def test_dcm_is_rotation_and_inverts_to_euler() -> None:
    rng = np.random.default_rng(4)
    th = np.column_stack([rng.uniform(-3, 3, 100), rng.uniform(-1.5, 1.5, 100), rng.uniform(-3, 3, 100)])
    c = dcm_body_from_inertial(th)
    np.testing.assert_allclose(c @ np.swapaxes(c, -1, -2), np.broadcast_to(np.eye(3), c.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(c), 1.0, atol=1e-12)
    np.testing.assert_allclose(euler_from_dcm(c), th, atol=1e-9)
    # eq. (3.2) for a pure yaw: C_B<-I = R3(psi)
    psi = 0.3
    np.testing.assert_allclose(
        dcm_body_from_inertial(np.array([0, 0, psi])),
        [[np.cos(psi), np.sin(psi), 0], [-np.sin(psi), np.cos(psi), 0], [0, 0, 1]], atol=1e-15)


def test_attitude_jacobians_match_central_differences() -> None:
    th = np.random.default_rng(5).uniform(-1.0, 1.0, (50, 3))
    for fun, jac in ((dcm_body_from_inertial, dcm_body_from_inertial_jac),
                     (euler_rates_matrix, euler_rates_matrix_jac)):
        d = jac(th)
        for j in range(3):
            num = _central(fun, th, j, 1e-6)
            np.testing.assert_allclose(d[..., j], num, atol=1e-8)


def test_euler_rates_matrix_inverts_body_rate_kinematics() -> None:
    """Θ̇ = Ω(Θ) ω (eq. 3.8) must agree with Ċ_{B←I} = -[ω]× C_{B←I}."""
    rng = np.random.default_rng(6)
    th, om = rng.uniform(-1, 1, (30, 3)), rng.uniform(-0.5, 0.5, (30, 3))
    th_dot = np.einsum("nij,nj->ni", euler_rates_matrix(th), om)
    c_dot = np.einsum("nikj,nj->nik", dcm_body_from_inertial_jac(th), th_dot)
    wx = np.zeros((30, 3, 3))
    wx[:, 0, 1], wx[:, 0, 2], wx[:, 1, 2] = -om[:, 2], om[:, 1], -om[:, 0]
    wx -= np.swapaxes(wx, 1, 2)
    np.testing.assert_allclose(c_dot, -wx @ dcm_body_from_inertial(th), atol=1e-12)


def test_mass_flow_and_hover() -> None:
    """eq. (3.4): ṁ = -α||F|| - β; upright hover thrust m g gives zero acceleration without drag."""
    p = model_params(Vehicle(), Environment(air_density=0.0))
    m = 40000.0
    x = np.zeros(NX)
    x[0], x[3] = m, 100.0
    u = np.array([0, 0, m * 9.81, 0, 0, 0])
    xd = dynamics(x, u, p)
    np.testing.assert_allclose(xd[4:7], 0.0, atol=1e-12)
    np.testing.assert_allclose(xd[0], -m * 9.81 / (280.0 * 9.80665) - p.beta)
    np.testing.assert_allclose(xd[7:], 0.0, atol=1e-15)


def test_drag_opposes_air_relative_motion_and_scales_with_speed_squared() -> None:
    rng = np.random.default_rng(7)
    x, _ = random_states(rng, 50)
    a_b = aerodynamic_force(x, P)
    a_i = np.einsum("nji,nj->ni", dcm_body_from_inertial(x[:, 7:10]), a_b)
    assert np.all(np.einsum("ni,ni->n", a_i, x[:, 4:7]) < 0)
    x2 = x.copy()
    x2[:, 4:7] *= 2.0
    np.testing.assert_allclose(aerodynamic_force(x2, P), 4.0 * a_b, rtol=1e-12)
    wind = x[:, 4:7].copy()
    np.testing.assert_allclose(aerodynamic_force(x, P, wind=wind), 0.0, atol=1e-12)


def test_torque_free_rotation_conserves_angular_momentum_and_energy() -> None:
    """With F = 0, τ = 0, no drag: |J ω| and ωᵀJω/2 are constant (RK4, small step)."""
    p = model_params(Vehicle(), Environment(air_density=0.0, ambient_pressure=0.0))
    x = np.zeros(NX)
    x[0], x[10:13] = 40000.0, (0.05, -0.02, 0.3)
    u = np.zeros(NU)
    h = 1e-3

    def f(z):
        return dynamics(z, u, p)

    def invariants(z):
        w = z[10:13]
        hb = p.J * w
        return np.linalg.norm(hb), 0.5 * w @ hb

    h0, e0 = invariants(x)
    for _ in range(2000):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    h1, e1 = invariants(x)
    assert abs(h1 - h0) / h0 < 1e-9 and abs(e1 - e0) / e0 < 1e-9


def test_disturbance_is_additive() -> None:
    x, u = random_states(np.random.default_rng(8), 10)
    w = np.random.default_rng(9).uniform(-0.1, 0.1, (10, NX))
    np.testing.assert_allclose(dynamics(x, u, P, w) - dynamics(x, u, P), w, atol=1e-9)


def test_tilt_angle() -> None:
    np.testing.assert_allclose(tilt_angle(np.array([0.0, 0.2, 1.0])), 0.2)
    np.testing.assert_allclose(tilt_angle(np.array([0.3, 0.0, -2.0])), 0.3)
