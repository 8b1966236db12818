"""The ``[descent]`` table: the terminal descent from the plan's final time to touchdown.

``enabled = true`` flies every controller as planned until t_f, then the terminal descent law
of :mod:`guidance.control.terminal_descent` (upright, at the target's velocity v_f from where
the vehicle is, horizontal velocity nulled) until the feet touch; the engine is cut at first contact
(``plant.cut_engine_at_touchdown``) and the plant's terminal cutoffs (``plant.final_cutoff_*``)
are not armed. It needs a plan that ends in hover (``target.hover = true``). The other keys are
the Bryson scales of the descent LQR (:class:`guidance.control.terminal_descent.DescentWeights`).
The table is registered after ``[navigation]`` in :data:`pdgsim.config.tables.TABLES`, so a
scenario resolved before it existed only gains a ``[descent]`` section at the end of its TOML.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from guidance.control.terminal_descent import DescentWeights
from pdgsim.config.table import Range, Table


@dataclass(frozen=True)
class DescentSettings:
    """Terminal descent (``[descent]`` table).

    Attributes
    ----------
    enabled : fly the terminal descent after t_f (default false: the thesis's flight ends at t_f)
    position_m, velocity_mps, attitude_deg, omega_degps : largest acceptable state errors
        (Bryson's rule) of the descent LQR
    thrust_fraction : axial thrust change as a fraction of the hover thrust
    gimbal_deg : lateral thrust as the gimbal angle of the hover thrust, deg
    torque_fraction : RCS torque per axis as a fraction of ``constraints.torque_max``
    """

    enabled: bool = False
    position_m: float = DescentWeights.position_m
    velocity_mps: float = DescentWeights.velocity_mps
    attitude_deg: float = DescentWeights.attitude_deg
    omega_degps: float = DescentWeights.omega_degps
    thrust_fraction: float = DescentWeights.thrust_fraction
    gimbal_deg: float = DescentWeights.gimbal_deg
    torque_fraction: float = DescentWeights.torque_fraction

    def weights(self) -> DescentWeights:
        """The LQR scales as :class:`DescentWeights`."""
        return DescentWeights(**{f.name: getattr(self, f.name) for f in fields(DescentWeights)})


#: Range checks of the ``[descent]`` keys: every scale is positive.
DESCENT_RANGES: dict[str, Range] = {
    f"descent.{f.name}": (0.0, None, True) for f in fields(DescentWeights)}

TABLE = Table("descent", DescentSettings, DESCENT_RANGES)
