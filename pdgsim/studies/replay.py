"""Replay and comparison of run logs: attributing a miss to the plant, not the controller.

:func:`replay_run` re-flies a logged run open loop: the logged ``/pdg/control`` sequence (the
applied ``u``, or with ``commanded=True`` the commanded ``u_cmd``) is held sample by sample on
another plant, from the logged initial state (the first ``/pdg/state``), on the same time grid
(the runner's grid of the logged scenario and plan nodes), with the same eq. (4.5) disturbance
schedule and wind realisation (the generators of run i, :func:`pdgsim.runner.run_rng`, from the
logged ``seed`` and ``run_index``). Past the last logged control the last one is held (a MuJoCo
replay of an analytic run goes on to touchdown and settling). On the plant the run was flown on,
the replay reproduces the logged states: any difference on another plant is the plant's.

:func:`compare_runs` puts two logs on one time axis (the first's state samples inside both
logs' spans, the second's states linearly interpolated) and gives the state difference
Δx(t) = x_B(t) − x_A(t) per group: mass, position, velocity, Euler angles, ω.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pdgsim.controllers.base import ControlUpdate
from pdgsim.errors import BadInput
from pdgsim.files.log import RunLogger
from pdgsim.files.planfile import Plan
from pdgsim.files.runlog import RunLog, read_run
from pdgsim.metrics import run_scenario_of
from pdgsim.runner import RunResult, disturbance_for, run_metadata, run_rng, simulate
from pdgsim.simulation.plants import make_plant

#: State groups of the comparison: name → (slice of x, scale to the unit shown, unit).
GROUPS = {"mass": (slice(0, 1), 1.0, "kg"), "position": (slice(1, 4), 1.0, "m"),
          "velocity": (slice(4, 7), 1.0, "m/s"), "euler": (slice(7, 10), np.degrees(1.0), "deg"),
          "omega": (slice(10, 13), 1.0, "rad/s")}


class ReplayController:
    """Holds logged controls: at time t the control logged at the last sample ≤ t.

    Parameters
    ----------
    t_u : (K,) sample times;  u : (K, 6) controls;  x_ref, u_ref : (K, 13), (K, 6) the logged
    reference at those samples (for ``/pdg/reference``), or None
    """

    name = "replay"

    def __init__(self, t_u: np.ndarray, u: np.ndarray, x_ref: np.ndarray | None = None):
        if len(t_u) == 0:
            raise BadInput("replay: the log has no /pdg/control messages")
        self._t = np.asarray(t_u, float)
        self._u = np.asarray(u, float)
        self._x_ref = None if x_ref is None or len(x_ref) != len(t_u) else np.asarray(x_ref)

    def update(self, t: float, x: np.ndarray) -> ControlUpdate:
        start = time.perf_counter()
        k = int(np.searchsorted(self._t, t + 1e-9 * max(1.0, abs(t)), side="right") - 1)
        k = min(max(k, 0), len(self._t) - 1)
        x_ref = self._x_ref[k] if self._x_ref is not None else np.full(13, np.nan)
        return ControlUpdate(u=self._u[k].copy(), x_ref=x_ref, u_ref=self._u[k].copy(),
                             status="replay", solve_time_s=time.perf_counter() - start)


def log_plan(log: RunLog) -> Plan:
    """The reference nodes logged in the ``plan`` record, as a :class:`Plan` (no funnel)."""
    nodes = log.plan_nodes()
    if nodes is None:
        raise BadInput(f"{log.path}: no 'plan' metadata record: cannot rebuild the time grid")
    return Plan(t=nodes["t"], x=nodes["x"], u=nodes["u"], converged=True, iterations=0,
                solve_time_s=0.0, scenario=log.run.get("scenario", ""))


def _int(meta: dict[str, str], key: str, default: int = 0) -> int:
    value = meta.get(key, "")
    return int(value) if value.isdigit() else default


def replay_run(source: str | Path, plant: str, out: str | Path,
               commanded: bool = False) -> RunResult:
    """Re-fly the logged controls of ``source`` on ``plant``, logging to ``out`` (see the module
    docstring).

    Raises
    ------
    BadInput
        Not a run log, no controls, no plan record, unknown plant, or ``commanded`` on a log
        without ``u_cmd``.
    """
    log = read_run(source)
    if "scenario" not in log.run:
        raise BadInput(f"{source}: no 'run' metadata record: not a pdgsim run log")
    scenario = run_scenario_of(log)
    plan = log_plan(log)
    t_x, x = log.series("/pdg/state", "x")
    if len(t_x) == 0:
        raise BadInput(f"{source}: no /pdg/state messages")
    msgs = log.topic("/pdg/control")
    key = "u_cmd" if commanded else "u"
    if commanded and not all(key in m for m in msgs):
        raise BadInput(f"{source}: --commanded: the log has no u_cmd on /pdg/control")
    t_u = np.array([m["t"] for m in msgs], float)
    u = np.array([m[key] for m in msgs], float).reshape(-1, 6)
    refs = log.topic("/pdg/reference")
    x_ref = np.array([m["x_ref"] for m in refs], float) if refs else None
    ctrl = ReplayController(t_u, u, x_ref)
    seed, run_index = _int(log.run, "seed", scenario.seed), _int(log.run, "run_index")
    dist_rng, plant_rng = run_rng(seed, run_index)
    disturbance = disturbance_for(scenario, plan, dist_rng)
    vehicle = make_plant(plant, scenario, disturbance=disturbance, rng=plant_rng)
    meta = run_metadata(scenario, plant, "replay", run_index, plan, replay_of=str(source),
                        replay_controls=key, original_controller=log.run.get("controller", ""),
                        original_plant=log.run.get("plant", ""))
    nodes = {"t": plan.t, "x": plan.x, "u": plan.u}
    with RunLogger(out, meta, plan_nodes=nodes) as logger:
        return simulate(scenario, plan, ctrl, vehicle, logger, x0=x[0], disturbance=disturbance)


@dataclass(frozen=True)
class Comparison:
    """Δx(t) = x_B(t) − x_A(t) on A's samples in the common span."""

    t: np.ndarray
    dx: np.ndarray
    a: str
    b: str

    def norms(self, group: str) -> np.ndarray:
        """|Δ| of a group at every sample (2-norm of the group, in the group's unit)."""
        sl, scale, _ = GROUPS[group]
        return np.linalg.norm(self.dx[:, sl] * scale, axis=1)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"a": self.a, "b": self.b, "t_start": float(self.t[0]),
                               "t_end": float(self.t[-1]), "samples": len(self.t), "groups": {}}
        for name, (_, _, unit) in GROUPS.items():
            n = self.norms(name)
            i = int(np.nanargmax(n)) if np.isfinite(n).any() else 0
            out["groups"][name] = {"unit": unit, "max": float(n[i]), "t_max": float(self.t[i]),
                                   "final": float(n[-1])}
        pos = self.norms("position")
        over = np.nonzero(pos > 1.0)[0]
        out["t_position_diff_over_1m"] = float(self.t[over[0]]) if len(over) else None
        return out


def compare_runs(a: str | Path, b: str | Path) -> Comparison:
    """State difference of two run logs over their common span (see the module docstring).

    Raises
    ------
    BadInput
        A log without states, or logs whose spans do not overlap.
    """
    la, lb = read_run(a), read_run(b)
    ta, xa = la.series("/pdg/state", "x")
    tb, xb = lb.series("/pdg/state", "x")
    for path, t in ((a, ta), (b, tb)):
        if len(t) < 1:
            raise BadInput(f"{path}: no /pdg/state messages")
    # logs hold each sample once per control step; a repeated time keeps its last state
    keep_b = np.append(np.diff(tb) > 0, True)
    tb, xb = tb[keep_b], xb[keep_b]
    lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
    sel = (ta >= lo - 1e-9) & (ta <= hi + 1e-9)
    if not sel.any():
        raise BadInput(f"{a}, {b}: the runs' time spans do not overlap")
    t = ta[sel]
    xb_on_a = np.column_stack([np.interp(t, tb, xb[:, j]) for j in range(xb.shape[1])])
    return Comparison(t=t, dx=xb_on_a - xa[sel], a=str(a), b=str(b))


def comparison_figure(cmp: Comparison, out_dir: str | Path) -> Path:
    """``state_difference.png`` in ``out_dir``: Δx(t) per group, components and norms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(GROUPS), 1, figsize=(8, 11), sharex=True)
    for ax, (name, (sl, scale, unit)) in zip(axes, GROUPS.items()):
        comps = cmp.dx[:, sl] * scale
        labels = ["m"] if comps.shape[1] == 1 else ["x", "y", "z"]
        for j in range(comps.shape[1]):
            ax.plot(cmp.t, comps[:, j], lw=1, label=f"Δ{labels[j]}")
        if comps.shape[1] > 1:
            ax.plot(cmp.t, cmp.norms(name), "k", lw=1.2, label="|Δ|")
        ax.set_ylabel(f"Δ{name} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"B − A: {Path(cmp.b).name} − {Path(cmp.a).name}")
    fig.tight_layout()
    path = out / "state_difference.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def format_comparison(summary: dict[str, Any]) -> str:
    """Lines for the terminal."""
    lines = [f"A = {summary['a']}", f"B = {summary['b']}",
             (f"common span t = {summary['t_start']:.3f} .. {summary['t_end']:.3f} s "
              f"({summary['samples']} samples)")]
    for name, g in summary["groups"].items():
        lines.append(f"  |Δ{name}|: max {g['max']:.4g} {g['unit']} at t = {g['t_max']:.2f} s, "
                     f"final {g['final']:.4g} {g['unit']}")
    t1 = summary["t_position_diff_over_1m"]
    lines.append("  |Δr| > 1 m from t = " + (f"{t1:.2f} s" if t1 is not None else "never"))
    return "\n".join(lines)


__all__ = ["Comparison", "ReplayController", "compare_runs", "comparison_figure",
           "format_comparison", "log_plan", "replay_run"]
