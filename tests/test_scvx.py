"""SCvx (thesis §3.4) on the landing problem and on a small generic problem.

Every converged plan is checked independently: its FOH controls are integrated through the
nonlinear model (3.9) from x0 with a fine-step RK4 written here (not the discretisation's), and
the constraints (3.10)-(3.18) are evaluated at every node in their exact, unconvexified form.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from guidance.conic import NONNEG, ZERO, ConicProgram
from guidance.integrate import rk4_foh
from guidance.landing import constraint_tolerances, constraint_violations
from guidance.scvx import Scaling, SCvxSettings, Trajectory, Variables, scvx
from pdgsim.files.scenario import load_scenario
from pdgsim.planning import random_initial_condition, scenario_problem, solve_scenario

SCEN = "scenarios/{}.toml"


def assert_lands(scenario, result):
    """Converged, the flown plan reaches the goal, every constraint holds at every node."""
    assert result.converged, result.status
    problem = scenario_problem(scenario)
    last = result.history[-1]
    assert last.step < scenario.planner.tolerance  # stopping rule (3.36)
    assert last.virtual_control < 1e-5
    xe = rk4_foh(problem.x0, result.trajectory.t, result.trajectory.u, problem.params)[-1]
    xf = problem.xf
    assert np.linalg.norm(xe[1:4] - xf[1:4]) <= 1.0
    assert np.linalg.norm(xe[4:7] - xf[4:7]) <= 0.2
    assert np.degrees(np.max(np.abs(xe[7:10] - xf[7:10]))) <= 1.0
    viol = constraint_violations(problem, result.trajectory)
    tol = constraint_tolerances(problem)
    bad = {k: v for k, v in viol.items() if v > tol[k]}
    assert not bad, bad
    return problem


@pytest.fixture(scope="module")
def thesis():
    scenario = load_scenario(SCEN.format("thesis"))
    plan, result = solve_scenario(scenario)
    return scenario, plan, result


def test_thesis_case_converges_and_lands(thesis):
    scenario, plan, result = thesis
    problem = assert_lands(scenario, result)
    # a real free-final-time, fuel-optimal answer: shorter than the straight-line time
    # and with propellant to spare; the nodes are equally spaced in time
    assert 5.0 < plan.t[-1] < 40.0
    assert problem.vehicle.dry_mass < plan.x[-1, 0] < plan.x[0, 0]
    np.testing.assert_allclose(np.diff(plan.t), plan.t[-1] / (len(plan.t) - 1))
    np.testing.assert_allclose(plan.x[0], scenario.initial_state(), rtol=1e-9, atol=1e-9)
    # the thrust lower bound is never linearised into a violation, the mass decreases
    assert np.all(np.diff(plan.x[:, 0]) < 0.0)


def test_thesis_plan_is_nearly_optimal_among_neighbours(thesis):
    """Maximising the final mass: a stiffer trust region (slower, more careful iterations)
    does not find a heavier landing."""
    scenario, plan, _ = thesis
    careful = scvx(scenario_problem(scenario), SCvxSettings(tr_weight=1.0, max_iterations=60,
                                                            cost_stall=1e-4, tolerance=1e-4))
    assert careful.converged
    assert careful.trajectory.x[-1, 0] < plan.x[-1, 0] + 25.0  # kg


@pytest.mark.parametrize("family", ["thesis", "divert_no_rcs"])
def test_random_initial_conditions_converge_and_land(family):
    """A seeded random set of each family (the benchmark reports the rate on more)."""
    for i in range(6):
        overrides = random_initial_condition(family, np.random.default_rng([2024, i]))
        scenario = load_scenario(SCEN.format(family), overrides)
        _, result = solve_scenario(scenario)
        assert_lands(scenario, result)


def test_virtual_control_on_demand_gives_the_plan_of_always(thesis):
    """Solving without ν first (ν only when needed) reaches the same optimum as carrying ν in
    every subproblem: w_ν is an exact penalty, ν = 0 wherever the subproblem is feasible."""
    scenario, plan, result = thesis
    always = scvx(scenario_problem(scenario), SCvxSettings(virtual_control="always"))
    assert_lands(scenario, always)
    assert abs(always.trajectory.x[-1, 0] - plan.x[-1, 0]) < 1.0  # kg
    assert abs(always.trajectory.s - plan.t[-1]) < 1e-2  # s
    assert all(h.virtual_control == 0.0 for h in result.history)  # no ν needed here


def test_virtual_control_is_added_when_a_step_without_it_is_rejected():
    """From this initial condition the linearised dynamics without ν force a step the trust
    region cannot shorten (linearisation error above ``defect_reject``): the rejected iterate is
    retried with ν, which then shrinks to zero."""
    overrides = random_initial_condition("thesis", np.random.default_rng([0, 2]))
    scenario = load_scenario(SCEN.format("thesis"), overrides)
    _, result = solve_scenario(scenario)
    first = result.history[0]
    assert not first.accepted and first.virtual_control == 0.0
    assert result.history[1].virtual_control > 1e-3
    assert_lands(scenario, result)


def test_no_rcs_vehicle_uses_no_torque():
    scenario = load_scenario(SCEN.format("divert_no_rcs"))
    plan, result = solve_scenario(scenario)
    assert result.converged
    assert np.max(np.abs(plan.u[:, 3:])) < 1e-9  # N m: zero up to solver round-off
    # attitude comes from the gimbal alone: the vehicle still rotates to divert
    assert np.max(np.abs(plan.x[:, 7:10])) > math.radians(1.0)


def test_infeasible_landing_does_not_converge():
    """Less thrust than weight: virtual control cannot be driven out."""
    scenario = load_scenario(SCEN.format("thesis"), ["constraints.thrust_max=3.0e5",
                                                    "planner.max_iterations=8"])
    _, result = solve_scenario(scenario)
    assert not result.converged
    # the subproblem without ν is infeasible: ν is added (and cannot be driven out)
    assert result.history[-1].virtual_control > 1e-3


# --------------------------------------------------------------------------- generic problem


@dataclass(frozen=True)
class MinTimeCart:
    """A non-landing problem for the generic SCvx: a 1-D cart, |a| ≤ 1, rest to rest over a
    distance 1 in minimum time. Bang-bang optimum: t_f = 2."""

    nodes: int = 21
    scaling: Scaling = field(default_factory=lambda: Scaling(
        Px=np.ones(2), px=np.zeros(2), Pu=np.ones(1), pu=np.zeros(1), ps=3.0))

    def dynamics(self, x, u):
        return np.stack([x[..., 1], u[..., 0]], -1)

    def jacobians(self, x, u):
        k = x.shape[:-1]
        a = np.zeros(k + (2, 2))
        a[..., 0, 1] = 1.0
        b = np.zeros(k + (2, 1))
        b[..., 1, 0] = 1.0
        return a, b

    def initial_guess(self):
        lam = np.linspace(0.0, 1.0, self.nodes)[:, None]
        return Trajectory(x=lam * np.array([1.0, 0.0]), u=np.zeros((self.nodes, 1)), s=3.0)

    def cost(self, traj):
        return traj.s / self.scaling.ps

    def convexify(self, program: ConicProgram, var: Variables, ref: Trajectory) -> None:
        program.add(ZERO, var.x[0][:, None], 1.0, [0.0, 0.0])
        program.add(ZERO, var.x[-1][:, None], 1.0, [-1.0, 0.0])
        program.add(NONNEG, var.u, -1.0, 1.0)
        program.add(NONNEG, var.u, 1.0, 1.0)
        program.add_linear([var.s], 1.0)


def test_scvx_is_generic_minimum_time_cart():
    result = scvx(MinTimeCart(), SCvxSettings(tolerance=1e-6, cost_stall=1e-6, max_iterations=40))
    assert result.converged, result.status
    # FOH controls: the switch takes one interval, so slightly above the bang-bang 2 s
    assert 2.0 <= result.trajectory.s < 2.0 * (1 + 2.0 / 20)
    assert np.allclose(result.trajectory.x[-1], [1.0, 0.0], atol=1e-6)
    assert np.max(np.abs(result.trajectory.u)) <= 1.0 + 1e-7


def test_more_discretisation_substeps_shrink_the_node_defects():
    """``planner.substeps``: RK4 steps of the FOH discretisation (3.27)-(3.29). At N = 5 the
    default 2 leaves a defect of decimetres between an interval integrated finely from its node
    and the next node; 16 steps bring it below a centimetre."""
    from guidance.params import model_params

    defects = {}
    for k in (2, 16):
        sc = load_scenario("scenarios/thesis_funnel.toml", ["planner.nodes=5",
                                                            f"planner.substeps={k}"])
        plan, result = solve_scenario(sc)
        assert result.converged
        p = model_params(sc.vehicle, sc.environment)
        ends = [rk4_foh(plan.x[i], plan.t[i:i + 2], plan.u[i:i + 2], p, substeps=400)[-1]
                for i in range(len(plan.t) - 1)]
        defects[k] = float(np.abs(np.array(ends)[:, 1:4] - plan.x[1:, 1:4]).max())
    assert defects[2] > 0.1 and defects[16] < 0.01
