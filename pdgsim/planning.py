"""Reference trajectories for scenarios: the one call the project uses to get a plan.

``plan_scenario(scenario)`` builds the landing problem of :mod:`guidance.landing` from the
scenario's sections, runs SCvx (:mod:`guidance.scvx`) with the scenario's planner settings and
returns a :class:`pdgsim.planfile.Plan`.
"""

from __future__ import annotations

from guidance.landing import LandingProblem, landing_problem
from guidance.scvx import SCvxResult, SCvxSettings, scvx
from pdgsim.planfile import Plan
from pdgsim.scenario import Scenario, to_toml


def scenario_problem(scenario: Scenario) -> LandingProblem:
    """The SCvx landing problem of a scenario (boundary conditions (4.1), N = planner.nodes)."""
    return landing_problem(
        scenario.vehicle,
        scenario.environment,
        scenario.constraints,
        scenario.initial_state(),
        scenario.terminal_state(),
        scenario.planner.nodes,
    )


def scvx_settings(scenario: Scenario) -> SCvxSettings:
    """SCvx settings from the scenario's ``[planner]`` table."""
    p = scenario.planner
    return SCvxSettings(
        max_iterations=p.max_iterations,
        tolerance=p.tolerance,
        vc_weight=p.virtual_control_weight,
        tr_weight=p.trust_region_weight,
    )


def solve_scenario(scenario: Scenario) -> tuple[Plan, SCvxResult]:
    """Run SCvx on a scenario; the plan and the full SCvx outcome (status, history)."""
    result = scvx(scenario_problem(scenario), scvx_settings(scenario))
    traj = result.trajectory
    plan = Plan(
        t=traj.t,
        x=traj.x,
        u=traj.u,
        converged=result.converged,
        iterations=result.iterations,
        solve_time_s=result.solve_time_s,
        scenario=to_toml(scenario),
    )
    return plan, result


def plan_scenario(scenario: Scenario) -> Plan:
    """The SCvx reference trajectory of a scenario.

    Returns
    -------
    Plan
        Node times, states and FOH controls. ``plan.converged`` is False when SCvx did not
        converge (iteration limit or a failed subproblem); the trajectory is then the last
        iterate and must not be flown. Use :func:`solve_scenario` for the reason.
    """
    return solve_scenario(scenario)[0]
