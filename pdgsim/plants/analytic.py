"""The analytic plant: the guidance model itself, eq. (3.9) or its disturbed form (4.5), by RK4.

The vehicle the planner plans on, flown as a plant: a held control is integrated with classic
fourth-order Runge-Kutta in equal steps no longer than ``scenario.sim.analytic_step_s``. With a
disturbance schedule the additive w(t) of eq. (4.5) (piecewise constant per node interval) is
evaluated at every RK4 stage. There is no ground: the run ends at the plan's final time, where the
thesis evaluates its landing criterion (CoM 20 m above the pad).
"""

from __future__ import annotations

import math

import numpy as np

from guidance.dynamics import NX, dynamics
from guidance.params import model_params
from pdgsim.disturbance import DisturbanceSchedule
from pdgsim.plants.base import Event
from pdgsim.scenario import Scenario


class AnalyticPlant:
    """RK4 integration of :func:`guidance.dynamics.dynamics` under a held control.

    Parameters
    ----------
    scenario : Scenario
        Vehicle, environment and ``sim.analytic_step_s``.
    disturbance : DisturbanceSchedule, optional
        Eq. (4.5) schedule w(t); ``None`` flies the nominal model (3.9).
    rng : numpy.random.Generator, optional
        Unused (the model is deterministic); accepted for the common plant constructor.
    """

    name = "analytic"

    def __init__(
        self, scenario: Scenario, disturbance: DisturbanceSchedule | None = None,
        rng: np.random.Generator | None = None,
    ):
        self._p = model_params(scenario.vehicle, scenario.environment)
        self._h_max = float(scenario.sim.analytic_step_s)
        self._disturbance = disturbance
        self._x = scenario.initial_state()
        self._t = 0.0
        self._events: list[Event] = []
        self._u = np.zeros(6)
        self._diverged = False

    @property
    def t(self) -> float:
        """Current plant time, s."""
        return self._t

    def reset(self, x0: np.ndarray, t0: float = 0.0) -> None:
        """Put the vehicle in state ``x0`` (13,) at time ``t0``."""
        x0 = np.array(x0, dtype=float)
        if x0.shape != (NX,):
            raise ValueError(f"x0 must have shape ({NX},), got {x0.shape}")
        self._x, self._t = x0, float(t0)
        self._events.clear()
        self._u = np.zeros(6)
        self._diverged = False

    def _f(self, t: float, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        w = None if self._disturbance is None else self._disturbance(t)
        return dynamics(x, u, self._p, w)

    def step(self, u: np.ndarray, duration: float) -> None:
        """Hold ``u`` (6,) for ``duration`` s: ceil(duration / h_max) equal RK4 steps."""
        if duration <= 0.0 or self._diverged:
            return
        u = np.array(u, dtype=float)
        self._u = u
        n = max(1, math.ceil(duration / self._h_max - 1e-9))
        h = duration / n
        x, t, t_end = self._x, self._t, self._t + duration
        for _ in range(n):
            k1 = self._f(t, x, u)
            k2 = self._f(t + 0.5 * h, x + 0.5 * h * k1, u)
            k3 = self._f(t + 0.5 * h, x + 0.5 * h * k2, u)
            k4 = self._f(t + h, x + h * k3, u)
            x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            t += h
            if not np.all(np.isfinite(x)) or x[0] <= 0.0:
                self._diverged = True
                self._events.append(Event(t, "divergence", {"reason": "non-finite state or mass <= 0"}))
                break
        else:
            t = t_end
        self._x, self._t = x, t

    def state(self) -> np.ndarray:
        """Current 13-state (a copy)."""
        return self._x.copy()

    def applied_control(self) -> np.ndarray:
        """The control held during the last step: the analytic plant applies it unchanged."""
        return self._u.copy()

    def pop_events(self) -> list[Event]:
        """Events since the last call (only "divergence" on this plant), oldest first."""
        events, self._events = self._events, []
        return events
