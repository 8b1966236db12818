"""Planner margins (room reserved for feedback) and the ``[control]`` table.

The planner plans to (1 − margin) × the speed (3.13) and rate (3.17) limits; plan checks keep the
true limits; zero margins give exactly today's plan. ``scenarios/thesis_funnel.toml`` is the
thesis case planned with margins for the funnel. The funnel controller takes its rate-limit
option from ``[control]``.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from guidance.landing import constraint_violations, landing_problem, planning_constraints
from guidance.params import Constraints
from guidance.scvx import scvx
from pdgsim.config.scenario import ScenarioError, load_scenario, loads_scenario, to_toml
from pdgsim.controllers import make_controller
from pdgsim.planning.reference import scenario_problem, scvx_settings, solve_scenario
from tests.conftest import SCENARIOS

MARGINS = ["planner.speed_margin=0.1", "planner.throttle_rate_margin=0.25",
           "planner.gimbal_rate_margin=0.25"]


def _rates(t: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|Ḟ_z| (N/s) and the gimbal rate ||ΔF_xy|| / (Δt min F_z) (deg/s) per interval, (3.17)."""
    dt = np.diff(t)
    fz = np.minimum(u[:-1, 2], u[1:, 2])
    throttle = np.abs(np.diff(u[:, 2])) / dt
    gimbal = np.degrees(np.linalg.norm(np.diff(u[:, :2], axis=0), axis=1) / dt / fz)
    return throttle, gimbal


@pytest.fixture(scope="module")
def plans():
    """The thesis plan and the thesis_funnel plan (N = 30, SCvx only: well under a second each)."""
    thesis = load_scenario(SCENARIOS / "thesis.toml")
    funnel = load_scenario(SCENARIOS / "thesis_funnel.toml")
    return (thesis, *solve_scenario(thesis)), (funnel, *solve_scenario(funnel))


def test_planning_constraints_tighten_only_the_three_limits() -> None:
    c = Constraints()
    p = planning_constraints(c, 0.1, 0.25, 0.5)
    assert p.speed_max == pytest.approx(27.0) and p.throttle_rate_max == pytest.approx(6.0e4)
    assert p.gimbal_rate_max_deg == pytest.approx(5.0)
    assert dataclasses.replace(p, speed_max=c.speed_max, throttle_rate_max=c.throttle_rate_max,
                               gimbal_rate_max_deg=c.gimbal_rate_max_deg) == c
    assert planning_constraints(c) is c
    off = Constraints(speed_max=None, throttle_rate_max=None, gimbal_rate_max_deg=None)
    assert planning_constraints(off, 0.5, 0.5, 0.5) == off  # disabled stays disabled
    for bad in (-0.01, 0.95):
        with pytest.raises(ValueError, match="planner margin"):
            planning_constraints(c, throttle_rate_margin=bad)


def test_zero_margins_give_the_unmargined_plan_bit_for_bit() -> None:
    """Explicit zero margins through the scenario == the problem built without margins."""
    s = load_scenario(SCENARIOS / "thesis.toml",
                      ["planner.nodes=8"] + [m.split("=")[0] + "=0.0" for m in MARGINS])
    plan, _ = solve_scenario(s)
    bare = landing_problem(s.vehicle, s.environment, s.constraints, s.initial_state(),
                           s.terminal_state(), s.planner.nodes)
    ref = scvx(bare, scvx_settings(s)).trajectory
    assert plan.converged
    for a, b in ((plan.t, ref.t), (plan.x, ref.x), (plan.u, ref.u)):
        np.testing.assert_array_equal(a, b)


def test_a_replan_problem_has_its_start_nodes_and_the_planner_margins() -> None:
    """scenario_problem from another start over fewer nodes (the recompute controller's re-plan)
    keeps the margined limits and the goal of the scenario's own problem."""
    s = load_scenario(SCENARIOS / "thesis_funnel.toml")
    own = scenario_problem(s)
    x = s.initial_state() + np.r_[0.0, 5.0, -3.0, -40.0, np.zeros(9)]
    replan = scenario_problem(s, x, 12)
    np.testing.assert_array_equal(replan.x0, x)
    np.testing.assert_array_equal(replan.xf, own.xf)
    assert replan.nodes == 12 and own.nodes == s.planner.nodes
    assert replan.planned == own.planned != s.constraints


def test_thesis_funnel_plans_inside_the_margins(plans) -> None:
    (_, base, _), (scenario, plan, result) = plans
    assert plan.converged and base.converged
    c = scenario.constraints
    assert (c.speed_max, c.throttle_rate_max, c.gimbal_rate_max_deg) == (30.0, 8.0e4, 10.0)
    speed = np.linalg.norm(plan.x[:, 4:7], axis=1)
    throttle, gimbal = _rates(plan.t, plan.u)
    assert speed.max() <= 19.5 + 1e-5 and throttle.max() <= 6.0e4 * (1 + 1e-6)
    assert gimbal.max() <= 7.5 + 1e-4
    # the unmargined plan rides the limits the margins keep it away from
    base_speed = np.linalg.norm(base.x[:, 4:7], axis=1)
    base_throttle, _ = _rates(base.t, base.u)
    assert base_speed.max() > 29.99 and base_throttle.max() > 7.99e4
    # a tighter problem: not heavier at touchdown, not faster
    assert plan.x[-1, 0] <= base.x[-1, 0] + 1.0 and plan.t[-1] >= base.t[-1] - 1e-6
    # the plan is judged against the true limits: the margin is slack, not a violation
    viol = constraint_violations(scenario_problem(scenario), result.trajectory)
    assert viol["speed (3.13)"] == pytest.approx(-10.5, abs=1e-4)  # speed margin 0.35
    assert viol["throttle rate (3.17)"] == pytest.approx(-2.0e4, rel=1e-4)
    # the resolved scenario in the plan file records the true limits and the margins
    resolved = loads_scenario(plan.scenario)
    assert resolved.constraints == c and resolved.planner.throttle_rate_margin == 0.25


BAD = [
    ("[planner]\nspeed_margin = 0.95", "planner.speed_margin", "<= 0.9"),
    ("[planner]\nthrottle_rate_margin = -0.1", "planner.throttle_rate_margin", ">= 0.0"),
    ("[planner]\ngimbal_rate_margin = 'wide'", "planner.gimbal_rate_margin", "must be a number"),
    ("[control]\nrate_limits = 1", "control.rate_limits", "true or false"),
    ("[control]\nrate_limit = true", "control.rate_limit", "unknown key"),
]


@pytest.mark.parametrize(("text", "key", "reason"), BAD)
def test_bad_margin_or_control_key_is_one_line(text: str, key: str, reason: str) -> None:
    with pytest.raises(ScenarioError) as err:
        loads_scenario(text, "bad.toml")
    msg = str(err.value)
    assert msg.startswith("bad.toml: ") and "\n" not in msg
    assert err.value.key == key and reason in msg


def test_cli_rejects_a_bad_margin_with_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "p.npz"
    proc = subprocess.run([sys.executable, "-m", "pdgsim", "plan", str(SCENARIOS / "thesis.toml"),
                           "--set", "planner.speed_margin=1.5", "--out", str(out)],
                          check=False, capture_output=True, text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "planner.speed_margin" in lines[0] and "<= 0.9" in lines[0]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_control_table_round_trips() -> None:
    s = load_scenario(SCENARIOS / "thesis.toml", ["control.rate_limits=true"] + MARGINS)
    assert s.section("control").rate_limits
    assert loads_scenario(to_toml(s)) == s
    assert not load_scenario(SCENARIOS / "thesis.toml").section("control").rate_limits


def _gain_plan(plan, scenario):
    """The plan with a hand-made funnel: Q = diag(scale²), K feeds velocity error back to thrust
    (2 m/s² per m/s), Y = K Q. Enough to see whether the command is rate limited."""
    n = len(plan.t)
    scale = np.array([1e3, 10, 10, 10, 1, 1, 1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    Q = np.broadcast_to(np.diag(scale**2), (n, 13, 13)).copy()
    K = np.zeros((n, 6, 13))
    K[:, :3, 4:7] = -2.0 * scenario.initial.mass * np.eye(3)
    Y = K @ Q
    return dataclasses.replace(plan, Q=Q, Y=Y, K=K, alpha=0.05)


@pytest.mark.parametrize(("overrides", "keyword", "limited"), [
    ([], {}, False),
    (["control.rate_limits=true"], {}, True),
    (["control.rate_limits=true"], {"rate_limits": False}, False),
    ([], {"rate_limits": True}, True),
])
def test_funnel_controller_takes_rate_limits_from_the_scenario(plans, overrides, keyword, limited):
    """A velocity error of 3 m/s asks for a ~2.7e5 N thrust step: rate limited (3.17) only when
    the scenario's [control] table or an explicit keyword says so (the keyword wins)."""
    (base_sc, base, _), _ = plans
    scenario = load_scenario(SCENARIOS / "thesis.toml", overrides)
    ctrl = make_controller("funnel", _gain_plan(base, base_sc), scenario, **keyword)
    h = 1.0 / scenario.sim.sample_rate_hz
    first = ctrl.update(0.0, base.x[0])
    x = base.x[0].copy()
    x[6] += 3.0
    upd = ctrl.update(h, x)
    assert upd.info["rate_limited"] is limited
    step = abs(upd.u[2] - first.u[2])
    if limited:
        assert step <= scenario.constraints.throttle_rate_max * h * (1 + 1e-6)
        assert "rate_limit" in upd.events
    else:
        assert step > 1e5
    assert math.isfinite(upd.V)
