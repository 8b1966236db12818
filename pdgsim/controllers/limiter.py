"""The command limiter of the feedback controllers: what the actuators can deliver.

Every feedback controller (funnel, funnel-MPC, standard MPC, recomputation) passes its command
through the same two stages before the runner holds it, so that what it commands is what a
physical actuator delivers and the plant's limiter never fights the controller:

1. **saturation** (:func:`guidance.control.funnel_feedback.saturate`): thrust magnitude
   [F_min, F_max] (3.14), gimbal cone δ ≤ δ_max (3.16), RCS torque per axis (3.18);
2. **rate limits** (``[control] rate_limits = true``, or the controller's ``rate_limits``
   option): throttle and gimbal rate, eq. (3.17), from the previous command over the coming hold,
   by the same :class:`~pdgsim.simulation.plants.actuators.Actuators` model the MuJoCo plant
   applies (in the form ``[plant] rate_limits`` names, no lag).

The events ``"saturation"`` and ``"rate_limit"`` are emitted when a stage becomes active, not at
every sample while it stays active.
"""

from __future__ import annotations

import numpy as np

from guidance.control.funnel_feedback import saturate
from pdgsim.config.scenario import Scenario
from pdgsim.simulation.plants.actuators import ActuatorLimits, Actuators

#: Relative tolerance below which a rate-limited command counts as unchanged.
RATE_TOL = 1e-9


def coming_hold(t: float, t_final: float, period: float) -> float:
    """Length of the hold that starts at ``t``: the sample period, shortened so that it ends at
    ``t_final`` (the runner samples every plant exactly at the final time)."""
    if t < t_final < t + period:
        return t_final - t
    return period


def limiter_status(saturated: bool, limited: bool) -> str:
    """A feedback law's ``/pdg/solver`` status from the limiter's two stages: ``"saturated"``,
    ``"rate_limited"`` or ``"ok"`` (both stages: ``"saturated"``)."""
    return "saturated" if saturated else "rate_limited" if limited else "ok"


class CommandLimiter:
    """Saturation and (optionally) the (3.17) rate limits of one controller's commands.

    Parameters
    ----------
    scenario : Scenario
        ``[constraints]`` for both stages; ``[control] rate_limits`` and ``[plant] rate_limits``
        (the form of (3.17)) for the second.
    rate_limits : bool or None
        Apply the rate limits; ``None``: the scenario's ``[control] rate_limits`` (default false).
    """

    def __init__(self, scenario: Scenario, rate_limits: bool | None = None):
        self.constraints = scenario.constraints
        if rate_limits is None:
            rate_limits = getattr(scenario.extra.get("control"), "rate_limits", False)
        self.actuators: Actuators | None = None
        if rate_limits:
            form = getattr(scenario.extra.get("plant"), "rate_limits", "thesis")
            self.actuators = Actuators(
                ActuatorLimits.from_constraints(scenario.constraints, rate_form=form))
        self._active = (False, False)

    def reset(self) -> None:
        """Start afresh: the next command is not rate limited (as the plant's first output)."""
        if self.actuators is not None:
            self.actuators.reset()
        self._active = (False, False)

    def apply(self, u_cmd: np.ndarray, hold_s: float) -> tuple[np.ndarray, bool, bool]:
        """The command the actuators deliver over the coming hold of ``hold_s`` seconds.

        Returns
        -------
        u : (6,) saturated and, with rate limits, rate-limited command
        saturated, limited : whether each stage changed the command
        """
        u, saturated = saturate(u_cmd, self.constraints)
        limited = False
        if self.actuators is not None:
            u_rate = self.actuators.update(u, hold_s)
            limited = bool(np.abs(u_rate - u).max() > RATE_TOL * max(1.0, float(np.abs(u).max())))
            u = u_rate
        return u, saturated, limited

    def onsets(self, saturated: bool, limited: bool) -> tuple[str, ...]:
        """Names of the stages that became active at this command (``"saturation"``,
        ``"rate_limit"``)."""
        events = tuple(name for name, now, before in
                       (("saturation", saturated, self._active[0]),
                        ("rate_limit", limited, self._active[1])) if now and not before)
        self._active = (saturated, limited)
        return events


__all__ = ["RATE_TOL", "CommandLimiter", "coming_hold", "limiter_status"]
