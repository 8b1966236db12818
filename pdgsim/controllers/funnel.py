"""The ``funnel`` controller: the funnel feedback law (3.66) of a plan with a funnel.

u = ū + K(t)(x - x̄(t)) with K(t) = Y(t) Q(t)⁻¹ from the interpolated Q, Y of the plan file. The
feed-forward is the mean of the FOH ū over the coming hold (as the open-loop controller), the
feedback uses the state at the sample. The command is limited to the actuators (thrust
magnitude, gimbal cone, RCS torque); when it had to be clipped the update carries the
``"saturation"`` event and status ``"saturated"``. Every update reports V(t) = ηᵀQ(t)⁻¹η, which
the runner logs on ``/pdg/funnel``.
"""

from __future__ import annotations

import time

import numpy as np

from guidance.control.funnel_feedback import funnel_law, saturate
from guidance.params import model_params
from pdgsim.controllers.base import ControlUpdate
from pdgsim.controllers.open_loop import foh_hold_mean
from pdgsim.errors import BadInput
from pdgsim.planfile import Plan
from pdgsim.scenario import Scenario


class FunnelController:
    """Funnel feedback (3.66) on ``plan`` (which must carry Q, Y).

    Parameters
    ----------
    plan : Plan with a funnel
    scenario : Scenario (vehicle, environment for the reference; constraints for saturation;
        ``sim.sample_rate_hz`` for the hold period)
    """

    name = "funnel"

    def __init__(self, plan: Plan, scenario: Scenario, **options: object):
        if not plan.has_funnel:
            raise BadInput("--plan: the funnel controller needs a plan with a funnel "
                           "(pdgsim plan SCENARIO --funnel --out plan.npz)")
        p = model_params(scenario.vehicle, scenario.environment)
        self._law = funnel_law(plan.t, plan.x, plan.u, plan.Q, plan.Y, p)
        self._t = np.asarray(plan.t, float)
        self._u = np.asarray(plan.u, float)
        self._constraints = scenario.constraints
        self._period = 1.0 / scenario.sim.sample_rate_hz

    def update(self, t: float, x: np.ndarray) -> ControlUpdate:
        """u = mean ū over the hold + K(t)(x - x̄(t)), saturated; V(t) reported."""
        start = time.perf_counter()
        b = min(t + self._period, self._t[-1])
        u_ff = foh_hold_mean(self._t, self._u, t, b) if b > t else None
        u, x_ref, u_ref, V = self._law.control(t, x, u_ff)
        u_sat, clipped = saturate(u, self._constraints)
        return ControlUpdate(
            u=u_sat, x_ref=x_ref, u_ref=u_ref, status="saturated" if clipped else "ok",
            solve_time_s=time.perf_counter() - start, V=V,
            events=("saturation",) if clipped else ())
