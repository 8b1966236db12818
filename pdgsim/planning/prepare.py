"""Planning once, the same everywhere: scenario + "does the controller need a funnel" → plan.

``pdgsim plan``, ``pdgsim run`` without ``--plan``, campaigns and the Python API
(:mod:`pdgsim.api`) all plan through this module:

1. :func:`load_flight_scenario` loads the scenario a run is planned *and flown* with. When a
   funnel is wanted, the ``[planner]`` margins of :data:`FUNNEL_PLANNER_MARGINS` are applied
   wherever the scenario file and the ``--set`` overrides leave them unset (room for the feedback
   u = ū + K η below the speed limit (3.13) and the rate limits (3.17)); an explicit value,
   0 included, is kept. The margins stay in the flown scenario, so a controller that re-plans
   (``recompute``, through :func:`pdgsim.planning.reference.scenario_problem`) plans with them.
2. :func:`make_plan` runs SCvx and, only when a funnel is wanted, the funnel synthesis.
3. :func:`cached_plan` is :func:`make_plan` behind the plan cache of :mod:`pdgsim.planning.cache`
   (a campaign directory, or the user cache folder of ``pdgsim run``).

The funnel modules (cvxpy and the SDP machinery) are imported only when a funnel is made.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from guidance.scvx import SCvxResult
from pdgsim.config.scenario import Scenario, load_scenario
from pdgsim.errors import BadInput, JobFailed
from pdgsim.files.planfile import Plan, load_plan
from pdgsim.planning import cache
from pdgsim.planning.reference import solve_scenario

#: ``[planner]`` margins applied when a funnel is wanted and the scenario leaves them unset
#: (the values of ``scenarios/thesis_funnel.toml``). Without them the thesis reference rides
#: ||v|| = speed_max, and no funnel around it keeps the speed limit. The speed margin 0.35 is the
#: point of the robustness-fuel front (``tools/funnel_front.py``, docs/funnel/README.md) whose
#: certified funnel comes nearest to the thesis entry (4.4).
FUNNEL_PLANNER_MARGINS = {"speed_margin": 0.35, "throttle_rate_margin": 0.25,
                          "gimbal_rate_margin": 0.25}

_REASONS = {
    "iteration limit": "iteration limit reached",
    "subproblem PrimalInfeasible": "infeasible convex subproblem (the landing looks infeasible)",
    "subproblem DualInfeasible": "unbounded convex subproblem",
    "trust region collapsed": "no step reduces the penalised cost at an inconsistent iterate "
                              "(trust region at its limit)",
}


@dataclass(frozen=True)
class PlanSource:
    """A plan and where it came from.

    Attributes
    ----------
    plan : the converged plan (with its funnel when one was wanted)
    path : its cache file, or None when planned without a cache
    cached : True when read from the cache, False when planned now
    """

    plan: Plan
    path: Path | None
    cached: bool


def margin_overrides(path: str | Path, overrides: list[str] | tuple[str, ...]) -> list[str]:
    """``--set`` items of the :data:`FUNNEL_PLANNER_MARGINS` the scenario file and the overrides
    leave unset (an explicit value, 0 included, is kept). An unreadable file gives none (the
    scenario loader reports it)."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return []
    planner = raw.get("planner", {})
    given = {item.split("=", 1)[0].strip() for item in overrides}
    return [f"planner.{key}={value}" for key, value in FUNNEL_PLANNER_MARGINS.items()
            if not (isinstance(planner, dict) and key in planner) and f"planner.{key}" not in given]


def load_flight_scenario(path: str | Path, overrides: list[str] | tuple[str, ...] = (),
                         funnel: bool = False) -> Scenario:
    """The scenario a run is planned and flown with (module docstring, step 1).

    Parameters
    ----------
    path : scenario TOML file
    overrides : ``KEY=VALUE`` items (``--set``)
    funnel : a funnel will be synthesised (a controller or the initial-state draw needs one)

    Raises
    ------
    BadInput
        The scenario does not load.
    """
    margins = margin_overrides(path, overrides) if funnel else []
    return load_scenario(path, [*margins, *overrides])


def scvx_failure(result: SCvxResult, scenario: Scenario) -> str:
    """Why SCvx did not converge, in one line (the status, and whether the dynamics were met)."""
    reason = _REASONS.get(result.status, result.status)
    detail = f" after {result.iterations} iterations"
    last = result.history[-1] if result.history else None
    if result.status in ("iteration limit", "trust region collapsed") and last is not None:
        if last.virtual_control > 1e-3:
            detail += (f": the dynamics could not be met (virtual control "
                       f"{last.virtual_control:.2e} remained), the landing looks infeasible")
        else:
            detail += f" (last step {last.step:.2e}, tolerance {scenario.planner.tolerance:.1e})"
    return f"SCvx did not converge: {reason}{detail}"


def make_plan(scenario: Scenario, funnel: bool, *, verbose: bool = True,
              progress: Callable[[str], None] | None = None) -> tuple[Plan, SCvxResult]:
    """SCvx on ``scenario`` and, when ``funnel``, the funnel synthesis around its plan.

    Parameters
    ----------
    scenario : the scenario of :func:`load_flight_scenario` (or any resolved scenario)
    funnel : synthesise the funnel
    verbose : print the synthesis summary
    progress : receives the synthesis progress lines (default: printed when ``verbose``)

    Returns
    -------
    (Plan, SCvxResult)

    Raises
    ------
    JobFailed
        SCvx did not converge, or the funnel synthesis failed (the reason says why).
    """
    plan, result = solve_scenario(scenario)
    if not plan.converged:
        raise JobFailed(f"{scvx_failure(result, scenario)}; no plan written")
    if funnel:
        from pdgsim.planning.funnel import add_funnel  # cvxpy and the SDP machinery only now

        plan = add_funnel(plan, scenario, verbose=verbose, progress=progress)
    return plan, result


def cached_plan(scenario: Scenario, funnel: bool, cache_dir: Path | None, *,
                verbose: bool = True, progress: Callable[[str], None] | None = None,
                say: Callable[[str], None] | None = None) -> PlanSource:
    """The plan of ``scenario`` from the cache folder ``cache_dir``, planned and stored there on
    a miss (:func:`make_plan`); ``cache_dir=None`` plans without a cache.

    A cached file is used only after :func:`pdgsim.planning.cache.check_cached`; ``say``
    receives one line saying why a cached file is not used, or that planning starts.

    Raises
    ------
    JobFailed
        SCvx did not converge, or the funnel synthesis failed.
    BadInput
        The cache folder cannot be written.
    """
    tell = say or (lambda _line: None)
    path = None
    if cache_dir is not None:
        key = cache.plan_key(scenario, funnel)
        path = cache.plan_file(cache_dir, key)
        if path.exists():
            why = cache.check_cached(path, key, funnel)
            if why is None:
                return PlanSource(plan=load_plan(path), path=path, cached=True)
            tell(f"cached plan {path} not used ({why}); planning again")
    tell(f"planning (SCvx{' + funnel synthesis' if funnel else ''})"
         + (f" into {path}" if path is not None else "") + " ...")
    plan, _ = make_plan(scenario, funnel, verbose=verbose, progress=progress)
    if path is not None:
        try:
            cache.store(plan, path)
        except OSError as exc:
            raise BadInput(f"plan cache {cache_dir}: cannot write ({exc.strerror or exc})"
                           ) from None
    return PlanSource(plan=plan, path=path, cached=False)


__all__ = ["FUNNEL_PLANNER_MARGINS", "PlanSource", "cached_plan", "load_flight_scenario",
           "make_plan", "margin_overrides", "scvx_failure"]
