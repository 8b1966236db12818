"""The terminal descent phase: any controller until t_f, then the descent law to touchdown.

With ``[descent] enabled = true``, :func:`pdgsim.controllers.make_controller` wraps the
controller it builds in :class:`TerminalDescent`. Before the controller's final time (the plan's
t_f, or the one a re-planning controller announces) every sample is the controller's own; from
the first sample at or after it on, the law of :mod:`guidance.control.terminal_descent` flies
(built once, from the state of that sample), through a :class:`CommandLimiter` whose actuator
state starts at the controller's last command. Its ``/pdg/solver`` messages carry
``phase = "descent"`` and a feedback law's status (``"ok"``, ``"saturated"``,
``"rate_limited"``); a ``"descent"`` event marks the switch. The wrapper says ``flies_to_contact``: the runner then leaves the plant's terminal
cutoffs unarmed (the engine is cut at first contact).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from guidance.control.terminal_descent import DescentLaw, descent_law
from guidance.params import model_params
from pdgsim.config.scenario import Scenario
from pdgsim.controllers.base import Controller, ControlUpdate
from pdgsim.controllers.limiter import CommandLimiter, limiter_status
from pdgsim.files.planfile import Plan


class TerminalDescent:
    """``inner`` until its final time, then the terminal descent law (module docstring).

    Parameters
    ----------
    inner : the controller flown until t_f
    plan : its plan (t_f when the controller announces none)
    scenario : ``[target]`` (the descent velocity), ``[descent]`` (LQR scales), vehicle and
        environment (the analytic model the gain is computed on), ``sim.sample_rate_hz``,
        ``[constraints]`` and ``[control] rate_limits`` (the limiter)
    """

    flies_to_contact = True

    def __init__(self, inner: Controller, plan: Plan, scenario: Scenario):
        self.inner = inner
        self.name = inner.name
        self._t_plan = float(plan.t[-1])
        self._scenario = scenario
        self._period = 1.0 / scenario.sim.sample_rate_hz
        self._limiter = CommandLimiter(scenario)
        self._last_u: np.ndarray | None = None
        self.law: DescentLaw | None = None

    @property
    def final_time(self) -> float:
        """The inner controller's final time (the plan's t_f unless it announces another)."""
        announced = getattr(self.inner, "final_time", None)
        return self._t_plan if announced is None else float(announced)

    def update(self, t: float, x: np.ndarray) -> ControlUpdate:
        """The inner controller's update before t_f; the descent law's from t_f on."""
        if self.law is None and t < self.final_time - 1e-9:
            upd = self.inner.update(t, x)
            self._last_u = np.asarray(upd.u, float)
            return upd
        start = time.perf_counter()
        events: tuple[Any, ...] = ()
        if self.law is None:
            self.law = self._switch(t, x)
            events = (("descent", {"height_m": float(x[3]), "vertical_velocity_mps": float(x[6])}),)
        u_law, x_ref, u_ref = self.law.control(t, x)
        u, saturated, limited = self._limiter.apply(u_law, self._period)
        return ControlUpdate(u=u, x_ref=x_ref, u_ref=u_ref,
                             status=limiter_status(saturated, limited),
                             solve_time_s=time.perf_counter() - start,
                             info={"phase": "descent", "saturated": saturated,
                                   "rate_limited": limited, "u_law": u_law.tolist()},
                             events=events + self._limiter.onsets(saturated, limited))

    def _switch(self, t: float, x: np.ndarray) -> DescentLaw:
        sc = self._scenario
        self._limiter.reset()
        if self._last_u is not None:  # the actuators are where the controller left them
            self._limiter.apply(self._last_u, 0.0)
        return descent_law(t, x, np.asarray(sc.target.velocity, float),
                           model_params(sc.vehicle, sc.environment), self._period,
                           sc.constraints.torque_max, sc.section("descent").weights())


__all__ = ["TerminalDescent"]
