"""The plan that ends in hover (target.hover) and the terminal descent after it ([descent]).

References the code under test does not share: the hover thrust against the drag written out by
hand, the closed loop integrated on the nonlinear model (3.9) by RK4, the MuJoCo plant's own
touchdown record, and the free-end plan (a hover end is an extra constraint: it cannot save fuel).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from guidance.control.terminal_descent import _zoh, descent_law, hover_control
from guidance.dynamics import jacobians
from guidance.integrate import rk4_step
from guidance.params import model_params
from pdgsim.config.scenario import ScenarioError, load_scenario
from pdgsim.controllers import make_controller
from pdgsim.controllers.descent import TerminalDescent
from pdgsim.evaluation.failures import is_solver_failure
from pdgsim.files.runlog import read_run
from pdgsim.flight.builder import run_scenario
from pdgsim.planning.reference import plan_scenario

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "scenarios" / "thesis.toml"
HOVER = ["target.hover=true"]
DESCENT = HOVER + ["descent.enabled=true"]


@pytest.fixture(scope="module")
def hover_plans():
    """The thesis plan with a free final control and with a hover end (SCvx, N = 30)."""
    free = plan_scenario(load_scenario(THESIS))
    hover = plan_scenario(load_scenario(THESIS, HOVER))
    return free, hover


def test_hover_plan_ends_holding_its_weight(hover_plans):
    free, hover = hover_plans
    assert free.converged and hover.converged
    m_f, u_f = hover.x[-1, 0], hover.u[-1]
    assert u_f[2] == pytest.approx(9.81 * m_f, rel=1e-5)
    assert np.abs(u_f[[0, 1, 3, 4, 5]]).max() < 1e-3 * u_f[2]
    # the thesis's free end brakes at about twice the weight; a hover end costs fuel
    assert free.u[-1, 2] > 1.5 * 9.81 * free.x[-1, 0]
    assert hover.x[-1, 0] < free.x[-1, 0]


def test_hover_control_cancels_gravity_and_drag():
    s = load_scenario(THESIS)
    p = model_params(s.vehicle, s.environment)
    x = np.zeros(13)
    x[0], x[3], x[6] = 30000.0, 20.0, -3.0
    drag = 0.5 * s.environment.air_density * 9.0 * s.vehicle.drag_coefficients[2] \
        * s.vehicle.reference_area  # ½ ρ v² C_A A, upward while descending
    assert hover_control(x, p)[2] == pytest.approx(30000.0 * 9.81 - drag, rel=1e-9)


def test_descent_law_settles_on_the_descent_rate_on_the_nonlinear_model():
    """From 1.8 m/s down, 0.5 m/s sideways and 1° of tilt the law brings the vehicle to the
    descent rate and nulls the sideways speed (RK4 on (3.9), the command held per period)."""
    s = load_scenario(THESIS)
    p = model_params(s.vehicle, s.environment)
    period = 1.0 / s.sim.sample_rate_hz
    x = np.zeros(13)
    x[0], x[1], x[3], x[4], x[6], x[7] = 35000.0, 0.8, 22.0, 0.5, -1.8, math.radians(1.0)
    law = descent_law(0.0, x, np.array([0.0, 0.0, -1.0]), p, period, s.constraints.torque_max)
    a_c, b_c = jacobians(law.x0_ref, hover_control(law.x0_ref, p), p)
    a_d, b_d = _zoh(a_c[1:, 1:], b_c[1:], period)
    assert np.abs(np.linalg.eigvals(a_d + b_d @ law.K[:, 1:])).max() < 1.0
    assert np.all(law.K[:, 0] == 0.0)
    t = 0.0
    for _ in range(int(round(4.0 / period))):
        u, _, _ = law.control(t, x)
        for _ in range(5):
            x = rk4_step(x, u, period / 5, p)
        t += period
    assert x[6] == pytest.approx(-1.0, abs=0.03)
    assert np.hypot(x[4], x[5]) < 0.1 and abs(x[7]) < math.radians(0.3)


def test_descent_needs_a_hover_end():
    with pytest.raises(ScenarioError, match="descent.enabled.*target.hover"):
        load_scenario(THESIS, ["descent.enabled=true"])


def test_descent_lands_the_open_loop_hover_plan_on_mujoco(tmp_path, hover_plans):
    """The open-loop hover plan, 1 m high at t_f: the descent takes it down at 1 m/s and the
    engine is cut at first contact (no terminal cutoff armed); without the descent the plant's
    terminal cutoff cuts it 0.4 m up, and it falls onto its legs at sqrt(1 + 2 g 0.4) m/s."""
    _, hover = hover_plans
    x0 = hover.x[0].copy()
    x0[3] += 1.0
    flown = {}
    for name, over in (("descent", DESCENT), ("plain", HOVER)):
        sc = load_scenario(THESIS, over + ["sim.settle_timeout_s=4"])
        ctrl = make_controller("open-loop", hover, sc)
        assert isinstance(ctrl, TerminalDescent) == (name == "descent")
        flown[name] = run_scenario(sc, hover, "open-loop", "mujoco", tmp_path / f"{name}.mcap",
                                   x0=x0)
    res = flown["descent"]
    events = {e["event"]: e for e in res.events}
    assert "descent" in events and events["engine_cut"]["reason"] == "touchdown"
    phases = [m for m in read_run(tmp_path / "descent.mcap").topic("/pdg/solver")
              if m.get("phase") == "descent"]
    assert phases and not any(is_solver_failure(m["status"]) for m in phases)
    assert res.touchdown is not None and res.touchdown["vertical_speed"] == pytest.approx(1.0,
                                                                                          abs=0.25)
    assert res.touchdown["horizontal_speed"] < 0.3
    plain = {e["event"]: e for e in flown["plain"].events}
    assert plain["engine_cut"]["reason"] == "final cutoff"
    assert flown["plain"].touchdown["vertical_speed"] == pytest.approx(
        math.sqrt(1.0 + 2 * 9.81 * 0.4), abs=0.25)
