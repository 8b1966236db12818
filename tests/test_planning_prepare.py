"""Planning once, the same everywhere (pdgsim/planning/prepare.py, pdgsim/planning/cache.py):
``pdgsim plan``, ``pdgsim run`` without ``--plan``, campaigns and the recompute controller's
re-plan all plan the scenario the same way; a controller that needs no funnel gets no synthesis;
``pdgsim run`` caches its plan by the planning scenario's hash in ``$PDGSIM_CACHE``."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from pdgsim.cli import main
from pdgsim.config.scenario import load_scenario
from pdgsim.controllers import CONTROLLERS, needs_funnel
from pdgsim.files.planfile import load_plan
from pdgsim.planning.cache import plan_key, user_cache_dir
from pdgsim.planning.prepare import FUNNEL_PLANNER_MARGINS, load_flight_scenario
from pdgsim.planning.reference import scenario_problem
from pdgsim.studies.campaign.engine import CampaignSpec, prepare
from tests.conftest import SCENARIOS

THESIS = str(SCENARIOS / "thesis.toml")
FUNNEL = str(SCENARIOS / "thesis_funnel.toml")
#: a short flight of the thesis case on the analytic plant
FAST = ["sim.sample_rate_hz=10.0", "sim.analytic_step_s=0.1"]


def _sets(items: list[str]) -> list[str]:
    return [a for s in items for a in ("--set", s)]


def test_controllers_declare_whether_they_fly_a_funnel():
    assert not needs_funnel("open-loop")
    for name in ("funnel", "funnel-mpc", "standard-mpc", "recompute"):
        assert needs_funnel(name), name
    assert set(CONTROLLERS) >= {"open-loop", "funnel", "funnel-mpc", "standard-mpc", "recompute"}


def test_funnel_planning_scenario_is_the_one_of_plan_funnel_and_of_the_thesis_funnel_file():
    """thesis.toml planned for a funnel carries the margins, hashes like thesis_funnel.toml (which
    sets the same margins explicitly) and the recompute controller's re-plan keeps them."""
    sc = load_flight_scenario(THESIS, [], funnel=True)
    for key, value in FUNNEL_PLANNER_MARGINS.items():
        assert getattr(sc.planner, key) == value
    assert plan_key(sc, True) == plan_key(load_scenario(FUNNEL), True)
    assert plan_key(load_flight_scenario(THESIS, [], funnel=False), False) != plan_key(sc, False)
    assert scenario_problem(sc).planned.speed_max == pytest.approx(19.5)  # speed margin 0.35
    # an explicit margin (0 included) is the user's
    kept = load_flight_scenario(THESIS, ["planner.speed_margin=0.0"], funnel=True)
    assert kept.planner.speed_margin == 0.0 and kept.planner.gimbal_rate_margin == 0.25
    assert load_flight_scenario(THESIS, [], funnel=False).planner.speed_margin == 0.0


@pytest.mark.parametrize("controllers, initial, funnel", [
    (("open-loop",), "thesis-entry", False),
    (("open-loop",), "funnel-entry", True),   # the draw needs the funnel
    (("open-loop", "funnel-mpc"), "thesis-entry", True),
    (("recompute",), "scenario", True),
])
def test_campaign_plans_a_funnel_only_when_flown_or_drawn_from(tmp_path, controllers, initial,
                                                              funnel):
    spec = CampaignSpec(scenario=THESIS, controllers=controllers, plants=("analytic",), runs=1,
                        out_dir=tmp_path / "c", overrides=(f'campaign.initial="{initial}"',))
    prep = prepare(spec)
    assert prep.funnels == [funnel]
    margin = FUNNEL_PLANNER_MARGINS["speed_margin"] if funnel else 0.0
    assert prep.scenarios[0].planner.speed_margin == margin


def test_open_loop_campaign_gets_no_synthesis_and_no_failure_where_no_funnel_can_be_built(
        tmp_path, capsys):
    """A [funnel] table no synthesis accepts (an unknown variant: bad input as soon as a funnel is
    made) does not matter to a campaign that flies no funnel."""
    out = tmp_path / "ol"
    argv = ["campaign", THESIS, "--controllers", "open-loop", "--plants", "analytic", "--runs",
            "2", "--out", str(out), "--quiet", "--no-figures", "--workers", "1",
            *_sets([*FAST, 'campaign.initial="thesis-entry"', 'funnel.variant="bogus"'])]
    # open loop from thesis-entry starts lands no run: the campaign ran and exits 1 for that
    # alone (README exit codes), not 2 for the [funnel] table it never used
    assert main(argv) == 1
    assert "no run landed" in capsys.readouterr().err
    plans = list(out.glob("plan-*.npz"))
    assert len(plans) == 1 and not load_plan(plans[0]).has_funnel
    # the same campaign with a funnel controller needs the synthesis: it is asked for, and fails
    argv[3] = "open-loop,funnel"
    argv[argv.index(str(out))] = str(tmp_path / "f")
    assert main(argv) == 2
    assert "funnel.variant" in capsys.readouterr().err


def test_run_without_plan_caches_by_the_planning_scenarios_hash(tmp_path, capsys, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("PDGSIM_CACHE", str(cache))
    assert user_cache_dir() == cache
    out = tmp_path / "run.mcap"
    argv = ["run", THESIS, "--controller", "open-loop", "--plant", "analytic", "--out", str(out),
            *_sets(FAST)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    key = plan_key(load_flight_scenario(THESIS, FAST, funnel=False), False)
    cached = cache / f"plan-{key}.npz"
    assert "plan: planned (SCvx)" in text and str(cached) in text
    assert cached.is_file() and not load_plan(cached).has_funnel
    stamp = cached.stat().st_mtime_ns
    # a flight key (sim.*) is not part of the planning scenario: the same plan, from the cache
    assert main([*argv, "--set", "sim.sample_rate_hz=20.0"]) == 0
    assert f"plan: from the cache, {cached}" in capsys.readouterr().out
    assert cached.stat().st_mtime_ns == stamp
    with out.open("rb") as f:
        meta = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}["run"]
    assert meta["plan_file"] == str(cached)
    # a corrupt cache file is planned again, --no-cache neither reads nor writes the cache
    cached.write_bytes(b"not a plan")
    assert main(argv) == 0
    assert "not used" in capsys.readouterr().out and load_plan(cached).converged
    (cache / "other").mkdir()
    before = sorted(p.name for p in cache.iterdir())
    assert main([*argv, "--no-cache", "--set", "planner.nodes=12"]) == 0
    assert "(not cached)" in capsys.readouterr().out
    assert sorted(p.name for p in cache.iterdir()) == before


def test_run_of_an_unknown_controller_lists_the_registry(tmp_path, capsys):
    code = main(["run", THESIS, "--controller", "pid", "--plant", "analytic", "--out",
                 str(tmp_path / "r.mcap")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "unknown controller 'pid'" in err and "funnel-mpc" in err
    assert not Path(tmp_path / "r.mcap").exists()
