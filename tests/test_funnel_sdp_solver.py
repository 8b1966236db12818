"""How the funnel SDP is handed to Clarabel: the KKT ordering hint
(guidance.funnel.lmi.node_clique_pattern), the invariance margin, the solver cache.

The hint is an explicitly zero quadratic cost P whose pattern joins each node's variables: it
must leave the problem unchanged (same optimum as with no P at all) and it must steer the
approximate-minimum-degree ordering to a smaller factor of the KKT pattern, checked here with a
second AMD implementation (qdldl's, a declared test dependency) on a KKT pattern assembled
independently of Clarabel: [P + I, Aᵀ; A, -H] with one dense block H per PSD cone.
"""

from __future__ import annotations

import numpy as np
import pytest
import qdldl
import scipy.sparse as sp

from guidance.funnel.certificate import lmi_matrices
from guidance.funnel.lmi import FunnelSDP, SolverCache, node_clique_pattern

_rng = np.random.default_rng(3)
# sparse like the vehicle's Jacobians (a quarter of A's entries, B on half the state rows)
LTV_A = -np.eye(13) + 0.2 * _rng.standard_normal((4, 13, 13)) * (_rng.random((1, 13, 13)) < 0.3)
LTV_B = _rng.standard_normal((4, 13, 6)) * (_rng.random((1, 13, 1)) < 0.5)


def _sdp(invariance_margin=None, A=None, N=4) -> tuple[FunnelSDP, np.ndarray]:
    """A γ = 0 balanced SDP on N nodes of a stable random LTV system (the (3.89) shape)."""
    n, m = 13, 6
    A = (LTV_A if A is None else A)[:N]
    B = LTV_B[:N]
    R = np.repeat(np.eye(m)[None], N, 0)
    t = 0.6 * np.arange(N)
    sdp = FunnelSDP(t, A, B, R, None, 0.1, objective="balanced", w_q=15.0,
                    disturbance=0.01 * np.eye(n), invariance_margin=invariance_margin)
    return sdp, np.repeat(np.eye(n)[None], N, 0)


def test_pattern_is_upper_triangular_zeros_joining_each_group():
    P = node_clique_pattern(6, [np.array([0, 2, 3]), np.array([4, 5])])
    assert np.all(P.data == 0.0)
    coo = P.tocoo()
    assert np.all(coo.row <= coo.col)
    assert set(zip(coo.row.tolist(), coo.col.tolist())) == {
        (0, 0), (0, 2), (0, 3), (2, 2), (2, 3), (3, 3), (4, 4), (4, 5), (5, 5)}


def test_hint_leaves_the_optimum_unchanged():
    sdp, qb = _sdp()
    assert sdp.P.nnz > 0 and not np.any(sdp.P.data)
    gamma = np.zeros((sdp.N, 1))
    hinted = sdp.solve(gamma, qb)
    sdp.P = sp.csc_matrix((sdp.nvar, sdp.nvar))  # no hint: the plain linear objective
    plain = sdp.solve(gamma, qb)
    assert hinted.status == plain.status == "Solved"
    assert hinted.objective == pytest.approx(plain.objective, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(hinted.Q, plain.Q, atol=1e-4 * np.abs(plain.Q).max())


def test_hint_shrinks_the_amd_factor_of_the_kkt_pattern():
    sdp, qb = _sdp()
    A, _ = sdp.data(np.zeros((sdp.N, 1)), qb)
    rng = np.random.default_rng(0)
    blocks = []
    for size in sdp.psd_sizes:
        e = size * (size + 1) // 2
        M = rng.standard_normal((e, e))
        blocks.append(sp.csc_matrix(M @ M.T + e * np.eye(e)))
    blocks.append(sp.eye(sdp.m - sum(b.shape[0] for b in blocks)))
    H = sp.block_diag(blocks)

    def factor_nnz(P) -> int:
        P_full = (P + P.T).tocsc()
        K = sp.bmat([[P_full + sp.eye(sdp.nvar), A.T], [A, -H]]).tocsc()
        L, _, _ = qdldl.Solver(K).factors()
        return L.nnz

    # the hint's pattern with unit values (qdldl drops explicit zeros): the same pattern AMD sees
    P_pattern = sdp.P.copy()
    P_pattern.data[:] = 1e-12
    plain, hinted = factor_nnz(sp.csc_matrix((sdp.nvar, sdp.nvar))), factor_nnz(P_pattern)
    assert hinted < 0.7 * plain, (hinted, plain)


def test_larger_invariance_margin_is_imposed_and_stronger():
    """ε_inv > ε (the quick (3.89)): every invariance LMI at margin ε_inv, a smaller optimum."""
    gamma = np.zeros((4, 1))
    base, qb = _sdp()
    strong, _ = _sdp(invariance_margin=1e-3)
    b_sol, s_sol = base.solve(gamma, qb), strong.solve(gamma, qb)
    assert s_sol.objective >= b_sol.objective - 1e-9  # minimisation over a smaller set
    R = np.repeat(np.eye(6)[None], 4, 0)
    mats = lmi_matrices(strong.t, s_sol, gamma, LTV_A, LTV_B, R, qb, None, 0.1,
                        disturbance=0.01 * np.eye(13), lambda_w=0.01)
    inv = [S for name, S in mats.items() if name.startswith(("node", "cross"))]
    assert len(inv) == 9
    assert min(np.linalg.eigvalsh(0.5 * (S + S.T))[0] for S in inv) > 0.99e-3


def test_solver_cache_updates_a_solver_of_the_same_structure_and_matches_a_fresh_solve():
    gamma = np.zeros((4, 1))
    cache = SolverCache()
    first, qb = _sdp()
    first.solve(gamma, qb, cache=cache)
    # the next stretch: other Jacobian values on the same sparsity pattern (the recomputation)
    A2 = np.where(LTV_A != 0.0, LTV_A * 1.1, 0.0)
    second, _ = _sdp(A=A2)
    updated = second.solve(gamma, qb, cache=cache)
    assert (cache.setups, cache.updates) == (1, 1)
    fresh = second.solve(gamma, qb)  # no cache: a new Clarabel setup
    assert updated.status == fresh.status == "Solved"
    assert updated.objective == pytest.approx(fresh.objective, rel=1e-6, abs=1e-6)
    assert abs(updated.objective - first.solve(gamma, qb).objective) > 1e-3  # a new problem
    # another structure (3 nodes): a new solver, not an update
    third, qb3 = _sdp(N=3)
    third.solve(np.zeros((3, 1)), qb3, cache=cache)
    assert (cache.setups, cache.updates) == (2, 1)


def test_one_refinement_step_reaches_the_same_optimum():
    """``refinement = 1`` (the search's solves): the same optimum as Clarabel's default
    iterative refinement, to the solver's tolerance."""
    sdp, qb = _sdp()
    gamma = np.zeros((sdp.N, 1))
    default = sdp.solve(gamma, qb, tol=1e-6)
    one = sdp.solve(gamma, qb, tol=1e-6, refinement=1)
    assert one.status == default.status == "Solved"
    assert one.objective == pytest.approx(default.objective, rel=1e-5, abs=1e-6)


def test_a_set_stop_event_ends_the_solve():
    """A solve whose stop event is set (a search solve no longer needed) ends at its next
    interior-point iteration with FunnelSolveFailed, and the SDP solves normally afterwards."""
    import threading

    from guidance.funnel.lmi import FunnelSolveFailed

    sdp, qb = _sdp()
    gamma = np.zeros((sdp.N, 1))
    stop = threading.Event()
    stop.set()
    with pytest.raises(FunnelSolveFailed, match="CallbackTerminated after [01] it"):
        sdp.solve(gamma, qb, stop=stop)
    assert sdp.solve(gamma, qb, stop=threading.Event()).status == "Solved"


def test_rate_lmis_bound_the_linear_command_rate_on_the_ellipsoid(small_case):
    """The rate LMIs of ``RateBounds``: at both ends of every interval of the solved SDP, the
    command rate of the linear closed loop about the frozen gain, E [Ŷ̇ + K̄ (Â Q̂ + B̂ Ŷ - Q̂̇)] p,
    is within ρ for p on the ellipsoid pᵀ Q̂ p = 1: its maximum, computed directly as
    √λ_max(E M Q̂⁻¹ Mᵀ Eᵀ), does not exceed ρ (and some bound is active)."""
    from guidance.funnel.synthesis import gain, rate_bounds
    from pdgsim.studies.funnel_decay import scaled_funnel

    scenario, plan, _ = small_case
    sf = scaled_funnel(scenario, plan)
    fp = sf.problem
    bounds = rate_bounds(fp, plan.t, plan.u, scenario.constraints, gain(sf.Q_hat, sf.Y_hat))
    assert bounds is not None and len(bounds.rows) == 2
    sdp = FunnelSDP(plan.t, fp.Ah, fp.Bh, fp.Rh, None, 0.05, margin=1e-7,
                    speed_bound=fp.v_bound, rate_bounds=bounds)
    sol = sdp.solve(np.zeros((len(plan.t), 1)), fp.Qmax_h)
    assert sol.status in ("Solved", "AlmostSolved")
    dt = np.diff(plan.t)
    worst = 0.0
    for E, rho in zip(bounds.rows, bounds.rho):
        for j in range(len(dt)):
            qd = (sol.Q[j + 1] - sol.Q[j]) / dt[j]
            yd = (sol.Y[j + 1] - sol.Y[j]) / dt[j]
            for end, e in enumerate((j, j + 1)):
                M = yd + bounds.K_bar[e] @ (fp.Ah[e] @ sol.Q[e] + fp.Bh[e] @ sol.Y[e] - qd)
                C = E @ M
                peak = np.sqrt(np.linalg.eigvalsh(C @ np.linalg.solve(sol.Q[e], C.T))[-1])
                assert peak <= rho[j, end] * (1 + 1e-5), (j, end, peak, rho[j, end])
                worst = max(worst, peak / rho[j, end])
    assert worst > 0.5  # the rate bounds shape the funnel: some are (nearly) active
