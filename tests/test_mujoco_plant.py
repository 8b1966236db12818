"""Physics tests of the MuJoCo truth plant (pdgsim.simulation.plants.mujoco_plant).

MuJoCo integrates the rigid body; these tests hold it against closed-form results and against an
independent RK4 integration of the analytic model (guidance.dynamics.dynamics, eqs. 3.9 / 4.5)
done here, far above the ground.
"""

from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from guidance.attitude import dcm_body_from_inertial
from guidance.dynamics import aerodynamic_force, dynamics
from guidance.params import model_params
from pdgsim.config.scenario import ScenarioError, load_scenario, loads_scenario, to_toml
from pdgsim.config.wind import WindSettings
from pdgsim.errors import BadInput
from pdgsim.simulation.disturbance import DisturbanceSchedule
from pdgsim.simulation.plants.actuators import ActuatorLimits, Actuators
from pdgsim.simulation.plants.base import Plant
from pdgsim.simulation.plants.mujoco_plant import MujocoPlant
from pdgsim.simulation.wind import WindField

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
THESIS = SCENARIOS / "thesis.toml"
NO_RCS = SCENARIOS / "divert_no_rcs.toml"
HIGH_UP = "initial.position=[200.0, 0.0, 3000.0]"
CONST_J = "plant.scale_inertia_with_mass=false"


def _rk4(x: np.ndarray, u: np.ndarray, p, h: float, w: np.ndarray | None = None) -> np.ndarray:
    k1 = dynamics(x, u, p, w)
    k2 = dynamics(x + 0.5 * h * k1, u, p, w)
    k3 = dynamics(x + 0.5 * h * k2, u, p, w)
    k4 = dynamics(x + h * k3, u, p, w)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _profile(t: float) -> np.ndarray:
    """Thrust, gimbal and torque all changing, inside every actuator limit of the thesis."""
    thrust = 4.2e5 + 1.5e5 * math.sin(0.3 * t)
    gimbal = math.radians(3.0) * math.sin(0.5 * t)
    return np.array([
        thrust * math.sin(gimbal), 0.3 * thrust * math.sin(gimbal) * math.cos(0.7 * t),
        thrust * math.cos(gimbal), 3e3 * math.sin(0.4 * t), -2e3 * math.cos(0.6 * t),
        500.0 * math.sin(t),
    ])


def _compare(scenario, control, duration: float, disturbance=None, x0=None, dt: float = 0.02):
    """Fly both models under the same zero-order-hold control; max |Δr|, max |ΔΘ| (deg), |Δm|."""
    p = model_params(scenario.vehicle, scenario.environment)
    plant = MujocoPlant(scenario, disturbance=disturbance)
    x = scenario.initial_state() if x0 is None else np.asarray(x0, float)
    plant.reset(x, 0.0)
    dr = dth = dm = 0.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        u = control(t)
        plant.step(u, dt)
        x = _rk4(x, u, p, dt, None if disturbance is None else disturbance(t))
        y = plant.state()
        dr = max(dr, float(np.linalg.norm(y[1:4] - x[1:4])))
        dth = max(dth, math.degrees(float(np.abs(y[7:10] - x[7:10]).max())))
        dm = max(dm, abs(float(y[0] - x[0])))
    assert not plant.pop_events()  # no touchdown, divergence or engine cut up there
    return dr, dth, dm, x, plant


def _drop(scenario, vz: float, vx: float, pitch_deg: float, gap: float, t_max: float):
    """Release the vehicle with its lowest foot ``gap`` above the ground, at hover thrust."""
    s = scenario.section("plant")
    th = np.radians([0.0, pitch_deg, 0.0])
    c_ib = dcm_body_from_inertial(th).T
    feet = np.array([[r * c, r * sn, -(s.touchdown_height - s.foot_radius)]
                     for c, sn in ((1, 0), (-1, 0), (0, 1), (0, -1)) for r in [s.leg_radius]])
    z0 = gap + s.foot_radius - float((feet @ c_ib.T)[:, 2].min())
    plant = MujocoPlant(scenario)
    mass = 30000.0
    plant.reset(np.concatenate([[mass, 0.0, 0.0, z0, vx, 0.0, vz], th, np.zeros(3)]), 0.0)
    hover = np.array([0.0, 0.0, mass * 9.81, 0.0, 0.0, 0.0])
    events = []
    while plant.t < t_max and not any(e.event == "settled" for e in events):
        plant.step(hover, 0.02)
        events += plant.pop_events()
    return plant, {e.event: e for e in events}


# ------------------------------------------------------------------------------------ flight


def test_plant_protocol_and_initial_state():
    s = load_scenario(THESIS)
    plant = MujocoPlant(s)
    assert isinstance(plant, Plant) and plant.name == "mujoco"
    np.testing.assert_allclose(plant.state(), s.initial_state(), atol=1e-9)
    x0 = s.initial_state()
    x0[7:10] = [0.3, -0.4, 1.2]  # Θ → quaternion → Θ round trip
    x0[10:13] = [0.01, -0.02, 0.03]
    plant.reset(x0, 5.0)
    assert plant.t == 5.0
    np.testing.assert_allclose(plant.state(), x0, atol=1e-9)
    for k in range(25):
        plant.step(_profile(0.02 * k), 0.02)
    # body + feet: the reported CoM and its velocity are MuJoCo's own subtree CoM and velocity
    mujoco.mj_forward(plant.model, plant.data)
    mujoco.mj_subtreeVel(plant.model, plant.data)
    vid = plant.model.body("vehicle").id
    x = plant.state()
    np.testing.assert_allclose(x[1:4], plant.data.subtree_com[vid], atol=1e-8)
    np.testing.assert_allclose(x[4:7], plant.data.subtree_linvel[vid], atol=1e-8)


def test_agrees_with_analytic_model_high_up():
    """10 s of flight with throttle, gimbal and RCS changes; constant J as in the thesis model."""
    s = load_scenario(THESIS, [HIGH_UP, CONST_J])
    dr, dth, dm, _, _ = _compare(s, _profile, 10.0)
    # the issue asks for 0.5 m / 0.5 deg / 1 kg; the plant does two orders of magnitude better
    assert dr < 0.05 and dth < 0.05 and dm < 0.1, (dr, dth, dm)


def test_force_updates_every_step_agree_with_held_forces():
    """The accuracy cost of holding drag and mass over 20 ms updates (mj_step nstep=k)."""
    s_fast = load_scenario(THESIS, [HIGH_UP, CONST_J])
    s_ref = load_scenario(THESIS, [HIGH_UP, CONST_J, "plant.force_update_s=0.0"])
    a, b = MujocoPlant(s_fast), MujocoPlant(s_ref)
    for k in range(250):
        u = _profile(0.02 * k)
        a.step(u, 0.02)
        b.step(u, 0.02)
    xa, xb = a.state(), b.state()
    assert np.linalg.norm(xa[1:4] - xb[1:4]) < 0.01
    assert math.degrees(np.abs(xa[7:10] - xb[7:10]).max()) < 0.01


def test_acceleration_follows_thrust_over_depleting_mass():
    """Thrust-only vertical flight: v(t) = (F/|ṁ|) ln(m0/m(t)) - g t with m(t) = m0 - |ṁ| t."""
    s = load_scenario(THESIS, [HIGH_UP, "initial.velocity=[0.0, 0.0, 0.0]",
                               "environment.air_density=0.0"])
    p = model_params(s.vehicle, s.environment)
    plant = MujocoPlant(s)
    f, m0, g = 8.0e5, s.initial.mass, 9.81
    mdot = p.alpha * f + p.beta
    u = np.array([0.0, 0.0, f, 0.0, 0.0, 0.0])
    ts, vs = [], []
    for k in range(1, 501):  # 10 s, 7.8 t of propellant
        plant.step(u, 0.02)
        x = plant.state()
        ts.append(plant.t)
        vs.append(x[6])
        assert x[0] == pytest.approx(m0 - mdot * plant.t, abs=1e-6)
    t, v = np.array(ts), np.array(vs)
    v_exact = f / mdot * np.log(m0 / (m0 - mdot * t)) - g * t
    np.testing.assert_allclose(v, v_exact, atol=1e-6 * np.abs(v_exact).max())
    # finite-difference accelerations track F/m(t) - g as the mass falls by 17 %
    a_fd = np.gradient(v, t)[1:-1]
    np.testing.assert_allclose(a_fd, f / (m0 - mdot * t[1:-1]) - g, rtol=1e-5)
    assert v[-1] - (f / m0 - g) * t[-1] > 10.0  # a constant-mass body would be 10 m/s slower


def test_inertia_scales_with_mass_unless_told_otherwise():
    """Pure RCS torque about x_B: ω(t) = τ m0 / (J0 |ṁ|) ln(m0/m(t)) when J ∝ m, τ t / J0 if not."""
    tau, f = 1.0e4, 5.0e5
    u = np.array([0.0, 0.0, f, tau, 0.0, 0.0])
    for scale in (True, False):
        s = load_scenario(THESIS, [HIGH_UP, "initial.velocity=[0.0, 0.0, 0.0]",
                                   "environment.air_density=0.0",
                                   f"plant.scale_inertia_with_mass={str(scale).lower()}"])
        p = model_params(s.vehicle, s.environment)
        plant = MujocoPlant(s)
        for _ in range(500):
            plant.step(u, 0.02)
        m0, j0, t = s.initial.mass, s.vehicle.inertia[0], plant.t
        mdot = p.alpha * f + p.beta
        expected = (tau * m0 / (j0 * mdot) * math.log(m0 / (m0 - mdot * t)) if scale
                    else tau * t / j0)
        assert plant.state()[10] == pytest.approx(expected, rel=1e-6)


def test_drag_direction_and_magnitude_with_wind():
    """Eq. (3.7) on the air-relative velocity, at the centre of pressure; engine off, no gravity."""
    wind = (3.0, 4.0, 0.0)
    s = loads_scenario(THESIS.read_text(), str(THESIS), [
        HIGH_UP, "environment.gravity=[0.0, 0.0, 0.0]", "constraints.thrust_min=0.0",
        "vehicle.nozzle_area=0.0", f"wind.velocity={list(wind)}", "initial.velocity=[12.0, -5.0, -20.0]",
        "initial.euler_deg=[10.0, -15.0, 30.0]", "vehicle.cp_offset=[0.3, -0.2, 4.0]"])
    p = model_params(s.vehicle, s.environment)
    plant = MujocoPlant(s)
    x0 = plant.state()
    h = 0.02
    plant.step(np.zeros(6), h)
    x1 = plant.state()
    a_body = aerodynamic_force(x0, p, wind=np.array(wind))
    c_ib = dcm_body_from_inertial(x0[7:10]).T
    accel = (x1[4:7] - x0[4:7]) / h
    np.testing.assert_allclose(accel, c_ib @ a_body / x0[0], rtol=2e-3)
    v_air = x0[4:7] - np.array(wind)
    cos = accel @ v_air / (np.linalg.norm(accel) * np.linalg.norm(v_air))
    assert cos == pytest.approx(-1.0, abs=1e-5)  # isotropic C_A: straight against the air flow
    k = 0.5 * s.environment.air_density * s.vehicle.reference_area * s.vehicle.drag_coefficients[0]
    assert np.linalg.norm(accel) * x0[0] == pytest.approx(k * (v_air @ v_air), rel=2e-3)
    omega_dot = (x1[10:13] - x0[10:13]) / h
    np.testing.assert_allclose(omega_dot, np.cross(p.r_cp, a_body) / p.J, rtol=5e-3)
    assert x1[0] == x0[0]  # engine at zero thrust, no back-pressure term: no mass flow


def test_disturbances_match_eq_4_5():
    """Velocity / ω rows as force / torque, position / Euler / mass rows as state kicks."""
    s = load_scenario(THESIS, [HIGH_UP, CONST_J])
    rng = np.random.default_rng(7)
    t_nodes = np.linspace(0.0, 4.0, 5)
    w = rng.uniform(-1.0, 1.0, (4, 13)) * np.r_[np.full(7, 0.1), np.full(6, 0.01)]
    schedule = DisturbanceSchedule(t_nodes=t_nodes, w=w)
    dr, dth, dm, _, _ = _compare(s, _profile, 4.0, disturbance=schedule)
    assert dr < 0.02 and dth < 0.02 and dm < 0.05, (dr, dth, dm)
    dr0, dth0, _, _, _ = _compare(s, _profile, 4.0)  # the schedule really acts
    undisturbed = MujocoPlant(s)
    disturbed = MujocoPlant(s, disturbance=schedule)
    for k in range(200):
        undisturbed.step(_profile(0.02 * k), 0.02)
        disturbed.step(_profile(0.02 * k), 0.02)
    assert np.linalg.norm(undisturbed.state()[1:4] - disturbed.state()[1:4]) > 10 * (dr + dr0)


def test_no_rcs_vehicle_turns_with_the_gimbal_only():
    """The divert vehicle: torque_max = 0, engine pivot 14 m below the CoM, gimbal limit 7°."""
    s = load_scenario(NO_RCS, ["initial.position=[250.0, -100.0, 3000.0]", CONST_J])

    def control(t: float) -> np.ndarray:
        thrust = 5.0e5 + 1.0e5 * math.sin(0.4 * t)
        g = math.radians(2.0) * math.sin(0.8 * t)
        return np.array([thrust * math.sin(g), -0.5 * thrust * math.sin(g), thrust * math.cos(g),
                         5e3, -5e3, 1e3])  # the RCS request must come to nothing

    dr, dth, dm, x, plant = _compare(s, lambda t: control(t) * np.r_[1, 1, 1, 0, 0, 0], 5.0)
    assert dr < 0.05 and dth < 0.05 and dm < 0.1, (dr, dth, dm)
    plant.reset(s.initial_state())
    for k in range(250):
        plant.step(control(0.02 * k), 0.02)
        assert np.all(plant.applied_control()[3:] == 0.0)
    np.testing.assert_allclose(plant.state()[1:4], x[1:4], atol=0.05)
    assert abs(x[8]) > math.radians(1.0)  # the gimbal did turn the vehicle


def test_actuator_limits_are_applied():
    """Thrust range (3.14), gimbal cone (3.16), rate limits in the form of eq. (3.17), RCS (3.18)."""
    rate = math.radians(10.0)
    lim = ActuatorLimits(thrust_min=1e5, thrust_max=1e6, gimbal_max=math.radians(10.0),
                         throttle_rate_max=8e4, gimbal_rate_max=rate, torque_max=1e4)
    act = Actuators(lim)
    out = act.update(np.array([0.0, 0.0, 5e5, 2e4, -3e4, 10.0]), 0.02)
    np.testing.assert_allclose(out, [0.0, 0.0, 5e5, 1e4, -1e4, 10.0])  # first command, RCS clipped
    out = act.update(np.array([0.0, 0.0, 9e5, 0, 0, 0]), 0.02)
    assert out[2] == pytest.approx(5e5 + 8e4 * 0.02, rel=1e-8)  # axial thrust rate
    f_z = out[2]
    tilted = 5e5 * np.array([math.sin(0.5), 0.0, math.cos(0.5)])
    out = act.update(np.r_[tilted, 0, 0, 0], 0.02)
    assert out[2] == pytest.approx(f_z - 8e4 * 0.02, rel=1e-8)
    # lateral: δ̇_max F_z h with F_z at both ends of the interval (here the smaller, the end)
    assert out[0] == pytest.approx(rate * out[2] * 0.02, rel=1e-8)
    for _ in range(300):
        out = act.update(np.r_[tilted, 0, 0, 0], 0.02)
    assert math.degrees(math.atan2(out[0], out[2])) == pytest.approx(10.0)  # gimbal cone
    assert np.linalg.norm(out[:3]) == pytest.approx(5e5)
    out = act.update(np.r_[1e7 * tilted / 5e5, 0, 0, 0], 0.02)
    assert np.linalg.norm(out[:3]) <= 1e6 * (1 + 1e-12)
    for _ in range(1000):
        out = act.update(np.zeros(6), 0.02)
    assert np.linalg.norm(out[:3]) == pytest.approx(1e5)  # zero command: F_min, engine stays lit
    act.cut()
    assert np.all(act.update(np.r_[tilted, 0, 0, 0], 0.02)[:3] == 0.0)


def test_physical_rate_limits_bound_magnitude_rate_and_gimbal_angle_rate():
    lim = ActuatorLimits(thrust_min=1e5, thrust_max=1e6, gimbal_max=math.radians(20.0),
                         throttle_rate_max=8e4, gimbal_rate_max=math.radians(10.0),
                         torque_max=0.0, rate_form="physical")
    act = Actuators(lim)
    act.update(np.array([0.0, 0.0, 5e5, 0, 0, 0]), 0.02)
    target = 7e5 * np.array([math.sin(0.3), 0.0, math.cos(0.3)])
    angle = 0.0
    for k in range(1, 6):
        out = act.update(np.r_[target, 0, 0, 0], 0.02)
        assert np.linalg.norm(out[:3]) == pytest.approx(5e5 + 8e4 * 0.02 * k, rel=1e-8)
        new = math.atan2(out[0], out[2])
        assert new - angle == pytest.approx(math.radians(10.0) * 0.02, rel=1e-8)
        angle = new
    with pytest.raises(ValueError, match="rate_form"):
        ActuatorLimits(1e5, 1e6, None, None, None, 0.0, rate_form="bogus")
    with pytest.raises(BadInput, match="plant.rate_limits"):
        MujocoPlant(load_scenario(THESIS, ['plant.rate_limits="bogus"']))


def test_actuator_lag_is_first_order():
    lim = ActuatorLimits(thrust_min=0.0, thrust_max=1e6, gimbal_max=None, throttle_rate_max=None,
                         gimbal_rate_max=None, torque_max=1e4, lag_s=0.2)
    act = Actuators(lim)
    act.update(np.array([0.0, 0.0, 2e5, 0.0, 0.0, 0.0]), 0.02)
    for k in range(1, 11):
        out = act.update(np.array([0.0, 0.0, 6e5, 0.0, 1e3, 0.0]), 0.02)
        decay = math.exp(-0.02 * k / 0.2)
        assert out[2] == pytest.approx(6e5 - 4e5 * decay)
        assert out[4] == pytest.approx(1e3 * (1.0 - decay))


# ------------------------------------------------------------------------------------ ground


def test_drop_at_1_m_per_s_stands_upright():
    """From CoM 20 m at -1 m/s with hover thrust, cut at contact: the vehicle stands on its legs."""
    s = load_scenario(THESIS)
    plant, ev = _drop(s, vz=-1.0, vx=0.0, pitch_deg=0.0, gap=0.01, t_max=5.0)
    td = ev["touchdown"].data
    assert td["contact"] == "foot"
    assert td["vertical_speed"] == pytest.approx(1.0, abs=0.01) and td["horizontal_speed"] < 1e-6
    assert td["tilt_deg"] < 1e-6 and ev["touchdown"].t == pytest.approx(0.01, abs=0.003)
    assert ev["engine_cut"].data["reason"] == "touchdown"
    assert ev["settled"].data["upright"] is True
    x = plant.state()
    assert 19.5 < x[3] < 20.0  # the legs carry the vehicle, compressed by a few cm
    assert np.linalg.norm(x[4:7]) < 0.05 and math.degrees(np.abs(x[7:9]).max()) < 0.01
    assert np.all(plant.applied_control()[:3] == 0.0)
    summary = plant.touchdown
    assert summary["settled"] and summary["upright"] and summary["final_tilt_deg"] < 0.01


def test_drop_at_5_m_per_s_tilted_reports_touchdown_and_settles_upright():
    s = load_scenario(THESIS)
    plant, ev = _drop(s, vz=-5.0, vx=1.0, pitch_deg=5.0, gap=0.05, t_max=12.0)
    td = ev["touchdown"].data
    assert td["contact"] == "foot"
    assert td["vertical_speed"] == pytest.approx(5.0, abs=0.05)
    assert td["horizontal_speed"] == pytest.approx(1.0, abs=0.02)
    assert td["tilt_deg"] == pytest.approx(5.0, abs=0.05)
    assert "settled" in ev and ev["settled"].data["upright"] is True
    summary = plant.touchdown
    assert summary["vertical_speed"] == td["vertical_speed"] and summary["final_tilt_deg"] < 1.0
    assert 19.5 < plant.state()[3] < 20.0


def _brake_for(plant: MujocoPlant, x0: np.ndarray, told: bool, t_end: float = 2.0) -> list:
    """Events of a flight from ``x0`` braking at twice the weight of 30 t until ``t_end``,
    the plant told at once that the final time has come (``told``)."""
    brake = np.array([0.0, 0.0, 2.0 * 30000.0 * 9.81, 0.0, 0.0, 0.0])
    plant.reset(x0, 0.0)
    if told:
        plant.final_time()
    events = []
    while plant.t < t_end:
        plant.step(brake, 0.02)
        events += plant.pop_events()
    return events


def test_final_cutoff_cuts_the_engine_near_the_ground_after_t_f():
    """A vehicle braking at twice its weight with its feet 0.3 m up climbs away; told that the
    final time has come, the plant cuts the engine (within plant.final_cutoff_height = 0.4 m),
    and it falls onto its legs at the free-fall speed sqrt(v0² + 2 g gap) (hand-computed)."""
    s = load_scenario(THESIS)
    sp = s.section("plant")
    z0 = 0.3 + sp.touchdown_height
    x0 = np.concatenate([[30000.0, 0.0, 0.0, z0, 0.0, 0.0, -1.0], np.zeros(6)])
    for told in (False, True):
        plant = MujocoPlant(s)
        ev = {e.event: e for e in _brake_for(plant, x0, told)}
        if not told:  # the engine stays lit: the vehicle stops and climbs, no touchdown
            assert "touchdown" not in ev and "engine_cut" not in ev and plant.state()[3] > z0 + 1
            continue
        assert ev["engine_cut"].data["reason"] == "final cutoff" and ev["engine_cut"].t == 0.0
        td = ev["touchdown"].data
        assert td["vertical_speed"] == pytest.approx(math.sqrt(1.0 + 2 * 9.81 * 0.3), abs=0.02)
    # higher up the cut waits until the feet come within the height
    plant = MujocoPlant(s)
    plant.reset(np.concatenate([[30000.0, 0.0, 0.0, sp.touchdown_height + 2.0, 0.0, 0.0, -1.0],
                                np.zeros(6)]), 0.0)
    plant.final_time()
    events = []
    hover = np.array([0.0, 0.0, 30000.0 * 9.81, 0.0, 0.0, 0.0])
    while plant.t < 3.0 and not events:
        plant.step(hover, 0.02)
        events += plant.pop_events()
    assert events[0].event == "engine_cut"
    assert plant.state()[3] - sp.touchdown_height == pytest.approx(sp.final_cutoff_height,
                                                                    abs=0.03)


def test_final_apex_cutoff_cuts_the_engine_when_the_descent_stops():
    """Braking at twice its weight from 1 m/s with its feet 1 m up, the vehicle stops after
    v²/(2 g) = 0.051 m; with only the apex cutoff armed the engine is cut there and it falls from
    the apex at sqrt(2 g h_apex) (hand-computed); a descending vehicle keeps its engine."""
    s = load_scenario(THESIS, ["plant.final_cutoff_height=0"])
    sp = s.section("plant")
    x0 = np.concatenate([[30000.0, 0.0, 0.0, sp.touchdown_height + 1.0, 0.0, 0.0, -1.0],
                         np.zeros(6)])
    ev = {e.event: e for e in _brake_for(MujocoPlant(s), x0, True)}
    assert ev["engine_cut"].data["reason"] == "final apex"
    assert ev["engine_cut"].t == pytest.approx(1.0 / 9.81, abs=0.03)  # v = 0 after v0 / g
    h_apex = 1.0 - 1.0 / (2 * 9.81)
    assert ev["touchdown"].data["vertical_speed"] == pytest.approx(math.sqrt(2 * 9.81 * h_apex),
                                                                   abs=0.05)


def test_toppling_vehicle_is_not_upright():
    """Tilted 40° (beyond the 24° tip-over angle of 9 m legs under a 20 m CoM): it falls over."""
    s = load_scenario(THESIS)
    plant, ev = _drop(s, vz=0.0, vx=0.0, pitch_deg=40.0, gap=0.02, t_max=20.0)
    assert "touchdown" in ev and ev["touchdown"].data["contact"] == "foot"
    assert ev["settled"].data["upright"] is False and ev["settled"].data["tilt_deg"] > 60.0
    # the airframe hits the ground as it falls over, after the feet: logged once
    assert ev["airframe_contact"].t > ev["touchdown"].t


def test_engine_flames_out_at_dry_mass():
    s = load_scenario(THESIS, [HIGH_UP, "initial.mass=25300.0"])  # ~0.5 s of propellant
    plant = MujocoPlant(s)
    u = np.array([0.0, 0.0, 5e5, 0.0, 0.0, 0.0])
    events = []
    for _ in range(50):
        plant.step(u, 0.02)
        events += plant.pop_events()
    assert [(e.event, e.data["reason"]) for e in events] == [("engine_cut", "propellant exhausted")]
    p = model_params(s.vehicle, s.environment)
    assert events[0].t == pytest.approx(300.0 / (p.alpha * 5e5 + p.beta), abs=0.003)
    assert plant.state()[0] == s.vehicle.dry_mass and np.all(plant.applied_control()[:3] == 0.0)


def test_divergence_is_reported_and_stops_the_plant():
    s = load_scenario(THESIS, ["plant.divergence_speed=5.0"])  # the thesis start is at 18 m/s
    plant = MujocoPlant(s)
    plant.step(_profile(0.0), 0.1)
    events = plant.pop_events()
    assert [e.event for e in events] == ["divergence"]
    x = plant.state()
    plant.step(_profile(0.0), 0.1)
    np.testing.assert_array_equal(plant.state(), x)
    assert plant.t == pytest.approx(0.2)


# ------------------------------------------------------------------------------------ misc


def test_same_seed_same_log_and_wind_changes_the_flight():
    s = load_scenario(THESIS, ["wind.velocity=[4.0, -2.0, 0.0]", "wind.gust_intensity=3.0"])
    schedule = DisturbanceSchedule(t_nodes=np.linspace(0.0, 3.0, 4),
                                   w=np.random.default_rng(3).uniform(-0.1, 0.1, (3, 13)))

    def log(seed: int, scenario=s) -> np.ndarray:
        plant = MujocoPlant(scenario, disturbance=schedule, rng=np.random.default_rng([seed, 0]))
        out = []
        for k in range(150):
            plant.step(_profile(0.02 * k), 0.02)
            out.append(plant.state())
        return np.array(out)

    a, b, c = log(1), log(1), log(2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    calm = log(1, load_scenario(THESIS))
    assert np.abs(calm[-1, 4:7] - a[-1, 4:7]).max() > 1e-3


def test_uneven_step_durations_keep_exact_time():
    s = load_scenario(THESIS, [HIGH_UP])
    a, b = MujocoPlant(s), MujocoPlant(s)
    u = _profile(0.0)
    for h in (0.013, 0.0071, 0.02, 0.0599):
        a.step(u, h)
    b.step(u, 0.1)
    assert a.t == pytest.approx(0.1, abs=1e-12) and b.t == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(a.state(), b.state(), rtol=1e-9, atol=1e-6)


def test_wind_gusts_have_the_dryden_statistics():
    settings = WindSettings(velocity=(5.0, 0.0, 0.0), gust_intensity=2.0, gust_length_scale=40.0,
                            gust_airspeed=20.0, gust_sample_s=0.05)
    field = WindField(settings, np.random.default_rng(11))
    t = np.arange(0.0, 4000.0, 0.05)
    g = np.array([field(ti) for ti in t]) - settings.velocity
    assert np.all(np.abs(g.std(axis=0) - 2.0) < 0.15)
    lag = round(2.0 / 0.05)  # τ = L / V = 2 s: correlation e^-1
    rho = (g[:-lag] * g[lag:]).mean(axis=0) / g.var(axis=0)
    assert np.all(np.abs(rho - math.exp(-1.0)) < 0.08)
    again = WindField(settings, np.random.default_rng(11))
    assert np.array_equal(again(123.456), field(123.456))  # order of queries does not matter
    calm = WindField(WindSettings(velocity=(1.0, 2.0, 3.0)), np.random.default_rng(0))
    np.testing.assert_array_equal(calm(17.0), [1.0, 2.0, 3.0])


def test_plant_and_wind_tables_are_validated():
    s = load_scenario(THESIS)
    assert s.section("plant").timestep > 0 and s.section("wind").gust_intensity == 0.0
    assert "[plant]" in to_toml(s) and "[wind]" in to_toml(s)
    assert loads_scenario(to_toml(s)).section("plant") == s.section("plant")
    with pytest.raises(ScenarioError, match="plant.timestep"):
        load_scenario(THESIS, ["plant.timestep=-0.001"])
    with pytest.raises(ScenarioError, match="plant.bogus: unknown key"):
        load_scenario(THESIS, ["plant.bogus=1"])
    with pytest.raises(ScenarioError, match="wind.velocity"):
        load_scenario(THESIS, ["wind.velocity=[1.0, 2.0]"])
    with pytest.raises(BadInput, match="plant.leg_damping"):
        MujocoPlant(load_scenario(THESIS, ["plant.leg_damping=1e7"]))
    with pytest.raises(BadInput, match="vehicle.inertia"):
        MujocoPlant(load_scenario(THESIS, ["plant.foot_mass=2000.0"]))


def test_thesis_plan_open_loop_on_both_plants():
    """The done criterion of the issue: ≤ 0.5 m, ≤ 0.5°, final masses within 1 kg."""
    from pdgsim.planning import reference as planning
    from pdgsim.controllers.open_loop import OpenLoopController
    from pdgsim.simulation.plants.analytic import AnalyticPlant

    s = load_scenario(THESIS, [CONST_J])
    plan = planning.plan_scenario(s)
    assert plan.converged
    ctl = OpenLoopController(plan, s)
    analytic, truth = AnalyticPlant(s), MujocoPlant(s)
    t, t_f, period, k = 0.0, float(plan.t[-1]), 1.0 / s.sim.sample_rate_hz, 0
    analytic.reset(s.initial_state(), 0.0)
    truth.reset(s.initial_state(), 0.0)
    dr = dth = 0.0
    while t < t_f - 1e-9:
        u = ctl.update(t, analytic.state()).u
        t_next = min((k + 1) * period, t_f)
        analytic.step(u, t_next - t)
        truth.step(u, t_next - t)
        xa, xm = analytic.state(), truth.state()
        dr = max(dr, float(np.linalg.norm(xa[1:4] - xm[1:4])))
        dth = max(dth, math.degrees(float(np.abs(xa[7:10] - xm[7:10]).max())))
        t, k = t_next, k + 1
    assert dr <= 0.5 and dth <= 0.5 and abs(xa[0] - xm[0]) <= 1.0, (dr, dth, xa[0] - xm[0])
    assert truth.settle(max_time_s=5.0)
    td = truth.touchdown
    assert td["vertical_speed"] == pytest.approx(1.0, abs=0.1) and td["upright"]
    assert td["t"] == pytest.approx(t_f, abs=0.05)
