"""Plan files (DESIGN.md "Plan file"): a reference trajectory and optionally its funnel, as .npz.

Plain arrays and strings only, loaded with ``allow_pickle=False`` so a plan received from elsewhere
can never run code.
"""

from __future__ import annotations

import dataclasses
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from guidance.dynamics import NU, NX
from pdgsim.errors import BadInput


class PlanFileError(BadInput):
    """A plan file that cannot be used; ``str(err)`` is the one-line message."""


@dataclass(frozen=True)
class Plan:
    """Reference trajectory on N nodes, and optionally a quadratic funnel around it.

    Attributes
    ----------
    t : (N,) node times, s
    x : (N, 13) reference states;  u : (N, 6) reference controls (first-order hold between nodes)
    converged, iterations, solve_time_s : SCvx outcome
    scenario : resolved scenario TOML
    Q : (N, 13, 13), Y : (N, 6, 13), K : (N, 6, 13) funnel (K_i = Y_i Q_i^-1), or None
    alpha : funnel decay rate;  gamma : (N,) Lipschitz estimates;  funnel_time_s : synthesis time
    funnel_certificate : one line on the certificate the funnel carries (validity, LMI check,
    decay condition (3.43) on the nonlinear model, their margins), or None
    funnel_decay_margin : largest V̇ + αV found on the funnel boundary (≤ 0: (3.43) holds), or None
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    converged: bool
    iterations: int
    solve_time_s: float
    scenario: str
    Q: np.ndarray | None = None
    Y: np.ndarray | None = None
    K: np.ndarray | None = None
    alpha: float | None = None
    gamma: np.ndarray | None = None
    funnel_time_s: float | None = None
    funnel_certificate: str | None = None
    funnel_decay_margin: float | None = None

    @property
    def has_funnel(self) -> bool:
        return self.Q is not None


_FUNNEL = ("Q", "Y", "K", "alpha", "gamma", "funnel_time_s", "funnel_decay_margin")


def save_plan(plan: Plan, path: str | Path) -> None:
    """Write ``plan`` to ``path`` (.npz) in the DESIGN.md layout."""
    arrays = {
        "t": np.asarray(plan.t, float),
        "x": np.asarray(plan.x, float),
        "u": np.asarray(plan.u, float),
        "converged": np.bool_(plan.converged),
        "iterations": np.int64(plan.iterations),
        "solve_time_s": np.float64(plan.solve_time_s),
        "scenario": np.str_(plan.scenario),
    }
    for name in _FUNNEL:
        value = getattr(plan, name)
        if value is not None:
            arrays[name] = np.asarray(value, float)
    if plan.funnel_certificate is not None:
        arrays["funnel_certificate"] = np.str_(plan.funnel_certificate)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def load_plan(path: str | Path) -> Plan:
    """Read and check a plan file.

    Raises
    ------
    PlanFileError
        Missing or unreadable file, missing keys, or arrays of the wrong shape.
    """
    src = str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise PlanFileError(f"{src}: no such plan file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise PlanFileError(f"{src}: not a plan file ({exc})") from None
    for key in ("t", "x", "u", "converged", "iterations", "solve_time_s", "scenario"):
        if key not in data:
            raise PlanFileError(f"{src}: {key}: missing from plan file")
    n = data["t"].shape[0] if data["t"].ndim == 1 else -1
    expected = {"t": (n,), "x": (n, NX), "u": (n, NU), "Q": (n, NX, NX), "Y": (n, NU, NX),
                "K": (n, NU, NX), "gamma": (n,)}
    for key, shape in expected.items():
        if key in data and (n < 2 or data[key].shape != shape):
            raise PlanFileError(f"{src}: {key}: expected shape {shape}, got {data[key].shape}")
    if "Q" in data and not all(k in data for k in ("Y", "K", "alpha")):
        raise PlanFileError(f"{src}: Q: funnel fields Y, K, alpha missing")
    fields = {f.name for f in dataclasses.fields(Plan)}
    kwargs = {k: v for k, v in data.items() if k in fields}
    kwargs["converged"] = bool(kwargs["converged"])
    kwargs["iterations"] = int(kwargs["iterations"])
    kwargs["solve_time_s"] = float(kwargs["solve_time_s"])
    kwargs["scenario"] = str(kwargs["scenario"])
    if "funnel_certificate" in kwargs:
        kwargs["funnel_certificate"] = str(kwargs["funnel_certificate"])
    for key in ("alpha", "funnel_time_s", "funnel_decay_margin"):
        if key in kwargs:
            kwargs[key] = float(kwargs[key])
    return Plan(**kwargs)
