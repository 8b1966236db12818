"""The decay condition (3.43) checked on the nonlinear model (:mod:`guidance.funnel.decay`,
:mod:`pdgsim.studies.funnel_decay`), against finite differences of V along the closed loop and against
flights of the funnel controller on the analytic plant, on the small thesis funnel
(``small_case``, N = 5)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from guidance.dynamics import dynamics
from guidance.funnel.decay import boundary_vdot
from guidance.funnel.lipschitz import interpolate_nodes
from guidance.funnel.lmi import FunnelSDP
from guidance.funnel.synthesis import physical_funnel
from pdgsim.funnelplan import funnel_settings
from pdgsim.studies.funnel_decay import (
    decay_flights,
    plan_decay_check,
    scaled_funnel,
    write_decay_figure,
)
from tests.test_funnelcheck import _assert_figure


def test_boundary_vdot_matches_finite_differences_of_V(small_case):
    """V̇ of the check = dV/dt along the continuous closed loop u = ū + K(t)(x - x̄), by central
    differences of V over ±1 ms of RK4 integration of the nonlinear model (the reference
    integrated alongside under ū(t), as the check takes dx̄/dt = f(x̄, ū))."""
    scenario, plan, res = small_case
    sf = scaled_funnel(scenario, plan)
    fp = sf.problem
    rng = np.random.default_rng([scenario.seed, 71])
    t_nodes = plan.t

    def f(tt, z):  # z = [x, x̄]
        Q = interpolate_nodes(t_nodes, res.Q, np.array([tt]))[0]
        Y = interpolate_nodes(t_nodes, res.Y, np.array([tt]))[0]
        u_ref = fp.ref.u(np.array([tt]))[0]
        u = u_ref + np.linalg.solve(Q, Y.T).T @ (z[0] - z[1])
        return dynamics(z, np.stack([u, u_ref]), fp.p)

    def rk4(tt, z, h):
        k1 = f(tt, z)
        k2 = f(tt + h / 2, z + h / 2 * k1)
        k3 = f(tt + h / 2, z + h / 2 * k2)
        k4 = f(tt + h, z + h * k3)
        return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def V(tt, z):
        Q = interpolate_nodes(t_nodes, res.Q, np.array([tt]))[0]
        e = z[0] - z[1]
        return float(e @ np.linalg.solve(Q, e))

    for _ in range(4):
        t = rng.uniform(t_nodes[0] + 0.1, t_nodes[-1] - 0.1)
        d = rng.standard_normal(13)
        vd = boundary_vdot(fp.ref, sf.Q_hat, sf.Y_hat, fp.scaling, fp.mask, fp.p, np.array([t]),
                           (d / np.linalg.norm(d))[None])[0]
        z = np.stack([sf.boundary_state(t, d), fp.ref.x(np.array([t]))[0]])
        h = 1e-3
        assert V(t, z) == pytest.approx(1.0, abs=1e-9)
        fd = (V(t + h, rk4(t, z, h)) - V(t - h, rk4(t, z, -h))) / (2 * h)
        assert vd == pytest.approx(fd, rel=1e-4, abs=1e-5)


def test_certified_funnel_meets_the_decay_condition_on_the_nonlinear_model(small_case, tmp_path):
    """The Lipschitz certificate implies (3.43) on the nonlinear model: at every boundary point
    found V̇ ≤ -α, the synthesis reports the same, and the flights from the worst points stay
    inside the funnel."""
    scenario, plan, res = small_case
    assert res.decay.worst_decay <= 0.0
    sf, dc = plan_decay_check(scenario, plan, samples_per_node=500)
    assert dc.invariant and dc.worst_decay <= 0.0
    flights = decay_flights(scenario, plan, sf, dc, duration=1.0)
    assert len(flights) == len(plan.t)
    for fl in flights:
        assert fl.V[0] == pytest.approx(1.0, abs=1e-6)
        assert not fl.left
    write_decay_figure(tmp_path / "decay.png", plan, dc, flights)
    _assert_figure(tmp_path / "decay.png")


def test_linear_only_funnel_is_left_where_the_check_finds_vdot_positive(small_case):
    """The γ = 0 funnel (the linearisation's, iteration 0 of Algorithm 1) is not invariant on the
    nonlinear model: the check finds boundary points with V̇ > 0, and the funnel controller flown
    from them leaves the funnel (V > 1)."""
    scenario, plan, _res = small_case
    s = funnel_settings(scenario)
    fp = scaled_funnel(scenario, plan).problem
    sdp0 = FunnelSDP(plan.t, fp.Ah, fp.Bh, fp.Rh, None, s.alpha, margin=s.lmi_margin,
                     speed_bound=fp.v_bound)
    sol = sdp0.solve(np.zeros((len(plan.t), len(fp.mult.E))), fp.Qmax_h)
    Q, Y, K = physical_funnel(sol, fp.scaling, fp.mask)
    plan0 = dataclasses.replace(plan, Q=Q, Y=Y, K=K)
    sf, dc = plan_decay_check(scenario, plan0, samples_per_node=500)
    assert not dc.invariant
    flights = decay_flights(scenario, plan0, sf, dc, duration=1.0, only_positive=True)
    for fl in flights:
        assert fl.V[0] == pytest.approx(1.0, abs=1e-6)
    assert any(fl.left for fl in flights)
    assert max(fl.V.max() for fl in flights) > 1.01


def test_funnel_points_in_chunks_are_the_points_of_one_batch(small_case, monkeypatch):
    """``funnel_points`` evaluates its samples in chunks on threads (``POINT_CHUNK``): every
    point is the one a single batch gives, bit for bit, and V = |s|² on each."""
    from guidance.funnel import lipschitz
    from guidance.funnel.synthesis import funnel_problem
    from pdgsim.funnelplan import funnel_settings

    scenario, plan, _ = small_case
    fp = funnel_problem(plan.t, plan.x, plan.u, scenario.vehicle, scenario.environment,
                        scenario.constraints, funnel_settings(scenario))
    sc, mask = fp.scaling, fp.mask
    Qh, Yh = sc.q_to_scaled(plan.Q), sc.y_to_scaled(plan.Y)[:, mask]
    rng = np.random.default_rng(5)
    tt = rng.uniform(plan.t[0], plan.t[-1], 1000)
    ss = lipschitz.unit_ball_samples(rng, 1000, 13)
    monkeypatch.setattr(lipschitz, "POINT_CHUNK", 10_000)
    whole = lipschitz.funnel_points(fp.ref, Qh, Yh, sc, mask, tt, ss)
    monkeypatch.setattr(lipschitz, "POINT_CHUNK", 64)
    chunked = lipschitz.funnel_points(fp.ref, Qh, Yh, sc, mask, tt, ss)
    for f in ("eta", "xi", "eta_h", "xi_h", "p_eta_h"):
        assert np.array_equal(getattr(whole, f), getattr(chunked, f)), f
    V = np.einsum("mi,mi->m", chunked.eta_h, chunked.p_eta_h)
    np.testing.assert_allclose(V, np.einsum("mi,mi->m", ss, ss), rtol=1e-9, atol=1e-12)
