"""Fine-step RK4 of the nonlinear model (3.9) under first-order-hold controls (3.24).

The reference integrator for validating a plan: independent of the FOH discretisation SCvx plans
with (``guidance.discretize``) and of the plants that fly it.
"""

from __future__ import annotations

import numpy as np

from guidance.dynamics import dynamics
from guidance.foh import foh
from guidance.params import ModelParams


def rk4_step(x: np.ndarray, u: np.ndarray, h: float, p: ModelParams,
             w: np.ndarray | None = None) -> np.ndarray:
    """One classical RK4 step of length ``h`` of eq. (3.9) with the control ``u`` (and the
    disturbance ``w``, eq. (4.5)) held over the step."""
    k1 = dynamics(x, u, p, w)
    k2 = dynamics(x + 0.5 * h * k1, u, p, w)
    k3 = dynamics(x + 0.5 * h * k2, u, p, w)
    k4 = dynamics(x + h * k3, u, p, w)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_foh(
    x0: np.ndarray, t_nodes: np.ndarray, u_nodes: np.ndarray, p: ModelParams, substeps: int = 20
) -> np.ndarray:
    """Integrate ẋ = f(x, u(t)) of eq. (3.9) with u(t) the FOH of ``u_nodes`` (eq. 3.24).

    Parameters
    ----------
    x0 : ndarray, shape (13,)
        State at ``t_nodes[0]``.
    t_nodes : ndarray, shape (N,)
        Node times.
    u_nodes : ndarray, shape (N, 6)
        Node controls.
    p : ModelParams
    substeps : int
        Classical RK4 steps per node interval.

    Returns
    -------
    ndarray, shape (N, 13)
        The state at every node (row 0 is ``x0``).
    """
    t = np.asarray(t_nodes, dtype=float)
    x = np.array(x0, dtype=float)
    out = np.empty((len(t), x.size))
    out[0] = x
    for k in range(len(t) - 1):
        h = (t[k + 1] - t[k]) / substeps
        ta = t[k] + h * np.arange(substeps)
        ua, um, ub = (foh(t, u_nodes, ta + c * h) for c in (0.0, 0.5, 1.0))
        for i in range(substeps):
            k1 = dynamics(x, ua[i], p)
            k2 = dynamics(x + 0.5 * h * k1, um[i], p)
            k3 = dynamics(x + 0.5 * h * k2, um[i], p)
            k4 = dynamics(x + h * k3, ub[i], p)
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[k + 1] = x
    return out
