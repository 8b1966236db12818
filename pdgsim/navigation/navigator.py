"""The navigation a run loop calls once per control sample (``[navigation] mode = "ekf"``).

Given the plant state and the true acceleration at each control sample, :class:`Navigator`
interpolates the truth to the IMU ticks (:mod:`pdgsim.navigation.truth_path`), measures it with
the sensors at their rates (:mod:`pdgsim.navigation.sensors`), runs the MEKF
(:mod:`pdgsim.navigation.mekf`) and returns its estimate at the sample.

The IMU ticks between two measurements are propagated together
(:meth:`pdgsim.navigation.mekf.MEKF.propagate_many`). Latency of the position fix: at the tick
a fix describes (after that tick's other updates) the filter clones its position error state,
and the fix updates against the clone when it arrives ``fix_latency_s`` later
(:class:`pdgsim.navigation.mekf.MEKF`, stochastic cloning); its innovation is reported then,
with the fix's time.
"""

from __future__ import annotations

import math

import numpy as np

from pdgsim.config.navigation import NavigationSettings
from pdgsim.errors import BadInput
from pdgsim.navigation.mekf import (
    MEKF,
    FilterState,
    ImuNoise,
    Innovation,
    NavigationEstimate,
    error_parameters,
    error_state,
    nees_pair,
)
from pdgsim.navigation.rotations import quat_exp, quat_multiply
from pdgsim.navigation.sensors import (
    DopplerVelocimeter,
    Imu,
    Measurement,
    PositionFix,
    RadarAltimeter,
)
from pdgsim.navigation.truth_path import interpolate_truth, quat_from_euler

_TOL = 1e-9


class _Clock:
    """Samples at t0 + k/rate, k = 1, 2, …: due at the first IMU tick at or after each."""

    def __init__(self, rate_hz: float, t0: float):
        self.period, self.next = 1.0 / rate_hz, t0 + 1.0 / rate_hz

    def due(self, t: float) -> bool:
        if t < self.next - _TOL:
            return False
        self.next += self.period * max(1, math.floor((t - self.next) / self.period + _TOL) + 1)
        return True


def _truth(x: np.ndarray, accel: np.ndarray) -> tuple:
    """(r_I, v_I, q_{I←B}, ω_B, a_I) of a DESIGN.md state and its acceleration."""
    x = np.asarray(x, dtype=float)
    q = quat_from_euler(x[7:10])
    return x[1:4].copy(), x[4:7].copy(), q, x[10:13].copy(), np.asarray(accel, dtype=float)


class Navigator:
    """Sensors and MEKF run at their rates on the truth stream of the control samples.

    Parameters
    ----------
    settings : NavigationSettings
    gravity : ndarray, shape (3,)
        g_I of the scenario (``environment.gravity``), m/s².
    sample_rate_hz : float
        Control rate (``sim.sample_rate_hz``); ``imu_rate_hz`` must be an integer multiple.
    rng : numpy.random.Generator
        The run's generator; the IMU, each aiding sensor and the initial error draw from
        independent children of it (``rng.spawn``), so switching one sensor off leaves the
        others' draws unchanged.
    """

    def __init__(self, settings: NavigationSettings, gravity: np.ndarray, sample_rate_hz: float,
                 rng: np.random.Generator):
        ratio = settings.imu_rate_hz / sample_rate_hz
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * ratio:
            raise BadInput(f"navigation.imu_rate_hz: must be an integer multiple of the control "
                           f"rate {sample_rate_hz:g} Hz (got {settings.imu_rate_hz:g})")
        self.settings = settings
        self.gravity = np.asarray(gravity, dtype=float)
        self.ticks_per_sample = n
        self.dt = 1.0 / settings.imu_rate_hz
        r_imu, r_alt, r_vel, r_fix, r_init = rng.spawn(5)
        self.imu = Imu(settings, self.gravity, r_imu)
        self.altimeter = RadarAltimeter(settings, r_alt)
        self.velocimeter = DopplerVelocimeter(settings, r_vel)
        self.fix = PositionFix(settings, r_fix)
        self._init_rng = r_init
        self.filter: MEKF | None = None
        self._prev: tuple | None = None
        self._t_prev = 0.0
        self._clocks: dict[str, _Clock] = {}
        self._pending: list[tuple[float, Measurement]] = []
        self._dt_last = self.dt
        self._innovations: list[Innovation] = []

    # -- initialisation -------------------------------------------------------------------
    def _initial_state(self, t: float, truth: tuple) -> FilterState:
        """Truth minus an error drawn from the initial covariance P0 (biases, scale factors and
        misalignments estimated 0, their prior the settings' turn-on σ)."""
        s = self.settings
        r, v, q, w, _ = truth
        sig = np.concatenate([np.full(3, s.initial_position_sigma_m),
                              np.full(3, s.initial_velocity_sigma),
                              np.full(3, np.deg2rad(s.initial_attitude_sigma_deg)),
                              np.full(3, s.accel_bias_sigma), np.full(3, s.gyro_bias_sigma),
                              np.full(3, s.accel_scale_factor_ppm * 1e-6),
                              np.full(6, s.accel_misalignment_rad),
                              np.full(3, s.gyro_scale_factor_ppm * 1e-6),
                              np.full(6, s.gyro_misalignment_rad)])
        e = self._init_rng.normal(0.0, sig[:9])
        q_hat = quat_multiply(q, quat_exp(-e[6:9]))
        P0 = np.diag(np.maximum(sig, 1e-12) ** 2)
        return FilterState(t=t, r=r - e[0:3], v=v - e[3:6], q=q_hat, accel_bias=np.zeros(3),
                           gyro_bias=np.zeros(3), P=P0,
                           angular_rate=self.imu.measure_rate(w, self.dt))

    def _start(self, t: float, truth: tuple) -> None:
        s = self.settings
        noise = ImuNoise(s.accel_noise_density, s.gyro_noise_density, s.accel_bias_random_walk,
                         s.gyro_bias_random_walk)
        self.filter = MEKF(self._initial_state(t, truth), self.gravity, noise)
        for name, rate in (("altimeter", s.altimeter_rate_hz),
                           ("velocimeter", s.velocimeter_rate_hz), ("fix", s.fix_rate_hz)):
            if rate is not None:
                self._clocks[name] = _Clock(rate, t)

    # -- one control sample ---------------------------------------------------------------
    def step(self, t: float, x_true: np.ndarray, accel_true: np.ndarray,
             mass: float | None = None) -> NavigationEstimate:
        """The estimate at control sample t.

        Parameters
        ----------
        t : float
            Time of the sample, s, after the previous call's (the first call starts the filter
            there). An interval of T s is flown in max(1, round(T / h)) equal IMU ticks (h =
            1 / ``imu_rate_hz``): a control period gives ``imu_rate_hz / sample_rate_hz`` ticks
            of h, a shortened hold (the loop's samples at t_f and at the stop time) fewer or
            shorter ones.
        x_true : ndarray, shape (13,)
            Plant state (DESIGN.md convention).
        accel_true : ndarray, shape (3,)
            True inertial acceleration v̇_I at t, m/s² (gravity included).
        mass : float, optional
            Mass reported in the estimate (default the plant's: the filter does not estimate it).
        """
        truth = _truth(x_true, accel_true)
        m = float(x_true[0]) if mass is None else float(mass)
        if self.filter is None:
            self._start(t, truth)
        else:
            self._advance(t, truth)
        self._prev, self._t_prev = truth, t
        out = self.filter.estimate(m, self._dt_last, tuple(self._innovations))
        self._innovations = []
        return out

    def _advance(self, t: float, truth: tuple) -> None:
        n = max(1, round((t - self._t_prev) / self.dt))
        path = interpolate_truth(self._t_prev, t, self._prev, truth, n)
        samples = self.imu.measure(path)
        h = (t - self._t_prev) / n
        h = self.dt if abs(h - self.dt) <= 1e-9 * self.dt else h  # (the cached Q of h)
        self._dt_last = h
        f, done = self.filter, 0
        for j in range(1, len(path.t)):
            t_j = float(path.t[j])
            due = [name for name, clock in self._clocks.items() if clock.due(t_j)]
            arrived = bool(self._pending) and self._pending[0][0] <= t_j + _TOL
            if not due and not arrived and j < n:
                continue  # propagate the ticks without a measurement together
            f.propagate_many(samples.specific_force[done:j], samples.angular_rate[done:j], h)
            done = j
            fix = None
            for name in due:
                if name == "fix":
                    fix = self.fix.measure(t_j, path.r[j])
                    continue
                if name == "altimeter":
                    meas = self.altimeter.measure(t_j, path.r[j], path.q[j])
                else:
                    meas = self.velocimeter.measure(t_j, path.r[j], path.v[j], path.q[j])
                if meas is not None:
                    self._innovations.append(f.update(meas))
            if fix is not None:  # after this tick's updates, as the fix's instant
                f.clone_position(t_j)
                self._pending.append((t_j + self.settings.fix_latency_s, fix))
            while self._pending and self._pending[0][0] <= t_j + _TOL:
                self._innovations.append(f.update_position(self._pending.pop(0)[1]))

    # -- for tests and logs ---------------------------------------------------------------
    @property
    def state(self) -> FilterState:
        """The filter's nominal state and covariance."""
        return self.filter.state

    def true_biases(self) -> tuple[np.ndarray, np.ndarray]:
        """The IMU's current (accelerometer, gyro) biases, what the bias states estimate."""
        return self.imu.accel_bias.copy(), self.imu.gyro_bias.copy()

    def true_errors(self) -> tuple[np.ndarray, np.ndarray]:
        """The IMU's (accelerometer, gyro) scale-factor and misalignment parameters e (9,) each
        (:func:`pdgsim.navigation.mekf.error_parameters`), what the e states estimate."""
        return (error_parameters(self.imu.accel_errors - np.eye(3)),
                error_parameters(self.imu.gyro_errors - np.eye(3)))

    def error(self, x_true: np.ndarray) -> np.ndarray:
        """The filter's error state (33,) against the truth: the plant state ``x_true`` (13,)
        at the filter's time and the IMU's true biases, scale factors and misalignments."""
        b_a, b_g = self.true_biases()
        e_a, e_g = self.true_errors()
        r, v, q, _, _ = _truth(x_true, np.zeros(3))
        return error_state(self.filter.state, r, v, q, b_a, b_g, e_a, e_g)

    def nees(self, x_true: np.ndarray) -> tuple[float, float]:
        """NEES of the whole error state (33 degrees of freedom) and of the navigation states
        δr, δv, δθ (9) against the truth ``x_true`` (:meth:`error`)."""
        return nees_pair(self.error(x_true), self.filter.state.P, 9)
