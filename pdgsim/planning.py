"""Reference trajectories for scenarios: the one call the project uses to get a plan.

``plan_scenario(scenario)`` builds the landing problem of :mod:`guidance.landing` from the
scenario's sections, runs SCvx (:mod:`guidance.scvx`) with the scenario's planner settings and
returns a :class:`pdgsim.files.planfile.Plan`.
"""

from __future__ import annotations

from guidance.landing import LandingProblem, landing_problem
from guidance.scvx import SCvxResult, SCvxSettings, scvx
from pdgsim.files.planfile import Plan
from pdgsim.files.scenario import Scenario, to_toml


def scenario_problem(scenario: Scenario) -> LandingProblem:
    """The SCvx landing problem of a scenario (boundary conditions (4.1), N = planner.nodes,
    speed and rate limits less the ``[planner]`` margins reserved for feedback)."""
    p = scenario.planner
    return landing_problem(
        scenario.vehicle,
        scenario.environment,
        scenario.constraints,
        scenario.initial_state(),
        scenario.terminal_state(),
        p.nodes,
        speed_margin=p.speed_margin,
        throttle_rate_margin=p.throttle_rate_margin,
        gimbal_rate_margin=p.gimbal_rate_margin,
    )


def scvx_settings(scenario: Scenario) -> SCvxSettings:
    """SCvx settings from the scenario's ``[planner]`` table."""
    p = scenario.planner
    return SCvxSettings(
        max_iterations=p.max_iterations,
        tolerance=p.tolerance,
        vc_weight=p.virtual_control_weight,
        tr_weight=p.trust_region_weight,
        substeps=p.substeps,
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


#: The two scenario families of the planner's acceptance tests and benchmark.
FAMILIES = ("thesis", "divert_no_rcs")


def random_initial_condition(family: str, rng) -> list[str]:
    """``--set`` overrides of one random initial condition of a scenario family.

    ``"thesis"`` (scenarios/thesis.toml): altitude 200-500 m, horizontal offset uniform in
    ±300 m per axis, horizontal speed ≤ 15 m/s in a random direction, vertical speed
    -25...-5 m/s. ``"divert_no_rcs"`` (scenarios/divert_no_rcs.toml): altitude 500 m, offset
    ±300 m per axis, descending at 60-100 m/s, horizontal speed ≤ 10 m/s pointing back towards
    the pad.

    Parameters
    ----------
    family : str
        One of :data:`FAMILIES`.
    rng : numpy.random.Generator
    """
    import numpy as np

    xy = rng.uniform(-300.0, 300.0, 2)
    if family == "thesis":
        z = rng.uniform(200.0, 500.0)
        heading = rng.uniform(0.0, 2.0 * np.pi)
        vh = rng.uniform(0.0, 15.0) * np.array([np.cos(heading), np.sin(heading)])
        vz = rng.uniform(-25.0, -5.0)
    elif family == "divert_no_rcs":
        z = 500.0
        back = -xy / max(float(np.linalg.norm(xy)), 1e-9)
        vh = rng.uniform(0.0, 10.0) * back
        vz = -rng.uniform(60.0, 100.0)
    else:
        raise ValueError(f"unknown scenario family {family!r} (expected one of {FAMILIES})")
    pos = [float(xy[0]), float(xy[1]), float(z)]
    vel = [float(vh[0]), float(vh[1]), float(vz)]
    return [f"initial.position={pos}", f"initial.velocity={vel}"]
