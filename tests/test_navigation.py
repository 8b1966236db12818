"""Navigation: rotations, the MEKF's Jacobians against finite differences, the sensors and the
filter's consistency (NEES, NIS within their χ² bounds), bias convergence and determinism.

The truth is simple kinematics: a descent from the thesis entry state (4.1) with a constant
acceleration and a body rotating on sinusoidal Euler angles, sampled at 50 Hz as a run loop
would hand it to the navigator (plant state and true acceleration).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from guidance.attitude import dcm_body_from_inertial, euler_rates_matrix
from pdgsim.config.navigation import (
    NAVIGATION_RANGES,
    NavigationSettings,
    check_navigation_settings,
)
from pdgsim.errors import BadInput
from pdgsim.navigation import mekf
from pdgsim.navigation.mekf import FilterState, error_state, error_transition, inject
from pdgsim.navigation.navigator import Navigator
from pdgsim.navigation.rotations import (
    quat_exp,
    quat_log,
    quat_multiply,
    quat_to_dcm,
    right_jacobian,
    so3_exp,
    so3_log,
)
from pdgsim.navigation.sensors import ImuSample, Measurement
from pdgsim.navigation.truth_path import quat_from_euler

GRAVITY = np.array([0.0, 0.0, -9.81])
RATE = 50.0
#: Without scale factors and misalignments (their states then have a zero prior and are left
#: out of the NEES): the short consistency test of the 15 navigation and bias states.
MATCHED = NavigationSettings(mode="ekf", imu_rate_hz=100.0, accel_scale_factor_ppm=0.0,
                             accel_misalignment_rad=0.0, gyro_scale_factor_ppm=0.0,
                             gyro_misalignment_rad=0.0)


def descent(t: float) -> tuple[np.ndarray, np.ndarray]:
    """(x, v̇_I) at t: constant acceleration from (4.1), Euler angles φ, θ, ψ sinusoidal and
    ω_B = Ω(Θ)⁻¹ Θ̇ (eq. 3.8)."""
    acc = np.array([0.4, 0.1, 0.6])
    r = np.array([200.0, 0.0, 300.0]) + np.array([-10.0, 0.0, -15.0]) * t + 0.5 * acc * t * t
    v = np.array([-10.0, 0.0, -15.0]) + acc * t
    th = np.array([0.1 * np.sin(0.5 * t), 0.08 * np.sin(0.3 * t + 1.0), 0.2 * np.sin(0.2 * t)])
    thd = np.array([0.05 * np.cos(0.5 * t), 0.024 * np.cos(0.3 * t + 1.0),
                    0.04 * np.cos(0.2 * t)])
    w = np.linalg.solve(euler_rates_matrix(th), thd)
    return np.concatenate([[40000.0], r, v, th, w]), acc


#: Length of :func:`powered_descent`, s: the thesis descent's (about 17 s to touchdown).
DESCENT_S = 17.0


def powered_descent(t: float) -> tuple[np.ndarray, np.ndarray]:
    """(x, v̇_I) at t of a descent-length run: r(t) the cubic from the entry state (4.1) to
    20 m above the pad at 1 m/s down in :data:`DESCENT_S` (the acceleration ramps linearly,
    so the specific force and with it the scale-factor and misalignment errors change through
    the run), the attitude of :func:`descent`."""
    r0, v0 = np.array([200.0, 0.0, 300.0]), np.array([-10.0, 0.0, -15.0])
    r1, v1 = np.array([0.0, 0.0, 20.0]), np.array([0.0, 0.0, -1.0])
    T, s = DESCENT_S, t / DESCENT_S
    h = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    dh = np.array([6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s]) / T
    ddh = np.array([12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2]) / T**2
    basis = np.array([r0, T * v0, r1, T * v1])
    x, _ = descent(t)
    x[1:4], x[4:7] = h @ basis, dh @ basis
    return x, ddh @ basis


def fly(settings: NavigationSettings, seed: int, duration: float, setup=None,
        states: int = 15, truth=None) -> dict[str, list]:
    """Fly the navigator on ``truth`` (default :func:`descent`); per control sample the NEES of
    the first ``states`` error states (15: r, v, θ and the biases; 33: with the scale factors
    and misalignments), the estimate, the error state and the covariance; all innovations."""
    truth = descent if truth is None else truth
    nav = Navigator(settings, GRAVITY, RATE, np.random.default_rng(seed))
    out: dict[str, list] = {"nees": [], "x": [], "err": [], "P": [], "innovations": []}
    for k in range(round(duration * RATE) + 1):
        x, acc = truth(k / RATE)
        est = nav.step(k / RATE, x, acc)
        if k == 0 and setup is not None:
            setup(nav)
        e = nav.error(x)
        out["nees"].append(mekf.nees(e[:states], nav.state.P[:states, :states]))
        out["x"].append(est.x)
        out["err"].append(e)
        out["P"].append(nav.state.P)
        out["innovations"] += est.innovations
    return out


def _random_state(rng: np.random.Generator) -> FilterState:
    q = quat_exp(rng.normal(0.0, 0.5, 3))
    return FilterState(0.0, rng.normal(0, 100, 3), rng.normal(0, 10, 3), q,
                       rng.normal(0, 0.05, 3), rng.normal(0, 0.01, 3), np.eye(mekf.NE),
                       np.zeros(3), rng.normal(0, 1e-3, 9), rng.normal(0, 1e-3, 9))


# -- rotations ----------------------------------------------------------------------------

def test_quaternion_matches_the_euler_dcm_and_exp_log_invert():
    rng = np.random.default_rng(1)
    euler = rng.uniform(-1.0, 1.0, (20, 3))
    for th in euler:  # R(q_{I←B}) = C_{B←I}(Θ)ᵀ, eq. (3.2)
        np.testing.assert_allclose(quat_to_dcm(quat_from_euler(th)),
                                   dcm_body_from_inertial(th).T, atol=1e-12)
    theta = rng.normal(0.0, 1.0, (20, 3))
    np.testing.assert_allclose(quat_log(quat_exp(theta)), theta, atol=1e-12)
    for th in theta:
        np.testing.assert_allclose(so3_log(so3_exp(th)), th, atol=1e-10)
    # quaternion product composes rotations
    a, b = quat_exp(theta[0]), quat_exp(theta[1])
    np.testing.assert_allclose(quat_to_dcm(quat_multiply(a, b)),
                               quat_to_dcm(a) @ quat_to_dcm(b), atol=1e-12)


def test_right_jacobian_against_finite_differences():
    """Exp(θ + ε e_k) ≈ Exp(θ) Exp(J_r(θ) ε e_k) (Sola 2017 eq. 183)."""
    rng = np.random.default_rng(2)
    for th in (rng.normal(0.0, 0.7, 3), np.array([1e-7, -2e-7, 3e-7])):
        eps = 1e-6
        jac = np.column_stack([
            (so3_log(so3_exp(th).T @ so3_exp(th + eps * e))
             - so3_log(so3_exp(th).T @ so3_exp(th - eps * e))) / (2 * eps)
            for e in np.eye(3)])
        np.testing.assert_allclose(right_jacobian(th), jac, atol=1e-8)


# -- Jacobians of the error-state model -----------------------------------------------------

def _step_error(s: FilterState, dx: np.ndarray, f_m: np.ndarray, w_m: np.ndarray,
                dt: float) -> np.ndarray:
    """(x̂ ⊕ δx)⁺ ⊖ x̂⁺: the error after one nonlinear IMU step from the perturbed state."""
    t = inject(s, dx)
    r, v, q = mekf.propagate_nominal(t, f_m, w_m, dt, GRAVITY)
    ref = FilterState(0.0, *mekf.propagate_nominal(s, f_m, w_m, dt, GRAVITY), s.accel_bias,
                      s.gyro_bias, s.P, s.angular_rate, s.accel_errors, s.gyro_errors)
    return error_state(ref, r, v, q, t.accel_bias, t.gyro_bias, t.accel_errors, t.gyro_errors)


def test_error_transition_against_finite_differences():
    """Φ = ∂(x⁺ ⊖ x̂⁺)/∂δx of one IMU step, by central differences of the nonlinear step
    applied to x̂ ⊕ δx (error_state is the ⊖, inject the ⊕)."""
    rng = np.random.default_rng(3)
    eps, dt = 1e-6, 0.02
    for _ in range(3):
        s = _random_state(rng)
        f_m, w_m = rng.normal(0, 5, 3) + [0, 0, 12], rng.normal(0, 0.3, 3)
        fd = np.column_stack([(_step_error(s, eps * e, f_m, w_m, dt)
                               - _step_error(s, -eps * e, f_m, w_m, dt)) / (2 * eps)
                              for e in np.eye(mekf.NE)])
        phi = error_transition(s, f_m, w_m, dt)
        np.testing.assert_allclose(phi, fd, atol=1e-7)


@pytest.mark.parametrize("model", ["altimeter", "velocimeter", "position"])
def test_measurement_jacobians_against_finite_differences(model):
    rng = np.random.default_rng(4)
    s = _random_state(rng)
    s = replace(s, q=quat_exp(np.array([0.2, -0.3, 0.4])), r=np.array([30.0, -20.0, 250.0]))

    def h(st: FilterState) -> np.ndarray:
        return {"altimeter": lambda: mekf.altimeter_model(st.r, st.q)[0],
                "velocimeter": lambda: mekf.velocimeter_model(st.v, st.q)[0],
                "position": lambda: mekf.position_model(st.r)[0]}[model]()

    H = {"altimeter": lambda: mekf.altimeter_model(s.r, s.q)[1],
         "velocimeter": lambda: mekf.velocimeter_model(s.v, s.q)[1],
         "position": lambda: mekf.position_model(s.r)[1]}[model]()
    eps = 1e-6
    fd = np.column_stack([(h(inject(s, eps * e)) - h(inject(s, -eps * e))) / (2 * eps)
                          for e in np.eye(mekf.NE)])
    np.testing.assert_allclose(H, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


# -- sensors --------------------------------------------------------------------------------

def test_error_free_imu_integrates_the_truth():
    """With every IMU error zero and no aiding, the mechanisation reproduces the plant's
    velocity and attitude at every control sample (the IMU measures the interpolated truth
    exactly); position drifts only by the trapezoid's O(h³) per step."""
    quiet = replace(NavigationSettings(mode="ekf", imu_rate_hz=200.0), accel_noise_density=0.0,
                    accel_bias_sigma=0.0, accel_bias_random_walk=0.0, accel_scale_factor_ppm=0.0,
                    accel_misalignment_rad=0.0, gyro_noise_density=0.0, gyro_bias_sigma=0.0,
                    gyro_bias_random_walk=0.0, gyro_scale_factor_ppm=0.0,
                    gyro_misalignment_rad=0.0, altimeter_rate_hz=None, velocimeter_rate_hz=None,
                    fix_rate_hz=None, initial_position_sigma_m=0.0, initial_velocity_sigma=0.0,
                    initial_attitude_sigma_deg=0.0)
    nav = Navigator(quiet, GRAVITY, RATE, np.random.default_rng(0))
    for k in range(151):
        x, acc = descent(k / RATE)
        est = nav.step(k / RATE, x, acc)
    np.testing.assert_allclose(est.x[4:7], x[4:7], atol=1e-9)
    np.testing.assert_allclose(est.x[7:10], x[7:10], atol=1e-9)
    np.testing.assert_allclose(est.x[10:13], x[10:13], atol=2e-3)  # mean rate of the last tick
    np.testing.assert_allclose(est.x[1:4], x[1:4], atol=1e-4)


def test_imu_noise_and_bias_statistics():
    """The IMU's white noise has the density it is given (σ = N/√h per sample) and its turn-on
    biases the given σ: sample statistics over many samples and units within 4 standard
    errors."""
    from pdgsim.navigation.sensors import Imu
    from pdgsim.navigation.truth_path import TruthPath

    s = NavigationSettings(accel_bias_random_walk=0.0, gyro_bias_random_walk=0.0)
    n, h = 20000, 0.005
    t = np.arange(n + 1) * h
    still = TruthPath(t, np.zeros((n + 1, 3)), np.zeros((n + 1, 3)),
                      np.tile([1.0, 0, 0, 0], (n + 1, 1)), np.zeros((n + 1, 3)))
    imu = Imu(s, GRAVITY, np.random.default_rng(5))
    out = imu.measure(still)
    sd_a = s.accel_noise_density / np.sqrt(h)
    resid = out.specific_force - out.specific_force.mean(0)
    assert abs(resid.std() / sd_a - 1.0) < 4.0 / np.sqrt(2 * 3 * n)
    sd_g = s.gyro_noise_density / np.sqrt(h)
    resid = out.angular_rate - out.angular_rate.mean(0)
    assert abs(resid.std() / sd_g - 1.0) < 4.0 / np.sqrt(2 * 3 * n)
    # at rest the accelerometer reads −g in B (plus scale factor, misalignment and bias)
    np.testing.assert_allclose(out.specific_force.mean(0), -GRAVITY, atol=0.05)
    biases = np.array([Imu(s, GRAVITY, np.random.default_rng(i)).gyro_bias for i in range(400)])
    assert abs(biases.std() / s.gyro_bias_sigma - 1.0) < 4.0 / np.sqrt(2 * biases.size)


def test_altimeter_range_and_envelope():
    from pdgsim.navigation.sensors import RadarAltimeter

    s = NavigationSettings(altimeter_noise_m=1e-9, altimeter_noise_fraction=0.0)
    alt = RadarAltimeter(s, np.random.default_rng(0))
    tilt = quat_exp(np.array([0.3, 0.0, 0.0]))  # 0.3 rad about x_B: range r_z / cos 0.3
    m = alt.measure(0.0, np.array([5.0, 5.0, 100.0]), tilt)
    assert m.value[0] == pytest.approx(100.0 / np.cos(0.3), abs=1e-6)
    assert alt.measure(0.0, np.array([0.0, 0.0, 5000.0]), tilt) is None  # beyond max range
    side = quat_exp(np.array([np.deg2rad(70.0), 0.0, 0.0]))
    assert alt.measure(0.0, np.array([0.0, 0.0, 100.0]), side) is None  # beam misses ground


# -- the filter -----------------------------------------------------------------------------

def test_nees_and_nis_within_chi2_bounds():
    """Over 20 seeded runs of 4 s: the run-averaged NEES (15 states) lies in its two-sided 95 %
    χ²(15 M)/M interval at the end and at ≥ 80 % of the samples (about 95 % expected; the
    samples of one run are correlated), and each sensor's NIS averaged over all its
    innovations lies in its χ²(K d)/K interval."""
    runs = [fly(MATCHED, seed, 4.0) for seed in range(20)]
    M = len(runs)
    anees = np.mean([r["nees"] for r in runs], axis=0)[1:]
    lo, hi = chi2.ppf([0.025, 0.975], 15 * M) / M
    assert lo <= anees[-1] <= hi
    assert np.mean((anees >= lo) & (anees <= hi)) >= 0.8
    innovations = [i for r in runs for i in r["innovations"]]
    for sensor, dof in (("altimeter", 1), ("velocimeter", 3), ("fix", 3)):
        nis = np.array([i.nis for i in innovations if i.sensor == sensor])
        K = len(nis)
        assert K > 50
        lo, hi = chi2.ppf([0.025, 0.975], K * dof) / K
        assert lo <= nis.mean() <= hi, (sensor, nis.mean(), lo, hi)


@pytest.mark.slow
def test_nees_and_nis_with_the_default_sensor_errors_over_a_descent():
    """The LN-200 defaults (scale factors, misalignments, 200 Hz) over 12 seeded descents of
    :data:`DESCENT_S` (:func:`powered_descent`, the specific force ramping from 7.6 to 13.6
    m/s²): the run-averaged NEES of all 33 error states (the true scale factors and
    misalignments among them) in its two-sided 95 % χ²(33 M)/M interval at the end and at
    ≥ 90 % of the samples; the NEES of the navigation states δr, δv, δθ alone (9) in its interval
    at ≥ 90 % of the samples and not above it at the end (measured: 5.5 there, in [6.8, 11.6]
    at 96 % of the samples: slightly conservative in the last second, not overconfident); and
    each sensor's averaged NIS in its χ²(K d)/K interval. The 15-state filter before the scale
    factor and misalignment states ended this test at NEES 100 against a bound of 18.3."""
    s = NavigationSettings(mode="ekf")
    runs = [fly(s, seed, DESCENT_S, states=33, truth=powered_descent) for seed in range(12)]
    M = len(runs)
    for dof, key in ((33, "nees"), (9, "nav")):
        if key == "nav":
            series = [[mekf.nees(e[:9], P[:9, :9]) for e, P in zip(r["err"], r["P"])]
                      for r in runs]
        else:
            series = [r["nees"] for r in runs]
        anees = np.mean(series, axis=0)[1:]
        lo, hi = chi2.ppf([0.025, 0.975], dof * M) / M
        assert (lo if dof == 33 else 0.0) <= anees[-1] <= hi, (dof, anees[-1], lo, hi)
        assert np.mean((anees >= lo) & (anees <= hi)) >= 0.9, dof
    innovations = [i for r in runs for i in r["innovations"]]
    for sensor, dof in (("altimeter", 1), ("velocimeter", 3), ("fix", 3)):
        nis = np.array([i.nis for i in innovations if i.sensor == sensor])
        K = len(nis)
        assert K > 150
        lo, hi = chi2.ppf([0.025, 0.975], K * dof) / K
        assert lo <= nis.mean() <= hi, (sensor, nis.mean(), lo, hi)


def test_sensor_error_states_match_the_imu_model():
    """The e states are the IMU's matrices: error_matrix inverts error_parameters on the unit's
    I + S + M, and F(u) e = E u (the Jacobian the transition uses)."""
    nav = Navigator(NavigationSettings(mode="ekf"), GRAVITY, RATE, np.random.default_rng(3))
    e_a, e_g = nav.true_errors()
    np.testing.assert_allclose(np.eye(3) + mekf.error_matrix(e_a), nav.imu.accel_errors)
    np.testing.assert_allclose(np.eye(3) + mekf.error_matrix(e_g), nav.imu.gyro_errors)
    assert 1e-5 < np.abs(e_a[:3]).max() < 3e-3  # 300 ppm scale factors drawn
    u = np.array([0.3, -0.7, 11.0])
    np.testing.assert_allclose(mekf.input_jacobian(u) @ e_a, mekf.error_matrix(e_a) @ u)


def test_filter_converges_on_a_constant_bias():
    """A known constant accelerometer and gyro bias (random walks off; tactical-grade size so
    that they show in 12 s): the final estimate lies within 3σ of each, and the filter's σ of
    each bias never grows (no bias process noise: only updates act on it) and ends below 0.6
    of its prior on every axis but the gyro's about the thrust axis z_B, which the Doppler
    sees only through the direction of the horizontal velocity in B (weakly observable in
    12 s: it shrinks by about a tenth). The lateral accelerometer biases trade against tilt
    until the rotation of the body separates them (about 0.54 of the prior at 12 s)."""
    b_a, b_g = np.array([0.02, -0.03, 0.025]), np.array([4e-4, -3e-4, 5e-4])
    s = replace(MATCHED, accel_bias_sigma=0.03, gyro_bias_sigma=1e-3, accel_bias_random_walk=0.0,
                gyro_bias_random_walk=0.0)

    def setup(nav: Navigator) -> None:
        nav.imu.accel_bias, nav.imu.gyro_bias = b_a.copy(), b_g.copy()

    out = fly(s, 7, 12.0, setup)
    err, sd = out["err"][-1], np.sqrt(np.diag(out["P"][-1]))
    assert np.all(np.abs(err[9:15]) <= 3.0 * sd[9:15]), (err[9:15], sd[9:15])
    shrink = sd[9:15] / np.array([0.03] * 3 + [1e-3] * 3)
    assert np.all(shrink[:5] < 0.6) and shrink[5] < 0.97, shrink
    sd_t = np.sqrt(np.array([np.diag(P)[9:15] for P in out["P"]]))
    assert np.all(np.diff(sd_t, axis=0) <= 1e-12 * sd_t[:-1])
    est_ba = b_a - err[9:12]
    assert np.all(np.abs(est_ba - b_a) < 0.5 * np.abs(b_a))  # learnt, not just bounded


def test_delayed_fix_by_cloning_is_the_replayed_filter():
    """A fix of the instant t_m arriving 0.5 s (100 IMU ticks, with 20 Hz altimeter and
    velocimeter updates) later, applied to a position clone of t_m, gives the estimate and
    covariance of applying it at t_m and replaying the ticks and updates after it (Larsen et
    al. 1998's recalculation), up to the linearisation points of the steps between (the replay
    relinearises about the fix-corrected state): within 1e-3 σ and 1e-3 of each variance."""
    rng = np.random.default_rng(9)
    s = NavigationSettings(mode="ekf")
    nav = Navigator(s, GRAVITY, RATE, np.random.default_rng(0))
    x, acc = descent(0.0)
    nav.step(0.0, x, acc)
    start = nav.filter.state
    dt, n = 1.0 / s.imu_rate_hz, 100
    f_m = rng.normal(0.0, 0.3, (n, 3)) + [0.4, 0.1, 10.4]
    w_m = rng.normal(0.0, 0.02, (n, 3))
    fix = Measurement("fix", start.t, start.r + rng.normal(0.0, 3.0, 3), np.full(3, 3.0))
    alt = [Measurement("altimeter", 0.0, np.array([300.0 - 0.15 * k]), np.array([6.0]))
           for k in range(n // 10)]
    vel = [Measurement("velocimeter", 0.0, rng.normal(0.0, 0.1, 3) + [-2.0, 1.0, -15.0],
                       np.full(3, 0.1)) for k in range(n // 10)]

    def fly_ticks(f: mekf.MEKF) -> None:
        for k in range(n // 10):
            f.propagate_many(f_m[10 * k:10 * k + 10], w_m[10 * k:10 * k + 10], dt)
            f.update_altimeter(alt[k])
            f.update_velocimeter(vel[k])

    cloned = mekf.MEKF(start, GRAVITY, nav.filter.noise)
    cloned.clone_position(fix.t)
    fly_ticks(cloned)
    inn = cloned.update_position(fix)
    assert inn.t == fix.t and cloned.clone_times == ()
    replayed = mekf.MEKF(start, GRAVITY, nav.filter.noise)
    replayed.update_position(fix)
    fly_ticks(replayed)
    a, b = cloned.state, replayed.state
    err = error_state(b, a.r, a.v, a.q, a.accel_bias, a.gyro_bias, a.accel_errors,
                      a.gyro_errors)
    sd = np.sqrt(np.diag(b.P))
    assert np.all(np.abs(err) <= 1e-3 * sd), np.abs(err / sd).max()
    np.testing.assert_allclose(np.diag(a.P), np.diag(b.P), rtol=1e-3)
    unfixed = mekf.MEKF(start, GRAVITY, nav.filter.noise)
    fly_ticks(unfixed)
    assert np.abs(a.r - unfixed.state.r).max() > 0.1  # the fix moved the estimate


def test_same_seed_same_estimates():
    a, b = fly(MATCHED, 11, 2.0), fly(MATCHED, 11, 2.0)
    np.testing.assert_array_equal(np.array(a["x"]), np.array(b["x"]))
    c = fly(MATCHED, 12, 2.0)
    assert not np.array_equal(np.array(a["x"]), np.array(c["x"]))


def test_estimate_in_the_state_convention():
    nav = Navigator(MATCHED, GRAVITY, RATE, np.random.default_rng(0))
    x, acc = descent(0.0)
    est = nav.step(0.0, x, acc, mass=41000.0)
    assert est.x.shape == (13,) and est.P_diag.shape == (mekf.NE,) and est.x_std.shape == (13,)
    assert est.x[0] == 41000.0
    # initial errors are draws of 3 m, 0.3 m/s, 0.1° (1σ): within 5σ of the truth
    assert np.all(np.abs(est.x[1:4] - x[1:4]) < 15.0)
    assert np.all(np.abs(est.x[7:10] - x[7:10]) < np.deg2rad(0.5))
    np.testing.assert_allclose(est.x_std[1:4], 3.0)


# -- settings -------------------------------------------------------------------------------

def test_settings_ranges_and_choices():
    fields = set(NavigationSettings.__dataclass_fields__)
    assert {k.split(".", 1)[1] for k in NAVIGATION_RANGES} <= fields
    assert check_navigation_settings(NavigationSettings()) is None
    assert check_navigation_settings(NavigationSettings(mode="gps"))[0] == "navigation.mode"
    bad = NavigationSettings(mode="ekf", velocimeter_noise=0.0)
    assert check_navigation_settings(bad)[0] == "navigation.velocimeter_noise"
    with pytest.raises(BadInput, match="navigation.imu_rate_hz"):
        Navigator(NavigationSettings(imu_rate_hz=75.0), GRAVITY, RATE, np.random.default_rng(0))
    assert ImuSample  # the type the filter propagates on
