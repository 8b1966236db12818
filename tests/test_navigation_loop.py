"""Navigation in the loop (``navigation.mode = "ekf"``): the plants' true acceleration, the truth
mode unchanged, the controllers flying on the estimate, ``/pdg/estimate`` and determinism.

The fast tests fly the hand-made plan of tests/test_runner.py open loop, where the control does
not depend on the state: an ekf run then has exactly the truth run's states and controls (the
navigation never touches the plant or the other random streams). The slow ones fly funnel-MPC on
MuJoCo on the N = 5 funnel of ``small_case`` and, for the truth mode, compare a run of this code
with one of the code before the navigation was in the loop (``git archive`` of :data:`BEFORE`).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from guidance.attitude import dcm_body_from_inertial
from guidance.dynamics import dynamics
from guidance.params import model_params
from pdgsim.config.scenario import Scenario, load_scenario
from pdgsim.evaluation.run_metrics import run_metrics
from pdgsim.files.log import schema_for
from pdgsim.files.planfile import save_plan
from pdgsim.files.runlog import read_run
from pdgsim.flight.builder import disturbance_for, navigator_for, run_scenario
from pdgsim.flight.randomness import initial_rng, navigation_rng, run_rng
from pdgsim.simulation.plants import make_plant
from tests.conftest import ROOT, SCENARIOS
from tests.test_runner import hand_plan

#: main before the navigation was put in the loop (issue 23 item 2).
BEFORE = "6f3167d"
EKF = 'navigation.mode="ekf"'


def _ekf(scenario: Scenario) -> Scenario:
    nav = dataclasses.replace(scenario.section("navigation"), mode="ekf")
    return dataclasses.replace(scenario, extra={**scenario.extra, "navigation": nav})


@pytest.fixture(scope="module")
def thesis() -> Scenario:
    return load_scenario(SCENARIOS / "thesis.toml")


# -- the plants' acceleration ---------------------------------------------------------------

@pytest.mark.parametrize("name", ["analytic", "mujoco"])
def test_plant_acceleration_is_the_velocity_derivative_and_reading_it_changes_nothing(
        thesis, name):
    """At every 50 Hz sample of a held control (thrust ramp with lateral and torque components,
    the (4.5) disturbances on), :meth:`Plant.acceleration` is the left limit of v̇_I: it agrees
    with the mean acceleration (v_k − v_{k−1})/T of the interval before to within its change over
    one interval, exactly the analytic model there; and a plant whose acceleration is read at
    every sample flies bit for bit as one that is not read."""
    sc = dataclasses.replace(thesis, disturbance=dataclasses.replace(thesis.disturbance,
                                                                     enabled=True))
    plan = hand_plan(sc)
    sched = disturbance_for(sc, plan, run_rng(sc.seed, 0)[0])
    p = model_params(sc.vehicle, sc.environment)

    def fly(probe: bool) -> tuple[np.ndarray, np.ndarray]:
        plant = make_plant(name, sc, disturbance=sched, rng=np.random.default_rng(0))
        plant.reset(sc.initial_state(), 0.0)
        xs, acc = [plant.state()], []
        for k in range(150):
            u = plan.u[0] + (plan.u[-1] - plan.u[0]) * k / 500.0
            plant.step(u, 0.02)
            if probe:
                acc.append(plant.acceleration())
                if name == "analytic":
                    x = plant.state()
                    np.testing.assert_allclose(
                        acc[-1], dynamics(x, u, p, sched(0.02 * (k + 1) - 1e-9))[4:7],
                        rtol=1e-12)
            xs.append(plant.state())
        return np.array(xs), np.array(acc)

    quiet, _ = fly(False)
    probed, acc = fly(True)
    np.testing.assert_array_equal(quiet, probed)
    mean = np.diff(probed[:, 4:7], axis=0) / 0.02  # over [t_{k-1}, t_k]
    change = np.abs(np.diff(acc, axis=0)).max()
    assert np.abs(acc[1:] - mean[1:]).max() <= 2.0 * change + 1e-6
    assert np.all(acc[:, 2] + 9.81 > 5.0)  # the thrust's share, gravity included


# -- truth mode unchanged --------------------------------------------------------------------

def test_truth_mode_has_no_navigator_and_the_navigation_stream_is_its_own(thesis):
    assert thesis.section("navigation").mode == "truth"
    assert navigator_for(thesis, 0) is None
    assert navigator_for(_ekf(thesis), 0) is not None
    # the other streams of run i are what they were, drawn from or not
    seed, i = 4, 7
    before = (run_rng(seed, i)[0].random(3), run_rng(seed, i)[1].random(3),
              initial_rng(seed, i).random(3))
    navigation_rng(seed, i).random(100)
    after = (run_rng(seed, i)[0].random(3), run_rng(seed, i)[1].random(3),
             initial_rng(seed, i).random(3))
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)
    nav = navigation_rng(seed, i).random(3)
    assert not any(np.array_equal(nav, a) for a in before)


@pytest.mark.parametrize("name", ["analytic", "mujoco"])
def test_open_loop_ekf_run_flies_the_truth_run_and_logs_the_estimate(thesis, tmp_path, name):
    """Open loop (the control ignores the state): the ekf run's /pdg/state and /pdg/control are
    the truth run's, bit for bit, with (4.5) disturbances on; it has a schema-valid
    /pdg/estimate at every control sample, which differs from the state by the filter's error."""
    sc = dataclasses.replace(thesis, disturbance=dataclasses.replace(thesis.disturbance,
                                                                     enabled=True))
    plan = hand_plan(sc, t_f=4.0, n=5)
    logs = {}
    for mode, s in (("truth", sc), ("ekf", _ekf(sc))):
        run_scenario(s, plan, "open-loop", name, tmp_path / f"{mode}.mcap")
        logs[mode] = read_run(tmp_path / f"{mode}.mcap")
    truth, ekf = logs["truth"], logs["ekf"]
    for topic in ("/pdg/state", "/pdg/control"):
        assert truth.topic(topic) == ekf.topic(topic), topic
    assert "/pdg/estimate" not in truth.messages
    est = ekf.topic("/pdg/estimate")
    assert [m["t"] for m in est] == [m["t"] for m in ekf.topic("/pdg/control")]
    schema = schema_for("/pdg/estimate")[1]
    for m in est:
        jsonschema.validate(m, schema)
    assert len(est[0]["P_diag"]) == 33 and len(est[-1]["x_std"]) == 13
    sensors = {s for m in est for s in m["innovations"]}
    assert sensors == {"altimeter", "velocimeter", "fix"}
    _, x = ekf.series("/pdg/state", "x")
    _, xe = ekf.series("/pdg/estimate", "x")
    err = xe - x[: len(xe)]
    assert 0.0 < np.abs(err[:, 1:4]).max() < 15.0  # the initial 3 m (1σ) fix-class error


# -- the controllers on the estimate ---------------------------------------------------------

def _attitude_error(euler_a: np.ndarray, euler_b: np.ndarray) -> np.ndarray:
    """Rotation vector (body, rad) of C_a C_bᵀ (small angles: the skew part)."""
    R = dcm_body_from_inertial(euler_a) @ dcm_body_from_inertial(euler_b).T
    return 0.5 * np.array([R[1, 2] - R[2, 1], R[2, 0] - R[0, 2], R[0, 1] - R[1, 0]])


@pytest.mark.slow
def test_ekf_funnel_mpc_on_mujoco_lands_on_the_estimate_deterministically(small_case, tmp_path):
    """Funnel-MPC on MuJoCo flying on the MEKF estimate lands (criterion and the touchdown
    envelope); /pdg/estimate is schema-valid at every control sample; at touchdown the estimate's
    position, velocity and attitude errors lie within 3σ of its x_std; a second flight of the same
    run is identical and another run index is not (its first estimate, taken from 0.2 s flights
    open loop on the analytic plant: the first estimate is the start state and run i's navigation
    stream only, as the run 0 one of them shows)."""
    scenario, plan, _ = small_case
    sc = _ekf(scenario)
    out = [tmp_path / f"ekf{k}.mcap" for k in range(2)]
    res = run_scenario(sc, plan, "funnel-mpc", "mujoco", out[0])
    run_scenario(sc, plan, "funnel-mpc", "mujoco", out[1])
    short = [tmp_path / f"short{i}.mcap" for i in range(2)]
    for i, path in enumerate(short):
        run_scenario(sc, hand_plan(sc, t_f=0.2, n=2), "open-loop", "analytic", path, run_index=i)
    log = read_run(out[0])
    m = run_metrics(log)
    td = res.touchdown
    assert m["success"], m["final_errors"]
    assert td is not None and td["contact"] == "foot" and td["upright"]
    assert td["vertical_speed"] <= 3.0 and td["horizontal_speed"] <= 1.2 and td["tilt_deg"] <= 5.0
    est = log.topic("/pdg/estimate")
    assert len(est) == len(log.topic("/pdg/control"))
    schema = schema_for("/pdg/estimate")[1]
    for msg in est:
        jsonschema.validate(msg, schema)
    # the estimate at the last sample before touchdown against the plant state there
    ts, xs = log.series("/pdg/state", "x")
    te, xe = log.series("/pdg/estimate", "x")
    _, sd = log.series("/pdg/estimate", "x_std")
    k = int(np.searchsorted(te, td["t"])) - 1
    x = xs[int(np.searchsorted(ts, te[k]))]
    assert ts[int(np.searchsorted(ts, te[k]))] == te[k]
    err = xe[k] - x
    assert np.all(np.abs(err[1:7]) <= 3.0 * sd[k, 1:7]), (err[1:7], sd[k, 1:7])
    dth = _attitude_error(xe[k, 7:10], x[7:10])
    assert np.all(np.abs(dth) <= 3.0 * sd[k, 7:10] + 1e-6), (dth, sd[k, 7:10])
    # determinism: the same run again is the same; another run index is not
    again = read_run(out[1])
    for topic in ("/pdg/state", "/pdg/control", "/pdg/estimate"):
        assert log.topic(topic) == again.topic(topic), topic
    first = [read_run(path).topic("/pdg/estimate")[0] for path in short]
    assert first[0] == est[0]  # the short flight's first estimate is the full flight's
    assert first[1]["x"] != est[0]["x"]


@pytest.mark.slow
def test_truth_mode_flies_bit_for_bit_as_before_the_navigation_loop(small_case, tmp_path):
    """The same ``pdgsim run`` of funnel-MPC on MuJoCo (thesis_funnel.toml at N = 5, the (4.5)
    disturbances on) with this code and with the code of :data:`BEFORE`: identical /pdg/state and
    /pdg/control. The plan file given to the old code has its scenario without the
    ``[navigation]`` section (which that code does not know: resolved TOML is the same
    otherwise)."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the code before cannot be extracted")
    _, plan, _ = small_case
    old = tmp_path / "before"
    old.mkdir()
    archive = tmp_path / "before.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), BEFORE], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(old, filter="data")
    text = plan.scenario
    old_plan = dataclasses.replace(plan, scenario=text[: text.index("\n[navigation]\n")] + "\n")
    save_plan(plan, tmp_path / "new.npz")
    save_plan(old_plan, tmp_path / "old.npz")
    args = ["run", str(SCENARIOS / "thesis_funnel.toml"), "--controller", "funnel-mpc",
            "--plant", "mujoco", "--set", "planner.nodes=5", "--set", "planner.substeps=16",
            "--set", "disturbance.enabled=true"]
    for code, plan_file, out in ((ROOT, "new.npz", "new.mcap"), (old, "old.npz", "old.mcap")):
        env = {**os.environ, "PYTHONPATH": str(code), "MPLBACKEND": "Agg"}
        done = subprocess.run([sys.executable, "-m", "pdgsim", *args, "--plan",
                               str(tmp_path / plan_file), "--out", str(tmp_path / out)],
                              env=env, cwd=code, capture_output=True, text=True, check=False)
        assert done.returncode in (0, 1), done.stderr  # flown (landed or not), no bad input
    new, before = read_run(tmp_path / "new.mcap"), read_run(tmp_path / "old.mcap")
    assert new.run["version"] and Path(new.path).exists()
    for topic in ("/pdg/state", "/pdg/control"):
        assert len(new.topic(topic)) > 500
        assert new.topic(topic) == before.topic(topic), topic
    assert "/pdg/estimate" not in new.messages
