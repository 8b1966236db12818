"""Solve time per MPC step of a run log, as PNG (the MPC controllers' real-time budget).

From the ``/pdg/solver`` messages of the updates that solved (``solved`` true; written by
``funnel-mpc`` and ``standard-mpc``, :mod:`pdgsim.controllers.mpc_base`): the whole controller
update, and of it the Clarabel solve (``qp_time_s``), against time, with failed solves marked and
the time between solves (the deadline of a real-time MPC) as a line. matplotlib, Agg backend.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pdgsim.files.runlog import RunLog


def solve_time_figure(log: RunLog, out_dir: str | Path) -> Path | None:
    """Write ``solve_time.png`` into ``out_dir``; None when the run has no MPC solves.

    Returns
    -------
    Path or None
    """
    solves = [m for m in log.topic("/pdg/solver") if m.get("solved")]
    if not solves:
        return None
    t = np.array([m["t"] for m in solves], float)
    total = 1e3 * np.array([m["solve_time_s"] for m in solves], float)
    qp = 1e3 * np.array([m.get("qp_time_s", np.nan) for m in solves], float)
    failed = np.array([m.get("mpc_status") not in ("Solved", "AlmostSolved") for m in solves])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "solve_time.png"
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    ax.semilogy(t, total, "C0.-", lw=1.0, ms=4, label="controller update (model + QP)")
    ax.semilogy(t, qp, "C2.", ms=4, label="Clarabel solve")
    if failed.any():
        ax.semilogy(t[failed], total[failed], "rx", ms=7, label="failed solve")
    if len(t) > 1:
        gap = 1e3 * float(np.median(np.diff(t)))
        ax.axhline(gap, color="k", ls="--", lw=1.0, label=f"time between solves ({gap:.0f} ms)")
    controller = solves[0].get("controller", "mpc")
    ax.set_title(f"{controller}: solve time per MPC step (median {np.median(total):.1f} ms)")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("wall time [ms]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
