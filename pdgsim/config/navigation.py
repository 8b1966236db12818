"""The ``[navigation]`` table: navigation mode and the sensor parameters (issue 23 item 2).

``mode = "truth"`` (default) flies the controllers on the plant state; ``"ekf"`` on the estimate
of :class:`pdgsim.navigation.navigator.Navigator`. The other keys are the sensor parameters
(one flat table, grouped by prefix: ``imu_``/``accel_``/``gyro_``, ``altimeter_``,
``velocimeter_``, ``fix_``, ``initial_``), SI units (``_deg`` keys in degrees, ``_ppm`` in parts
per million). A sensor whose rate is ``false`` is absent. Types are checked by the scenario loader
(field types), ranges by :data:`NAVIGATION_RANGES`, choices by
:func:`check_navigation_settings`. The table is registered last in
:data:`pdgsim.config.tables.TABLES`, so a scenario resolved before it existed only gains a
``[navigation]`` section at the end of its TOML (and loads as it did: every key has its default,
``mode = "truth"``).

Default sources (lander-class hardware):

* IMU: Northrop Grumman LN-200 (the LN-200S flew on MER, MSL and Mars 2020), datasheet figures
  at the navigation-grade end of its ranges: gyro bias repeatability 1 °/h, angle random walk
  0.07 °/√h, scale factor 100 ppm; accelerometer bias repeatability 300 µg, velocity random walk
  35 µg/√Hz, scale factor 300 ppm. The datasheet quotes turn-on repeatability, not in-run drift:
  the bias random walks below (a tenth of the turn-on bias in 100 s) and the 0.1 mrad axis
  misalignments are assumptions of ours for a calibrated unit.
* Radar altimeter and Doppler velocimeter: the MSL Terminal Descent Sensor (Ka-band, six pencil
  beams; Pollard & Chen 2009, "A Radar Terminal Descent Sensor for the Mars Science Laboratory
  Mission", IEEE Aerospace Conf.): "better than 2 % range accuracy" and "decimetre-per-second
  velocity accuracy", used here as 1σ = 2 % of range (with a 0.1 m floor) and 0.1 m/s per body
  axis. The 20 Hz rate, the 4 km maximum range and the 60° maximum beam incidence are
  assumptions of ours of the order of the TDS envelope (it acquires during parachute descent).
* Position fix: the Mars 2020 Lander Vision System (Johnson et al. 2017, "The Lander Vision
  System for Mars 2020 Entry Descent and Landing", AAS GN&C Conference; in flight the rover
  landed 5 m from the target selected with it, Johnson et al. 2022, "Mars 2020 Lander Vision
  System Flight Performance", AIAA SciTech): 3 m 1σ per axis; the 1 Hz rate and 0.5 s latency
  (image processing) are assumptions of ours. Its requirement was 40 m; flight did far better.
* Initial knowledge at the start of powered descent: 3 m (a fix), 0.3 m/s, 0.1° (assumed).
"""

from __future__ import annotations

from dataclasses import dataclass

from pdgsim.config.table import Range, Table

#: Accepted values of :attr:`NavigationSettings.mode`.
NAVIGATION_MODES = ("truth", "ekf")

_G0 = 9.80665  # standard gravity, m/s^2 (datasheet µg to m/s^2)
_DEG_PER_H = 3.141592653589793 / 180.0 / 3600.0  # °/h to rad/s


@dataclass(frozen=True)
class NavigationSettings:
    """Navigation options (``[navigation]`` table).

    Attributes
    ----------
    mode : str
        ``"truth"``: controllers see the plant state; ``"ekf"``: the MEKF estimate.
    imu_rate_hz : float
        IMU output rate (LN-200: up to 400 Hz); an integer multiple of the control rate.
    accel_noise_density : float
        Accelerometer white noise, m/s²/√Hz (velocity random walk; LN-200 35 µg/√Hz).
    accel_bias_sigma : float
        Accelerometer turn-on bias, 1σ per axis, m/s² (LN-200 300 µg).
    accel_bias_random_walk : float
        Accelerometer bias random walk, m/s²/√s (assumed, see the module docstring).
    accel_scale_factor_ppm : float
        Accelerometer scale-factor error, 1σ per axis, ppm (LN-200 300 ppm). Estimated
        (states of :mod:`pdgsim.navigation.mekf`, this their prior σ).
    accel_misalignment_rad : float
        Accelerometer axis misalignment, 1σ per off-diagonal element, rad (assumed).
        Estimated, as the scale factor.
    gyro_noise_density : float
        Gyro white noise, rad/s/√Hz (angle random walk; LN-200 0.07 °/√h).
    gyro_bias_sigma : float
        Gyro turn-on bias, 1σ per axis, rad/s (LN-200 1 °/h).
    gyro_bias_random_walk : float
        Gyro bias random walk, rad/s/√s (assumed).
    gyro_scale_factor_ppm, gyro_misalignment_rad : float
        As for the accelerometer (LN-200 100 ppm; 0.1 mrad assumed). Estimated.
    altimeter_rate_hz : float or None
        Radar altimeter rate (``false``: no altimeter).
    altimeter_noise_m, altimeter_noise_fraction : float
        Range noise 1σ = √(noise_m² + (fraction · range)²) (TDS: 2 % of range).
    altimeter_max_range_m : float
        No return beyond this slant range, m.
    altimeter_max_incidence_deg : float
        No return when the beam (−z_B) is further than this from the local vertical, deg.
    velocimeter_rate_hz : float or None
        Doppler velocimeter rate (``false``: none); it shares the altimeter's beam envelope.
    velocimeter_noise : float
        Velocity noise, 1σ per body axis, m/s (TDS 0.1 m/s).
    fix_rate_hz : float or None
        Position-fix rate (``false``: none).
    fix_noise_m : float
        Position-fix noise, 1σ per inertial axis, m (LVS).
    fix_latency_s : float
        Delay between the instant a fix describes and its arrival, s (processed against a clone
        of the position error of that instant: :class:`pdgsim.navigation.mekf.MEKF`).
    initial_position_sigma_m, initial_velocity_sigma, initial_attitude_sigma_deg : float
        1σ per axis of the initial estimate error (drawn per run) and of the initial covariance.
    """

    mode: str = "truth"
    imu_rate_hz: float = 200.0
    accel_noise_density: float = 35.0e-6 * _G0
    accel_bias_sigma: float = 300.0e-6 * _G0
    accel_bias_random_walk: float = 3.0e-5
    accel_scale_factor_ppm: float = 300.0
    accel_misalignment_rad: float = 1.0e-4
    gyro_noise_density: float = 0.07 * 3.141592653589793 / 180.0 / 60.0
    gyro_bias_sigma: float = 1.0 * _DEG_PER_H
    gyro_bias_random_walk: float = 5.0e-8
    gyro_scale_factor_ppm: float = 100.0
    gyro_misalignment_rad: float = 1.0e-4
    altimeter_rate_hz: float | None = 20.0
    altimeter_noise_m: float = 0.1
    altimeter_noise_fraction: float = 0.02
    altimeter_max_range_m: float = 4000.0
    altimeter_max_incidence_deg: float = 60.0
    velocimeter_rate_hz: float | None = 20.0
    velocimeter_noise: float = 0.1
    fix_rate_hz: float | None = 1.0
    fix_noise_m: float = 3.0
    fix_latency_s: float = 0.5
    initial_position_sigma_m: float = 3.0
    initial_velocity_sigma: float = 0.3
    initial_attitude_sigma_deg: float = 0.1


#: Range checks of the ``[navigation]`` keys: key -> (lo, hi, strict-lo).
NAVIGATION_RANGES: dict[str, Range] = {
    "navigation.imu_rate_hz": (0.0, 10000.0, True),
    "navigation.accel_noise_density": (0.0, 1.0, False),
    "navigation.accel_bias_sigma": (0.0, 10.0, False),
    "navigation.accel_bias_random_walk": (0.0, 1.0, False),
    "navigation.accel_scale_factor_ppm": (0.0, 1.0e5, False),
    "navigation.accel_misalignment_rad": (0.0, 0.1, False),
    "navigation.gyro_noise_density": (0.0, 0.1, False),
    "navigation.gyro_bias_sigma": (0.0, 0.1, False),
    "navigation.gyro_bias_random_walk": (0.0, 0.01, False),
    "navigation.gyro_scale_factor_ppm": (0.0, 1.0e5, False),
    "navigation.gyro_misalignment_rad": (0.0, 0.1, False),
    "navigation.altimeter_rate_hz": (0.0, 10000.0, True),
    "navigation.altimeter_noise_m": (0.0, None, False),
    "navigation.altimeter_noise_fraction": (0.0, 1.0, False),
    "navigation.altimeter_max_range_m": (0.0, None, True),
    "navigation.altimeter_max_incidence_deg": (0.0, 89.0, True),
    "navigation.velocimeter_rate_hz": (0.0, 10000.0, True),
    "navigation.velocimeter_noise": (0.0, None, False),
    "navigation.fix_rate_hz": (0.0, 10000.0, True),
    "navigation.fix_noise_m": (0.0, None, False),
    "navigation.fix_latency_s": (0.0, 10.0, False),
    "navigation.initial_position_sigma_m": (0.0, None, False),
    "navigation.initial_velocity_sigma": (0.0, None, False),
    "navigation.initial_attitude_sigma_deg": (0.0, 45.0, False),
}

#: String choices of the ``[navigation]`` table.
NAVIGATION_CHOICES: dict[str, tuple[str, ...]] = {"navigation.mode": NAVIGATION_MODES}


def check_navigation_settings(s: NavigationSettings) -> tuple[str, str] | None:
    """The first invalid choice or contradiction of ``s`` as (key, reason), or None.

    A filter needs every measurement noise > 0 (its innovation covariance must be invertible),
    so with ``mode = "ekf"`` a present sensor with zero noise is rejected.
    """
    for key, allowed in NAVIGATION_CHOICES.items():
        value = getattr(s, key.split(".", 1)[1])
        if value not in allowed:
            return key, f"must be one of {', '.join(map(repr, allowed))} (got {value!r})"
    if s.mode == "ekf":
        if s.altimeter_rate_hz is not None and s.altimeter_noise_m <= 0.0:
            return "navigation.altimeter_noise_m", "must be > 0 with an altimeter (got 0)"
        for key, rate, noise in (("velocimeter_noise", s.velocimeter_rate_hz, s.velocimeter_noise),
                                 ("fix_noise_m", s.fix_rate_hz, s.fix_noise_m)):
            if rate is not None and noise <= 0.0:
                return f"navigation.{key}", f"must be > 0 with this sensor (got {noise})"
    return None


TABLE = Table("navigation", NavigationSettings, NAVIGATION_RANGES,
              check=check_navigation_settings)
