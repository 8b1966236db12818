"""Thesis eq. (4.5) additive disturbances: uniform per component, piecewise constant per node
interval, seeded. Both plants read the same schedule, so a seed means the same disturbance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.dynamics import NX


@dataclass(frozen=True)
class DisturbanceSchedule:
    """w(t) of eq. (4.5): ``w[k]`` (13,) holds on [t_nodes[k], t_nodes[k+1]); the last value holds
    after the final node."""

    t_nodes: np.ndarray
    w: np.ndarray  # (N-1, 13)

    def __call__(self, t: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(self.t_nodes, t, side="right") - 1, 0, len(self.w) - 1))
        return self.w[k]


def disturbance_bounds(bound_translational: float, bound_rotational: float) -> np.ndarray:
    """Per-row bounds of eq. (4.5): mass, position, velocity rows ``bound_translational``;
    Euler-angle and ω rows ``bound_rotational``. Shape (13,)."""
    b = np.full(NX, float(bound_translational))
    b[7:] = bound_rotational
    return b


def sample_disturbances(
    t_nodes: np.ndarray, bound_translational: float, bound_rotational: float,
    rng: np.random.Generator,
) -> DisturbanceSchedule:
    """Draw one eq. (4.5) schedule: w_k ~ U[-b, b] per component for every node interval."""
    t_nodes = np.asarray(t_nodes, dtype=float)
    b = disturbance_bounds(bound_translational, bound_rotational)
    w = rng.uniform(-1.0, 1.0, size=(len(t_nodes) - 1, NX)) * b
    return DisturbanceSchedule(t_nodes=t_nodes, w=w)
