"""The funnel controller flies the MuJoCo truth plant (Table 4.2 actuator rate limits on) from
inside the funnel entry and lands by the thesis criterion (§4.5); its command respects (3.17).

The SCvx reference rides the throttle-rate limit (|Ḟ_z| = Ḟ_max on almost every interval of the
thesis plan), so the feedback of (3.66) has no rate authority left and the rate-limited plant
diverges from inside the entry. The plan here is made with planner margins (it plans to 90 % of
v_max and 75 % of Ḟ_max and δ̇_max, ``planner.*_margin``; the scenario keeps the Table 4.2
limits) and flown on the plant with the full limits, the controller limiting its command
by ``control.rate_limits``. One small synthesis per module: N = 5, 20 samples per node, one
γ-iteration.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from guidance.control.funnel_feedback import saturate
from pdgsim.controllers import make_controller
from pdgsim.evaluation.criterion import landing_check
from pdgsim.config.scenario import load_scenario, loads_scenario
from pdgsim.flight.loop import simulate
from pdgsim.planning.funnel import synthesize_for_plan, with_funnel
from pdgsim.planning.reference import plan_scenario
from pdgsim.simulation.plants import make_plant

SCENARIO = "scenarios/thesis.toml"
#: Fly with the controller applying the (3.17) rate limits to its command, as the plant will.
FLY = ["planner.nodes=5", "control.rate_limits=true"]
#: Plan with room for the feedback (scenarios/thesis_funnel.toml before issue 25): to 90 % of
#: the speed limit and 75 % of the Table 4.2 throttle and gimbal rates.
PLAN = FLY + ["planner.speed_margin=0.1", "planner.throttle_rate_margin=0.25",
              "planner.gimbal_rate_margin=0.25",
              "funnel.samples_per_node=20", "funnel.max_iterations=1"]


@pytest.fixture(scope="module")
def margin_case():
    plan_sc = load_scenario(SCENARIO, PLAN)
    plan = plan_scenario(plan_sc)
    assert plan.converged
    assert loads_scenario(plan.scenario).constraints == plan_sc.constraints  # true limits
    res = synthesize_for_plan(plan, plan_sc, verbose=False)
    assert res.certificate.passed
    funnel = with_funnel(plan, res)
    return load_scenario(SCENARIO, FLY), funnel


class _Recorder:
    """Wraps a controller and keeps (t, x, u) of every update."""

    def __init__(self, inner):
        self.inner, self.name, self.log = inner, inner.name, []

    def update(self, t, x):
        upd = self.inner.update(t, x)
        self.log.append((t, np.array(x), np.array(upd.u)))
        return upd


class _Tap:
    """Wraps a plant and keeps (commanded, delivered) control of every hold."""

    def __init__(self, plant):
        self.plant, self.holds = plant, []

    def step(self, u, duration):
        self.plant.step(u, duration)
        self.holds.append((np.array(u), self.plant.applied_control(),
                           self.plant.actuators.engine_on))

    def __getattr__(self, name):
        return getattr(self.plant, name)


def _landed(scenario, x):
    """The thesis §4.5 criterion, as the report evaluates it."""
    return landing_check(x, np.asarray(scenario.target.position),
                         np.asarray(scenario.target.velocity)).success


def test_mujoco_lands_from_inside_the_entry(margin_case):
    """V₀ = 0.25 (half-way to the entry boundary), full Table 4.2 rate limits on the plant: the
    state at t_f meets the thesis criterion and the plant delivers exactly the command."""
    scenario, plan = margin_case
    c = scenario.constraints
    assert c.throttle_rate_max == 8.0e4 and c.gimbal_rate_max_deg == 10.0
    L = np.linalg.cholesky(plan.Q[0])
    rng = np.random.default_rng([scenario.seed, 4])
    t_f = float(plan.t[-1])
    for _ in range(2):
        s = rng.standard_normal(13)
        x0 = plan.x[0] + 0.5 * L @ (s / np.linalg.norm(s))
        ctrl = _Recorder(make_controller("funnel", plan, scenario))
        plant = _Tap(make_plant("mujoco", scenario))
        res = simulate(scenario, plan, ctrl, plant, None, x0=x0)
        assert res.reason in ("settled", "plan_end"), res.reason
        t = np.array([r[0] for r in ctrl.log])
        assert ctrl.inner._law.lyapunov(0.0, x0) == pytest.approx(0.25, rel=1e-6)
        k_f = int(np.argmin(np.abs(t - t_f)))
        assert abs(t[k_f] - t_f) < 1e-9
        x_f = ctrl.log[k_f][1]
        assert _landed(scenario, x_f), x_f
        # the plant's limiter never changes the command in flight (engine lit, up to t_f)
        flight = [(u_cmd, u_app) for (u_cmd, u_app, lit), tk in zip(plant.holds, t)
                  if lit and tk < t_f]
        assert len(flight) > 0.9 * t_f * scenario.sim.sample_rate_hz
        for u_cmd, u_app in flight:
            np.testing.assert_allclose(u_app, u_cmd, rtol=1e-9, atol=1e-6)


def test_command_respects_rate_limits_and_restarts(margin_case):
    """Successive commands differ by at most (3.17) over the hold; a jump of the state is met
    at the limit (event once), and a call at an earlier time starts afresh."""
    scenario, plan = margin_case
    c = scenario.constraints
    ctrl = make_controller("funnel", plan, scenario)
    h = 1.0 / scenario.sim.sample_rate_hz
    first = ctrl.update(0.0, plan.x[0])
    assert first.status == "ok" and first.events == ()
    x = plan.x[0].copy()
    x[4:7] += [1.5, -1.0, -2.0]  # a velocity error: the law asks for a thrust step
    prev, events = first.u, []
    for k in range(1, 6):
        upd = ctrl.update(k * h, x)
        dF = upd.u[:3] - prev[:3]
        assert abs(dF[2]) <= c.throttle_rate_max * h * (1 + 1e-6)
        f_z = max(prev[2], upd.u[2])
        assert math.hypot(dF[0], dF[1]) <= math.radians(c.gimbal_rate_max_deg) * f_z * h * (1 + 1e-6)
        events += list(upd.events)
        prev = upd.u
    assert upd.info["rate_limited"] and upd.status in ("rate_limited", "saturated")
    assert events.count("rate_limit") == 1
    law = np.asarray(upd.info["u_law"])
    assert np.abs(law[:3] - upd.u[:3]).max() > 1e3  # still catching up with the law
    again = ctrl.update(0.0, x)  # time went back: a new run, no rate limit on its first command
    assert not again.info["rate_limited"] and again.status in ("ok", "saturated")
    expected, _ = saturate(np.asarray(again.info["u_law"]), c)
    np.testing.assert_allclose(again.u, expected, rtol=1e-12, atol=1e-9 * np.abs(again.u).max())
