"""Sensor models: strapdown IMU, radar altimeter, Doppler velocimeter, position fix.

Every error source is drawn from the numpy Generator the sensor is built with (turn-on biases,
scale factors and misalignments once, noise at each sample), so a seed reproduces a run. The
defaults and their sources are those of :mod:`pdgsim.config.navigation` (an LN-200 IMU, the
MSL Terminal Descent Sensor, the Mars 2020 Lander Vision System).

Frames: the IMU and the radar sit at the centre of mass with their axes along B (lever arms
and mounting rotations are left out). The radar beam points along −z_B (down the thrust axis
of an upright vehicle: z_B is the vehicle axis, the engine at −z_B) and the ground is the plane
z_I = 0 (the landing site's, DESIGN.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pdgsim.config.navigation import NavigationSettings
from pdgsim.navigation.rotations import quat_log, quat_multiply, quat_to_dcm
from pdgsim.navigation.truth_path import TruthPath

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


@dataclass(frozen=True)
class ImuSample:
    """One IMU output: mean specific force f_m (m/s²) and body rate ω_m (rad/s) over an
    interval (see :class:`ImuSamples`)."""

    specific_force: np.ndarray
    angular_rate: np.ndarray


@dataclass(frozen=True)
class ImuSamples:
    """IMU outputs over consecutive intervals of length ``dt`` ending at ``t``.

    Attributes
    ----------
    t : ndarray, shape (n,)
        End of each interval, s.
    dt : float
        Interval, s.
    specific_force : ndarray, shape (n, 3)
        f_m = Δv_B / dt: the velocity increment (specific force integrated, rotation and
        sculling compensated) in the body frame at the start of the interval, over dt, m/s².
    angular_rate : ndarray, shape (n, 3)
        ω_m = Δθ / dt: the coning-compensated rotation vector of the interval over dt, rad/s.
    """

    t: np.ndarray
    dt: float
    specific_force: np.ndarray
    angular_rate: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, j: int) -> ImuSample:
        return ImuSample(self.specific_force[j], self.angular_rate[j])


def _error_matrix(rng: np.random.Generator, scale_ppm: float, misalignment: float) -> np.ndarray:
    """I + diag(s) + M: per-axis scale factor s ~ N(0, (ppm·1e-6)²) and misalignment M with
    off-diagonal elements ~ N(0, misalignment²) (Groves 2013, "Principles of GNSS, Inertial, and
    Multisensor Integrated Navigation Systems", 2nd ed., eq. 4.16)."""
    m = rng.normal(0.0, misalignment, (3, 3)) * (1.0 - np.eye(3))
    return np.eye(3) + np.diag(rng.normal(0.0, scale_ppm * 1e-6, 3)) + m


class Imu:
    """Strapdown IMU (accelerometer and gyro triads) measuring a :class:`TruthPath`.

    Model per interval j of length h (Groves 2013 eq. 4.16-4.17; the discrete white noise of
    a density N has σ = N/√h per mean-rate sample, so the increment has variance N² h):

        f_m = (I + S_a + M_a) f + b_a,j + n_a,   ω_m = (I + S_g + M_g) ω + b_g,j + n_g,
        b_j = b_{j−1} + σ_rw √h ξ_j  (bias random walk),  b_0 ~ N(0, σ_b²) (turn-on bias),

    with the true mean rates f = C_j−1ᵀ (Δv_I/h − g) and ω = Log(q_{j−1}⁻¹ ⊗ q_j)/h of the path.

    Parameters
    ----------
    settings : NavigationSettings
    gravity : ndarray, shape (3,)
        g_I of the scenario, m/s².
    rng : numpy.random.Generator
    """

    def __init__(self, settings: NavigationSettings, gravity: np.ndarray,
                 rng: np.random.Generator):
        s = settings
        self.rng = rng
        self.gravity = np.asarray(gravity, dtype=float)
        self.accel_noise, self.gyro_noise = s.accel_noise_density, s.gyro_noise_density
        self.accel_rw, self.gyro_rw = s.accel_bias_random_walk, s.gyro_bias_random_walk
        #: Current true biases (m/s², rad/s): what the filter's bias states estimate.
        self.accel_bias = rng.normal(0.0, s.accel_bias_sigma, 3)
        self.gyro_bias = rng.normal(0.0, s.gyro_bias_sigma, 3)
        self.accel_errors = _error_matrix(rng, s.accel_scale_factor_ppm, s.accel_misalignment_rad)
        self.gyro_errors = _error_matrix(rng, s.gyro_scale_factor_ppm, s.gyro_misalignment_rad)

    def measure(self, path: TruthPath) -> ImuSamples:
        """Outputs over the n intervals of ``path`` (the biases walk on). The draws of one call,
        in order: the accelerometer's and the gyro's bias steps, then their white noise, (n, 3)
        each."""
        n = len(path.t) - 1
        h = float(path.t[1] - path.t[0])
        c_prev = quat_to_dcm(path.q[:-1])  # R_{I←B} at each interval start
        dv = (path.v[1:] - path.v[:-1]) / h - self.gravity
        f_true = (dv[:, None, :] @ c_prev)[:, 0]  # C_j−1ᵀ Δv
        w_true = quat_log(quat_multiply(path.q[:-1] * _CONJ, path.q[1:])) / h
        sd = 1.0 / np.sqrt(h)
        draws = self.rng.standard_normal((4, n, 3)) * np.array(
            [self.accel_rw * np.sqrt(h), self.gyro_rw * np.sqrt(h), self.accel_noise * sd,
             self.gyro_noise * sd])[:, None, None]
        walk = np.cumsum(draws[:2], axis=1)
        b_a, b_g = self.accel_bias + walk[0], self.gyro_bias + walk[1]
        self.accel_bias, self.gyro_bias = b_a[-1].copy(), b_g[-1].copy()
        f_m = f_true @ self.accel_errors.T + b_a + draws[2]
        w_m = w_true @ self.gyro_errors.T + b_g + draws[3]
        return ImuSamples(t=path.t[1:].copy(), dt=h, specific_force=f_m, angular_rate=w_m)

    def measure_rate(self, omega: np.ndarray, h: float) -> np.ndarray:
        """One gyro reading of the body rate ``omega`` as a mean rate over h (the first
        sample of a run, before any interval): (I + S_g + M_g) ω + b_g + n_g."""
        noise = self.rng.normal(0.0, self.gyro_noise / np.sqrt(h), 3)
        return self.gyro_errors @ omega + self.gyro_bias + noise


@dataclass(frozen=True)
class Measurement:
    """One aiding measurement: ``value`` with independent noise of 1σ ``sigma`` per component,
    describing the state at time ``t``; ``sensor`` is ``"altimeter"``, ``"velocimeter"`` or
    ``"fix"``."""

    sensor: str
    t: float
    value: np.ndarray
    sigma: np.ndarray


def slant_range(r: np.ndarray, c_ib: np.ndarray, max_incidence_rad: float) -> float:
    """Range along −z_B from r to the plane z_I = 0: ρ = r_z / (e3ᵀ C_{I←B} e3), or NaN when
    the beam looks more than ``max_incidence_rad`` off the downward vertical or the vehicle is
    not above the plane."""
    cos_inc = float(c_ib[2, 2])
    if r[2] <= 0.0 or cos_inc <= np.cos(max_incidence_rad):
        return float("nan")
    return float(r[2]) / cos_inc


def altimeter_sigma(rho: float, settings: NavigationSettings) -> float:
    """Range noise 1σ = √(σ0² + (k ρ)²) (TDS: k = 2 %, Pollard & Chen 2009)."""
    return float(np.hypot(settings.altimeter_noise_m, settings.altimeter_noise_fraction * rho))


class RadarAltimeter:
    """Radar altimeter: slant range along −z_B to the ground plane, with range-proportional
    noise, no return beyond ``altimeter_max_range_m`` or the incidence limit."""

    def __init__(self, settings: NavigationSettings, rng: np.random.Generator):
        self.settings, self.rng = settings, rng
        self.max_incidence = np.deg2rad(settings.altimeter_max_incidence_deg)

    def measure(self, t: float, r: np.ndarray, q: np.ndarray) -> Measurement | None:
        """The range at (r_I, q_{I←B}), or None without a return."""
        rho = slant_range(r, quat_to_dcm(q), self.max_incidence)
        if not rho <= self.settings.altimeter_max_range_m:  # NaN too
            return None
        sigma = altimeter_sigma(rho, self.settings)
        return Measurement("altimeter", t, np.array([rho + self.rng.normal(0.0, sigma)]),
                           np.array([sigma]))


class DopplerVelocimeter:
    """Doppler velocimeter: ground-relative velocity in B, v_B = C_{I←B}ᵀ v_I + n, when the
    beams reach the ground (the altimeter's envelope; the TDS measures both on its beams)."""

    def __init__(self, settings: NavigationSettings, rng: np.random.Generator):
        self.settings, self.rng = settings, rng
        self.max_incidence = np.deg2rad(settings.altimeter_max_incidence_deg)

    def measure(self, t: float, r: np.ndarray, v: np.ndarray, q: np.ndarray) -> Measurement | None:
        """The body-frame velocity at (r_I, v_I, q_{I←B}), or None without a ground return."""
        c_ib = quat_to_dcm(q)
        rho = slant_range(r, c_ib, self.max_incidence)
        if not rho <= self.settings.altimeter_max_range_m:
            return None
        sigma = np.full(3, self.settings.velocimeter_noise)
        return Measurement("velocimeter", t, c_ib.T @ v + self.rng.normal(0.0, sigma), sigma)


class PositionFix:
    """Terrain-relative position fix (LVS-like): r_I + n, describing the instant ``t``; it
    reaches the filter ``fix_latency_s`` later (the navigator holds it until then)."""

    def __init__(self, settings: NavigationSettings, rng: np.random.Generator):
        self.settings, self.rng = settings, rng

    def measure(self, t: float, r: np.ndarray) -> Measurement:
        sigma = np.full(3, self.settings.fix_noise_m)
        return Measurement("fix", t, r + self.rng.normal(0.0, sigma), sigma)
