"""Reference trajectories for scenarios: the one call the project uses to get a plan.

``plan_scenario(scenario)`` builds the landing problem of :mod:`guidance.landing` from the
scenario's sections, runs SCvx (:mod:`guidance.scvx`) with the scenario's planner settings and
returns a :class:`pdgsim.files.planfile.Plan`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from guidance.landing import LandingProblem, landing_problem
from guidance.scvx import SCvxResult, SCvxSettings, scvx
from pdgsim.config.scenario import Scenario, to_toml
from pdgsim.files.planfile import Plan


def scenario_problem(scenario: Scenario, initial_state: np.ndarray | None = None,
                     nodes: int | None = None) -> LandingProblem:
    """The SCvx landing problem of a scenario: boundary conditions (4.1), speed and rate limits
    less the ``[planner]`` margins reserved for feedback.

    Parameters
    ----------
    scenario : Scenario
    initial_state : (13,) start of the landing; default the scenario's ``[initial]`` state (a
        re-plan passes the measured state)
    nodes : number of nodes N; default ``planner.nodes`` (a re-plan: the nodes left)
    """
    p = scenario.planner
    return landing_problem(
        scenario.vehicle,
        scenario.environment,
        scenario.constraints,
        scenario.initial_state() if initial_state is None else initial_state,
        scenario.terminal_state(),
        p.nodes if nodes is None else nodes,
        speed_margin=p.speed_margin,
        throttle_rate_margin=p.throttle_rate_margin,
        gimbal_rate_margin=p.gimbal_rate_margin,
        terminal_hover=scenario.target.hover,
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
        substep_max=p.substep_max_s,
    )


def solve_scenario(scenario: Scenario) -> tuple[Plan, SCvxResult]:
    """Run SCvx on a scenario; the plan and the full SCvx outcome (status, history).

    When SCvx does not converge, two fallbacks are tried in turn until one converges:

    1. ``planner.fallback_iterations`` > 0: the landing is planned once more from the first
       guess with the ratio test alone (``adaptation = "ratio"``, the trust-region rule of Mao,
       Szmuk and Açıkmeşe whose convergence argument is the method's; slower, no fast path) for
       that many iterations;
    2. ``planner.fallback_time_factor`` > 0: with the scenario's SCvx settings from the
       straight-line guess of that factor × the guessed flight time (the guess knows only the
       vertical descent; a large divert needs longer).

    The result then reports every run: iterations and times added, histories concatenated, the
    status of the last run and ``fallback = True``. A plan that converges the first time is
    never touched, nor one the first fallback lands.
    """
    problem, cfg = scenario_problem(scenario), scvx_settings(scenario)
    result = scvx(problem, cfg)
    p = scenario.planner
    retries = []
    if p.fallback_iterations > 0:
        retries.append((problem, dataclasses.replace(
            cfg, adaptation="ratio", max_iterations=p.fallback_iterations)))
    if p.fallback_time_factor > 0:
        retries.append((dataclasses.replace(
            problem, tf_guess=p.fallback_time_factor * problem.tf_guess), cfg))
    for retry_problem, retry_cfg in retries:
        if result.converged:
            break
        retry = scvx(retry_problem, retry_cfg)
        timing = {k: result.timing.get(k, 0.0) + retry.timing.get(k, 0.0)
                  for k in set(result.timing) | set(retry.timing)}
        best = retry if retry.converged else result
        result = SCvxResult(
            trajectory=best.trajectory, converged=retry.converged,
            status=retry.status, fallback=True,
            iterations=result.iterations + retry.iterations,
            solve_time_s=result.solve_time_s + retry.solve_time_s,
            history=result.history + retry.history, timing=timing)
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
