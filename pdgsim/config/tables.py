"""The scenario tables, in the order of the resolved TOML.

To add a table: write its module in :mod:`pdgsim.config` (frozen dataclass with defaults, its
ranges and check, ``TABLE = Table(...)``) and add ``its_module.TABLE`` to :data:`TABLES`; to add
a key: add a field to the table's dataclass (and its range, if it has one).
"""

from __future__ import annotations

from pdgsim.config import (
    campaign,
    constraints,
    control,
    criterion,
    descent,
    dispersion,
    disturbance,
    environment,
    funnel,
    initial,
    mpc,
    navigation,
    planner,
    plant,
    recompute,
    sim,
    target,
    vehicle,
    wind,
)
from pdgsim.config.table import Table

#: TOML table name → table. Order is the order of the resolved TOML (and of the checks).
TABLES: dict[str, Table] = {t.name: t for t in (
    initial.TABLE,
    target.TABLE,
    planner.TABLE,
    vehicle.TABLE,
    environment.TABLE,
    constraints.TABLE,
    disturbance.TABLE,
    sim.TABLE,
    wind.TABLE,
    plant.TABLE,
    funnel.TABLE,
    control.TABLE,
    mpc.TABLE,
    recompute.TABLE,
    campaign.TABLE,
    criterion.TABLE,
    dispersion.TABLE,
    navigation.TABLE,
    descent.TABLE,  # last: older resolved scenarios only lack this section
)}

#: TOML table name → its dataclass, in the order of :data:`TABLES`.
SECTIONS: dict[str, type] = {name: t.settings for name, t in TABLES.items()}
