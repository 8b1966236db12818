"""One control step of the funnel feedback law (3.66): feed-forward, law, limiter.

The funnel controller, the funnel fallback of the MPC controllers and the law flown by the
recomputation (and its delay compensation) all command the same way: the feed-forward is the
mean of the reference's first-order hold ū over the coming control sample [t, t + T] (clipped
at t_f, as the open-loop controller holds the plan), the feedback K(t)(x − x̄(t)) uses the state
at the sample, and the command passes through the
:class:`~pdgsim.controllers.limiter.CommandLimiter` (saturation, optionally the (3.17) rate
limits) over the hold that follows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.control.funnel_feedback import FunnelLaw
from pdgsim.controllers.limiter import CommandLimiter, limiter_status
from pdgsim.controllers.open_loop import foh_hold_mean


@dataclass(frozen=True)
class FunnelCommand:
    """The outcome of :func:`funnel_command`.

    Attributes
    ----------
    u : (6,) the command the actuators deliver (saturated, rate limited when asked)
    u_law : (6,) the law (3.66) before the limiter
    x_ref, u_ref : x̄(t), ū(t);  V : Lyapunov value ηᵀQ(t)⁻¹η (3.44)
    saturated, limited : whether each stage of the limiter changed the command
    """

    u: np.ndarray
    u_law: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    V: float
    saturated: bool
    limited: bool

    @property
    def status(self) -> str:
        """``"saturated"``, ``"rate_limited"`` or ``"ok"`` (both stages: ``"saturated"``)."""
        return limiter_status(self.saturated, self.limited)


def funnel_command(law: FunnelLaw, limiter: CommandLimiter, t: float, x: np.ndarray,
                   period: float, hold_s: float) -> FunnelCommand:
    """u = mean ū over [t, min(t + T, t_f)] + K(t)(x − x̄(t)), eq. (3.66), limited over the hold.

    Parameters
    ----------
    law : the funnel law (its reference's nodes give the feed-forward and t_f)
    limiter : the controller's command limiter (its actuator state advances)
    t : time, s;  x : (13,) measured state
    period : control sample T, s (the feed-forward's averaging window)
    hold_s : length of the hold the command is limited over, s
    """
    ref = law.reference
    b = min(t + period, float(ref.t_nodes[-1]))
    u_ff = foh_hold_mean(ref.t_nodes, ref.u_nodes, t, b) if b > t else None
    u_law, x_ref, u_ref, V = law.control(t, x, u_ff)
    u, saturated, limited = limiter.apply(u_law, hold_s)
    return FunnelCommand(u=u, u_law=u_law, x_ref=x_ref, u_ref=u_ref, V=V, saturated=saturated,
                         limited=limited)


__all__ = ["FunnelCommand", "funnel_command"]
