"""Scenario files: TOML → validated frozen dataclasses, ``--set`` overrides, resolved TOML.

A scenario is a set of named sections, each a frozen dataclass whose field names are the TOML
keys. Validation is driven by the dataclass field types (``float``, ``int``, ``bool``, ``str``,
fixed-length tuples of floats, ``X | None`` where TOML ``false`` means "disabled"), by the range
table ``_RANGES`` and by the cross-field checks of :func:`_check_contradictions`. Every failure is a
:class:`ScenarioError` whose message is one line naming the file, the key and the reason.

To add a section: define its frozen dataclass (defaults filled in) and register it in
``SECTIONS``; to add a key: add a field to the section's dataclass.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from guidance.funnel.settings import RANGES as FUNNEL_RANGES
from guidance.funnel.settings import FunnelSettings
from guidance.landing import MARGIN_MAX
from guidance.params import Constraints, Environment, PlannerSettings, Vehicle
from pdgsim.controllers.mpc_settings import MPC_RANGES, MPCSettings, check_mpc_settings
from pdgsim.controllers.recompute_settings import (
    RECOMPUTE_CHOICES,
    RECOMPUTE_RANGES,
    RecomputeSettings,
)
from pdgsim.controllers.settings import ControlSettings
from pdgsim.errors import BadInput
from pdgsim.simulation.plant_settings import PLANT_RANGES, PlantSettings
from pdgsim.simulation.wind import WIND_RANGES, WindSettings
from pdgsim.studies.campaign.settings import CAMPAIGN_RANGES, CampaignSettings

Vec3 = tuple[float, float, float]


class ScenarioError(BadInput):
    """A scenario that cannot be used. ``str(err)`` is the one-line message for the user."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}" if key else f"{source}: {reason}")


@dataclass(frozen=True)
class Initial:
    """Initial state at t = 0 (kg, m, m/s, deg, rad/s); thesis boundary conditions (4.1)."""

    mass: float = 45000.0
    position: Vec3 = (200.0, 0.0, 300.0)
    velocity: Vec3 = (-10.0, 0.0, -15.0)
    euler_deg: Vec3 = (0.0, 0.0, 0.0)
    omega: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Target:
    """Terminal position and velocity; terminal attitude is upright with ω = 0 (eq. 4.1)."""

    position: Vec3 = (0.0, 0.0, 20.0)
    velocity: Vec3 = (0.0, 0.0, -1.0)


@dataclass(frozen=True)
class Disturbance:
    """Thesis eq. (4.5) additive disturbances, uniform per component, constant per node interval.

    ``bound_translational`` bounds the mass, position and velocity rows; ``bound_rotational``
    the Euler-angle and ω rows.
    """

    enabled: bool = False
    bound_translational: float = 0.1
    bound_rotational: float = 0.01


@dataclass(frozen=True)
class Sim:
    """Closed-loop simulation settings (read by ``pdgsim.runner`` and the analytic plant).

    Attributes
    ----------
    sample_rate_hz : controller sampling rate; the control is held between samples
    analytic_step_s : RK4 step of the analytic plant (the hold is split into equal steps no longer
        than this)
    settle_timeout_s : on a plant with ground contact, how long the run goes on after the plan's
        final time (a "settled" event from the plant ends it earlier)
    wall_time_limit_s : a run that takes longer than this on the wall clock is ended
    divergence_distance_m : a run whose vehicle is farther than this from the target is ended
        as diverged (so is a non-finite state or a non-positive mass)
    """

    sample_rate_hz: float = 50.0
    analytic_step_s: float = 0.02
    settle_timeout_s: float = 8.0
    wall_time_limit_s: float = 600.0
    divergence_distance_m: float = 5000.0


#: TOML table name → section dataclass. Order is the order of the resolved TOML.
SECTIONS: dict[str, type] = {
    "initial": Initial,
    "target": Target,
    "planner": PlannerSettings,
    "vehicle": Vehicle,
    "environment": Environment,
    "constraints": Constraints,
    "disturbance": Disturbance,
    "sim": Sim,
    "wind": WindSettings,
    "plant": PlantSettings,
    "funnel": FunnelSettings,
    "control": ControlSettings,
    "mpc": MPCSettings,
    "recompute": RecomputeSettings,
    "campaign": CampaignSettings,
}

#: key → (lower, upper, strict-lower): range checks applied after type checks.
_RANGES: dict[str, tuple[float | None, float | None, bool]] = {
    "initial.mass": (0.0, None, True),
    "planner.nodes": (3, 1000, False),
    "planner.max_iterations": (1, 10000, False),
    "planner.tolerance": (0.0, None, True),
    "planner.virtual_control_weight": (0.0, None, True),
    "planner.trust_region_weight": (0.0, None, True),
    "planner.substeps": (1, 1000, False),
    "planner.substep_max_s": (0.0, None, False),
    "planner.fallback_iterations": (0, 100000, False),
    "planner.fallback_time_factor": (0.0, 100.0, False),
    "planner.speed_margin": (0.0, MARGIN_MAX, False),
    "planner.throttle_rate_margin": (0.0, MARGIN_MAX, False),
    "planner.gimbal_rate_margin": (0.0, MARGIN_MAX, False),
    "vehicle.wet_mass": (0.0, None, True),
    "vehicle.dry_mass": (0.0, None, True),
    "vehicle.isp": (0.0, None, True),
    "vehicle.reference_area": (0.0, None, False),
    "vehicle.nozzle_area": (0.0, None, False),
    "environment.air_density": (0.0, None, False),
    "environment.ambient_pressure": (0.0, None, False),
    "constraints.approach_angle_max_deg": (0.0, 90.0, True),
    "constraints.tilt_max_deg": (0.0, 90.0, True),
    "constraints.speed_max": (0.0, None, True),
    "constraints.omega_max_deg": (0.0, None, True),
    "constraints.thrust_min": (0.0, None, False),
    "constraints.thrust_max": (0.0, None, True),
    "constraints.torque_max": (0.0, None, False),
    "constraints.gimbal_max_deg": (0.0, 90.0, True),
    "constraints.throttle_rate_max": (0.0, None, True),
    "constraints.gimbal_rate_max_deg": (0.0, None, True),
    "disturbance.bound_translational": (0.0, None, False),
    "disturbance.bound_rotational": (0.0, None, False),
    "sim.sample_rate_hz": (0.0, 10000.0, True),
    "sim.analytic_step_s": (0.0, 1.0, True),
    "sim.settle_timeout_s": (0.0, 600.0, False),
    "sim.wall_time_limit_s": (0.0, None, True),
    "sim.divergence_distance_m": (0.0, None, True),
    **WIND_RANGES,
    **PLANT_RANGES,
    **FUNNEL_RANGES,
    **MPC_RANGES,
    **RECOMPUTE_RANGES,
    **CAMPAIGN_RANGES,
}
_POSITIVE_VECTORS = ("vehicle.inertia",)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: one attribute per section plus the master ``seed``."""

    seed: int
    initial: Initial
    target: Target
    planner: PlannerSettings
    vehicle: Vehicle
    environment: Environment
    constraints: Constraints
    disturbance: Disturbance
    sim: Sim
    extra: dict[str, Any] = field(default_factory=dict)  # registered sections beyond the core
    source: str = field(default="<scenario>", compare=False)

    def section(self, name: str) -> Any:
        """The dataclass of section ``name`` (core or registered later)."""
        if name in self.extra:
            return self.extra[name]
        return getattr(self, name)

    def initial_state(self) -> np.ndarray:
        """x0 (13,) in the DESIGN.md convention (Euler angles converted to radians)."""
        i = self.initial
        return np.concatenate(
            [[i.mass], i.position, i.velocity, np.radians(i.euler_deg), i.omega]
        ).astype(float)

    def terminal_state(self) -> np.ndarray:
        """x_f (13,): target position and velocity, upright, ω = 0. Mass is free: NaN."""
        t = self.target
        return np.concatenate([[np.nan], t.position, t.velocity, np.zeros(6)]).astype(float)


# ----------------------------------------------------------------------------- loading


def load_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Read, override and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        TOML scenario file.
    overrides : list of str
        ``KEY=VALUE`` strings (VALUE parsed as a TOML value), applied in order.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Unreadable file, broken TOML, unknown key, wrong type or length, out-of-range or
        contradictory value.
    """
    source = str(path)
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ScenarioError(source, "", f"cannot read file ({exc.strerror or exc})") from None
    return loads_scenario(text, source, overrides)


def loads_scenario(
    text: str, source: str = "<scenario>", overrides: list[str] | tuple[str, ...] = ()
) -> Scenario:
    """Like :func:`load_scenario`, from TOML text."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"invalid TOML ({exc})") from None
    for item in overrides:
        _apply_override(raw, item, source)
    return from_dict(raw, source)


def _apply_override(raw: dict, item: str, source: str) -> None:
    key, sep, value = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(source, item, "--set expects KEY=VALUE")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise ScenarioError(
            source, key, f"--set value {value.strip()!r} is not a TOML value (quote strings)"
        ) from None
    *tables, leaf = key.split(".")
    node = raw
    for name in tables:
        node = node.setdefault(name, {})
        if not isinstance(node, dict):
            raise ScenarioError(source, key, f"{name!r} is not a table")
    node[leaf] = parsed


def from_dict(raw: dict, source: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario`."""
    sections: dict[str, Any] = {}
    for name, value in raw.items():
        if name == "seed":
            continue
        if name not in SECTIONS:
            raise ScenarioError(source, name, f"unknown table (expected one of: seed, {', '.join(SECTIONS)})")
        if not isinstance(value, dict):
            raise ScenarioError(source, name, "must be a table")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(source, "seed", f"must be a non-negative integer (got {seed!r})")
    for name, cls in SECTIONS.items():
        sections[name] = _build_section(cls, name, raw.get(name, {}), source)
    core = {f.name for f in dataclasses.fields(Scenario)}
    extra = {k: v for k, v in sections.items() if k not in core}
    scenario = Scenario(
        seed=seed, extra=extra, source=source, **{k: v for k, v in sections.items() if k in core}
    )
    _check_contradictions(scenario)
    return scenario


def _build_section(cls: type, name: str, table: dict, source: str) -> Any:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in table:
        if key not in names:
            raise ScenarioError(source, f"{name}.{key}", f"unknown key (expected one of: {', '.join(names)})")
    values = {}
    for key in names:
        if key in table:
            values[key] = _coerce(table[key], hints[key], f"{name}.{key}", source)
    obj = cls(**values)
    for key in names:
        _check_range(getattr(obj, key), f"{name}.{key}", source)
    return obj


def _type_name(tp: Any) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    return str(tp)


def _coerce(value: Any, tp: Any, key: str, source: str) -> Any:
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is False:
            return None
        return _coerce(value, args[0], key, source)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            raise ScenarioError(source, key, f"must be an array of {len(args)} numbers (got {value!r})")
        if len(value) != len(args):
            raise ScenarioError(source, key, f"must have {len(args)} elements (got {len(value)})")
        return tuple(_coerce(v, a, key, source) for v, a in zip(value, args))
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(source, key, f"must be a number (got {value!r})")
        if not math.isfinite(value):
            raise ScenarioError(source, key, f"must be finite (got {value!r})")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(source, key, f"must be an integer (got {value!r})")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(source, key, f"must be true or false (got {value!r})")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(source, key, f"must be a string (got {value!r})")
        return value
    raise TypeError(f"scenario field {key} has unsupported type {tp}")  # programming error


def _check_range(value: Any, key: str, source: str) -> None:
    if key in _POSITIVE_VECTORS and min(value) <= 0:
        raise ScenarioError(source, key, f"every element must be > 0 (got {list(value)})")
    if key not in _RANGES or value is None:
        return
    lo, hi, strict = _RANGES[key]
    if lo is not None and (value <= lo if strict else value < lo):
        raise ScenarioError(source, key, f"must be {'>' if strict else '>='} {lo} (got {value})")
    if hi is not None and value > hi:
        raise ScenarioError(source, key, f"must be <= {hi} (got {value})")


def _check_contradictions(s: Scenario) -> None:
    src, v, c, i = s.source, s.vehicle, s.constraints, s.initial

    def fail(key: str, reason: str) -> None:
        raise ScenarioError(src, key, reason)

    if v.dry_mass >= v.wet_mass:
        fail("vehicle.dry_mass", f"must be less than vehicle.wet_mass ({v.dry_mass} >= {v.wet_mass})")
    if c.thrust_min > c.thrust_max:
        fail("constraints.thrust_min", f"exceeds constraints.thrust_max ({c.thrust_min} > {c.thrust_max})")
    if i.mass > v.wet_mass:
        fail("initial.mass", f"heavier than vehicle.wet_mass ({i.mass} > {v.wet_mass})")
    if i.mass <= v.dry_mass:
        fail("initial.mass", f"not above vehicle.dry_mass ({i.mass} <= {v.dry_mass})")
    r = np.asarray(i.position)
    if r[2] < 0.0:
        fail("initial.position", f"below ground (z = {r[2]} m < 0)")
    if c.approach_angle_max_deg is not None:
        # eq. (3.11): -r_z + ||r|| cos(gamma_max) <= 0
        if -r[2] + np.linalg.norm(r) * math.cos(math.radians(c.approach_angle_max_deg)) > 1e-9:
            ang = math.degrees(math.atan2(np.linalg.norm(r[:2]), r[2]))
            fail("initial.position", f"outside the approach cone ({ang:.1f} deg > "
                 f"constraints.approach_angle_max_deg = {c.approach_angle_max_deg})")
    speed = float(np.linalg.norm(i.velocity))
    if c.speed_max is not None and speed > c.speed_max:
        fail("initial.velocity", f"faster than constraints.speed_max ({speed:.2f} > {c.speed_max} m/s)")
    if c.tilt_max_deg is not None:
        phi, theta = np.radians(i.euler_deg[:2])
        tilt = math.degrees(math.acos(min(1.0, math.cos(phi) * math.cos(theta))))
        if tilt > c.tilt_max_deg:
            fail("initial.euler_deg", f"tilt {tilt:.1f} deg exceeds constraints.tilt_max_deg = {c.tilt_max_deg}")
    if c.omega_max_deg is not None:
        w_max = float(np.max(np.abs(i.omega)))
        if w_max > math.radians(c.omega_max_deg):
            fail("initial.omega", f"|omega| = {w_max:.3f} rad/s exceeds constraints.omega_max_deg = {c.omega_max_deg}")
    tgt = np.asarray(s.target.position)
    if tgt[2] < 0.0:
        fail("target.position", f"below ground (z = {tgt[2]} m < 0)")
    bad_mpc = check_mpc_settings(s.extra["mpc"]) if "mpc" in s.extra else None
    if bad_mpc is not None:
        fail(*bad_mpc)
    rc = s.extra.get("recompute")
    for key, accepted in RECOMPUTE_CHOICES.items():
        if rc is not None and getattr(rc, key.split(".")[1]) not in accepted:
            fail(key, f"must be one of {', '.join(accepted)} (got "
                 f"{getattr(rc, key.split('.')[1])!r})")


# ----------------------------------------------------------------------------- output


def _toml_value(value: Any) -> str:
    """One TOML value for the scalar and flat-array types of scenario fields."""
    if value is None:
        return "false"  # a disabled constraint
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if value != value else
                                                         ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as a scenario value")


def to_toml(s: Scenario) -> str:
    """The resolved scenario as TOML: every section and key, defaults filled in.

    ``loads_scenario(to_toml(s))`` reproduces ``s`` (apart from ``source``).
    """
    lines = [f"seed = {s.seed}"]
    for name in SECTIONS:
        obj = s.section(name)
        lines += ["", f"[{name}]"]
        lines += [f"{f.name} = {_toml_value(getattr(obj, f.name))}" for f in dataclasses.fields(obj)]
    return "\n".join(lines) + "\n"
