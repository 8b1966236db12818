"""The ``[plant]`` table: settings of the MuJoCo truth plant.

Only the MuJoCo plant reads this table; the analytic plant ignores it. Every default keeps the
thesis scenarios valid and makes the open-loop comparison with the analytic model fair (no
actuator lag).
"""

from __future__ import annotations

from dataclasses import dataclass

from pdgsim.config.table import Range, Table


@dataclass(frozen=True)
class PlantSettings:
    """MuJoCo truth-plant settings (``[plant]`` table).

    Attributes
    ----------
    timestep : float
        MuJoCo RK4 step, s (1-2 ms; see ``leg_armature`` for the leg stability limit).
    actuator_update_s : float
        The actuator outputs (thrust vector, RCS torque) change once per interval of at most this
        length, s: the rate limits and the lag act over it. With the default (the control sample
        of 50 Hz) a zero-order-hold command that respects the rate limits passes unchanged.
    force_update_s : float
        Longest interval over which the wrapper holds the mass and inertia, the drag and the
        disturbance wrench constant and lets MuJoCo take several steps
        (``mj_step(..., nstep=k)``), s. The runner's control sample is split into pieces no longer
        than this. ``0`` updates them every MuJoCo step (slowest, the reference for accuracy).
        Within 2 m of the ground (and after touchdown) the plant always updates every step.
    rate_limits : str
        Form of the throttle- and gimbal-rate limits: ``"thesis"`` (eq. 3.17: axial thrust rate
        and lateral thrust rate ≤ δ̇_max F_z; a plan feasible for (3.17) is delivered unchanged) or
        ``"physical"`` (thrust-magnitude rate and angular rate of the thrust direction; a model
        mismatch for plans made with (3.17)). See :mod:`pdgsim.simulation.plants.actuators`.
    actuator_lag_s : float
        Time constant of a first-order lag on the commanded thrust vector and RCS torque, s.
        ``0`` (default) disables it; use it in model-mismatch studies.
    scale_inertia_with_mass : bool
        J(t) = J_B m(t) / m(t0) when true (``vehicle.inertia`` is the inertia at the reset mass);
        constant ``vehicle.inertia`` as in the thesis model when false.
    touchdown_height : float
        Height of the centre of mass above the ground when the unloaded feet touch it, m
        (the thesis terminal altitude, eq. 4.1, is 20 m).
    leg_radius : float
        Horizontal distance of each foot from the vehicle axis, m.
    foot_radius : float
        Radius of the spherical feet, m.
    foot_mass : float
        Mass of each of the four feet, kg (part of the vehicle mass; the body is lightened and
        its CoM shifted so the total mass, CoM and inertia are those of the scenario).
    leg_armature : float
        Reflected inertia of each shock absorber's moving parts (MuJoCo joint armature), kg.
        With ``foot_mass`` it is the inertia that the leg damper acts on; RK4 needs
        ``leg_damping * timestep / (foot_mass + leg_armature)`` below about 1. It adds no mass
        to the vehicle, so heavy-foot stability does not cost the thesis roll inertia.
    leg_stiffness, leg_damping : float
        Spring (N/m) and damper (N s/m) of each leg's shock absorber.
    leg_stroke : float
        Shock-absorber stroke until the hard stop, m.
    ground_friction : float
        Sliding friction coefficient between feet / airframe and the ground.
    cut_engine_at_touchdown : bool
        Shut the engine down at first ground contact.
    final_cutoff_height : float
        Terminal engine cutoff, m: from the plan's final time t_f on (the runner tells the
        plant, :meth:`MuJoCoPlant.final_time`), the engine is shut down as soon as the lowest
        foot (or the airframe) is within this height of the ground, as a lander's contact
        probes do (Apollo's hung 1.7 m below the footpads, for the Moon's gravity). Without it
        a vehicle a few centimetres up at t_f, still braking at about twice its weight (the
        plan's end, which the throttle-rate limit (3.17) cannot unwind in less than seconds),
        climbs away instead of landing (contact-only shutdown, measured on 20 thesis-entry
        starts with (4.5): funnel-MPC 8 of 20 climb away, recompute 2). The default is sized to
        the touchdown envelope (``[criterion]``): the free fall from h at the terminal 1 m/s
        ends at sqrt(1 + 2 g h) ≤ 3.0 m/s for h ≤ 0.408 m; 0.4 m gives 2.97 m/s (the earlier
        0.5 m gave 3.29 m/s, and one funnel-MPC touchdown of 3.27 m/s in those 20). 0 disables.
    final_cutoff_apex : bool
        Terminal engine cutoff at the apex: from t_f on, the engine is shut down the moment the
        vehicle stops descending (its velocity along the ground normal reaches zero) before it
        has touched the ground. With the engine on, s² + 2 g h (s the descent speed, h the
        height) falls while the vehicle descends, so a free fall from the apex, at
        sqrt(2 g h_apex), is the slowest touchdown of a vehicle that would otherwise climb
        away, and a descending vehicle keeps its engine until contact
        (``cut_engine_at_touchdown``) or ``final_cutoff_height``.
    settle_time_s : float
        The vehicle is settled once it has stayed still (``settle_speed``, ``settle_rate_deg``)
        on the ground for this long after touchdown, s.
    settle_speed : float
        Still means ‖v‖ below this, m/s ...
    settle_rate_deg : float
        ... and ‖ω‖ below this, deg/s.
    upright_tilt_max_deg : float
        A settled vehicle is upright if its tilt is at most this angle, deg.
    divergence_speed : float
        A speed (m/s) or angular rate (rad/s) above this is reported as a divergence.
    """

    timestep: float = 0.002
    actuator_update_s: float = 0.02
    force_update_s: float = 0.02
    rate_limits: str = "thesis"
    actuator_lag_s: float = 0.0
    scale_inertia_with_mass: bool = True
    touchdown_height: float = 20.0
    leg_radius: float = 9.0
    foot_radius: float = 0.5
    foot_mass: float = 20.0
    leg_armature: float = 650.0
    leg_stiffness: float = 1.0e6
    leg_damping: float = 2.5e5
    leg_stroke: float = 1.0
    ground_friction: float = 0.8
    cut_engine_at_touchdown: bool = True
    final_cutoff_height: float = 0.4
    final_cutoff_apex: bool = True
    settle_time_s: float = 0.5
    settle_speed: float = 0.05
    settle_rate_deg: float = 0.5
    upright_tilt_max_deg: float = 10.0
    divergence_speed: float = 1000.0


#: Range checks of the ``[plant]`` keys: key → (lower, upper, strict-lower).
PLANT_RANGES: dict[str, Range] = {
    "plant.timestep": (0.0, 0.01, True),
    "plant.actuator_update_s": (0.0, 1.0, False),
    "plant.force_update_s": (0.0, 1.0, False),
    "plant.actuator_lag_s": (0.0, None, False),
    "plant.touchdown_height": (0.0, None, True),
    "plant.leg_radius": (0.0, None, True),
    "plant.foot_radius": (0.0, None, True),
    "plant.foot_mass": (0.0, None, True),
    "plant.leg_armature": (0.0, None, False),
    "plant.leg_stiffness": (0.0, None, True),
    "plant.leg_damping": (0.0, None, False),
    "plant.leg_stroke": (0.0, None, True),
    "plant.ground_friction": (0.0, None, False),
    "plant.final_cutoff_height": (0.0, None, False),
    "plant.settle_time_s": (0.0, None, False),
    "plant.settle_speed": (0.0, None, True),
    "plant.settle_rate_deg": (0.0, None, True),
    "plant.upright_tilt_max_deg": (0.0, 90.0, True),
    "plant.divergence_speed": (0.0, None, True),
}

TABLE = Table("plant", PlantSettings, PLANT_RANGES)
