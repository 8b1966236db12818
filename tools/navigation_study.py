"""Navigation study of a campaign flown with ``navigation.mode = "ekf"``: the filter's
consistency in the loop (NEES, NIS) and the estimation error at touchdown; optionally the cost
of the filter per run.

    python tools/navigation_study.py CAMPAIGN_DIR [--out DIR]
                                     [--cost N --scenario TOML --plan PLAN.npz [--set K=V ...]]

From ``CAMPAIGN_DIR/results.csv`` and each run's MCAP (``/pdg/state``, ``/pdg/estimate``, the
touchdown event):

- landed / success counts of the campaign;
- the estimation error at touchdown: the estimate of the last control sample at or before first
  ground contact against the plant state of that sample; position and velocity error norms, the
  attitude error angle |Log(C_est C_trueᵀ)|, and the largest |error| / σ over the components
  of r, v and the rotation vector (σ from ``x_std``); median and max over the runs;
- ``nees.png``: the run-averaged NEES of the whole error state (33: navigation states, IMU biases,
  scale factors, misalignments; ``nees`` of ``/pdg/estimate``) and of δr, δv, δθ alone (9:
  ``nees_nav``) against time, with the two-sided 95 % band χ²(d M)/M of the M runs averaged at
  that sample (Bar-Shalom, Li & Kirubarajan 2001, "Estimation with Applications to Tracking and
  Navigation", §5.4.2); the fraction of samples inside it;
- ``nis.png``: per sensor (altimeter, velocimeter, position fix) the NIS of every update,
  averaged in 1 s bins over all runs, with the band χ²(K d)/K of the K updates of each bin;
  the overall mean beside its band.

With ``--cost N`` it also flies ``funnel-mpc`` on ``mujoco`` (run 0 of ``--scenario`` with
``--plan``, no log) N times with ``navigation.mode = "truth"`` and N times with ``"ekf"`` and
reports the median wall and CPU seconds per run of each.

Writes ``DIR/nees.png``, ``DIR/nis.png`` and ``DIR/navigation_study.json`` and prints the numbers
as Markdown. Exit 0 when done, 2 on bad input (one line).
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from guidance.attitude import dcm_body_from_inertial
from pdgsim.errors import BadInput

#: Degrees of freedom of ``nees`` (the MEKF error state) and of ``nees_nav`` (δr, δv, δθ).
NEES_DOF = {"nees": 33, "nees_nav": 9}
#: Measurement dimension of each sensor's innovation.
SENSOR_DOF = {"altimeter": 1, "velocimeter": 3, "fix": 3}
#: Two-sided probability of the consistency bands.
BAND = 0.95


def _rotation_error(euler_est: np.ndarray, euler_true: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of C_est C_trueᵀ, both C_{B←I}(Θ) of eq. (3.2) (exact Log)."""
    R = dcm_body_from_inertial(euler_est) @ dcm_body_from_inertial(euler_true).T
    angle = float(np.arccos(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)))
    axis = 0.5 * np.array([R[1, 2] - R[2, 1], R[2, 0] - R[0, 2], R[0, 1] - R[1, 0]])
    s = np.linalg.norm(axis)
    return axis * (angle / s) if s > 1e-15 else axis


def run_figures(path: Path) -> dict[str, Any]:
    """One run's series and touchdown error from its MCAP.

    Returns
    -------
    dict
        ``t`` (M,), ``nees`` (M,), ``nees_nav`` (M,) at the control samples; ``innovations``:
        sensor → list of (t, nis); ``touchdown``: None without ground contact, else ``t``,
        ``position_m``, ``velocity_mps``, ``attitude_deg`` (error norms), ``max_sigma`` (largest
        |error| / σ over r, v, θ) and ``sample_t`` (the estimate's time).
    """
    from pdgsim.files.runlog import read_run

    log = read_run(path)
    est = log.topic("/pdg/estimate")
    if not est:
        raise BadInput(f"{path}: no /pdg/estimate (not flown with navigation.mode = \"ekf\")")
    ts, xs = log.series("/pdg/state", "x")
    out: dict[str, Any] = {
        "t": np.array([m["t"] for m in est]),
        "nees": np.array([m.get("nees", np.nan) for m in est]),
        "nees_nav": np.array([m.get("nees_nav", np.nan) for m in est]),
        "innovations": {s: [(i["t"], i["nis"]) for m in est for i in m["innovations"].get(s, [])]
                        for s in SENSOR_DOF},
        "touchdown": None,
    }
    touch = log.events("touchdown")
    if touch:
        t_td = float(touch[0]["t"])
        k = int(np.searchsorted(out["t"], t_td, side="right")) - 1
        m = est[k]
        j = int(np.searchsorted(ts, m["t"]))
        x, xe, sd = xs[j], np.asarray(m["x"]), np.asarray(m["x_std"])
        dth = _rotation_error(xe[7:10], x[7:10])
        # σ of the rotation vector: x_std holds Euler-angle σ; near upright they coincide
        ratio = np.abs(np.concatenate([xe[1:7] - x[1:7], dth])) / sd[1:10]
        out["touchdown"] = {
            "t": t_td, "sample_t": float(m["t"]),
            "position_m": float(np.linalg.norm(xe[1:4] - x[1:4])),
            "velocity_mps": float(np.linalg.norm(xe[4:7] - x[4:7])),
            "attitude_deg": float(np.degrees(np.linalg.norm(dth))),
            "max_sigma": float(ratio.max()),
        }
    return out


def campaign_rows(directory: Path) -> list[dict[str, str]]:
    """``results.csv`` of a campaign directory.

    Raises
    ------
    BadInput
        No ``results.csv`` in ``directory``.
    """
    path = directory / "results.csv"
    if not path.exists():
        raise BadInput(f"{directory}: no results.csv (not a campaign directory)")
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def nees_band(runs: list[dict[str, Any]], key: str, period: float) -> dict[str, np.ndarray]:
    """Run-averaged ``key`` at each control sample (times rounded to the sample grid; of a run's
    samples that round to the same grid point, the loop's extra sample at t_f, the first) with
    its band: ``t``, ``mean``, ``lo``, ``hi``, ``runs`` (M at each sample)."""
    sums: dict[int, list[float]] = {}
    for r in runs:
        seen: set[int] = set()
        for t, v in zip(r["t"], r[key]):
            k = round(t / period)
            if np.isfinite(v) and k not in seen:
                seen.add(k)
                sums.setdefault(k, []).append(float(v))
    ks = sorted(sums)
    M = np.array([len(sums[k]) for k in ks])
    d = NEES_DOF[key]
    a = (1.0 - BAND) / 2.0
    return {"t": np.array(ks) * period, "mean": np.array([np.mean(sums[k]) for k in ks]),
            "lo": chi2.ppf(a, d * M) / M, "hi": chi2.ppf(1.0 - a, d * M) / M, "runs": M}


def nis_bins(runs: list[dict[str, Any]], sensor: str, width: float = 1.0) -> dict[str, Any]:
    """NIS of ``sensor`` over all runs in time bins of ``width`` s: bin centres, means, bands,
    counts, and the overall mean with its band."""
    pairs = np.array([p for r in runs for p in r["innovations"][sensor]]).reshape(-1, 2)
    d, a = SENSOR_DOF[sensor], (1.0 - BAND) / 2.0
    if len(pairs) == 0:
        return {"K": 0}
    idx = np.floor(pairs[:, 0] / width).astype(int)
    bins = np.unique(idx)
    K = np.array([np.sum(idx == b) for b in bins])
    K_all = len(pairs)
    return {"t": (bins + 0.5) * width,
            "mean": np.array([pairs[idx == b, 1].mean() for b in bins]),
            "lo": chi2.ppf(a, d * K) / K, "hi": chi2.ppf(1.0 - a, d * K) / K, "count": K,
            "K": K_all, "overall": float(pairs[:, 1].mean()),
            "overall_band": [float(chi2.ppf(a, d * K_all) / K_all),
                             float(chi2.ppf(1.0 - a, d * K_all) / K_all)]}


def write_figures(out: Path, nees: dict[str, dict], nis: dict[str, dict],
                  t_touchdown: float | None) -> None:
    """``nees.png`` and ``nis.png`` (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for ax, key, title in ((axes[0], "nees", "whole error state (33)"),
                           (axes[1], "nees_nav", "navigation states δr, δv, δθ (9)")):
        b = nees[key]
        ax.fill_between(b["t"], b["lo"], b["hi"], color="tab:green", alpha=0.25,
                        label=f"{BAND:.0%} χ² band of the run average")
        ax.plot(b["t"], b["mean"], color="tab:blue", lw=1.2,
                label=f"NEES averaged over runs (M = {int(b['runs'].max())})")
        ax.axhline(NEES_DOF[key], color="k", lw=0.6, ls=":")
        if t_touchdown is not None:
            ax.axvline(t_touchdown, color="tab:red", lw=0.8, ls="--",
                       label="median touchdown")
        ax.set_ylabel("NEES")
        ax.set_title(f"NEES, {title}")
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("t, s")
    fig.tight_layout()
    fig.savefig(out / "nees.png", dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(len(SENSOR_DOF), 1, figsize=(9, 8), sharex=True)
    for ax, (sensor, d) in zip(axes, SENSOR_DOF.items()):
        b = nis[sensor]
        if not b["K"]:
            ax.set_title(f"{sensor}: no updates")
            continue
        ax.fill_between(b["t"], b["lo"], b["hi"], color="tab:green", alpha=0.25, step="mid",
                        label=f"{BAND:.0%} χ² band of each 1 s bin")
        ax.plot(b["t"], b["mean"], "o-", ms=3, color="tab:blue", label="NIS, bin mean")
        ax.axhline(d, color="k", lw=0.6, ls=":")
        lo, hi = b["overall_band"]
        ax.set_title(f"NIS, {sensor} (d = {d}): mean {b['overall']:.3f} over {b['K']} updates, "
                     f"band [{lo:.3f}, {hi:.3f}]")
        ax.set_ylabel("NIS")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    fig.savefig(out / "nis.png", dpi=120)
    plt.close(fig)


def cost(scenario_path: str, plan_path: str, overrides: list[str], n: int) -> dict[str, Any]:
    """Median wall and CPU seconds per run of funnel-mpc on mujoco, truth and ekf navigation."""
    from pdgsim.config.scenario import load_scenario
    from pdgsim.files.planfile import load_plan
    from pdgsim.flight.builder import run_scenario

    plan = load_plan(plan_path)
    out: dict[str, Any] = {}
    for mode in ("truth", "ekf"):
        sc = load_scenario(scenario_path, [*overrides, f'navigation.mode="{mode}"'])
        wall, cpu = [], []
        for _ in range(n):
            w0, c0 = time.perf_counter(), time.process_time()
            res = run_scenario(sc, plan, "funnel-mpc", "mujoco", None)
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        out[mode] = {"wall_s": statistics.median(wall), "cpu_s": statistics.median(cpu),
                     "samples": res.samples, "runs": n}
    out["ekf_over_truth_cpu"] = out["ekf"]["cpu_s"] / out["truth"]["cpu_s"]
    return out


def _summary(values: list[float]) -> dict[str, float]:
    return {"median": float(np.median(values)), "max": float(np.max(values))}


def study(directory: Path, out: Path) -> dict[str, Any]:
    """The figures and numbers of a campaign (module docstring)."""
    rows = campaign_rows(directory)
    runs = [run_figures(directory / r["mcap"]) for r in rows]
    td = [r["touchdown"] for r in runs if r["touchdown"] is not None]
    period = float(np.median(np.diff(runs[0]["t"])))
    nees = {key: nees_band(runs, key, period) for key in NEES_DOF}
    nis = {s: nis_bins(runs, s) for s in SENSOR_DOF}
    t_td = float(np.median([d["t"] for d in td])) if td else None
    out.mkdir(parents=True, exist_ok=True)
    write_figures(out, nees, nis, t_td)
    inside = {}
    for key, b in nees.items():
        flying = b["t"] <= (t_td if t_td is not None else np.inf)
        full = b["runs"] == len(runs)
        sel = flying & full
        inside[key] = {
            "fraction_in_band": float(np.mean((b["mean"][sel] >= b["lo"][sel])
                                              & (b["mean"][sel] <= b["hi"][sel]))),
            "time_mean": float(b["mean"][sel].mean()), "dof": NEES_DOF[key],
            "band_of_time_mean": [
                float(chi2.ppf((1 - BAND) / 2, NEES_DOF[key] * len(runs)) / len(runs)),
                float(chi2.ppf(1 - (1 - BAND) / 2, NEES_DOF[key] * len(runs)) / len(runs))],
            "samples": int(sel.sum())}
    return {
        "campaign": directory.name, "runs": len(rows),
        "landed": sum(r.get("landed", r["success"]) == "true" for r in rows),
        "success": sum(r["success"] == "true" for r in rows),
        "touchdown": {"runs": len(td),
                      **{k: _summary([d[k] for d in td])
                         for k in ("position_m", "velocity_mps", "attitude_deg", "max_sigma")},
                      "within_3_sigma": sum(d["max_sigma"] <= 3.0 for d in td)},
        "nees": inside,
        "nis": {s: {"mean": b.get("overall"), "band": b.get("overall_band"), "updates": b["K"]}
                for s, b in nis.items()},
    }


def markdown(res: dict[str, Any]) -> str:
    """The numbers as Markdown lines."""
    td = res["touchdown"]
    lines = [f"- runs {res['runs']}: landed {res['landed']}, success {res['success']}",
             (f"- estimation error at touchdown ({td['runs']} runs), median / max: position "
             f"{td['position_m']['median']:.2f} / {td['position_m']['max']:.2f} m, velocity "
             f"{td['velocity_mps']['median']:.3f} / {td['velocity_mps']['max']:.3f} m/s, "
             f"attitude {td['attitude_deg']['median']:.3f} / {td['attitude_deg']['max']:.3f} deg;"
             f" largest |error|/σ over r, v, θ {td['max_sigma']['median']:.2f} / "
             f"{td['max_sigma']['max']:.2f} ({td['within_3_sigma']} of {td['runs']} within 3σ)")]
    for v in res["nees"].values():
        lo, hi = v["band_of_time_mean"]
        lines.append(f"- NEES ({v['dof']} dof) until touchdown: run average inside its 95 % "
                     f"band at {v['fraction_in_band']:.0%} of {v['samples']} samples; time mean "
                     f"{v['time_mean']:.2f} (one sample's band [{lo:.2f}, {hi:.2f}])")
    for s, v in res["nis"].items():
        if v["updates"]:
            lines.append(f"- NIS {s}: mean {v['mean']:.3f} over {v['updates']} updates, 95 % "
                         f"band [{v['band'][0]:.3f}, {v['band'][1]:.3f}]")
    if "cost" in res:
        c = res["cost"]
        lines.append(f"- cost per run (funnel-mpc on mujoco, median of {c['truth']['runs']}): "
                     f"truth {c['truth']['wall_s']:.2f} s wall / {c['truth']['cpu_s']:.2f} s CPU,"
                     f" ekf {c['ekf']['wall_s']:.2f} s wall / {c['ekf']['cpu_s']:.2f} s CPU "
                     f"(×{c['ekf_over_truth_cpu']:.2f} CPU)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", type=Path, help="campaign directory flown with ekf navigation")
    ap.add_argument("--out", type=Path, default=Path("docs/navigation"))
    ap.add_argument("--cost", type=int, default=0, help="runs per mode of the cost measurement")
    ap.add_argument("--scenario", help="scenario of the cost measurement")
    ap.add_argument("--plan", help="plan file of the cost measurement")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    try:
        if args.cost and not (args.scenario and args.plan):
            raise BadInput("--cost: needs --scenario and --plan")
        res = study(args.campaign, args.out)
        if args.cost:
            res["cost"] = cost(args.scenario, args.plan, args.overrides, args.cost)
    except BadInput as exc:
        print(f"navigation_study: {exc}", file=sys.stderr)
        return 2
    (args.out / "navigation_study.json").write_text(json.dumps(res, indent=2) + "\n")
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
