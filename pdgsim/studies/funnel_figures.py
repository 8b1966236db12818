"""Thesis-style figures of a funnel Monte Carlo (:mod:`pdgsim.studies.funnelcheck`) as PNG.

- ``funnel_V_<tag>.png``: V(t) = ηᵀQ⁻¹η (3.44) of every run with the invariance limit V = 1
  (thesis Fig. 4.20 undisturbed, Fig. 4.33 disturbed);
- ``funnel_states_<tag>.png``: the 12 state components r, v, Θ (deg), ω against time, every run
  thin, the reference x̄(t) bold and the funnel's projection band x̄_k(t) ± sqrt(Q_kk(t)) shaded
  (Q linear between nodes; thesis Figs. 4.8-4.19 undisturbed, 4.21-4.32 disturbed).

``<tag>`` is ``<plant>_nominal`` or ``<plant>_disturbed``. Same house style as
:mod:`pdgsim.studies.figures` (plant signals C0, reference C1, light grid, 110 dpi); matplotlib with
the Agg backend: headless.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.collections import LineCollection

from pdgsim.studies.funnelcheck import FunnelMonteCarlo, funnel_band

#: Points of the reference / band curve over [t_0, t_f].
_BAND_POINTS = 400
_DPI = 110

#: (state slice, row title, component labels, unit, factor from SI) of the grid rows.
_ROWS = (
    (slice(1, 4), "position r_I", ("x", "y", "z"), "m", 1.0),
    (slice(4, 7), "velocity v_I", ("v_x", "v_y", "v_z"), "m/s", 1.0),
    (slice(7, 10), "Euler angles Θ (3-2-1)", ("φ", "θ", "ψ"), "deg", math.degrees(1.0)),
    (slice(10, 13), "angular velocity ω_B", ("ω_x", "ω_y", "ω_z"), "rad/s", 1.0),
)


def figure_tag(mc: FunnelMonteCarlo) -> str:
    """``<plant>_nominal`` or ``<plant>_disturbed``: the file-name tag of ``mc``'s figures."""
    return f"{mc.plant}_{'disturbed' if mc.disturbed else 'nominal'}"


def _what(mc: FunnelMonteCarlo) -> str:
    dist = "eq. (4.5) disturbances" if mc.disturbed else "no disturbances"
    scale = f", starts on {mc.scale:g}× entry boundary" if mc.scale else ""
    return f"{len(mc.runs)} runs, {mc.plant} plant, {dist}, funnel {mc.variant}{scale}"


def lyapunov_figure(mc: FunnelMonteCarlo, path: str | Path) -> Path:
    """V(t) of every run and the invariance limit V = 1 (thesis Figs. 4.20, 4.33).

    Parameters
    ----------
    mc : the Monte Carlo;  path : PNG file to write

    Returns
    -------
    Path written
    """
    path = Path(path)
    s = mc.summary()
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    lines = [np.column_stack([r.t, r.V]) for r in mc.runs if len(r.t)]
    ax.add_collection(LineCollection(lines, colors="C0", linewidths=0.6, alpha=0.45,
                                     label="V(t) = ηᵀQ⁻¹η, one line per run"))
    ax.axhline(1.0, color="C3", ls="--", lw=1.2, label="funnel boundary V = 1")
    ax.autoscale_view()
    ax.set_ylim(bottom=0.0, top=max(1.1, 1.05 * s.max_V) if math.isfinite(s.max_V) else 1.1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V [-]")
    ax.set_title(f"Lyapunov function V(t): {s.invariant}/{s.runs} runs with V ≤ 1 throughout, "
                 f"max V = {s.max_V:.3g}\n{_what(mc)}", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def states_figure(mc: FunnelMonteCarlo, path: str | Path) -> Path:
    """The 12 state components of every run against the reference and the funnel projection
    band x̄_k(t) ± sqrt(Q_kk(t)) (thesis Figs. 4.8-4.19, 4.21-4.32; mass omitted as there).

    Parameters
    ----------
    mc : the Monte Carlo;  path : PNG file to write

    Returns
    -------
    Path written
    """
    path = Path(path)
    plan = mc.plan
    tb = np.linspace(float(plan.t[0]), float(plan.t[-1]), _BAND_POINTS)
    x_ref, half = funnel_band(plan, mc.scenario, tb)
    fig, axes = plt.subplots(4, 3, figsize=(13.0, 11.0), sharex=True)
    for row, (sl, title, labels, unit, factor) in enumerate(_ROWS):
        for col, k in enumerate(range(sl.start, sl.stop)):
            ax = axes[row, col]
            ref = x_ref[:, k] * factor
            ax.fill_between(tb, ref - half[:, k] * factor, ref + half[:, k] * factor,
                            color="C1", alpha=0.18, lw=0, label="funnel x̄ ± √Q_kk")
            lines = [np.column_stack([r.t, r.x[:, k] * factor]) for r in mc.runs if len(r.t)]
            ax.add_collection(LineCollection(lines, colors="C0", linewidths=0.5, alpha=0.35,
                                             label="runs"))
            ax.plot(tb, ref, "C1-", lw=2.0, label="reference x̄")
            ax.plot(plan.t, plan.x[:, k] * factor, "C1.", ms=4, label="plan nodes")
            ax.autoscale_view()
            ax.set_ylabel(f"{labels[col]} [{unit}]")
            ax.set_title(f"{title}: {labels[col]}", fontsize=9)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes[0, 0].legend(loc="best", fontsize=7)
    fig.suptitle(f"State components against the reference and the funnel projection\n{_what(mc)}",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def write_funnel_figures(mc: FunnelMonteCarlo, out_dir: str | Path) -> list[Path]:
    """Write ``funnel_V_<tag>.png`` and ``funnel_states_<tag>.png`` (see the module docstring)
    into ``out_dir`` (created if needed).

    Returns
    -------
    list of Path
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tag = figure_tag(mc)
    return [lyapunov_figure(mc, out / f"funnel_V_{tag}.png"),
            states_figure(mc, out / f"funnel_states_{tag}.png")]


__all__ = ["figure_tag", "lyapunov_figure", "states_figure", "write_funnel_figures"]
