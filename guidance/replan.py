"""The re-plan of the recomputation algorithm (thesis Algorithm 2, §3.7): SCvx from a measured state.

From the state measured at recomputation node i, SCvx plans to the goal over the remaining
N − i nodes (the thesis's N − i + 1 with nodes counted from 1), free final time, warm started
from the tail of the reference being flown (``LandingProblem.guess``). Recursive feasibility as
the thesis argues it (§3.7, "Recursive Feasibility"): the first N1 re-planned nodes must lie
inside the funnel currently flown,

    || L_k⁻¹ (x_k − x̄_k) ||₂ ≤ ρ_k,   Q_k = L_k L_kᵀ,   k = 1, ..., N1 − 1,

second-order cones added to every SCvx subproblem (node 0 is the measured state itself, fixed
by the boundary condition). ρ_k = max(1, √V₀) with V₀ = η₀ᵀQ₀⁻¹η₀ of the measured state: a state
that has left the funnel (disturbances, or an initial state outside the offline funnel's entry)
keeps the level set of the same Lyapunov function that contains it, so the cones never make the
problem infeasible by construction.

:class:`ReplanProblem` is a thin wrapper: :class:`guidance.landing.LandingProblem` keeps the
model, constraints (3.10)-(3.18) and cost; the wrapper only adds the cones in :meth:`convexify`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from guidance.conic import SOC, ConicProgram
from guidance.landing import LandingProblem
from guidance.scvx import SCvxResult, SCvxSettings, Trajectory, Variables, scvx


@dataclass(frozen=True)
class FunnelCones:
    """Funnel membership cones ||L_k⁻¹(x_{node_k} − center_k)|| ≤ radius_k.

    Attributes
    ----------
    nodes : (m,) re-planned node indices;  centers : (m, 13) funnel centres x̄;
    Q : (m, 13, 13) funnel shapes;  radius : (m,) level-set radii (√V)
    """

    nodes: np.ndarray
    centers: np.ndarray
    Q: np.ndarray
    radius: np.ndarray

    def values(self, x: np.ndarray) -> np.ndarray:
        """√V_k = ||L_k⁻¹(x_{node_k} − center_k)|| of a trajectory's states ``x`` (N, 13)."""
        eta = np.asarray(x, float)[self.nodes] - self.centers
        return np.sqrt(np.einsum("ki,ki->k", eta, np.linalg.solve(self.Q, eta[..., None])[..., 0]))


def funnel_cones(x_meas: np.ndarray, centers: np.ndarray, Q: np.ndarray) -> FunnelCones:
    """Cones for re-planned nodes 1..m on the funnel (centres, Q) at those nodes.

    ``centers[0]``, ``Q[0]`` are the funnel at the measured state's node (node 0); they fix the
    radius ρ = max(1, √V₀) of the remaining nodes (module docstring).
    """
    eta0 = np.asarray(x_meas, float) - centers[0]
    v0 = float(eta0 @ np.linalg.solve(Q[0], eta0))
    m = len(centers) - 1
    return FunnelCones(nodes=np.arange(1, m + 1), centers=np.asarray(centers[1:], float),
                       Q=np.asarray(Q[1:], float), radius=np.full(m, max(1.0, np.sqrt(v0))))


@dataclass(frozen=True)
class ReplanProblem:
    """A :class:`LandingProblem` with the funnel cones of :class:`FunnelCones` (SCvx protocol)."""

    base: LandingProblem
    cones: FunnelCones | None = None

    @property
    def nodes(self) -> int:
        return self.base.nodes

    @property
    def scaling(self):
        return self.base.scaling

    @property
    def guess(self) -> Trajectory | None:
        """The warm start (the tail of the reference flown): SCvx closes out from it."""
        return self.base.guess

    def dynamics(self, x, u):
        return self.base.dynamics(x, u)

    def jacobians(self, x, u):
        return self.base.jacobians(x, u)

    def initial_guess(self) -> Trajectory:
        return self.base.initial_guess()

    def cost(self, traj: Trajectory) -> float:
        return self.base.cost(traj)

    def convexify(self, program: ConicProgram, var: Variables, ref: Trajectory) -> None:
        """The landing problem's constraints and cost, plus the funnel cones (module docstring)."""
        self.base.convexify(program, var, ref)
        c = self.cones
        if c is None or len(c.nodes) == 0:
            return
        sc = self.base.scaling
        n = c.centers.shape[1]
        for k, node in enumerate(c.nodes):
            Linv = np.linalg.inv(np.linalg.cholesky(c.Q[k]))
            # rows: Linv (Px x̂ + px − center); head: radius
            coef = Linv * sc.Px[None, :]
            const = Linv @ (sc.px - c.centers[k])
            idx = np.vstack([np.full((1, n), -1), np.tile(var.x[node], (n, 1))])
            cf = np.vstack([np.zeros((1, n)), coef])
            program.add(SOC, idx, cf, np.concatenate([[c.radius[k]], const]), dim=n + 1)


def tail_guess(t_ref: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray, start: int, t_now: float,
               x_meas: np.ndarray) -> Trajectory:
    """Warm start from the tail of the reference flown: its nodes ``start``.. with node 0
    replaced by the measured state and s = t_f − t_now."""
    x = np.array(x_ref[start:], float)
    x[0] = x_meas
    s = max(float(t_ref[-1]) - float(t_now), 1e-3 * max(1.0, float(t_ref[-1])))
    return Trajectory(x=x, u=np.array(u_ref[start:], float), s=s)


def resampled_guess(reference, t_final: float, t_now: float, x_meas: np.ndarray,
                    nodes: int) -> Trajectory:
    """Warm start on the re-plan's own node grid: the reference flown (a
    :class:`guidance.funnel.reference.DenseReference`) sampled at ``nodes`` equally spaced
    times from ``t_now`` to its final time, node 0 replaced by the measured (or predicted)
    state. Unlike :func:`tail_guess` its nodes sit where the re-planned ones will (at the same
    final time), also when ``t_now`` is between the reference's nodes (a delay-compensated
    re-plan)."""
    s = max(float(t_final) - float(t_now), 1e-3 * max(1.0, float(t_final)))
    tau = float(t_now) + s * np.linspace(0.0, 1.0, nodes)
    x = np.array(reference.x(tau), float)
    x[0] = x_meas
    return Trajectory(x=x, u=np.array(reference.u(tau), float), s=s)


def replan(problem: LandingProblem, guess: Trajectory, cones: FunnelCones | None,
           settings: SCvxSettings) -> SCvxResult:
    """SCvx on the re-plan problem, warm started from ``guess`` (thesis Algorithm 2, line 4).

    ``problem`` is the landing problem from the measured state with ``len(guess.x)`` nodes.
    """
    if problem.nodes != len(guess.x):
        raise ValueError(f"guess has {len(guess.x)} nodes, problem {problem.nodes}")
    base = dataclasses.replace(problem, guess=guess)
    return scvx(ReplanProblem(base, cones), settings)


__all__ = ["FunnelCones", "ReplanProblem", "funnel_cones", "replan", "resampled_guess",
           "tail_guess"]
