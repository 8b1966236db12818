"""The ``funnel-mpc`` controller: MPC with the funnel's parameters, thesis eq. (3.87).

Cost Σ_{i=1}^{N-1} η_iᵀ Q_i⁻¹ η_i + w_N η_Nᵀ Q_N⁻¹ η_N + Σ Δu_iᵀ W_U Δu_i with Q_i = Q(t_i) of the
plan's funnel, and the terminal cone x_N ∈ ε_Q(t_N) = {‖L_N⁻¹ η_N‖ ≤ 1} (Q_N = L_N L_Nᵀ),
softened by default (``[mpc] terminal = "soft"``): the thesis's (4.4) entry is larger than our
funnel's, so from a start outside the funnel the hard cone can be out of reach for the first
horizons; the slack σ is penalised exactly (``terminal_penalty``), so it is zero whenever the
hard constraint is feasible, and it is logged (``terminal_slack`` on ``/pdg/solver``). Everything
else (constraints, solver, fallback, hold between solves) is :mod:`pdgsim.controllers.mpc_base`.
"""

from __future__ import annotations

import numpy as np

from pdgsim.controllers.mpc_base import MPCController


class FunnelMPCController(MPCController):
    """Funnel-MPC (3.87) on a plan with a funnel; horizon N = 6 unless ``[mpc] horizon``.

    The thesis flies N = 4 steps of 0.5 s (50 nodes); on the N = 30 plan of
    ``scenarios/thesis_funnel.toml`` (0.56 s steps) from the thesis's (4.4) entry with the
    eq. (4.5) disturbances, N = 4 lands 16/20 (18/20 with ``terminal_penalty = 30``: the
    failures are the starts farthest out, which the 2.3 s horizon corrects too aggressively), N = 6
    (3.4 s) lands 20/20, as does N = 8 (docs/mpc).
    """

    name = "funnel-mpc"
    default_horizon = 6
    terminal_kind = "ellipsoid"

    def _cost_and_terminal(self, t_grid: np.ndarray) -> dict[str, np.ndarray | None]:
        Q = self.Q_at(t_grid[1:])
        L = np.linalg.cholesky(Q)
        eye = np.broadcast_to(np.eye(Q.shape[-1]), Q.shape)
        L_inv = np.linalg.solve(L, eye)  # ηᵀQ⁻¹η = ‖L⁻¹η‖²
        G = L_inv.copy()
        G[-1] *= np.sqrt(self.settings.terminal_weight)
        return {"G": G, "terminal_L_inv": L_inv[-1]}
