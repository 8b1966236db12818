"""The MuJoCo truth plant: the vehicle as a MuJoCo rigid body with engine, RCS, legs and ground.

MuJoCo integrates the rigid-body motion (RK4, ``plant.timestep``); the analytic equations of motion
(3.9) are not used for it. The wrapper supplies what the rigid body cannot know by itself:

- **mass depletion**, eq. (3.4): ṁ = -α‖F_B‖ - β while the engine is lit, with the *delivered*
  thrust; the body's mass, inertia (scaled with mass when ``plant.scale_inertia_with_mass``) and
  inertial offset are rewritten before every force update so that body + feet have exactly the
  vehicle's mass, CoM and inertia (the body is ``simple="false"`` and has child bodies, so MuJoCo
  rebuilds its mass matrix from them every step; ``mj_setConst`` is never called);
- **thrust**: a site motor at the gimbal pivot ``vehicle.engine_offset``; the delivered thrust
  direction (body frame) is written into ``actuator_gear`` and its magnitude into ``ctrl``, after the
  limits of :mod:`pdgsim.simulation.plants.actuators` (thrust range, gimbal cone, throttle and gimbal rate
  in the form of eq. 3.17, optional first-order lag);
- **RCS**: three site motors producing torques about the body axes, saturating at ``torque_max``;
- **drag**, eq. (3.7), from the air-relative velocity (``[wind]``), applied through
  ``xfrc_applied`` at the centre of pressure ``vehicle.cp_offset`` (``xfrc_applied`` is a world-frame
  wrench at the body's CoM, so r × F about that point is added to the torque); MuJoCo's own fluid
  model stays off;
- **thesis disturbances**, eq. (4.5): the velocity row as a force m w_v and the ω row as a body
  torque J w_ω; the mass, position and Euler-angle rows as small state kicks over each update;
- **ground contact** through four compliant landing legs whose feet touch the ground when the CoM
  is at ``plant.touchdown_height``; the engine is cut at first contact.

The actuator outputs change once per ``plant.actuator_update_s``; mass properties, drag and the
disturbance wrench are held constant over a *force update* of at most ``plant.force_update_s``
(MuJoCo takes ``nstep`` steps inside it): the mass is the exact mid-update value of its linear
decrease and the drag is evaluated at the predicted mid-update velocity (on the thesis plan this
costs < 1 mm against updating every step, at a fifth of the wall time). Higher than 2 m (plus
the descent of one update) above the ground, contact detection is off; closer, the steps of an
update are taken one at a time with a geometric contact check after each, so touchdown and the
engine cut are resolved to one MuJoCo step.

State convention (DESIGN.md): x = [m, r_I, v_I, Θ (3-2-1), ω_B]. r_I and v_I are those of the
vehicle's centre of mass (legs included); Θ comes from the body quaternion through C_{I←B}
(``xmat``), so body z is the long axis and upright is Θ = 0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from guidance.attitude import dcm_body_from_inertial, euler_from_dcm
from guidance.dynamics import NX, aerodynamic_force
from guidance.params import model_params
from pdgsim.config.plant import PlantSettings
from pdgsim.config.scenario import Scenario
from pdgsim.config.wind import WindSettings
from pdgsim.errors import BadInput
from pdgsim.simulation.dispersion import Actuation, PlantEffects
from pdgsim.simulation.disturbance import DisturbanceSchedule
from pdgsim.simulation.plants.actuators import RATE_FORMS, ActuatorLimits, Actuators
from pdgsim.simulation.plants.base import Event, as_state
from pdgsim.simulation.wind import WindField


#: The vehicle asset (MJCF); numbers that depend on the scenario are written by :func:`build_model`.
def _asset(name: str) -> Path:
    """``assets/<name>`` of the source tree, or the copy installed as ``pdgsim/assets``."""
    source = Path(__file__).resolve().parents[3] / "assets" / name
    if source.exists():
        return source
    return Path(__file__).resolve().parents[2] / "assets" / name


ASSET = _asset("rocket.xml")

_LEGS = ("px", "nx", "py", "ny")
_LEG_DIRS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
_AIRFRAME_RADIUS = 1.83  # m, 3.66 m diameter
_AIRFRAME_TOP = 20.0  # m above the CoM
_AIRFRAME_CLEARANCE = 4.0  # m between the airframe's lowest point and the feet's
_NEAR_GROUND = 2.0  # m: below this clearance (plus the travel of one update) update every step


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b for 3-vectors (np.cross costs ~20 µs per call; this is called every update)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _section(scenario: Scenario, name: str, default: type) -> Any:
    """A registered section of the scenario, or its defaults when the table is not registered."""
    try:
        return scenario.section(name)
    except (AttributeError, KeyError):
        return default()


def _foot_positions(settings: PlantSettings) -> np.ndarray:
    """Body-frame centres of the four feet with unloaded legs, shape (4, 3)."""
    z = -(settings.touchdown_height - settings.foot_radius)
    return np.column_stack([settings.leg_radius * _LEG_DIRS, np.full(4, z)])


def _airframe_ends(settings: PlantSettings) -> np.ndarray:
    """Body-frame end points of the airframe capsule's axis, shape (2, 3)."""
    bottom = -(settings.touchdown_height - _AIRFRAME_CLEARANCE) + _AIRFRAME_RADIUS
    return np.array([[0.0, 0.0, min(bottom, _AIRFRAME_TOP - 1.0)], [0.0, 0.0, _AIRFRAME_TOP]])


def _sphere_inertia(mass: float, radius: float) -> float:
    return 0.4 * mass * radius * radius


class BodyMassModel:
    """Mass, CoM offset and inertia of the vehicle body such that body + feet = the vehicle.

    The vehicle frame's origin is the centre of mass of the whole vehicle (feet included, legs
    unloaded); the four feet are spheres of ``settings.foot_mass`` (point masses plus their own
    sphere inertia). Constant foot terms are computed once.
    """

    def __init__(self, settings: PlantSettings):
        m_f = settings.foot_mass
        feet = _foot_positions(settings)
        self.feet_mass = 4.0 * m_f
        self._moment = -m_f * feet.sum(axis=0)  # m_b c = -Σ m_f p_f
        # parallel-axis terms, diagonal by the symmetry of the feet (and of c, along z)
        self._feet_j = (m_f * (np.sum(feet**2, axis=1)[:, None] - feet**2).sum(axis=0)
                        + 4.0 * _sphere_inertia(m_f, settings.foot_radius))

    def __call__(self, mass: float, inertia: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """Body properties for total mass ``mass`` and total inertia diagonal ``inertia``.

        Parameters
        ----------
        mass : float
            Total vehicle mass m, kg.
        inertia : ndarray, shape (3,)
            Diagonal of the total inertia J_B about the vehicle CoM, kg m².

        Returns
        -------
        body_mass : float
        ipos : ndarray, shape (3,)
            Body CoM in the vehicle frame, m.
        body_inertia : ndarray, shape (3,)
            Diagonal of the body inertia about its own CoM, kg m² (may be unphysical: check it
            with :func:`_check_inertia`).
        """
        m_b = mass - self.feet_mass
        c = self._moment / m_b
        body_j = m_b * (c @ c - c * c)
        return m_b, c, inertia - self._feet_j - body_j


def _check_inertia(j: np.ndarray) -> str | None:
    """Why a principal inertia is not physical (positive, triangle inequality), or None."""
    if np.any(j <= 0.0):
        return "a principal inertia of the airframe is not positive"
    if j[0] + j[1] < j[2] or j[0] + j[2] < j[1] or j[1] + j[2] < j[0]:
        return "the airframe inertia violates the triangle inequality"
    return None


def build_model(scenario: Scenario, settings: PlantSettings,
                ground_normal: np.ndarray | None = None) -> mujoco.MjModel:
    """Compile ``assets/rocket.xml`` with the scenario's vehicle, legs, ground and options.

    Parameters
    ----------
    scenario : Scenario
        Vehicle (mass, inertia, engine and CP offsets) and environment (gravity).
    settings : PlantSettings
        Leg geometry and dynamics, ground friction, timestep.
    ground_normal : ndarray (3,), optional
        Unit normal of a tilted ground plane through the pad (a terrain-slope dispersion);
        ``None`` keeps the level ground of the asset.

    Returns
    -------
    mujoco.MjModel
    """
    v = scenario.vehicle
    spec = mujoco.MjSpec.from_file(str(ASSET))
    spec.option.timestep = settings.timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.gravity = np.asarray(scenario.environment.gravity, float)
    spec.option.density = 0.0
    spec.option.viscosity = 0.0

    m_b, ipos, j_b = BodyMassModel(settings)(scenario.initial.mass, np.asarray(v.inertia, float))
    why = _check_inertia(j_b)
    if why is not None:
        raise BadInput(f"{scenario.source}: vehicle.inertia: {why} (feet of plant.foot_mass = "
                       f"{settings.foot_mass} kg at plant.leg_radius = {settings.leg_radius} m)")
    body = spec.body("vehicle")
    body.mass, body.ipos, body.inertia = m_b, ipos, j_b
    spec.site("engine_pivot").pos = np.asarray(v.engine_offset, float)
    spec.geom("engine_bell").pos = np.asarray(v.engine_offset, float) - [0.0, 0.0, 0.8]
    spec.site("cp").pos = np.asarray(v.cp_offset, float)
    if ground_normal is not None:
        quat = np.empty(4)
        mujoco.mju_quatZ2Vec(quat, np.asarray(ground_normal, float))
        spec.geom("ground").quat = quat

    feet = _foot_positions(settings)
    spec.geom("airframe").fromto = _airframe_ends(settings).reshape(-1)
    spec.geom("airframe").size = [_AIRFRAME_RADIUS, 0.0, 0.0]
    strut_top_z = 0.4 * feet[0, 2]
    for name, foot, d in zip(_LEGS, feet, _LEG_DIRS):
        b = spec.body(f"foot_{name}")
        b.pos = foot
        b.mass = settings.foot_mass
        b.inertia = np.full(3, _sphere_inertia(settings.foot_mass, settings.foot_radius))
        spec.geom(f"foot_{name}").size = [settings.foot_radius, 0.0, 0.0]
        j = spec.joint(f"leg_{name}")
        j.stiffness = [settings.leg_stiffness, 0.0, 0.0]
        j.damping = [settings.leg_damping, 0.0, 0.0]
        j.armature = settings.leg_armature
        j.range = [-0.2, settings.leg_stroke]
        top = [d[0] * _AIRFRAME_RADIUS, d[1] * _AIRFRAME_RADIUS, strut_top_z]
        spec.geom(f"strut_{name}").fromto = np.concatenate([top, foot])
    for g in spec.geoms:
        if g.contype or g.conaffinity:
            g.friction = [settings.ground_friction, 0.005, 0.0001]
    model = spec.compile()
    vid = model.body("vehicle").id
    # the inertial frame is rotated like the body frame; its position is rewritten at run time
    model.body_sameframe[vid] = mujoco.mjtSameFrame.mjSAMEFRAME_BODYROT
    return model


class MujocoPlant:
    """The MuJoCo truth plant (name ``"mujoco"``).

    Parameters
    ----------
    scenario : Scenario
        Vehicle, environment, constraints (actuator limits), ``[plant]`` and ``[wind]`` tables.
    disturbance : DisturbanceSchedule, optional
        Thesis eq. (4.5) schedule w(t), mapped onto the body (module docstring).
    rng : numpy.random.Generator, optional
        Used only for the wind gusts; ``default_rng([scenario.seed, 0])`` if not given.
    dispersion : PlantEffects, optional
        A ``[dispersion]`` draw's effects beyond the (already perturbed) scenario: thrust bias and
        drift, misalignment, gimbal bias, RCS scale and failure
        (:class:`pdgsim.simulation.dispersion.Actuation`), products of inertia, tilted ground.
    """

    name = "mujoco"

    def __init__(
        self, scenario: Scenario, disturbance: DisturbanceSchedule | None = None,
        rng: np.random.Generator | None = None, dispersion: PlantEffects | None = None,
    ):
        self.scenario = scenario
        self.settings: PlantSettings = _section(scenario, "plant", PlantSettings)
        s = self.settings
        ratio = s.leg_damping * s.timestep / (s.foot_mass + s.leg_armature)
        if ratio > 1.0:
            raise BadInput(
                f"{scenario.source}: plant.leg_damping: leg_damping * timestep / (foot_mass + "
                f"leg_armature) = {ratio:.2f} > 1 makes the RK4 leg dynamics unstable")
        self._p = model_params(scenario.vehicle, scenario.environment)
        self._dry_mass = scenario.vehicle.dry_mass
        self._inertia = np.asarray(scenario.vehicle.inertia, float)
        self._r_cp = np.asarray(scenario.vehicle.cp_offset, float)
        self._drag_on = self._p.k_drag > 0.0 and np.any(self._p.C_A != 0.0)
        if rng is None:
            rng = np.random.default_rng([scenario.seed, 0])
        self.wind = WindField(_section(scenario, "wind", WindSettings), rng)
        self._wind_on = self.wind.gusty or np.any(self.wind.mean != 0.0)
        self.disturbance = disturbance
        if s.rate_limits not in RATE_FORMS:
            raise BadInput(f"{scenario.source}: plant.rate_limits: must be one of "
                           f"{', '.join(RATE_FORMS)} (got {s.rate_limits!r})")
        self.actuators = Actuators(ActuatorLimits.from_constraints(
            scenario.constraints, s.actuator_lag_s, s.rate_limits))
        self.dispersion = dispersion
        self._actuation = None if dispersion is None else Actuation(dispersion)
        self._ground_n = None if dispersion is None else dispersion.ground_normal
        self._products = None if dispersion is None else dispersion.principal_axes

        self.model = build_model(scenario, s, self._ground_n)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._vid = m.body("vehicle").id
        if self._products is not None:  # principal axes of the body no longer the body axes
            m.body_sameframe[self._vid] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE
        self._engine = m.actuator("engine").id
        self._rcs = np.array([m.actuator(f"rcs_{a}").id for a in "xyz"])
        self._leg_q = np.array([m.jnt_qposadr[m.joint(f"leg_{n}").id] for n in _LEGS])
        self._leg_v = np.array([m.jnt_dofadr[m.joint(f"leg_{n}").id] for n in _LEGS])
        self._feet = _foot_positions(s)
        self._mass_model = BodyMassModel(s)
        self._x_buf = np.zeros(NX)
        self._hull = _airframe_ends(s)
        self._reach = max(float(np.linalg.norm(self._feet, axis=1).max()) + s.foot_radius,
                          float(np.linalg.norm(self._hull, axis=1).max()) + _AIRFRAME_RADIUS)
        self._foot_radius = s.foot_radius
        self._chunk = max(1, int(round(s.force_update_s / s.timestep))) if s.force_update_s > 0 else 1
        self.reset(scenario.initial_state(), 0.0)

    # ------------------------------------------------------------------ protocol

    @property
    def t(self) -> float:
        """Current plant time, s."""
        return self._t

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        """Put the vehicle in state ``x0`` (13,) at time ``t0``, legs unloaded, engine lit."""
        x0 = as_state(x0)
        if not x0[0] > 4.0 * self.settings.foot_mass:
            raise ValueError(f"mass {x0[0]} kg is not above the mass of the feet")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._mass, self._mass_ref = float(x0[0]), float(x0[0])
        for mass in (self._mass, min(self._dry_mass, self._mass)):
            why = _check_inertia(self._body_properties(mass)[2])
            if why is not None:
                raise BadInput(f"{self.scenario.source}: vehicle.inertia: at mass {mass:.0f} kg "
                               f"{why} (feet of plant.foot_mass = {self.settings.foot_mass} kg "
                               f"at plant.leg_radius = {self.settings.leg_radius} m)")
        c_ib = dcm_body_from_inertial(x0[7:10]).T
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, c_ib.reshape(-1))
        d.qpos[0:3] = x0[1:4]
        d.qpos[3:7] = quat
        d.qvel[0:3] = x0[4:7]
        d.qvel[3:6] = x0[10:13]
        d.time = float(t0)
        self._t = float(t0)
        self._set_mass_properties(self._mass)
        self.actuators.reset()
        if self._actuation is not None:
            self._actuation.reset()
        self._final_cutoff = False
        self._applied = np.zeros(6)
        self._events: list[Event] = []
        self._touchdown: dict[str, Any] | None = None
        self._airframe_hit = False
        self._still_since: float | None = None
        self._accel = np.zeros(3)  # of the CoM over the last force update, for the drag
        self._diverged = False
        self._last_u = np.zeros(6)
        self._contact_on = True
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        mujoco.mj_forward(m, d)

    def step(self, u: np.ndarray, duration: float) -> None:
        """Hold the commanded ``u`` (6,) for ``duration`` s (many MuJoCo steps inside).

        The hold is split into actuator intervals of at most ``plant.actuator_update_s``
        (the actuator outputs change once per interval, after the limits and lag), each into force
        updates of at most ``plant.force_update_s`` and those into MuJoCo steps of
        ``plant.timestep``; a remainder shorter than a step is taken as one shorter step so the
        plant time stays exact.
        """
        u = np.array(u, dtype=float)
        if u.shape != (6,):
            raise ValueError(f"u must have shape (6,), got {u.shape}")
        self._last_u = u
        if duration <= 0.0:
            return
        dt = self.model.opt.timestep
        t_end = self._t + float(duration)
        n = int(math.floor(duration / dt + 1e-9))
        rest = float(duration) - n * dt
        rest = rest if rest > 1e-9 * dt else 0.0
        s = self.settings
        pieces = max(1, math.ceil(duration / s.actuator_update_s - 1e-9)) if s.actuator_update_s > 0 else 1
        pieces = min(pieces, max(n, 1))
        if self._actuation is not None:
            u = self._actuation.command(u)
        done = 0
        for j in range(pieces):
            if self._diverged:
                break
            n_j = (j + 1) * n // pieces - done
            done += n_j
            h_j = n_j * dt + (rest if j == pieces - 1 else 0.0)
            self._applied = self.actuators.update(u, h_j)
            if self._actuation is not None:
                self._applied = self._actuation.deliver(self._t, self._applied)
            while n_j > 0 and not self._diverged:
                fine = self._needs_fine_steps()
                n_j -= self._advance(min(n_j, self._chunk), dt, fine)
        if rest and not self._diverged:
            self.model.opt.timestep = rest
            try:
                self._advance(1, rest, self._needs_fine_steps())
            finally:
                self.model.opt.timestep = dt
        self._t = t_end

    def state(self) -> np.ndarray:
        """Current 13-state [m, r_I, v_I, Θ, ω_B] of the vehicle's centre of mass (a copy)."""
        d = self.data
        c_ib = self._c_ib()
        omega = d.qvel[3:6].copy()
        # legs: the feet slide along z_B, which moves the CoM of the whole vehicle
        m_f = self.settings.foot_mass
        dz = m_f * d.qpos[self._leg_q].sum() / self._mass
        dvz = m_f * d.qvel[self._leg_v].sum() / self._mass
        r = d.qpos[0:3] + c_ib[:, 2] * dz
        v = d.qvel[0:3] + c_ib @ (_cross(omega, [0.0, 0.0, dz]) + [0.0, 0.0, dvz])
        return np.concatenate([[self._mass], r, v, euler_from_dcm(c_ib.T), omega])

    def pop_events(self) -> list[Event]:
        """Events since the last call, oldest first: "touchdown" (first-contact ``vertical_speed``,
        ``horizontal_speed``, ``tilt_deg``...), "airframe_contact" (the airframe touched the
        ground, at first contact or later: a strike or a tip-over), "engine_cut" (``reason``),
        "settled" (``upright``, ``tilt_deg``), "divergence" (``reason``)."""
        events, self._events = self._events, []
        return events

    # ------------------------------------------------------------------ extras

    def acceleration(self) -> np.ndarray:
        """v̇_I (3,) of the vehicle's centre of mass now, gravity included, m/s²: ``mj_forward``
        at the current state with the actuator outputs, mass properties and applied wrenches
        of the last force update (the left limit at a control sample), then the free joint's
        translational ``qacc`` (world frame; the joint's origin is the vehicle CoM with unloaded
        legs, the leg strokes' share of the CoM motion after touchdown is left out).
        ``mj_forward`` only recomputes what the next ``mj_step`` computes again from the same
        inputs, so reading it leaves the motion unchanged bit for bit
        (``tests/test_navigation_loop.py``).
        """
        mujoco.mj_forward(self.model, self.data)
        return self.data.qacc[0:3].copy()

    def applied_control(self) -> np.ndarray:
        """[F_B, τ_B] (6,) the actuators delivered during the last force update (after limits
        and lag; zero thrust once the engine is cut)."""
        return self._applied.copy()

    @property
    def touchdown(self) -> dict[str, Any] | None:
        """Touchdown summary, ``None`` before first ground contact.

        Keys: ``t``, ``contact`` ("foot" or "airframe"), ``vertical_velocity`` (m/s, signed),
        ``vertical_speed``, ``horizontal_speed`` (m/s), ``tilt_deg``, ``position`` (CoM, m),
        ``settled`` (bool), ``t_settled`` and ``upright`` (``None`` until settled),
        ``final_tilt_deg``.
        """
        return None if self._touchdown is None else dict(self._touchdown)

    def cut_engine(self, reason: str = "command") -> None:
        """Shut the engine down now (it stays off until :meth:`reset`)."""
        if self.actuators.engine_on:
            self.actuators.cut()
            self._applied[0:3] = 0.0
            self._events.append(Event(self._t, "engine_cut", {"reason": reason}))

    def final_time(self) -> None:
        """The plan's final time has come: from now on the engine is cut once the lowest foot
        or the airframe is within ``plant.final_cutoff_height`` of the ground, or, with
        ``plant.final_cutoff_apex``, once the vehicle stops descending above it (checked now
        and after every force update; ``engine_cut`` event with reason ``"final cutoff"`` or
        ``"final apex"``)."""
        s = self.settings
        self._final_cutoff = s.final_cutoff_height > 0.0 or s.final_cutoff_apex
        self._check_final_cutoff()

    def _check_final_cutoff(self) -> None:
        if not (self._final_cutoff and self.actuators.engine_on and self._touchdown is None):
            return
        s = self.settings
        if s.final_cutoff_height > 0.0 and min(self._clearance()) <= s.final_cutoff_height:
            self.cut_engine("final cutoff")
        elif s.final_cutoff_apex and self._climb_rate() >= 0.0:
            self.cut_engine("final apex")

    def settle(self, max_time_s: float = 10.0, step_s: float = 0.02) -> bool:
        """After touchdown, hold the last command until the vehicle settles (or ``max_time_s``).

        Returns
        -------
        bool
            True when the vehicle settled ("settled" event, ``touchdown["upright"]``).
        """
        t_stop = self._t + max_time_s
        while self._t < t_stop - 1e-9 and not self._diverged:
            if self._touchdown is not None and self._touchdown["settled"]:
                return True
            self.step(self._last_u, min(step_s, t_stop - self._t))
        return self._touchdown is not None and self._touchdown["settled"]

    # ------------------------------------------------------------------ internals

    def _c_ib(self) -> np.ndarray:
        """C_{I←B} from the body quaternion (row-major 3×3)."""
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, self.data.qpos[3:7])
        return mat.reshape(3, 3)

    def _inertia_at(self, mass: float) -> np.ndarray:
        if self.settings.scale_inertia_with_mass:
            return self._inertia * (mass / self._mass_ref)
        return self._inertia

    def _body_properties(self, mass: float) -> tuple[float, np.ndarray, np.ndarray]:
        m_b, ipos, j_b = self._mass_model(mass, self._inertia_at(mass))
        if self._products is not None:
            j_b = self._principal(j_b, self._inertia_at(mass))[0]
        return m_b, ipos, j_b

    def _principal(self, j_b: np.ndarray, j_total: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Principal inertia and its frame (quaternion) of the body when the vehicle's inertia
        is R diag(``j_total``) Rᵀ (R the dispersed principal axes): the feet and the body's
        parallel-axis terms, ``j_total - j_b``, are diagonal in the body frame."""
        rot = self._products
        full = rot @ np.diag(j_total) @ rot.T - np.diag(j_total - j_b)
        vals, vecs = np.linalg.eigh(0.5 * (full + full.T))
        if np.linalg.det(vecs) < 0.0:
            vecs[:, 2] = -vecs[:, 2]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(vecs).reshape(-1))
        return vals, quat

    def _set_mass_properties(self, mass: float) -> None:
        """Write body mass, inertial offset and inertia for total mass ``mass`` into the model."""
        m, vid = self.model, self._vid
        m_b, ipos, j_b = self._mass_model(mass, self._inertia_at(mass))
        if self._products is not None:
            j_b, m.body_iquat[vid] = self._principal(j_b, self._inertia_at(mass))
        m.body_mass[vid] = m_b
        m.body_ipos[vid] = ipos
        m.body_inertia[vid] = j_b
        m.body_subtreemass[vid] = mass
        m.body_subtreemass[0] = mass
        self._ipos = ipos

    def clearance(self) -> tuple[float, float]:
        """Lowest height above the ground (along its normal) of the feet and of the airframe,
        m."""
        return self._clearance()

    def _clearance(self) -> tuple[float, float]:
        """Lowest height above the ground of the feet and of the airframe, m."""
        d = self.data
        if self._ground_n is None:
            w, x, y, z = d.qpos[3:7]
            # third row of C_{I←B} from the unit quaternion: z_I components of the body axes
            z_row = np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x),
                              1.0 - 2.0 * (x * x + y * y)])
            base = d.qpos[2]
        else:  # a tilted ground through the pad: heights along its normal n
            z_row = self._c_ib().T @ self._ground_n
            base = float(self._ground_n @ d.qpos[0:3])
        feet = self._feet[:, 2] + d.qpos[self._leg_q]
        foot_z = base + self._feet[:, :2] @ z_row[:2] + feet * z_row[2] - self._foot_radius
        hull_z = base + self._hull @ z_row - _AIRFRAME_RADIUS
        return float(foot_z.min()), float(hull_z.min())

    def _climb_rate(self) -> float:
        """Velocity of the body origin along the ground normal (world z on flat ground), m/s."""
        if self._ground_n is None:
            return float(self.data.qvel[2])
        return float(self._ground_n @ self.data.qvel[0:3])

    def _needs_fine_steps(self) -> bool:
        """Decide how the next force update runs, and switch ground contact on or off.

        Far from the ground (more than 2 m plus twice the descent of one update) contact
        detection is switched off (``mjDSBL_CONTACT``: nothing can touch) and updates span
        ``plant.force_update_s``. Closer, contact is on and, until touchdown has cut the engine,
        updates happen every MuJoCo step. After touchdown contact stays on.
        """
        landed = self._touchdown is not None
        if landed:
            near = True
        else:
            height, climb = self.data.qpos[2], self._climb_rate()
            if self._ground_n is not None:
                height = float(self._ground_n @ self.data.qpos[0:3])
            margin = _NEAR_GROUND + 2.0 * abs(climb) * self._chunk * self.model.opt.timestep
            # cheap test first: the CoM height minus the farthest collision point
            near = height - self._reach < margin and min(self._clearance()) < margin
        if near != self._contact_on:
            self._contact_on = near
            flags = self.model.opt.disableflags
            bit = int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            self.model.opt.disableflags = (flags & ~bit) if near else (flags | bit)
        return near and not (landed and not self.actuators.engine_on)

    def _advance(self, k: int, dt: float, fine: bool) -> int:
        """One force update: hold actuator outputs, mass properties and wrenches for ``k`` steps.

        With ``fine`` the steps are taken one at a time and the update ends early at first ground
        contact (touchdown, engine cut). Returns the number of steps taken.
        """
        m, d = self.model, self.data
        force, torque = self._applied[0:3], self._applied[3:6]
        thrust = float(np.linalg.norm(force))
        mdot = -(self._p.alpha * thrust + self._p.beta) if self.actuators.engine_on else 0.0
        w = None if self.disturbance is None else np.asarray(self.disturbance(self._t + 0.5 * k * dt), float)
        if w is not None:
            mdot += w[0]
        if mdot < 0.0 and self.actuators.engine_on:  # end the update when the propellant runs out
            k = max(1, min(k, math.ceil((self._mass - self._dry_mass) / (-mdot * dt) - 1e-9)))
        h = k * dt
        t_mid = self._t + 0.5 * h
        m_mid = max(self._mass + 0.5 * h * mdot, self._dry_mass)
        self._set_mass_properties(m_mid)

        if thrust > 0.0:
            m.actuator_gear[self._engine, 0:3] = force / thrust
        d.ctrl[self._engine] = thrust
        d.ctrl[self._rcs] = torque

        c_ib = self._c_ib()
        arm_c = c_ib @ self._ipos  # vehicle CoM -> body CoM (where xfrc_applied acts), world
        f_ext = np.zeros(3)
        t_ext = np.zeros(3)
        if self._drag_on:
            # eq. (3.7) at the mid-update velocity, predicted with the acceleration of the last
            # update (the drag is held for the whole update)
            x = self._x_buf  # aerodynamic_force reads v_I and Θ only
            x[4:7] = d.qvel[0:3] + (0.5 * h) * self._accel
            x[7:10] = euler_from_dcm(c_ib.T)
            wind = self.wind(t_mid) if self._wind_on else None
            f_drag = c_ib @ aerodynamic_force(x, self._p, wind=wind)
            f_ext += f_drag
            t_ext += _cross(c_ib @ self._r_cp - arm_c, f_drag)
        if w is not None:
            f_w = m_mid * w[4:7]
            f_ext += f_w
            t_ext += _cross(-arm_c, f_w) + c_ib @ (self._inertia_at(m_mid) * w[10:13])
            self._kick(w, h)
        d.xfrc_applied[self._vid, 0:3] = f_ext
        d.xfrc_applied[self._vid, 3:6] = t_ext

        v_start = d.qvel[0:3].copy()
        taken = k
        if fine:
            for taken in range(1, k + 1):
                mujoco.mj_step(m, d)
                if self._touchdown is None:
                    foot, hull = self._clearance()
                    if min(foot, hull) <= 0.0:
                        self._end_update(taken, dt, mdot)
                        self._record_touchdown("foot" if foot <= hull else "airframe")
                        self._after_update()
                        return taken
        else:
            mujoco.mj_step(m, d, nstep=k)
        self._end_update(taken, dt, mdot)
        self._accel = (d.qvel[0:3] - v_start) / (taken * dt)
        self._after_update()
        return taken

    def _end_update(self, steps: int, dt: float, mdot: float) -> None:
        """Advance the plant clock and the mass (eq. 3.4) over ``steps`` MuJoCo steps."""
        self._t += steps * dt
        self._mass = max(self._mass + steps * dt * mdot, self._dry_mass)
        if self._mass <= self._dry_mass and self.actuators.engine_on:
            self.cut_engine("propellant exhausted")

    def _kick(self, w: np.ndarray, h: float) -> None:
        """Eq. (4.5) position and Euler-angle rows as state kicks over an update of length h."""
        d = self.data
        d.qpos[0:3] += h * w[1:4]
        if np.any(w[7:10] != 0.0):
            theta = euler_from_dcm(self._c_ib().T) + h * w[7:10]
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, dcm_body_from_inertial(theta).T.reshape(-1))
            d.qpos[3:7] = quat

    def _after_update(self) -> None:
        """Divergence, touchdown and settling checks after a force update."""
        d, s = self.data, self.settings
        bad = d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0
        if bad or not math.isfinite(float(d.qpos.sum() + d.qvel.sum())):
            self._diverge("MuJoCo integration became unstable (bad qacc or non-finite state)")
            return
        if float(np.abs(d.qvel[0:6]).max()) > s.divergence_speed:
            self._diverge(f"speed or angular rate above plant.divergence_speed = {s.divergence_speed}")
            return
        if self._touchdown is not None and not self._airframe_hit and self._clearance()[1] <= 0.0:
            self._airframe_hit = True
            self._events.append(Event(self._t, "airframe_contact",
                                      {"position": self.state()[1:4].tolist()}))
        if self._touchdown is not None and not self._touchdown["settled"]:
            self._check_settled()
        self._check_final_cutoff()

    def _diverge(self, reason: str) -> None:
        self._diverged = True
        self._events.append(Event(self._t, "divergence", {"reason": reason}))

    def _record_touchdown(self, contact: str) -> None:
        x = self.state()
        tilt = math.degrees(math.acos(float(np.clip(self._c_ib()[2, 2], -1.0, 1.0))))
        data = {
            "contact": contact,
            "vertical_velocity": float(x[6]),
            "vertical_speed": abs(float(x[6])),
            "horizontal_speed": float(np.hypot(x[4], x[5])),
            "tilt_deg": tilt,
            "position": x[1:4].tolist(),
        }
        self._touchdown = {"t": self._t, **data, "settled": False, "t_settled": None,
                           "upright": None, "final_tilt_deg": None}
        self._events.append(Event(self._t, "touchdown", data))
        if self.settings.cut_engine_at_touchdown:
            self.cut_engine("touchdown")

    def _check_settled(self) -> None:
        """"settled" once the vehicle has been still for ``plant.settle_time_s``."""
        s, d, td = self.settings, self.data, self._touchdown
        still = (np.linalg.norm(d.qvel[0:3]) <= s.settle_speed
                 and np.linalg.norm(d.qvel[3:6]) <= math.radians(s.settle_rate_deg))
        if not still:
            self._still_since = None
            return
        if self._still_since is None:
            self._still_since = self._t
        if self._t - self._still_since < s.settle_time_s - 1e-9:
            return
        tilt = math.degrees(math.acos(float(np.clip(self._c_ib()[2, 2], -1.0, 1.0))))
        upright = tilt <= s.upright_tilt_max_deg
        td.update(settled=True, t_settled=self._t, upright=upright, final_tilt_deg=tilt)
        self._events.append(Event(self._t, "settled", {"upright": upright, "tilt_deg": tilt,
                                                       "position": self.state()[1:4].tolist()}))
