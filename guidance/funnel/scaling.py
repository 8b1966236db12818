"""Constant diagonal scaling of states and inputs for the funnel SDP and the Lipschitz estimate.

x = x̄ + S_x η̂, u = ū + S_u ξ̂ with S_x, S_u the largest feasible half-widths over the nodes
(square roots of the diagonals of Q_max, R_max). In scaled units every feasible ellipsoid has
extent ≤ 1 per axis, which keeps the SDP well conditioned; the LMIs (3.77) are congruent in the
two coordinates (Q = S_x Q̂ S_x, Y = S_u Ŷ S_x), so the conditions are unchanged, while the
nonlinear channels act on the scaled differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Scaling:
    """Diagonal scaling S_x (13,), S_u (6,)."""

    sx: np.ndarray
    su: np.ndarray

    def q_to_scaled(self, Q: np.ndarray) -> np.ndarray:
        """Q̂ = S_x⁻¹ Q S_x⁻¹ (..., 13, 13)."""
        return Q / self.sx[:, None] / self.sx[None, :]

    def q_from_scaled(self, Qh: np.ndarray) -> np.ndarray:
        """Q = S_x Q̂ S_x."""
        return Qh * self.sx[:, None] * self.sx[None, :]

    def r_to_scaled(self, R: np.ndarray) -> np.ndarray:
        """R̂ = S_u⁻¹ R S_u⁻¹."""
        return R / self.su[:, None] / self.su[None, :]

    def y_to_scaled(self, Y: np.ndarray) -> np.ndarray:
        """Ŷ = S_u⁻¹ Y S_x⁻¹ (..., 6, 13)."""
        return Y / self.su[:, None] / self.sx[None, :]

    def y_from_scaled(self, Yh: np.ndarray) -> np.ndarray:
        """Y = S_u Ŷ S_x."""
        return Yh * self.su[:, None] * self.sx[None, :]

    def a_to_scaled(self, A: np.ndarray) -> np.ndarray:
        """Â = S_x⁻¹ A S_x (..., 13, 13)."""
        return A / self.sx[:, None] * self.sx[None, :]

    def b_to_scaled(self, B: np.ndarray) -> np.ndarray:
        """B̂ = S_x⁻¹ B S_u (..., 13, 6)."""
        return B / self.sx[:, None] * self.su[None, :]


def scaling_from_bounds(q_max: np.ndarray, r_max: np.ndarray, mode: str = "geometric") -> Scaling:
    """S_x, S_u from the feasible half-widths sqrt(diag Q_max), sqrt(diag R_max) over the nodes.

    ``mode="max"`` takes the largest half-width, ``"geometric"`` (default) the geometric mean
    over the nodes, which centres the range of the scaled funnel (the terminal set is 100×
    tighter than the entry) around 1.
    """
    dq = np.sqrt(np.diagonal(q_max, axis1=-2, axis2=-1))
    du = np.sqrt(np.diagonal(r_max, axis1=-2, axis2=-1))
    if mode == "max":
        return Scaling(sx=dq.max(axis=0), su=du.max(axis=0))
    with np.errstate(divide="ignore"):
        sx = np.exp(np.mean(np.log(dq), axis=0))
        su = np.where(du.min(axis=0) > 0, np.exp(np.mean(np.log(np.maximum(du, 1e-300)), axis=0)),
                      du.max(axis=0))
    return Scaling(sx=sx, su=su)
