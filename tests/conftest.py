"""Shared fixtures: paths, a random-state generator for physics checks, and one small funnel
synthesis per test session."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# MuJoCo picks its OpenGL back end when it is first imported, and the suite imports it long before
# tests/test_render.py renders: offscreen EGL (Mesa's software rasteriser here), never a display
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
#: Overrides of the small funnel case: N = 5, with the RK4 steps of the discretisation that keep
#: the plan's node defects at the N = 30 level (the funnel and its flights assume none).
#: The case keeps the speed margin it was written with (0.1; ``scenarios/thesis_funnel.toml``
#: plans with 0.35 since issue 25, the robustness-fuel front's choice at N = 30).
SMALL = ["planner.nodes=5", "planner.substeps=16", "planner.speed_margin=0.1"]


#: Fixtures that run a funnel synthesis (Algorithm 1) when first used: :func:`small_case` and
#: the planner-margin case of ``tests/test_funnel_truth_plant.py``.
SYNTHESIS_FIXTURES = frozenset({"small_case", "margin_case"})


def pytest_collection_modifyitems(config, items) -> None:
    """Every test that needs a funnel synthesis fixture (:data:`SYNTHESIS_FIXTURES`, half a
    minute to minutes of Algorithm 1 each) is ``slow``, so ``-m "not slow"`` is a quick loop that
    never builds one; other long tests carry ``@pytest.mark.slow`` themselves."""
    for item in items:
        if SYNTHESIS_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def _plan_cache(tmp_path_factory, monkeypatch) -> None:
    """``pdgsim run`` without ``--plan`` caches in ``$PDGSIM_CACHE``: a folder of the test
    session, never the user's ``~/.cache/pdgsim``."""
    monkeypatch.setenv("PDGSIM_CACHE", str(tmp_path_factory.getbasetemp() / "plan-cache"))


@pytest.fixture
def thesis_path() -> Path:
    return SCENARIOS / "thesis.toml"


def random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """States and controls spread over the thesis flight envelope (and somewhat beyond)."""
    x = np.column_stack([
        rng.uniform(25500.0, 45000.0, n),
        rng.uniform(-300.0, 300.0, (n, 2)), rng.uniform(0.0, 500.0, n),
        rng.uniform(-30.0, 30.0, (n, 3)),
        rng.uniform(-0.6, 0.6, (n, 3)),
        rng.uniform(-0.35, 0.35, (n, 3)),
    ])
    u = np.column_stack([
        rng.uniform(-3e5, 3e5, (n, 2)), rng.uniform(1e5, 1e6, n),
        rng.uniform(-1e4, 1e4, (n, 3)),
    ])
    return x, u


@pytest.fixture(scope="session")
def small_case():
    """(scenario, plan with funnel, FunnelResult) of the thesis case planned with room for the
    feedback (``scenarios/thesis_funnel.toml``: planner margins, Table 4.2 limits) at
    ``planner.nodes = 5`` (:data:`SMALL`).

    One synthesis per test session, shared by every test file that asks for it: Algorithm 1 at
    N = 5 takes about half a minute on 2 cores (the N = 30 case is ``tools/bench_funnel.py``).
    """
    from pdgsim.config.scenario import load_scenario
    from pdgsim.planning.funnel import synthesize_for_plan, with_funnel
    from pdgsim.planning.reference import plan_scenario

    scenario = load_scenario(SCENARIOS / "thesis_funnel.toml", SMALL)
    plan = plan_scenario(scenario)
    assert plan.converged
    result = synthesize_for_plan(plan, scenario, verbose=False)
    return scenario, with_funnel(plan, result), result
