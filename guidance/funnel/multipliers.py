"""Local multiplier structures for the nonlinear channels: the choice of M in eqs. (3.49)-(3.54).

The thesis fixes one multiplier for all channels, M_γ = diag(γ² I, -I) of eq. (3.67): with
p = φ(q) stacked over the nine channels of §4.2.1 it bounds ||p|| ≤ γ ||q||. That one bound
charges every input of q (the thrust deviation most of all) with a perturbation that may enter
every output row. A block-diagonal multiplier is an equally valid choice of M (the S-procedure
(3.52) holds for each block with its own λ), and it keeps the nonlinearity where the channel
table puts it:

    ||p_o|| ≤ γ_o ||q_o||,   p_o = the remainder on the rows of output group o,
                             q_o = the inputs of the channels feeding o,

with output groups m, v, Θ, ω (the channels with the same output rows of §4.2.1, merged) and
input groups F, m, v, Θ, ω (:data:`OUTPUT_GROUPS`). By Young's inequality, 2 aᵀ p_o ≤ μ_o ||a_o||² + γ_o² ||q_o||² / μ_o,
so the Lyapunov condition (3.53) holds when (in Q-coordinates, ν_o = 1/λ_o)

    F - Q̇ + Σ_o ν_o E_o E_oᵀ + Σ_g c_g G_gᵀ G_g ⪯ 0,   c_g = Σ_{o ∋ g} γ_o² / ν_o,

with G_g = L_g [Q; Y] the rows of input group g. :mod:`guidance.funnel.lmi` writes this as one
LMI of the same order as (3.75) after the Schur complement, [·, γ̄ Gᵀ; γ̄ G, -diag(τ_g I)] ⪯ 0
with γ̄_g = max_{o ∋ g} γ_o (:func:`gamma_scales`; it keeps τ_g of the size of ν_o), and the
convex coupling τ_g Σ_o ρ_og²/ν_o ≤ 1, ρ_og = γ_o/γ̄_g, as rotated cones ρ_og² τ_g² ≤ s_og ν_o,
Σ_o s_og ≤ τ_g.

:func:`single_multiplier` is the thesis form (3.67) in the same structure (one output group E',
one input group L, the compressed channel factors of :mod:`guidance.funnel.channels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.dynamics import NU, NX, TH, F, M, V, W
from guidance.funnel.channels import ChannelMatrices, channel_matrices

#: Accepted values of ``FunnelSettings.multipliers``.
MULTIPLIER_KINDS = ("channels", "single")


@dataclass(frozen=True)
class Multipliers:
    """Output groups (E_o), input groups (L_g) and which inputs feed which outputs.

    Attributes
    ----------
    outputs : names of the output groups;  E : (13, k_o) per output group
    inputs : names of the input groups;  L : (n_g, 13 + n_u) per input group, acting on [η; ξ]
    pairs : (o, g) for every input group g feeding output group o
    """

    outputs: tuple[str, ...]
    E: tuple[np.ndarray, ...]
    inputs: tuple[str, ...]
    L: tuple[np.ndarray, ...]
    pairs: tuple[tuple[int, int], ...]

    @property
    def L_all(self) -> np.ndarray:
        """The input rows of every group stacked, (Σ n_g, 13 + n_u)."""
        return np.vstack(self.L)

    @property
    def input_rows(self) -> np.ndarray:
        """Input group of each row of :attr:`L_all`."""
        return np.concatenate([np.full(Lg.shape[0], g) for g, Lg in enumerate(self.L)])

    def feeding(self, o: int) -> list[int]:
        """Input groups feeding output group ``o``."""
        return [g for oo, g in self.pairs if oo == o]

    def restricted(self, input_mask: np.ndarray) -> Multipliers:
        """The same structure on the active inputs only (columns 13 + i for ``input_mask[i]``)."""
        keep = np.concatenate([np.ones(NX, bool), np.asarray(input_mask, bool)])
        return Multipliers(self.outputs, self.E, self.inputs,
                           tuple(Lg[:, keep] for Lg in self.L), self.pairs)


#: Output groups of the channel table of §4.2.1 (channels with the same output rows merged) and
#: the input groups bounding each. The remainder of v̇ = C(Θ) F / m + ... is bilinear in (Θ, F)
#: and (m, F), so the thrust deviation is an input of the velocity group as well (the thesis
#: multiplier (3.67) has it in its one q through the thrust→mass channel).
OUTPUT_GROUPS: tuple[tuple[str, slice, tuple[str, ...]], ...] = (
    ("mass", slice(M, M + 1), ("thrust",)),
    ("velocity", V, ("thrust", "mass", "velocity", "euler")),
    ("euler", TH, ("euler", "omega")),
    ("omega", W, ("velocity", "euler", "omega")),
)
#: Input groups: name → (``"x"`` state / ``"u"`` control, slice).
INPUT_GROUPS: dict[str, tuple[str, slice]] = {
    "thrust": ("u", F), "mass": ("x", slice(M, M + 1)), "velocity": ("x", V),
    "euler": ("x", TH), "omega": ("x", W),
}


def channel_multipliers(outputs=OUTPUT_GROUPS, inputs=INPUT_GROUPS) -> Multipliers:
    """One multiplier per output group of the channel table (the block-diagonal M)."""
    names_in = tuple(inputs)
    eye = np.eye(NX + NU)
    L = tuple(eye[(NX if kind == "u" else 0) + sl.start:(NX if kind == "u" else 0) + sl.stop]
              for kind, sl in inputs.values())
    E = tuple(np.eye(NX)[:, sl] for _name, sl, _feeds in outputs)
    pairs = tuple((o, names_in.index(g)) for o, (_n, _sl, feeds) in enumerate(outputs)
                  for g in feeds)
    return Multipliers(tuple(name for name, _sl, _f in outputs), E, names_in, L, pairs)


def single_multiplier(ch: ChannelMatrices | None = None) -> Multipliers:
    """The thesis multiplier M_γ (3.67): one γ for all nine channels (compressed factors)."""
    ch = channel_matrices() if ch is None else ch
    return Multipliers(("all",), (ch.E_c,), ("all",), (ch.L,), ((0, 0),))


def make_multipliers(kind: str) -> Multipliers:
    """:func:`channel_multipliers` (``"channels"``) or :func:`single_multiplier` (``"single"``)."""
    if kind == "channels":
        return channel_multipliers()
    if kind == "single":
        return single_multiplier()
    raise ValueError(f"unknown multiplier structure {kind!r} (expected one of "
                     f"{', '.join(MULTIPLIER_KINDS)})")


def group_ratios(r_hat: np.ndarray, z_hat: np.ndarray,
                 mult: Multipliers) -> tuple[np.ndarray, np.ndarray]:
    """Γ*_o(η) = ||E_o⁺ r|| / ||q_o|| per output group: the closed form of (3.73) per block.

    Parameters
    ----------
    r_hat : (M, 13) scaled remainder of (3.40);  z_hat : (M, 13 + n_u) scaled [η; ξ]
    mult : multiplier structure (restricted to the active inputs)

    Returns
    -------
    ratios : (M, n_o);  v : (M,) norm of the remainder no output group carries (virtual control)
    """
    qn2 = np.stack([np.sum((z_hat @ Lg.T) ** 2, axis=1) for Lg in mult.L], axis=1)  # (M, n_g)
    ratios = np.empty((r_hat.shape[0], len(mult.E)))
    carried = np.zeros_like(r_hat)
    for o, Eo in enumerate(mult.E):
        po = r_hat @ np.linalg.pinv(Eo).T
        carried += po @ Eo.T
        qo = np.sqrt(qn2[:, mult.feeding(o)].sum(axis=1))
        ratios[:, o] = np.linalg.norm(po, axis=1) / np.maximum(qo, 1e-300)
    return ratios, np.linalg.norm(r_hat - carried, axis=1)


def gamma_scales(gamma_nodes: np.ndarray, mult: Multipliers) -> tuple[np.ndarray, np.ndarray]:
    """Interval scales of the LMI and the coupling cones from node estimates γ_o,i.

    γ_o,j = max(γ_o,i, γ_o,i+1) on interval j (the sampling of node i covers the half intervals
    beside it), γ̄_g,j = max_{o ∋ g} γ_o,j and ρ_og,j = γ_o,j / γ̄_g,j (0 where γ̄ = 0).

    Parameters
    ----------
    gamma_nodes : (N, n_o)
    mult : multiplier structure

    Returns
    -------
    gbar : (N-1, n_g);  rho : (N-1, n_pairs)
    """
    g = np.asarray(gamma_nodes, float).reshape(np.shape(gamma_nodes)[0], -1)
    gj = np.maximum(g[:-1], g[1:])
    po = np.array([o for o, _ in mult.pairs])
    pg = np.array([gg for _, gg in mult.pairs])
    gbar = np.zeros((gj.shape[0], len(mult.L)))
    for k in range(len(mult.pairs)):
        gbar[:, pg[k]] = np.maximum(gbar[:, pg[k]], gj[:, po[k]])
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(gbar[:, pg] > 0, gj[:, po] / gbar[:, pg], 0.0)
    return gbar, rho
