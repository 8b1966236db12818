"""Plan files and first-order hold: the file contract of DESIGN.md and eq. (3.24)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from guidance.foh import foh
from pdgsim.files.planfile import Plan, PlanFileError, load_plan, save_plan


def _plan(n: int = 5, funnel: bool = False) -> Plan:
    rng = np.random.default_rng(0)
    extra = {}
    if funnel:
        q = np.stack([np.eye(13) * (i + 1) for i in range(n)])
        y = rng.normal(size=(n, 6, 13))
        extra = dict(Q=q, Y=y, K=y @ np.linalg.inv(q), alpha=0.05, gamma=np.zeros(n),
                     funnel_time_s=1.5)
    return Plan(t=np.linspace(0, 10, n), x=rng.normal(size=(n, 13)), u=rng.normal(size=(n, 6)),
                converged=True, iterations=6, solve_time_s=0.1, scenario="seed = 0\n", **extra)


@pytest.mark.parametrize("funnel", [False, True])
def test_plan_round_trip(tmp_path: Path, funnel: bool) -> None:
    plan = _plan(funnel=funnel)
    save_plan(plan, tmp_path / "p.npz")
    back = load_plan(tmp_path / "p.npz")
    assert back.has_funnel == funnel and back.converged and back.iterations == 6
    np.testing.assert_array_equal(back.x, plan.x)
    if funnel:
        np.testing.assert_array_equal(back.K, plan.K)
        assert back.alpha == 0.05
    with np.load(tmp_path / "p.npz", allow_pickle=False) as z:  # plain arrays only
        assert z["scenario"].dtype.kind == "U"


def test_bad_plan_files(tmp_path: Path) -> None:
    with pytest.raises(PlanFileError, match="no such plan file"):
        load_plan(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(PlanFileError, match="not a plan file"):
        load_plan(tmp_path / "junk.npz")
    np.savez(tmp_path / "short.npz", t=np.zeros(3))
    with pytest.raises(PlanFileError, match="missing"):
        load_plan(tmp_path / "short.npz")
    p = _plan()
    np.savez(tmp_path / "shape.npz", t=p.t, x=p.x[:, :12], u=p.u, converged=True, iterations=1,
             solve_time_s=0.0, scenario="")
    with pytest.raises(PlanFileError, match="x: expected shape"):
        load_plan(tmp_path / "shape.npz")


def test_foh_is_linear_between_nodes_and_exact_at_nodes() -> None:
    t = np.array([0.0, 1.0, 3.0])
    v = np.array([[0.0, 1.0], [2.0, 1.0], [6.0, -1.0]])
    np.testing.assert_allclose(foh(t, v, t), v)
    np.testing.assert_allclose(foh(t, v, 2.0), [4.0, 0.0])
    np.testing.assert_allclose(foh(t, v, [0.5, 10.0, -1.0]), [[1.0, 1.0], [6.0, -1.0], [0.0, 1.0]])
    m = np.stack([np.eye(2), 3 * np.eye(2), np.eye(2)])
    np.testing.assert_allclose(foh(t, m, 0.5), 2 * np.eye(2))
