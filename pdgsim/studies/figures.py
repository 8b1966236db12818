"""Thesis-style figures of a run log as PNG (thesis Figs. 4.1-4.6 and their closed-loop kin).

Each figure plots the logged plant signal (solid) against the reference (dashed) and the plan's
nodes (dots): position, velocity, Euler angles and ω (Figs. 4.1-4.4), the X-Z and Y-Z side views
with the vehicle axis and thrust vectors (Figs. 4.5-4.6), mass, controls, and V(t) when a funnel
was flown. matplotlib with the Agg backend: headless.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from guidance.attitude import dcm_body_from_inertial
from pdgsim.files.runlog import RunLog

_AXES = ("x", "y", "z")


def _components(
    path: Path, title: str, t: np.ndarray, y: np.ndarray, t_ref: np.ndarray | None,
    y_ref: np.ndarray | None, nodes: tuple[np.ndarray, np.ndarray] | None, labels: list[str],
    unit: str,
) -> Path:
    n = y.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 1.9 * n + 0.6), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, y[:, i], "C0-", lw=1.5, label="plant")
        if t_ref is not None and y_ref is not None and len(t_ref):
            ax.plot(t_ref, y_ref[:, i], "C1--", lw=1.2, label="reference")
        if nodes is not None:
            ax.plot(nodes[0], nodes[1][:, i], "C1.", ms=5, label="plan nodes")
        ax.set_ylabel(f"{labels[i]} [{unit}]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_title(title)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _side_view(path: Path, log: RunLog, horizontal: int, title: str) -> Path:
    t, x = log.series("/pdg/state", "x")
    _, u = log.series("/pdg/control", "u")
    nodes = log.plan_nodes()
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    ax.plot(x[:, 1 + horizontal], x[:, 3], "C0-", lw=1.5, label="plant")
    if nodes is not None:
        ax.plot(nodes["x"][:, 1 + horizontal], nodes["x"][:, 3], "C1.--", lw=1.0, ms=5,
                label="plan")
    span = max(np.ptp(x[:, 3]), np.ptp(x[:, 1 + horizontal]), 1.0)
    step = max(1, len(t) // 25)
    k = np.arange(0, min(len(x), len(u)), step)
    if len(k):
        c_ib = np.swapaxes(dcm_body_from_inertial(x[k, 7:10]), -1, -2)
        up = c_ib[..., :, 2]  # z_B in I
        thrust = np.einsum("kij,kj->ki", c_ib, u[k, :3])
        fmax = max(float(np.linalg.norm(thrust, axis=1).max()), 1.0)
        scale = 0.06 * span
        px, pz = x[k, 1 + horizontal], x[k, 3]
        ax.quiver(px, pz, up[:, horizontal] * scale, up[:, 2] * scale, color="C2",
                  angles="xy", scale_units="xy", scale=1.0, width=0.003, label="upright z_B")
        ax.quiver(px, pz, -thrust[:, horizontal] / fmax * scale, -thrust[:, 2] / fmax * scale,
                  color="C3", angles="xy", scale_units="xy", scale=1.0, width=0.003,
                  label="thrust (plume)")
    ax.set_xlabel(f"{_AXES[horizontal]} [m]")
    ax.set_ylabel("z [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(log: RunLog, out_dir: str | Path) -> list[Path]:
    """Write the run's figures as PNG files into ``out_dir`` (created if needed).

    Returns
    -------
    list of Path
        position, velocity, euler, omega (thesis Figs. 4.1-4.4), side_xz, side_yz (4.5, 4.6),
        mass, thrust, torque, and funnel_V when the run has ``/pdg/funnel``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t, x = log.series("/pdg/state", "x")
    if len(t) == 0:
        return []
    ref = log.topic("/pdg/reference")
    t_ref = np.array([m["t"] for m in ref], float) if ref else None
    x_ref = np.array([m["x_ref"] for m in ref], float) if ref else None
    u_ref = np.array([m["u_ref"] for m in ref], float) if ref else None
    nodes = log.plan_nodes()

    def node_cols(sl: slice, scale: float = 1.0, key: str = "x"):
        return None if nodes is None else (nodes["t"], nodes[key][:, sl] * scale)

    def ref_cols(arr: np.ndarray | None, sl: slice, scale: float = 1.0):
        return None if arr is None else arr[:, sl] * scale

    deg = float(np.degrees(1.0))
    files = [
        _components(out / "position.png", "Position r_I", t, x[:, 1:4], t_ref,
                    ref_cols(x_ref, slice(1, 4)), node_cols(slice(1, 4)), list(_AXES), "m"),
        _components(out / "velocity.png", "Velocity v_I", t, x[:, 4:7], t_ref,
                    ref_cols(x_ref, slice(4, 7)), node_cols(slice(4, 7)), list(_AXES), "m/s"),
        _components(out / "euler.png", "Euler angles (3-2-1)", t, x[:, 7:10] * deg, t_ref,
                    ref_cols(x_ref, slice(7, 10), deg), node_cols(slice(7, 10), deg),
                    ["φ", "θ", "ψ"], "deg"),
        _components(out / "omega.png", "Angular velocity ω_B", t, x[:, 10:13], t_ref,
                    ref_cols(x_ref, slice(10, 13)), node_cols(slice(10, 13)),
                    ["ω_x", "ω_y", "ω_z"], "rad/s"),
        _side_view(out / "side_xz.png", log, 0, "Trajectory, X-Z view"),
        _side_view(out / "side_yz.png", log, 1, "Trajectory, Y-Z view"),
        _components(out / "mass.png", "Mass", t, x[:, 0:1], t_ref, ref_cols(x_ref, slice(0, 1)),
                    node_cols(slice(0, 1)), ["m"], "kg"),
    ]
    t_u, u = log.series("/pdg/control", "u")
    if len(t_u):
        files.append(_components(out / "thrust.png", "Thrust F_B (applied)", t_u, u[:, 0:3],
                                 t_ref, ref_cols(u_ref, slice(0, 3)),
                                 node_cols(slice(0, 3), key="u"), ["F_x", "F_y", "F_z"], "N"))
        files.append(_components(out / "torque.png", "RCS torque τ_B (applied)", t_u, u[:, 3:6],
                                 t_ref, ref_cols(u_ref, slice(3, 6)),
                                 node_cols(slice(3, 6), key="u"), ["τ_x", "τ_y", "τ_z"], "N m"))
    funnel = log.topic("/pdg/funnel")
    if funnel:
        tv = np.array([m["t"] for m in funnel], float)
        v = np.array([[m["V"]] for m in funnel], float)
        fig_path = out / "funnel_V.png"
        fig, ax = plt.subplots(figsize=(7.0, 3.0))
        ax.plot(tv, v[:, 0], "C0-", label="V(t) = ηᵀQ⁻¹η")
        ax.axhline(1.0, color="C3", ls="--", label="funnel boundary")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("V")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.tight_layout()
        fig.savefig(fig_path, dpi=110)
        plt.close(fig)
        files.append(fig_path)
    return files
