"""Difference dynamics with nonlinear channels, eqs. (3.39)-(3.42), for the nine channels of §4.2.1.

With η = x - x̄, ξ = u - ū (3.38) the model is

    η̇ = A(t) η + B(t) ξ + E p,    q = C η + D ξ,    p = φ(q)                 (3.40)

and each channel i selects its input q_i from (η, ξ) with (C_i, D_i) and adds its output p_i to
the rows of η̇ selected by E_i. Only E Eᵀ and [C D]ᵀ[C D] enter the LMIs (3.75)-(3.77) and the
Lipschitz estimate (3.71), so :func:`compress` replaces E by E' (13 × rank) with E' E'ᵀ = E Eᵀ and
[C D] by L (rank × 19) with Lᵀ L = [C D]ᵀ[C D]. That keeps the LMIs as small as the channels
allow (13 + rank L rows instead of 13 + n_p + n_q) without changing the conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.dynamics import NU, NX, TH, F, M, V, W

#: The nine channels of thesis §4.2.1: (name, input (``"x"`` state / ``"u"`` control, slice),
#: output rows of η̇).
CHANNELS: tuple[tuple[str, tuple[str, slice], slice], ...] = (
    ("thrust->mass", ("u", F), slice(M, M + 1)),
    ("mass->velocity", ("x", slice(M, M + 1)), V),
    ("velocity->velocity", ("x", V), V),
    ("euler->velocity", ("x", TH), V),
    ("euler->euler", ("x", TH), TH),
    ("omega->euler", ("x", W), TH),
    ("velocity->omega", ("x", V), W),
    ("euler->omega", ("x", TH), W),
    ("omega->omega", ("x", W), W),
)


@dataclass(frozen=True)
class ChannelMatrices:
    """Stacked selectors of eq. (3.41) and their compressed factors.

    Attributes
    ----------
    C : (n_q, 13), D : (n_q, 6), E : (13, n_p)
        Selector matrices of eq. (3.41).
    E_c : (13, r_e)
        E' with E' E'ᵀ = E Eᵀ (full column rank).
    L : (r_q, 19)
        L with Lᵀ L = [C D]ᵀ [C D]; q-norm ||q|| = ||L [η; ξ]||.
    """

    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    E_c: np.ndarray
    L: np.ndarray

    @property
    def L_x(self) -> np.ndarray:
        """State part of L, (r_q, 13)."""
        return self.L[:, :NX]

    @property
    def L_u(self) -> np.ndarray:
        """Control part of L, (r_q, 6)."""
        return self.L[:, NX:]


def selector_matrices(channels=CHANNELS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """C, D, E of eq. (3.41) for a channel table.

    Parameters
    ----------
    channels : sequence of (name, (kind, slice), out_slice)

    Returns
    -------
    C : (n_q, 13), D : (n_q, 6), E : (13, n_p)
    """
    c_rows, d_rows, e_cols = [], [], []
    for _name, (kind, sl), out in channels:
        eye_x, eye_u = np.eye(NX), np.eye(NU)
        if kind == "x":
            c_rows.append(eye_x[sl])
            d_rows.append(np.zeros((eye_x[sl].shape[0], NU)))
        else:
            d_rows.append(eye_u[sl])
            c_rows.append(np.zeros((eye_u[sl].shape[0], NX)))
        e_cols.append(eye_x[:, out])
    return np.vstack(c_rows), np.vstack(d_rows), np.hstack(e_cols)


def _psd_factor(G: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """F (rank × n) with Fᵀ F = G for a PSD matrix G."""
    w, v = np.linalg.eigh(G)
    keep = w > tol * max(1.0, w.max())
    return (v[:, keep] * np.sqrt(w[keep])).T


def compress(C: np.ndarray, D: np.ndarray, E: np.ndarray) -> ChannelMatrices:
    """Compressed channel factors E', L with the same E Eᵀ and [C D]ᵀ[C D] (eqs. 3.75, 3.71).

    Parameters
    ----------
    C, D, E : selector matrices of eq. (3.41)

    Returns
    -------
    ChannelMatrices
    """
    E_c = _psd_factor(E @ E.T).T
    CD = np.hstack([C, D])
    L = _psd_factor(CD.T @ CD)
    return ChannelMatrices(C=C, D=D, E=E, E_c=E_c, L=L)


def channel_matrices(channels=CHANNELS) -> ChannelMatrices:
    """The nine channels of §4.2.1 as :class:`ChannelMatrices`."""
    return compress(*selector_matrices(channels))


def nonlinear_remainder(
    f_pert: np.ndarray, f_ref: np.ndarray, A: np.ndarray, B: np.ndarray,
    eta: np.ndarray, xi: np.ndarray,
) -> np.ndarray:
    """E p = η̇ - A η - B ξ, the part of the difference dynamics (3.40) the channels must carry.

    Parameters
    ----------
    f_pert : (..., 13) f(x̄ + η, ū + ξ);  f_ref : (..., 13) f(x̄, ū) = dx̄/dt
    A : (..., 13, 13), B : (..., 13, 6) the (interpolated) Jacobians used in the LMIs
    eta : (..., 13), xi : (..., 6)

    Returns
    -------
    (..., 13)
    """
    return (f_pert - f_ref - np.einsum("...ij,...j->...i", A, eta)
            - np.einsum("...ij,...j->...i", B, xi))
