"""The reference trajectory between nodes: x̄(t) integrated from each node under the FOH ū(t).

The plan stores x̄ and ū at the nodes only. Between nodes the funnel conditions (3.66) and the
Lipschitz sampling (3.72) need a reference that satisfies the dynamics, dx̄/dt = f(x̄, ū). Like
the multiple-shooting discretisation of SCvx, each interval is integrated from its own node
(RK4, ``substeps`` per interval) and the dense samples are interpolated by cubic Hermite splines
(values and derivatives f). At a converged SCvx solution the end of each interval meets the next
node to within the solver tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.dynamics import dynamics
from guidance.foh import foh
from guidance.params import ModelParams


@dataclass(frozen=True)
class DenseReference:
    """Dense reference: grid times ``tg`` (M,), states ``xg`` (M, 13), derivatives ``fg``.

    Grid points of one interval are [t_i, t_i + h, ..., t_{i+1}); the last node closes the grid.
    """

    t_nodes: np.ndarray
    u_nodes: np.ndarray
    tg: np.ndarray
    xg: np.ndarray
    fg: np.ndarray

    def u(self, t: float | np.ndarray) -> np.ndarray:
        """ū(t), first-order hold of the node controls."""
        return foh(self.t_nodes, self.u_nodes, t)

    def x(self, t: float | np.ndarray) -> np.ndarray:
        """x̄(t) by cubic Hermite interpolation of the dense grid (clamped to [t_1, t_N])."""
        tq = np.clip(np.asarray(t, float), self.tg[0], self.tg[-1])
        k = np.clip(np.searchsorted(self.tg, tq, side="right") - 1, 0, len(self.tg) - 2)
        h = self.tg[k + 1] - self.tg[k]
        s = ((tq - self.tg[k]) / h)[..., None]
        h = h[..., None] if np.ndim(h) else h
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        out = (h00 * self.xg[k] + h10 * h * self.fg[k] + h01 * self.xg[k + 1]
               + h11 * h * self.fg[k + 1])
        return out


def dense_reference(t_nodes: np.ndarray, x_nodes: np.ndarray, u_nodes: np.ndarray,
                    p: ModelParams, substeps: int = 10) -> DenseReference:
    """Integrate each interval from its node under FOH control (RK4), eq. (3.24) between nodes.

    Parameters
    ----------
    t_nodes : (N,), x_nodes : (N, 13), u_nodes : (N, 6)
    p : model parameters;  substeps : RK4 steps per interval

    Returns
    -------
    DenseReference
    """
    t_nodes = np.asarray(t_nodes, float)
    x_nodes = np.asarray(x_nodes, float)
    u_nodes = np.asarray(u_nodes, float)
    h = np.diff(t_nodes) / substeps  # (N-1,)
    u0, u1 = u_nodes[:-1], u_nodes[1:]

    def uc(lam):  # FOH control at fraction lam of every interval, (N-1, 6)
        return (1 - lam) * u0 + lam * u1

    xs = [x_nodes[:-1].copy()]
    x = x_nodes[:-1].copy()
    for k in range(substeps):
        l0, l1 = k / substeps, (k + 1) / substeps
        lm = 0.5 * (l0 + l1)
        hh = h[:, None]
        k1 = dynamics(x, uc(l0), p)
        k2 = dynamics(x + 0.5 * hh * k1, uc(lm), p)
        k3 = dynamics(x + 0.5 * hh * k2, uc(lm), p)
        k4 = dynamics(x + hh * k3, uc(l1), p)
        x = x + hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x.copy())
    grid = np.stack(xs[:-1], axis=1)  # (N-1, substeps, 13), start of each substep
    tg = (t_nodes[:-1, None] + h[:, None] * np.arange(substeps)[None, :]).ravel()
    xg = grid.reshape(-1, x_nodes.shape[1])
    tg = np.append(tg, t_nodes[-1])
    xg = np.vstack([xg, x_nodes[-1]])
    ug = foh(t_nodes, u_nodes, tg)
    fg = dynamics(xg, ug, p)
    return DenseReference(t_nodes=t_nodes, u_nodes=u_nodes, tg=tg, xg=xg, fg=fg)
