"""Scenario files: TOML → validated frozen dataclasses, ``--set`` overrides, resolved TOML.

A scenario is a set of named tables, each a frozen dataclass whose field names are the TOML
keys, registered in :data:`pdgsim.config.tables.TABLES` (one module of :mod:`pdgsim.config` per
table). Validation is driven by the dataclass field types (``float``, ``int``, ``bool``, ``str``,
fixed-length tuples of floats, ``X | None`` where TOML ``false`` means "disabled"), by each
table's ranges, by the landing problem's cross-table checks of :func:`_check_contradictions` and
then by each table's own check. Every failure is a :class:`ScenarioError` whose message is one
line naming the file, the key and the reason.

To add a table or a key: see :mod:`pdgsim.config.tables`.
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

from guidance.params import Constraints, Environment, PlannerSettings, Vehicle
from pdgsim.config.disturbance import Disturbance
from pdgsim.config.initial import Initial
from pdgsim.config.sim import Sim
from pdgsim.config.table import Table
from pdgsim.config.tables import TABLES
from pdgsim.config.target import Target
from pdgsim.errors import BadInput


class ScenarioError(BadInput):
    """A scenario that cannot be used. ``str(err)`` is the one-line message for the user."""

    def __init__(self, source: str, key: str, reason: str):
        self.source, self.key, self.reason = source, key, reason
        super().__init__(f"{source}: {key}: {reason}" if key else f"{source}: {reason}")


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
    extra: dict[str, Any] = field(default_factory=dict)  # registered tables beyond the core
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
        if name not in TABLES:
            raise ScenarioError(
                source, name, f"unknown table (expected one of: seed, {', '.join(TABLES)})")
        if not isinstance(value, dict):
            raise ScenarioError(source, name, "must be a table")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(source, "seed", f"must be a non-negative integer (got {seed!r})")
    for name, table in TABLES.items():
        sections[name] = _build_section(table, raw.get(name, {}), source)
    core = {f.name for f in dataclasses.fields(Scenario)}
    extra = {k: v for k, v in sections.items() if k not in core}
    scenario = Scenario(
        seed=seed, extra=extra, source=source, **{k: v for k, v in sections.items() if k in core}
    )
    _check_contradictions(scenario)
    for name, table in TABLES.items():
        bad = table.check(scenario.section(name)) if table.check is not None else None
        if bad is not None:
            raise ScenarioError(source, *bad)
    return scenario


def _build_section(table: Table, raw: dict, source: str) -> Any:
    """The dataclass of ``table`` from its TOML table ``raw``: keys, types and ranges checked."""
    cls, name = table.settings, table.name
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in raw:
        if key not in names:
            raise ScenarioError(
                source, f"{name}.{key}", f"unknown key (expected one of: {', '.join(names)})")
    values = {}
    for key in names:
        if key in raw:
            values[key] = _coerce(raw[key], hints[key], f"{name}.{key}", source)
    obj = cls(**values)
    for key in names:
        _check_range(getattr(obj, key), f"{name}.{key}", table, source)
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
            raise ScenarioError(
                source, key, f"must be an array of {len(args)} numbers (got {value!r})")
        if len(value) != len(args):
            raise ScenarioError(source, key, f"must have {len(args)} elements (got {len(value)})")
        return tuple(_coerce(v, a, key, source) for v, a in zip(value, args))
    if dataclasses.is_dataclass(tp):  # a TOML inline table of a dataclass's fields
        if not isinstance(value, dict):
            raise ScenarioError(source, key, f"must be an inline table {{...}} or false "
                                f"(got {value!r})")
        hints = typing.get_type_hints(tp)
        names = [f.name for f in dataclasses.fields(tp)]
        for sub in value:
            if sub not in names:
                raise ScenarioError(source, f"{key}.{sub}",
                                    f"unknown key (expected one of: {', '.join(names)})")
        return tp(**{sub: _coerce(v, hints[sub], f"{key}.{sub}", source)
                     for sub, v in value.items()})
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


def _check_range(value: Any, key: str, table: Table, source: str) -> None:
    if key in table.positive_vectors and min(value) <= 0:
        raise ScenarioError(source, key, f"every element must be > 0 (got {list(value)})")
    if key not in table.ranges or value is None:
        return
    lo, hi, strict = table.ranges[key]
    if lo is not None and (value <= lo if strict else value < lo):
        raise ScenarioError(source, key, f"must be {'>' if strict else '>='} {lo} (got {value})")
    if hi is not None and value > hi:
        raise ScenarioError(source, key, f"must be <= {hi} (got {value})")


def _check_contradictions(s: Scenario) -> None:
    """The landing problem's cross-table checks: vehicle masses, thrust bounds, the initial state
    against the vehicle and the constraints, the target above ground."""
    src, v, c, i = s.source, s.vehicle, s.constraints, s.initial

    def fail(key: str, reason: str) -> None:
        raise ScenarioError(src, key, reason)

    if v.dry_mass >= v.wet_mass:
        fail("vehicle.dry_mass",
             f"must be less than vehicle.wet_mass ({v.dry_mass} >= {v.wet_mass})")
    if c.thrust_min > c.thrust_max:
        fail("constraints.thrust_min",
             f"exceeds constraints.thrust_max ({c.thrust_min} > {c.thrust_max})")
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
        fail("initial.velocity",
             f"faster than constraints.speed_max ({speed:.2f} > {c.speed_max} m/s)")
    if c.tilt_max_deg is not None:
        phi, theta = np.radians(i.euler_deg[:2])
        tilt = math.degrees(math.acos(min(1.0, math.cos(phi) * math.cos(theta))))
        if tilt > c.tilt_max_deg:
            fail("initial.euler_deg",
                 f"tilt {tilt:.1f} deg exceeds constraints.tilt_max_deg = {c.tilt_max_deg}")
    if c.omega_max_deg is not None:
        w_max = float(np.max(np.abs(i.omega)))
        if w_max > math.radians(c.omega_max_deg):
            fail("initial.omega", f"|omega| = {w_max:.3f} rad/s exceeds "
                 f"constraints.omega_max_deg = {c.omega_max_deg}")
    tgt = np.asarray(s.target.position)
    if tgt[2] < 0.0:
        fail("target.position", f"below ground (z = {tgt[2]} m < 0)")
    descent = s.extra.get("descent")
    if descent is not None and descent.enabled and not s.target.hover:
        fail("descent.enabled", "needs target.hover = true (a plan that ends braking, as the "
             "thesis's does at about twice its weight, cannot be continued by a descent)")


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
    if dataclasses.is_dataclass(value):  # an inline table
        return "{" + ", ".join(f"{f.name} = {_toml_value(getattr(value, f.name))}"
                               for f in dataclasses.fields(value)) + "}"
    raise TypeError(f"cannot write {value!r} as a scenario value")


def to_toml(s: Scenario) -> str:
    """The resolved scenario as TOML: every section and key, defaults filled in.

    ``loads_scenario(to_toml(s))`` reproduces ``s`` (apart from ``source``).
    """
    lines = [f"seed = {s.seed}"]
    for name in TABLES:
        obj = s.section(name)
        lines += ["", f"[{name}]"]
        lines += [f"{f.name} = {_toml_value(getattr(obj, f.name))}"
                  for f in dataclasses.fields(obj)]
    return "\n".join(lines) + "\n"
