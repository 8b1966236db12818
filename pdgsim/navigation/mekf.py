"""Multiplicative error-state extended Kalman filter (MEKF) driven by the IMU.

Nominal state: r_I, v_I, q = q_{I←B} (Hamilton, scalar first), accelerometer and gyro biases
b_a, b_g, and the parameters e_a, e_g (9 each) of the IMU's scale-factor and misalignment
matrices E = diag(s) + M (:func:`error_matrix`; the sensor is f_m = (I + E_a) f + b_a + n_a,
:class:`pdgsim.navigation.sensors.Imu`). Error state (33): δx = [δr, δv, δθ, δb_a, δb_g, δe_a,
δe_g] with the attitude error local (in B): q_true = q ⊗ q{δθ} (Sola 2017, "Quaternion kinematics
for the error-state Kalman filter", §5, §6; Markley & Crassidis 2014, "Fundamentals of Spacecraft
Attitude Determination and Control", §7.2 MEKF). Propagation is IMU-driven (mechanisation of
Sola eq. 260 with the IMU mean rates, the sensor errors removed to first order in E):

    f = (I − E_a)(f_m − b_a),  ω = (I − E_g)(ω_m − b_g),  a = R(q) f + g
    r⁺ = r + v h + ½ a h²,  v⁺ = v + a h,  q⁺ = q ⊗ q{ω h}

and the error transition Φ is the exact first-order Jacobian of that map (Sola eq. 270 with
the ½h² position terms and the right Jacobian J_r of SO(3) on the gyro terms), with
E u = F(u) e (:func:`input_jacobian`), u_a = f_m − b_a, u_g = ω_m − b_g:

    δr⁺ = δr + h δv − ½h² R[f]× δθ − ½h² R ((I − E_a) δb_a + F(u_a) δe_a)
    δv⁺ = δv − h R[f]× δθ − h R ((I − E_a) δb_a + F(u_a) δe_a)
    δθ⁺ = Exp(ω h)ᵀ δθ − h J_r(ω h) ((I − E_g) δb_g + F(u_g) δe_g),    δb⁺ = δb,  δe⁺ = δe

Why the scale factors and misalignments are states (issue 23 item 2.3): they are constants of
the unit that multiply the input, so their effect on v and θ grows with ∫f dt and ∫ω dt and
changes with the thrust; white process noise cannot represent that for every trajectory (an
inflation tuned on one descent is over- or under-confident on the next), and without them the
bias states absorb E f, E ω and the filter claims a bias it does not have (NEES 23 against a
95 % bound of 17.5 over 10 s with the LN-200 defaults). With the states the filter's model is
the sensor model, so its NEES against the true errors is χ²(33); they are weakly observable in a
descent (their σ stays near the prior), which costs nothing in consistency. The truth's
f = (I + E_a)⁻¹(f_m − b_a − n_a) differs from the first-order inverse by E² f (< 1e-6 m/s² at
the defaults, far below the white noise).

The discrete process noise follows from the IMU model of :class:`pdgsim.navigation.sensors.Imu`
(white noise of density N_a, N_g; bias random walks σ_a,rw, σ_g,rw): Q_vv = N_a² h I,
Q_rv = ½ N_a² h² I, Q_rr = ¼ N_a² h³ I, Q_θθ = N_g² h I, Q_ba = σ_a,rw² h I, Q_bg = σ_g,rw² h I,
none on e.

Updates are the EKF update in Joseph form, δx = K ν injected into the nominal state, and the
covariance reset P ← G P Gᵀ with G = blockdiag(I, I, I − ½[δθ]×, I, …) (Sola §7.2, eq. 287).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from guidance.attitude import euler_from_dcm, euler_rates_matrix
from pdgsim.navigation.rotations import (
    quat_exp,
    quat_exp1,
    quat_log,
    quat_multiply,
    quat_multiply1,
    quat_to_dcm,
    quat_to_dcm1,
    right_jacobian,
    skew,
    skew1,
)
from pdgsim.navigation.sensors import ImuSample, Measurement

NE = 33
#: Slices of the error state.
DR, DV, DTH, DBA, DBG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
DEA, DEG = slice(15, 24), slice(24, 33)
#: Names of the 9 sensor-error parameters e (scale factors s_i, misalignments m_ij = E_ij).
ERROR_PARAMETERS = ("s_x", "s_y", "s_z", "m_xy", "m_xz", "m_yx", "m_yz", "m_zx", "m_zy")
#: (row, column) of E of each parameter.
_E_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
_E_ROWS = np.array([i for i, _ in _E_INDEX])
_E_COLS = np.array([j for _, j in _E_INDEX])
_E_BLOCK = np.arange(3, 12)
_E_MATRIX = np.zeros((9, 9))  # e @ _E_MATRIX is E row-major
_E_MATRIX[np.arange(9), 3 * _E_ROWS + _E_COLS] = 1.0
#: Error-state columns the accelerometer and the gyro terms act on: (b, e) of each.
_COLS_A, _COLS_G = np.r_[9:12, 15:24], np.r_[12:15, 24:33]
_CONJ = np.array([1.0, -1.0, -1.0, -1.0])
_E3 = np.array([0.0, 0.0, 1.0])
_I3, _IN = np.eye(3), np.eye(NE)
_DIAG3, _DIAG6 = np.arange(3), np.arange(6)
_IX_G, _ONES = np.ix_(_COLS_G, _COLS_G), np.ones(12)


def error_matrix(e: np.ndarray) -> np.ndarray:
    """E (3, 3) = diag(s) + M of the parameters e = [s_x, s_y, s_z, m_xy, m_xz, m_yx, m_yz, m_zx,
    m_zy] (Groves 2013, "Principles of GNSS, Inertial, and Multisensor Integrated Navigation
    Systems", 2nd ed., eq. 4.16: the sensor reads (I + E) times the true input)."""
    return (np.asarray(e, dtype=float) @ _E_MATRIX).reshape(3, 3)


def error_parameters(E: np.ndarray) -> np.ndarray:
    """e (9,) of a matrix E (the inverse of :func:`error_matrix`)."""
    return np.asarray(E, dtype=float)[_E_ROWS, _E_COLS].copy()


def input_jacobian(u: np.ndarray) -> np.ndarray:
    """F(u) (3, 9) with E u = F(u) e: column k is u_j e_i for the parameter at E_ij."""
    out = np.zeros((3, 9))
    out[_E_ROWS, np.arange(9)] = np.asarray(u, dtype=float)[_E_COLS]
    return out


@dataclass(frozen=True)
class ImuNoise:
    """The filter's IMU noise model (densities as in :class:`NavigationSettings`)."""

    accel_noise_density: float
    gyro_noise_density: float
    accel_bias_random_walk: float
    gyro_bias_random_walk: float


@dataclass(frozen=True)
class FilterState:
    """Nominal state, error covariance (33, 33) and the last gyro reading at time ``t``.

    ``accel_errors``, ``gyro_errors`` are the parameters e (9,) of :func:`error_matrix`.
    """

    t: float
    r: np.ndarray
    v: np.ndarray
    q: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray
    P: np.ndarray
    angular_rate: np.ndarray
    accel_errors: np.ndarray = field(default_factory=lambda: np.zeros(9))
    gyro_errors: np.ndarray = field(default_factory=lambda: np.zeros(9))


@dataclass(frozen=True)
class Innovation:
    """ν = z − h(x̂) of one update with its covariance S = H P Hᵀ + R, at time ``t``."""

    sensor: str
    t: float
    nu: np.ndarray
    S: np.ndarray

    @property
    def nis(self) -> float:
        """Normalised innovation squared νᵀ S⁻¹ ν (χ² with len(ν) degrees of freedom)."""
        return float(self.nu @ np.linalg.solve(self.S, self.nu))


@dataclass(frozen=True)
class NavigationEstimate:
    """The filter's output in the DESIGN.md state convention.

    Attributes
    ----------
    t : float
    x : ndarray, shape (13,)
        [m, r_I, v_I, Θ (Euler 3-2-1 of C_{B←I} = R(q)ᵀ), ω_B = (I − Ê_g)(ω_m − b̂_g)]; m passed
        through.
    P_diag : ndarray, shape (33,)
        Diagonal of the error covariance [δr, δv, δθ, δb_a, δb_g, δe_a, δe_g].
    x_std : ndarray, shape (13,)
        1σ of x: 0 for m, δΘ = Ω(Θ) δθ (eq. 3.8) for Θ, for ω the σ of
        (I − E_g) δb_g + F(u_g) δe_g and of the white noise N_g/√h.
    innovations : tuple of Innovation
        Updates since the previous estimate.
    """

    t: float
    x: np.ndarray
    P_diag: np.ndarray
    x_std: np.ndarray
    innovations: tuple[Innovation, ...] = ()


def sensor_block(e: np.ndarray, u: np.ndarray) -> np.ndarray:
    """G = [I − E | F(u)] (3, 12) = −∂/∂(b, e) of the corrected reading (I − E)(m − b) at
    u = m − b (:func:`error_matrix`, :func:`input_jacobian`); its first block applies it."""
    out = np.zeros((3, 12))
    out[0, 0] = out[1, 1] = out[2, 2] = 1.0
    out[_E_ROWS, _E_COLS] -= e
    out[_E_ROWS, _E_BLOCK] = u[_E_COLS]
    return out


@dataclass(frozen=True)
class Steps:
    """n IMU steps of length ``dt`` from one nominal state (the biases and the parameters e
    are constant between updates), everything :func:`propagate_steps` returns.

    Attributes
    ----------
    r, v, q : ndarray, shape (3,), (3,), (4,)
        Nominal state after the last step.
    rows : ndarray, shape (n, 9, 33)
        Rows 0-8 (δr, δv, δθ) of each step's Φ; the other rows of Φ are those of I.
    """

    r: np.ndarray
    v: np.ndarray
    q: np.ndarray
    rows: np.ndarray


def propagate_steps(s: FilterState, f_m: np.ndarray, w_m: np.ndarray, dt: float,
                    gravity: np.ndarray) -> Steps:
    """The mechanisation and the rows of Φ (module docstring) of n IMU steps from ``s`` with
    the readings ``f_m``, ``w_m`` (n, 3): the mean step by step, the Jacobians of all steps at
    once (R(q) of each step's start, the corrected rates f, ω, q{ω h}, J_r(ω h) and the sensor
    blocks G = [I − E | F(u)], :func:`sensor_block`)."""
    n = len(f_m)
    u_a, u_g = f_m - s.accel_bias, w_m - s.gyro_bias
    ia, ig = _I3 - error_matrix(s.accel_errors), _I3 - error_matrix(s.gyro_errors)
    f, wh = u_a @ ia.T, (u_g @ ig.T) * dt
    dq = quat_exp(wh)
    qs = np.empty((n + 1, 4))
    qs[0] = q = s.q
    for k in range(n):
        q = quat_multiply1(q, dq[k])
        qs[k + 1] = q = q / float(q @ q) ** 0.5
    c = quat_to_dcm(qs[:-1])  # R(q) at each step's start
    a = (c @ f[:, :, None])[:, :, 0] + gravity
    dv = a * dt
    cs = np.cumsum(dv, axis=0)  # v_k − v_0
    r = s.r + dt * (n * s.v + cs[:-1].sum(0)) + (0.5 * dt) * cs[-1]  # Σ v_{k−1} h + ½ a_k h²
    rf = c @ skew(f)
    hh = -0.5 * dt * dt
    rows = np.zeros((n, 9, NE))
    rows[:, _DIAG6, _DIAG6] = 1.0
    rows[:, _DIAG3, _DIAG3 + 3] = dt
    rows[:, DR, DTH] = hh * rf
    rows[:, DV, DTH] = -dt * rf
    rows[:, DTH, DTH] = quat_to_dcm(dq).transpose(0, 2, 1)
    ga = np.concatenate([c @ ia, c[:, :, _E_ROWS] * u_a[:, None, _E_COLS]], axis=2)
    rows[:, DR, _COLS_A] = hh * ga
    rows[:, DV, _COLS_A] = -dt * ga
    jr = right_jacobian(wh)
    rows[:, DTH, _COLS_G] = -dt * np.concatenate(
        [jr @ ig, jr[:, :, _E_ROWS] * u_g[:, None, _E_COLS]], axis=2)
    return Steps(r, s.v + cs[-1], q, rows)


def corrected_rates(s: FilterState, f_m: np.ndarray,
                    w_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(f, ω): the IMU readings corrected, f = (I − E_a)(f_m − b_a) and
    ω = (I − E_g)(ω_m − b_g)."""
    return (sensor_block(s.accel_errors, f_m - s.accel_bias)[:, :3] @ (f_m - s.accel_bias),
            sensor_block(s.gyro_errors, w_m - s.gyro_bias)[:, :3] @ (w_m - s.gyro_bias))


def propagate_nominal(s: FilterState, f_m: np.ndarray, w_m: np.ndarray, dt: float,
                      gravity: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r⁺, v⁺, q⁺) of one step of the mechanisation in the module docstring."""
    st = propagate_steps(s, np.atleast_2d(f_m), np.atleast_2d(w_m), dt, gravity)
    return st.r, st.v, st.q


def error_transition(s: FilterState, f_m: np.ndarray, w_m: np.ndarray,
                     dt: float) -> np.ndarray:
    """Φ (33, 33) of the module docstring: ∂δx⁺/∂δx of one propagation step from ``s``."""
    phi = _IN.copy()
    phi[:9] = propagate_steps(s, np.atleast_2d(f_m), np.atleast_2d(w_m), dt, np.zeros(3)).rows[0]
    return phi


def process_noise(noise: ImuNoise, dt: float) -> np.ndarray:
    """Discrete process noise Q (33, 33) of the module docstring."""
    na2 = noise.accel_noise_density ** 2
    q = np.zeros((NE, NE))
    i3 = np.eye(3)
    q[DR, DR] = 0.25 * na2 * dt ** 3 * i3
    q[DR, DV] = q[DV, DR] = 0.5 * na2 * dt ** 2 * i3
    q[DV, DV] = na2 * dt * i3
    q[DTH, DTH] = noise.gyro_noise_density ** 2 * dt * i3
    q[DBA, DBA] = noise.accel_bias_random_walk ** 2 * dt * i3
    q[DBG, DBG] = noise.gyro_bias_random_walk ** 2 * dt * i3
    return q


def altimeter_model(r: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h = r_z / c, c = e3ᵀ R(q) e3 (slant range along −z_B to z = 0) and H (1, 33).

    With R_true = R Exp(δθ): c_true ≈ c − e3ᵀ R [e3]× δθ, so ∂h/∂δθ = (r_z/c²) e3ᵀ R [e3]×
    and ∂h/∂δr = e3ᵀ / c.
    """
    c_ib = quat_to_dcm1(q)
    c = c_ib[2, 2]
    H = np.zeros((1, NE))
    H[0, 2] = 1.0 / c
    H[0, DTH] = r[2] / c ** 2 * (c_ib[2] @ skew1(_E3))
    return np.array([r[2] / c]), H


def velocimeter_model(v: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h = R(q)ᵀ v_I (body-frame velocity) and H (3, 33): ∂h/∂δv = Rᵀ, ∂h/∂δθ = [Rᵀ v]×
    (Exp(δθ)ᵀ ≈ I − [δθ]×)."""
    c_bi = quat_to_dcm1(q).T
    v_b = c_bi @ v
    H = np.zeros((3, NE))
    H[:, DV] = c_bi
    H[:, DTH] = skew1(v_b)
    return v_b, H


def position_model(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h = r_I and H = [I 0 … 0]."""
    H = np.zeros((3, NE))
    H[:, DR] = np.eye(3)
    return r.copy(), H


def inject(s: FilterState, dx: np.ndarray, P: np.ndarray | None = None) -> FilterState:
    """Nominal state ⊕ δx: additive for r, v, b, e; q ⊗ q{δθ} (Sola eq. 282-283); the covariance
    ``P`` (default: unchanged)."""
    q = quat_multiply1(s.q, quat_exp1(dx[DTH]))
    return FilterState(s.t, s.r + dx[DR], s.v + dx[DV], q / float(q @ q) ** 0.5,
                       s.accel_bias + dx[DBA], s.gyro_bias + dx[DBG],
                       s.P if P is None else P, s.angular_rate, s.accel_errors + dx[DEA],
                       s.gyro_errors + dx[DEG])


def error_state(s: FilterState, r: np.ndarray, v: np.ndarray, q: np.ndarray,
                accel_bias: np.ndarray, gyro_bias: np.ndarray,
                accel_errors: np.ndarray | None = None,
                gyro_errors: np.ndarray | None = None) -> np.ndarray:
    """True state ⊖ nominal state (33,): [r − r̂, v − v̂, Log(q̂⁻¹ ⊗ q), b_a − b̂_a, b_g − b̂_g,
    e_a − ê_a, e_g − ê_g], the error whose covariance the filter claims to be P (for NEES).
    Sensor-error parameters not given are taken as zero."""
    dth = quat_log(quat_multiply(s.q * _CONJ, q))
    e_a = np.zeros(9) if accel_errors is None else accel_errors
    e_g = np.zeros(9) if gyro_errors is None else gyro_errors
    return np.concatenate([r - s.r, v - s.v, dth, accel_bias - s.accel_bias,
                           gyro_bias - s.gyro_bias, e_a - s.accel_errors, e_g - s.gyro_errors])


def nees(err: np.ndarray, P: np.ndarray) -> float:
    """Normalised estimation error squared εᵀ P⁻¹ ε (χ² with len(ε) degrees of freedom for a
    consistent filter; :func:`nees_pair`)."""
    return nees_pair(err, P, len(err))[0]


def nees_pair(err: np.ndarray, P: np.ndarray, k: int) -> tuple[float, float]:
    """NEES εᵀ P⁻¹ ε of the whole ε and of its first k components with their block of P, from
    one factorisation: with the correlation matrix C = D⁻½ P D⁻½ = L Lᵀ (D = diag P; the
    states' variances span 25 orders of magnitude) and w = L⁻¹ D⁻½ ε, the NEES is |w|², and
    since L's leading k×k block is the factor of C's, that of the first k is |w_{:k}|²."""
    d = 1.0 / np.sqrt(np.diag(P))
    z = err * d
    C = P * np.outer(d, d)
    try:
        w = np.linalg.solve(np.linalg.cholesky(C), z)
    except np.linalg.LinAlgError:  # not positive definite in floating point: solve each
        return (float(z @ np.linalg.solve(C, z)),
                float(z[:k] @ np.linalg.solve(C[:k, :k], z[:k])))
    return float(w @ w), float(w[:k] @ w[:k])


class MEKF:
    """The filter: :meth:`propagate` (:meth:`propagate_many`) per IMU sample, ``update_*`` per
    aiding measurement, :meth:`clone_position` and :meth:`update_position` for a delayed
    position fix, :meth:`estimate` in the state convention.

    Delayed position fixes by stochastic cloning (Roumeliotis & Burdick 2002, "Stochastic
    cloning: a generalized framework for processing relative state measurements", IEEE ICRA):
    at the instant a fix describes, :meth:`clone_position` appends a copy of δr to the error
    state, the covariance augmented with P_rr and the cross-covariances of δr. A clone is
    constant (its rows of Φ are those of I) while the updates of the other sensors correct it
    through the cross-covariance, so when the fix arrives its estimate is the estimate of the
    position at the fix's instant given every measurement so far, and the fix updates the
    augmented state with H = [0 … I on the clone] before the clone is dropped. For a linear
    model this is the exact filter for delayed measurements, the same estimate as restoring the
    state of the fix's instant and replaying the filter from there (the "recalculation" of
    Larsen et al. 1998, "Incorporation of time delayed measurements in a discrete-time Kalman
    filter", IEEE CDC); here it differs only in the linearisation points of the steps between
    (the replay relinearises them about the fix-corrected state), at the cost of 3 more states
    while a fix is on its way instead of a replay of the latency interval.

    Parameters
    ----------
    state : FilterState
        Initial nominal state and covariance.
    gravity : ndarray, shape (3,)
        g_I of the scenario, m/s².
    noise : ImuNoise
    """

    def __init__(self, state: FilterState, gravity: np.ndarray, noise: ImuNoise):
        self.gravity = np.asarray(gravity, dtype=float)
        self.noise = noise
        self._q_cache: tuple[float, np.ndarray] | None = None
        self.state = state

    @property
    def state(self) -> FilterState:
        """Nominal state and covariance (setting it drops any clones)."""
        return self._state

    @state.setter
    def state(self, state: FilterState) -> None:
        self._state = state
        #: The covariance of the error state and the clones, (33 + 3 c, 33 + 3 c); never
        #: changed in place once made (``state.P`` is its leading block).
        self._P = state.P
        #: The clones: (time, nominal position r̂ at that time now) each.
        self._clones: list[tuple[float, np.ndarray]] = []

    @property
    def clone_times(self) -> tuple[float, ...]:
        """Times of the position clones waiting for their fix."""
        return tuple(t for t, _ in self._clones)

    def _process_noise(self, dt: float) -> np.ndarray:
        """The leading (15, 15) block of :func:`process_noise` (the rest is zero)."""
        if self._q_cache is None or self._q_cache[0] != dt:
            self._q_cache = (dt, process_noise(self.noise, dt)[:15, :15].copy())
        return self._q_cache[1]

    def propagate(self, imu_sample: ImuSample, dt: float) -> None:
        """One IMU interval of length dt (:meth:`propagate_many` of one sample)."""
        self.propagate_many(imu_sample.specific_force[None], imu_sample.angular_rate[None], dt)

    def propagate_many(self, f_m: np.ndarray, w_m: np.ndarray, dt: float) -> None:
        """n IMU intervals of length dt with the readings ``f_m``, ``w_m`` (n, 3) and no update
        between them: the nominal mechanisation step by step and P ← Φ P Φᵀ + Q per step, Φ
        applied by its rows 0-8 (the rest of Φ, and its rows on the clones, being those of I;
        :func:`propagate_steps`)."""
        s = self._state
        steps = propagate_steps(s, f_m, w_m, dt, self.gravity)
        q15 = self._process_noise(dt)
        P = self._P.copy()
        for rows in steps.rows:
            P[:9] = rows @ P[:NE]
            P[:, :9] = P[:, :NE] @ rows.T
            P[:15, :15] += q15
        P = 0.5 * (P + P.T)
        self._P = P
        self._state = FilterState(s.t + len(f_m) * dt, steps.r, steps.v, steps.q, s.accel_bias,
                                  s.gyro_bias, P[:NE, :NE], w_m[-1], s.accel_errors,
                                  s.gyro_errors)

    def clone_position(self, t: float | None = None) -> None:
        """Append a clone of δr now (class docstring), for the fix of time ``t`` (default the
        filter's time): the covariance gains the rows and columns of δr."""
        P, n = self._P, len(self._P)
        out = np.empty((n + 3, n + 3))
        out[:n, :n] = P
        out[n:, :n] = P[DR]
        out[:n, n:] = P[:, DR]
        out[n:, n:] = P[DR, DR]
        self._P = out
        self._clones.append((self._state.t if t is None else t, self._state.r.copy()))

    def _update(self, sensor: str, z: np.ndarray, sigma: np.ndarray, h: np.ndarray,
                H: np.ndarray, t: float | None = None) -> Innovation:
        """EKF update in Joseph form, injection and attitude-error reset (module docstring) of
        the error state and the clones; H (d, 33) or (d, 33 + 3 c) with the clones."""
        s, P = self._state, self._P
        n = len(P)
        if H.shape[1] != n:
            H = np.concatenate([H, np.zeros((len(H), n - H.shape[1]))], axis=1)
        R = np.diag(np.asarray(sigma, dtype=float) ** 2)
        nu = np.asarray(z, dtype=float) - h
        PHt = P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T
        dx = K @ nu
        A = np.eye(n) - K @ H
        P = A @ P @ A.T + K @ R @ K.T
        g = _I3 - 0.5 * skew1(dx[DTH])  # G P Gᵀ: G is I but on δθ
        P[DTH] = g @ P[DTH]
        P[:, DTH] = P[:, DTH] @ g.T
        P = 0.5 * (P + P.T)
        self._P = P
        self._state = inject(s, dx[:NE], P[:NE, :NE])
        self._clones = [(tc, rc + dx[NE + 3 * i:NE + 3 * i + 3])
                        for i, (tc, rc) in enumerate(self._clones)]
        return Innovation(sensor, s.t if t is None else t, nu, S)

    def update_altimeter(self, m: Measurement) -> Innovation:
        """Slant range along −z_B (:func:`altimeter_model`)."""
        h, H = altimeter_model(self._state.r, self._state.q)
        return self._update("altimeter", m.value, m.sigma, h, H)

    def update_velocimeter(self, m: Measurement) -> Innovation:
        """Body-frame velocity (:func:`velocimeter_model`)."""
        h, H = velocimeter_model(self._state.v, self._state.q)
        return self._update("velocimeter", m.value, m.sigma, h, H)

    def update_position(self, m: Measurement) -> Innovation:
        """Position fix of the instant ``m.t``: against the clone of that instant if there is
        one (then dropped; class docstring), else against the current position
        (:func:`position_model`). The innovation is reported at ``m.t``."""
        for i, (tc, rc) in enumerate(self._clones):
            if abs(tc - m.t) <= 1e-9 * max(1.0, abs(tc)):
                n, j = len(self._P), NE + 3 * i
                H = np.zeros((3, n))
                H[0, j] = H[1, j + 1] = H[2, j + 2] = 1.0
                inn = self._update("fix", m.value, m.sigma, rc, H, t=m.t)
                keep = np.r_[0:j, j + 3:n]
                self._P = self._P[np.ix_(keep, keep)]
                del self._clones[i]
                return inn
        h, H = position_model(self._state.r)
        return self._update("fix", m.value, m.sigma, h, H, t=m.t)

    def update(self, m: Measurement) -> Innovation:
        """The update of ``m.sensor``."""
        return {"altimeter": self.update_altimeter, "velocimeter": self.update_velocimeter,
                "fix": self.update_position}[m.sensor](m)

    def estimate(self, mass: float, dt_imu: float,
                 innovations: tuple[Innovation, ...] = ()) -> NavigationEstimate:
        """The estimate in the state convention (see :class:`NavigationEstimate`)."""
        s = self.state
        c_bi = quat_to_dcm1(s.q).T
        euler = euler_from_dcm(c_bi)
        hw = sensor_block(s.gyro_errors, s.angular_rate - s.gyro_bias)
        omega = hw[:, :3] @ (s.angular_rate - s.gyro_bias)
        P_diag = np.diag(s.P).copy()
        om = euler_rates_matrix(euler)
        std = np.zeros(13)
        std[1:7] = np.sqrt(P_diag[:6])
        std[7:10] = np.sqrt(((om @ s.P[DTH, DTH]) * om) @ _ONES[:3])
        p_w = ((hw @ s.P[_IX_G]) * hw) @ _ONES
        std[10:13] = np.sqrt(p_w + self.noise.gyro_noise_density ** 2 / dt_imu)
        x = np.concatenate([[mass], s.r, s.v, euler, omega])
        return NavigationEstimate(s.t, x, P_diag, std, innovations)
