"""First-order hold: node values linear in time between nodes (eq. 3.24), vectorised."""

from __future__ import annotations

import numpy as np


def foh(t_nodes: np.ndarray, values: np.ndarray, t: float | np.ndarray) -> np.ndarray:
    """Linear interpolation of node values, eq. (3.24)-(3.25); clamped outside [t_1, t_N].

    Parameters
    ----------
    t_nodes : ndarray, shape (N,)
        Increasing node times.
    values : ndarray, shape (N, ...)
        Node values (vectors or matrices).
    t : float or ndarray, shape (M,)
        Query times.

    Returns
    -------
    ndarray, shape values.shape[1:] for scalar ``t``, else (M,) + values.shape[1:]
    """
    t_nodes = np.asarray(t_nodes, dtype=float)
    values = np.asarray(values, dtype=float)
    tq = np.clip(np.asarray(t, dtype=float), t_nodes[0], t_nodes[-1])
    k = np.clip(np.searchsorted(t_nodes, tq, side="right") - 1, 0, len(t_nodes) - 2)
    lam = (tq - t_nodes[k]) / (t_nodes[k + 1] - t_nodes[k])
    lam = np.reshape(lam, np.shape(lam) + (1,) * (values.ndim - 1))
    return (1.0 - lam) * values[k] + lam * values[k + 1]
