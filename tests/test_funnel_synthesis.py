"""Funnel synthesis end to end on a short thesis case.

One synthesis per test session (the ``small_case`` fixture of ``tests/conftest.py``, shared with
``tests/test_funnelcheck.py``, where invariance is checked by simulation): the thesis scenario
with ``planner.nodes = 5`` keeps Algorithm 1 to about a minute on 2 cores; the full N = 30
case is measured by ``tools/bench_funnel.py``.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from pdgsim.config.scenario import load_scenario
from pdgsim.controllers import make_controller
from pdgsim.errors import JobFailed
from pdgsim.files.planfile import load_plan, save_plan
from pdgsim.planning.funnel import add_funnel, synthesize_for_plan
from pdgsim.planning.reference import plan_scenario

from .conftest import SMALL

SCENARIO = "scenarios/thesis_funnel.toml"


def test_certificate_and_plan_fields(small_case, tmp_path):
    _, plan, res = small_case
    assert res.certificate.passed, (res.certificate.worst_margin, res.certificate.worst_constraint)
    assert res.certificate.worst_margin >= -1e-7
    N = len(plan.t)
    assert plan.Q.shape == (N, 13, 13) and plan.Y.shape == (N, 6, 13) and plan.K.shape == (N, 6, 13)
    for i in range(N):
        # (K Q = Y holds by construction, K = Y Q⁻¹: not asserted.) Q is an ellipsoid: symmetric
        # positive definite
        np.testing.assert_array_equal(plan.Q[i], plan.Q[i].T)
        assert np.linalg.eigvalsh(plan.Q[i])[0] > 0.0
        # feasibility (3.63): Q ⪯ Q_max and K Q Kᵀ ⪯ R_max, up to solver tolerance
        d = np.sqrt(np.diag(res.Q_max[i]))
        assert np.linalg.eigvalsh((res.Q_max[i] - plan.Q[i]) / np.outer(d, d))[0] > -1e-6
        KQK = plan.K[i] @ plan.Q[i] @ plan.K[i].T
        e = np.sqrt(np.diag(res.R_max[i]))
        assert np.linalg.eigvalsh((res.R_max[i] - KQK) / np.outer(e, e))[0] > -1e-6
    assert np.all(plan.gamma > 0)
    path = tmp_path / "plan.npz"
    save_plan(plan, path)
    back = load_plan(path)
    np.testing.assert_array_equal(back.Q, plan.Q)
    assert back.alpha == pytest.approx(0.05) and back.funnel_time_s > 0


def test_controller_law_and_saturation(small_case):
    scenario, plan, _ = small_case
    ctrl = make_controller("funnel", plan, scenario)
    on_ref = ctrl.update(0.0, plan.x[0])
    assert on_ref.V == pytest.approx(0.0, abs=1e-12) and on_ref.events == ()
    eta = 0.3 * np.linalg.cholesky(plan.Q[0]) @ np.eye(13)[4]
    upd = ctrl.update(0.0, plan.x[0] + eta)
    np.testing.assert_allclose(upd.u - on_ref.u, plan.K[0] @ eta, rtol=1e-9, atol=1e-6)
    assert upd.V == pytest.approx(eta @ np.linalg.solve(plan.Q[0], eta), rel=1e-9)
    far = plan.x[0].copy()
    far[4:7] += [0.0, 0.0, -400.0]  # a huge velocity error asks for more than F_max
    sat = ctrl.update(0.0, far)
    assert sat.events == ("saturation",) and sat.status == "saturated"
    assert np.linalg.norm(sat.u[:3]) <= scenario.constraints.thrust_max * (1 + 1e-12)


@pytest.mark.slow
def test_robust_variant_infeasible_at_full_bounds_is_a_clean_failure():
    """Thesis §4.2.3: (3.86) at the full disturbance bounds has no solution; the synthesis says
    so with JobFailed instead of crashing."""
    scenario = load_scenario(SCENARIO, ["planner.nodes=5", "funnel.samples_per_node=20",
                                        'funnel.variant="robust"', "funnel.max_iterations=1"])
    plan = plan_scenario(scenario)
    with pytest.raises(JobFailed, match=r"robust.*(infeasible|not found)"):
        add_funnel(plan, scenario, verbose=False)


def test_reference_on_the_speed_limit_is_a_clean_failure():
    """The thesis plan rides ||v|| = v_max: no funnel around it keeps the speed limit, and the
    synthesis says so (plan with a speed margin) before any SDP is solved."""
    scenario = load_scenario("scenarios/thesis.toml", ["planner.nodes=5"])
    plan = plan_scenario(scenario)
    with pytest.raises(JobFailed, match=r"speed limit.*planner.speed_margin"):
        add_funnel(plan, scenario, verbose=False)


@pytest.mark.slow
def test_cli_plan_funnel_writes_fields_and_prints_iteration_table(tmp_path, capsys):
    from pdgsim.cli import main

    out = tmp_path / "plan.npz"
    code = main(["plan", SCENARIO, "--set", "planner.nodes=5", "--set",
                 "funnel.samples_per_node=20", "--set", "funnel.max_iterations=1",
                 "--funnel", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    # the table's rows, whatever the solver's name and numbers
    assert re.search(r"funnel it 1: \S+", text) and "kappa" in text
    assert "entry t0: m " in text
    assert "certificate PASSED" in text
    assert "funnel certificate: " in text and "validity decay (c = 0.5)" in text
    plan = load_plan(out)
    assert "validity decay (c = 0.5); LMI certificate passed" in plan.funnel_certificate
    assert plan.funnel_decay_margin == pytest.approx(
        float(text.split("max V̇ + αV ")[-1].split()[0]), abs=1e-3)
    assert plan.has_funnel and plan.gamma.shape == (5,) and plan.funnel_time_s > 0
    # the file's funnel is an ellipsoid at every node (K = Y Q⁻¹ by construction: not asserted)
    assert plan.Q.shape == (5, 13, 13) and plan.Y.shape == (5, 6, 13)
    assert np.all(np.linalg.eigvalsh(0.5 * (plan.Q + plan.Q.transpose(0, 2, 1)))[:, 0] > 0.0)
    np.testing.assert_allclose(plan.Q, plan.Q.transpose(0, 2, 1), rtol=0, atol=0)


def test_cli_funnel_plans_the_thesis_case_with_feedback_margins(tmp_path, capsys):
    """``pdgsim plan scenarios/thesis.toml --funnel`` works out of the box: the planner margins
    of the funnel are applied where the scenario leaves them unset, printed, and stored in the
    plan's resolved scenario; an explicit margin is kept (0: the reference rides the speed
    limit, and the synthesis says so)."""
    from pdgsim.cli import main
    from pdgsim.config.scenario import loads_scenario
    from pdgsim.planning.prepare import FUNNEL_PLANNER_MARGINS

    out = tmp_path / "plan.npz"
    fast = ["--set", "planner.nodes=5", "--set", "funnel.max_iterations=0", "--set",
            "funnel.samples_per_node=20"]
    code = main(["plan", "scenarios/thesis.toml", *fast, "--funnel", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    assert "planner margins for the funnel feedback" in text
    cost = re.search(r"cost (-?\d+) kg of fuel against the margin-free plan", text)
    assert cost is not None and int(cost.group(1)) > 0, text  # the margins cost fuel
    stored = loads_scenario(load_plan(out).scenario).planner
    assert stored.speed_margin == FUNNEL_PLANNER_MARGINS["speed_margin"] == 0.35
    assert stored.throttle_rate_margin == stored.gimbal_rate_margin == 0.25
    assert "NOT INVARIANT: validity none" in load_plan(out).funnel_certificate  # γ = 0 asked
    # an explicit margin is the user's: kept, the others still default
    code = main(["plan", "scenarios/thesis.toml", *fast, "--set", "planner.speed_margin=0.0",
                 "--funnel", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 1 and "speed limit" in captured.err and "planner.speed_margin" in captured.err
    # without --funnel the scenario plans as written (no margins)
    code = main(["plan", "scenarios/thesis.toml", "--set", "planner.nodes=5", "--out", str(out)])
    assert code == 0 and "planner margins" not in capsys.readouterr().out
    assert loads_scenario(load_plan(out).scenario).planner.speed_margin == 0.0


def test_local_search_of_the_outer_problem_raises_the_sampled_gamma(small_case):
    """(3.70) by sampling (3.72) under-estimates γ; the local search from the best samples only
    raises it, and finds more than sampling alone at these sample counts."""
    from guidance.funnel.lipschitz import estimate_gamma
    from guidance.funnel.synthesis import funnel_problem
    from pdgsim.planning.funnel import funnel_settings

    scenario, plan, _ = small_case
    fp = funnel_problem(plan.t, plan.x, plan.u, scenario.vehicle, scenario.environment,
                        scenario.constraints, funnel_settings(scenario))
    sc, mask, mult = fp.scaling, fp.mask, fp.mult
    args = (fp.ref, sc.q_to_scaled(plan.Q), sc.y_to_scaled(plan.Y)[:, mask], fp.A, fp.B, sc,
            mult, fp.p, 200)
    plain = estimate_gamma(*args, np.random.default_rng([0, 3]), input_mask=mask)
    refined = estimate_gamma(*args, np.random.default_rng([0, 3]), input_mask=mask,
                             refine_rounds=8)
    assert plain.gamma.shape == refined.gamma.shape == (len(plan.t), len(mult.E))
    assert np.all(refined.gamma >= plain.gamma)
    assert refined.gamma.sum() > 1.05 * plain.gamma.sum()


def test_default_funnel_is_the_decay_one_larger_than_lipschitz_and_invariant(small_case):
    """The default (``validity = "decay"``, issue 9): the smallest multiple of the sampled γ
    whose funnel meets (3.43) on the nonlinear model. Its LMIs pass the certificate, the fresh
    decay check of the result holds, the rate check (3.17) of the law is reported, and its entry
    is larger than the γ-covered (``"lipschitz"``) one in every group."""
    _scenario, plan, res = small_case
    assert res.validity.startswith("decay") and res.invariant and res.converged
    assert res.certificate.passed and res.decay.worst_decay <= 0.0
    assert res.rates is not None
    assert res.guarantee().startswith("INVARIANT: validity decay")
    sc = load_scenario(SCENARIO, [*SMALL, 'funnel.validity="lipschitz"'])
    res_lip = synthesize_for_plan(plan, sc, verbose=False)
    assert res_lip.validity == "lipschitz" and res_lip.certificate.passed
    assert np.all(res.entry_projection()[1:] > res_lip.entry_projection()[1:])
    # the sector bound of the γ used does not cover the decay funnel: that is the point
    assert not res.gamma_valid


def test_decay_validity_returns_the_gamma_zero_funnel_when_it_meets_the_check(small_case,
                                                                            monkeypatch):
    """When the γ = 0 funnel already meets the decay check, it is returned, certified with its
    own (channel-free) LMIs. The check is replaced by one that always passes, as it would on a
    mildly nonlinear problem."""
    from guidance.funnel import synthesis
    from guidance.funnel.decay import DecayCheck

    def passing(ref, Q_hat, Y_hat, scaling, p, alpha, samples_per_node, rng, **kw):
        N = len(Q_hat)
        return DecayCheck(vdot=np.full(N, -1.0), t_worst=ref.t_nodes.copy(),
                          s_worst=np.eye(13)[np.zeros(N, int)], alpha=alpha,
                          samples=N * samples_per_node)

    monkeypatch.setattr(synthesis, "decay_check", passing)
    _scenario, plan, _res = small_case
    sc = load_scenario(SCENARIO, [*SMALL, 'funnel.validity="decay"'])
    res = synthesize_for_plan(plan, sc, verbose=False)
    assert len(res.iterations) == 1 and np.all(res.gamma == 0.0)
    assert res.certificate.passed and res.converged


def test_zero_iterations_return_the_linearisation_funnel_and_say_it_is_not_invariant(small_case):
    """``funnel.max_iterations = 0``: the γ = 0 funnel of step 2 (close to the thesis's (4.4) at
    N = 30). Its LMIs pass the certificate; its entry is larger than the γ-covered one; the decay
    check on the nonlinear model finds it violated, and the result says so."""
    _scenario, plan, res_lip = small_case
    sc = load_scenario(SCENARIO, [*SMALL, "funnel.max_iterations=0"])
    res = synthesize_for_plan(plan, sc, verbose=False)
    assert res.certificate.passed
    assert len(res.iterations) == 1 and not res.converged and not res.gamma_valid
    assert np.all(res.gamma == 0.0)
    assert np.all(res.entry_projection()[1:] > res_lip.entry_projection()[1:])
    assert res.decay.worst_decay > 0.0


def test_unknown_validity_is_one_line_bad_input(capsys, tmp_path):
    from pdgsim.cli import main

    code = main(["plan", SCENARIO, "--set", 'funnel.validity="sometimes"', "--funnel",
                 "--out", str(tmp_path / "plan.npz")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.count("\n") == 0 and "funnel.validity: must be one of decay, lipschitz" in err


@pytest.mark.slow
def test_window_refinement_keeps_the_checks_and_never_shrinks_the_entry(small_case):
    """``funnel.window_refine`` (default): one more solve with c per node window after the
    bisection. A smaller γ only relaxes the LMIs, so the entry volume (the objective,
    log det Q(t_0)) of the default funnel is at least that of the bisection alone, and it carries
    the same two certificates."""
    _scenario, plan, ref = small_case
    sc = load_scenario(SCENARIO, [*SMALL, "funnel.window_refine=false"])
    res = synthesize_for_plan(plan, sc, verbose=False)
    assert ref.invariant and ref.certificate.passed and ref.decay.worst_decay <= 0.0
    assert res.invariant and ref.validity.startswith("decay")
    assert len(ref.iterations) in (len(res.iterations), len(res.iterations) + 1)
    assert np.linalg.slogdet(ref.Q[0])[1] >= np.linalg.slogdet(res.Q[0])[1] - 1e-3


def test_rate_lmis_keep_the_rate_limits_with_a_larger_entry_than_scaling(small_case):
    """``funnel.rate_limits = "lmi"``: the law's command rate (3.17) in the SDP, about the last
    funnel's gain, then the scaling for what is left. The funnel carries both certificates, its
    law keeps (3.17) at the fresh sampled points (an independent stream), and its entry is larger
    in every component than that of the scaling alone (``"scale"``)."""
    _scenario, plan, _ref = small_case
    lmi = synthesize_for_plan(plan, load_scenario(SCENARIO, [*SMALL, 'funnel.rate_limits="lmi"']),
                              verbose=False)
    assert lmi.invariant and lmi.certificate.passed and lmi.decay.worst_decay <= 0.0
    assert lmi.rates is not None and lmi.rates.holds
    assert "as LMIs" in lmi.validity
    scale = synthesize_for_plan(plan, load_scenario(SCENARIO, [*SMALL,
                                                               'funnel.rate_limits="scale"']),
                                verbose=False)
    assert np.all(lmi.entry_projection()[1:] > scale.entry_projection()[1:])


def test_warm_start_from_the_funnels_own_c_gives_it_in_one_channel_solve(small_case):
    """``warm_c`` (a front point's neighbour): warm-started from the c per node of the default
    funnel (``FunnelResult.c_nodes``), the search solves that SDP and 3/4 of it; the first meets
    the check, so the funnel is the same bit for bit (or, where 3/4 c meets it too, that one,
    no smaller), with its certificates, after two channel solves; a warm start that misses
    (c = 0 at every node) falls back to the bisection and returns the
    same funnel as the cold synthesis, bit for bit.

    The fallback is flown with ``funnel.threads = 1`` (every solve in turn, none started in
    advance; the default 2 runs the search's solves and the final checks side by side, the
    bisection's next step started before the current one is known): its funnel, γ, validity,
    decay check and iteration table (less the warm start's row) are those of the default
    two-thread synthesis, so one synthesis checks both (it was two, ~30 s each)."""
    import dataclasses

    from guidance.funnel.synthesis import synthesize_funnel
    from pdgsim.planning.funnel import funnel_settings

    scenario, plan, ref = small_case
    assert ref.c_nodes is not None and ref.c_nodes.shape == (5,) and np.all(ref.c_nodes > 0)

    def synth(warm, **settings):
        return synthesize_funnel(plan.t, plan.x, plan.u, scenario.vehicle, scenario.environment,
                                 scenario.constraints,
                                 dataclasses.replace(funnel_settings(scenario), **settings),
                                 seed=scenario.seed, warm_c=warm)

    res = synth(ref.c_nodes)
    assert res.invariant and res.certificate.passed
    if np.array_equal(res.c_nodes, ref.c_nodes):
        assert np.array_equal(res.Q, ref.Q) and np.array_equal(res.Y, ref.Y)
    else:  # the step down met the check
        np.testing.assert_allclose(res.c_nodes, 0.75 * ref.c_nodes, rtol=1e-9)
        assert np.linalg.slogdet(res.Q[0])[1] >= np.linalg.slogdet(ref.Q[0])[1] - 1e-3
    assert len(res.iterations) in (2, 3) and "warm" in res.validity  # γ = 0, the warm c, 3/4 c
    cold = synth(np.zeros(5), threads=1)
    assert cold.invariant and cold.certificate.passed and cold.decay.worst_decay <= 0.0
    assert np.array_equal(cold.Q, ref.Q) and np.array_equal(cold.Y, ref.Y)
    assert np.array_equal(cold.gamma, ref.gamma) and cold.validity == ref.validity
    assert cold.decay.worst_decay == ref.decay.worst_decay
    rows = [(r.status, r.solver_iterations) for r in cold.iterations]
    assert rows[:1] + rows[2:] == [(r.status, r.solver_iterations) for r in ref.iterations]
