"""Funnel synthesis building blocks: channels (3.39)-(3.42), feasible ellipsoids (3.59), the
closed-form inner problem (3.73), PSD vectorisation, the SDP on a small problem and the
independent certificate check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from guidance.dynamics import NU, NX, dynamics, jacobians
from guidance.funnel.certificate import check_certificate, lmi_matrices
from guidance.funnel.channels import channel_matrices, selector_matrices
from guidance.funnel.feasible import box_ellipsoid, max_volume_ellipsoid, speed_bounds
from guidance.funnel.lmi import FunnelSDP, smat, svec
from guidance.funnel.multipliers import channel_multipliers, group_ratios, single_multiplier
from guidance.funnel.synthesis import contraction, fill_ratio
from guidance.params import Environment, Vehicle, model_params


def test_nine_channels_and_compression():
    C, D, E = selector_matrices()
    assert C.shape == (25, NX) and D.shape == (25, NU) and E.shape == (NX, 25)
    ch = channel_matrices()
    np.testing.assert_allclose(ch.E_c @ ch.E_c.T, E @ E.T, atol=1e-12)
    CD = np.hstack([C, D])
    np.testing.assert_allclose(ch.L.T @ ch.L, CD.T @ CD, atol=1e-12)
    # LMI kept small: 13 + rank L = 26 rows instead of 13 + 25 + 25
    assert ch.L.shape[0] == 13 and ch.E_c.shape[1] == 10
    # position rows carry no channel (they are linear), every other row does
    rows = np.abs(E).sum(axis=1)
    assert np.all(rows[1:4] == 0) and np.all(rows[[0, *range(4, 13)]] > 0)


def test_remainder_lies_in_range_of_E_and_closed_form_is_min_norm():
    """r = f(x̄+η, ū+ξ) - f - Aη - Bξ is carried exactly by the channels (v = 0), and the
    closed-form Δ = p qᵀ/||q||² meets E Δ q = r with ||Δ||₂ = Γ*."""
    p = model_params(Vehicle(), Environment())
    rng = np.random.default_rng(3)
    x = np.array([40000, 50, 10, 200, -5, 1, -12, 0.1, -0.05, 0.2, 0.01, -0.02, 0.03])
    u = np.array([2e4, -1e4, 4e5, 100, -200, 50])
    A, B = jacobians(x, u, p)
    ch = channel_matrices()
    eta = rng.normal(size=(50, NX)) * np.array([50, 10, 10, 10, 2, 2, 2, .1, .1, .1, .05, .05, .05])
    xi = rng.normal(size=(50, NU)) * np.array([1e4, 1e4, 1e4, 300, 300, 300])
    r = dynamics(x + eta, u + xi, p) - dynamics(x, u, p) - eta @ A.T - xi @ B.T
    g, v = group_ratios(r, np.hstack([eta, xi]), single_multiplier(ch))
    g = g[:, 0]
    assert v.max() <= 1e-9 * np.abs(r).max()
    C, D, E = ch.C, ch.D, ch.E
    for k in range(5):
        q = C @ eta[k] + D @ xi[k]
        pk = np.linalg.pinv(E) @ r[k]
        Delta = np.outer(pk, q) / (q @ q)
        np.testing.assert_allclose(E @ Delta @ q, r[k], rtol=1e-8, atol=1e-8 * np.abs(r[k]).max())
        assert np.linalg.norm(Delta, 2) == pytest.approx(g[k], rel=1e-9)
        # any other Δ solving the constraint is not smaller (min-norm p)
        other = pk + (np.eye(25) - np.linalg.pinv(E) @ E) @ rng.normal(size=25)
        assert np.linalg.norm(other) >= np.linalg.norm(pk) - 1e-12


def test_box_ellipsoid_is_the_log_det_solution():
    rng = np.random.default_rng(0)
    n = 4
    lo, hi = -rng.uniform(1, 3, n), rng.uniform(1, 3, n)
    c = rng.uniform(-0.5, 0.5, n)
    a = np.vstack([np.eye(n), -np.eye(n)])
    b = np.concatenate([hi, -lo])
    Q_ld = max_volume_ellipsoid(a, b, c)
    Q_cf = box_ellipsoid(lo, hi, c)
    np.testing.assert_allclose(Q_ld, Q_cf, rtol=2e-4, atol=2e-5)
    # the ellipsoid touches, but does not cross, the nearer faces
    ext = np.sqrt(np.diag(Q_cf))
    assert np.all(c + ext <= hi + 1e-12) and np.all(c - ext >= lo - 1e-12)


def test_speed_bound_keeps_the_funnel_inside_the_speed_ball_and_touches_it():
    rng = np.random.default_rng(2)
    v = rng.normal(size=(50, 3))
    v *= (rng.uniform(0.0, 29.0, 50) / np.linalg.norm(v, axis=1))[:, None]
    S = speed_bounds(v, 30.0)
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    worst = []
    for vi, Si in zip(v, S):
        w, V = np.linalg.eigh(Si)
        worst.append(np.linalg.norm(vi + d @ (V * np.sqrt(w)).T, axis=1).max())
    assert max(worst) <= 30.0 + 1e-9
    assert min(worst) >= 29.9  # not loose: the ellipsoid reaches the ball
    # across the reference velocity it is wider than the room along it: sqrt(R rho) vs rho
    c = v[0] / np.linalg.norm(v[0])
    rho = 30.0 - np.linalg.norm(v[0])
    assert c @ S[0] @ c == pytest.approx(rho**2)
    assert np.linalg.eigvalsh(S[0])[-1] == pytest.approx(30.0 * rho)
    assert speed_bounds(v, None) is None


def test_svec_roundtrip_and_clarabel_convention():
    import clarabel
    import scipy.sparse as sp

    rng = np.random.default_rng(1)
    M = rng.normal(size=(5, 5))
    M = M + M.T
    np.testing.assert_allclose(smat(svec(M), 5), M)
    assert svec(M) @ svec(M) == pytest.approx(np.trace(M @ M))  # isometry
    # min <C, X> s.t. X ⪰ 0, tr X = 1  ->  smallest eigenvalue of C
    n, T = 5, 15
    A = sp.vstack([sp.csc_matrix(svec(np.eye(n))[None, :]), -sp.eye(T)]).tocsc()
    b = np.concatenate([[1.0], np.zeros(T)])
    s = clarabel.DefaultSettings()
    s.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((T, T)), svec(M), A, b,
                                 [clarabel.ZeroConeT(1), clarabel.PSDTriangleConeT(n)], s).solve()
    assert sol.obj_val == pytest.approx(np.linalg.eigvalsh(M)[0], abs=1e-7)


def test_contraction_and_fill_ratio():
    assert contraction(0.5, 0.6, 15.0) == pytest.approx(0.8)
    assert contraction(0.0, 0.6, 15.0) == pytest.approx(0.6, abs=1e-3)
    Q = np.diag([1.0, 0.0625])
    assert fill_ratio(Q, np.eye(2)) == pytest.approx(0.5)


def _small_problem(N=4):
    """A stable LTI-like system in scaled units on N nodes."""
    rng = np.random.default_rng(5)
    n, m = NX, NU
    A0 = -0.2 * np.eye(n) + 0.05 * rng.normal(size=(n, n))
    B0 = 0.3 * rng.normal(size=(n, m))
    A = np.repeat(A0[None], N, 0)
    B = np.repeat(B0[None], N, 0)
    t = np.linspace(0.0, 3.0, N)
    R = np.repeat(np.eye(m)[None], N, 0)
    Qb = np.repeat(np.eye(n)[None], N, 0)
    return t, A, B, R, Qb


def test_channel_multipliers_follow_the_channel_table():
    """One output group per distinct output rows of §4.2.1, fed by its channels' inputs (and the
    thrust for v̇ = C(Θ)F/m); the LMI keeps the order of the compressed single multiplier."""
    mult = channel_multipliers()
    assert mult.outputs == ("mass", "velocity", "euler", "omega")
    assert mult.inputs == ("thrust", "mass", "velocity", "euler", "omega")
    feeds = {mult.outputs[o]: {mult.inputs[g] for g in mult.feeding(o)} for o in range(4)}
    assert feeds == {"mass": {"thrust"}, "velocity": {"thrust", "mass", "velocity", "euler"},
                     "euler": {"euler", "omega"}, "omega": {"velocity", "euler", "omega"}}
    assert mult.L_all.shape == (13, NX + NU) == single_multiplier().L_all.shape
    # the groups carry every channel output row (v = 0) and bound each block by its own inputs
    p = model_params(Vehicle(), Environment())
    rng = np.random.default_rng(4)
    x = np.array([40000, 50, 10, 200, -5, 1, -12, 0.1, -0.05, 0.2, 0.01, -0.02, 0.03])
    u = np.array([2e4, -1e4, 4e5, 100, -200, 50])
    A, B = jacobians(x, u, p)
    eta = rng.normal(size=(20, NX)) * np.array([50, 10, 10, 10, 2, 2, 2, .1, .1, .1, .05, .05, .05])
    xi = rng.normal(size=(20, NU)) * np.array([1e4, 1e4, 1e4, 300, 300, 300])
    r = dynamics(x + eta, u + xi, p) - dynamics(x, u, p) - eta @ A.T - xi @ B.T
    g, v = group_ratios(r, np.hstack([eta, xi]), mult)
    assert g.shape == (20, 4) and v.max() <= 1e-9 * np.abs(r).max()
    np.testing.assert_allclose(g[:, 2], np.linalg.norm(r[:, 7:10], axis=1)
                               / np.linalg.norm(eta[:, 7:13], axis=1))


def _thesis_form_lmis(t, sol, gamma, A, B, ch, alpha):
    """The (3.75)/(3.77) matrices of the thesis, [F - Q̇ + νEEᵀ, γGᵀ; γG, -νI], per node."""
    out = []
    for j in range(len(t) - 1):
        for i in (j, j + 1):
            qd = (sol.Q[j + 1] - sol.Q[j]) / (t[j + 1] - t[j])
            BY = B[i] @ sol.Y[i]
            F = sol.Q[i] @ A[i].T + A[i] @ sol.Q[i] + BY + BY.T + alpha * sol.Q[i]
            nu, g = sol.nu[j, 0], max(gamma[j], gamma[j + 1])
            G = ch.L_x @ sol.Q[i] + ch.L_u @ sol.Y[i]
            M = np.block([[F - qd + nu * ch.E_c @ ch.E_c.T, g * G.T], [g * G, -nu * np.eye(13)]])
            out.append(M)
    return out


@pytest.mark.slow  # one funnel SDP each (20-35 s wall in a loaded full run)
@pytest.mark.parametrize("multipliers", ["single", "channels"])
def test_structured_sdp_passes_certificate_and_single_is_the_thesis_lmi(multipliers):
    t, A, B, R, Qb = _small_problem()
    ch = channel_matrices()
    mult = single_multiplier(ch) if multipliers == "single" else channel_multipliers()
    gamma = np.full((len(t), len(mult.E)), 0.05)
    sdp = FunnelSDP(t, A, B, R, mult, 0.05)
    sol = sdp.solve(gamma, Qb)
    assert sol.nu.shape == (len(t) - 1, len(mult.E)) and sol.tau.shape == (len(t) - 1, len(mult.L))
    cert = check_certificate(lmi_matrices(t, sol, gamma, A, B, R, Qb, mult, 0.05))
    assert cert.passed, (cert.worst_margin, cert.worst_constraint)
    assert any(k.startswith("coupling") for k in cert.margins)
    # a negative multiplier (λ < 0 in the S-procedure) is caught, though it eases both checks
    bad_nu = sol.nu.copy()
    bad_nu[1, -1] = -abs(bad_nu[1, -1])
    bad = check_certificate(lmi_matrices(t, dataclasses.replace(sol, nu=bad_nu), gamma, A, B, R,
                                         Qb, mult, 0.05))
    assert not bad.passed and bad.worst_constraint.startswith(("nu", "coupling"))
    if multipliers == "single":
        # τ ≤ ν (ρ = 1) makes the structured LMI imply the thesis form (3.75) at every node
        for M in _thesis_form_lmis(t, sol, gamma[:, 0], A, B, ch, 0.05):
            assert np.linalg.eigvalsh(M)[-1] <= 1e-7 * np.abs(M).max()
    else:
        # neither structure contains the other (the weights of E Eᵀ and Gᵀ G differ); on this
        # problem with equal γ the channel structure gives the larger entry
        single = FunnelSDP(t, A, B, R, single_multiplier(ch), 0.05).solve(gamma[:, :1], Qb)
        assert np.linalg.slogdet(sol.Q[0])[1] >= np.linalg.slogdet(single.Q[0])[1] - 1e-6


@pytest.mark.slow  # one funnel SDP each (20-35 s wall in a loaded full run)
@pytest.mark.parametrize("objective", ["original", "balanced"])
def test_sdp_solution_passes_independent_certificate(objective):
    t, A, B, R, Qb = _small_problem()
    ch = channel_matrices()
    mult = single_multiplier(ch)
    gamma = np.full((len(t), 1), 0.05)
    sdp = FunnelSDP(t, A, B, R, mult, 0.05, objective=objective)
    sol = sdp.solve(gamma, Qb)
    assert sol.status in ("Solved", "AlmostSolved")
    mats = lmi_matrices(t, sol, gamma, A, B, R, Qb, mult, 0.05)
    cert = check_certificate(mats)
    assert cert.passed, (cert.worst_margin, cert.worst_constraint)
    # the certificate is not vacuous: a funnel growing too fast breaks an invariance LMI
    Q_bad = sol.Q.copy()
    Q_bad[1:] *= 0.2
    bad = check_certificate(lmi_matrices(t, dataclasses.replace(sol, Q=Q_bad), gamma, A, B, R,
                                         Qb, mult, 0.05))
    assert not bad.passed
    assert min(m for k, m in bad.margins.items() if k.startswith(("node", "cross"))) < -1e-3
    # and a larger γ makes the problem tighter (smaller entry)
    sol2 = sdp.solve(gamma * 4, Qb)
    assert np.linalg.slogdet(sol2.Q[0])[1] < np.linalg.slogdet(sol.Q[0])[1]
