"""Polytopes {η : A η ≤ b} and the maximal positively invariant (MPI) set of η⁺ = A_cl η.

The MPI set of the autonomous system η⁺ = A_cl η under the constraint set X = {H η ≤ h} is
(Gilbert & Tan 1991)

    O_∞ = {η : H A_clᵏ η ≤ h, k = 0, 1, 2, ...},

the set of states whose whole trajectory stays in X. With A_cl asymptotically stable, X bounded
and 0 in its interior, O_∞ is *finitely determined*: there is a k* with O_∞ = O_k*, and k* is
found by the test "every row of H A_cl^{k+1} is redundant in O_k", one linear programme per row
(max (H A_cl^{k+1})_j η over O_k ≤ h_j). This is the set the thesis computes with MPT3 for the
standard-MPC terminal constraint x_N - x̄_N ∈ X_N, eq. (3.88).

Linear programmes go through scipy's HiGHS (``scipy.optimize.linprog(method="highs")``). They are
batched: the q support-function LPs max c_jᵀη s.t. G η ≤ g over one polytope are one block-diagonal
LP (the sum of the objectives separates, so its optimum is every block at its own optimum), which
costs one ``linprog`` call instead of q (a call costs ≈ 10 ms of overhead on the loaded 2-core
machine even for a 5 × 2 LP).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

#: Blocks per batched LP. A simplex iteration of a block LP costs in proportion to its total
#: size, so batches much larger than this gain nothing over the per-call overhead they save.
_BATCH = 64
#: Relative size below which LP coefficients are set to zero. HiGHS ignores matrix entries below
#: 1e-9 (``small_matrix_value``) but not cost entries, so a round-off-sized cost on a variable whose
#: column it dropped would make a bounded LP "unbounded".
_SMALL = 1e-9


def _clean(a: np.ndarray) -> np.ndarray:
    """``a`` with entries below _SMALL × (the largest of their row) set to zero."""
    a = np.array(a, float)
    big = np.abs(a).max(axis=-1, keepdims=True)
    a[np.abs(a) < _SMALL * big] = 0.0
    return a


@dataclass(frozen=True)
class Polytope:
    """The polyhedron {η : A η ≤ b}.

    Attributes
    ----------
    A : ndarray, shape (m, n)
    b : ndarray, shape (m,)
    """

    A: np.ndarray
    b: np.ndarray

    def __post_init__(self) -> None:
        a = np.atleast_2d(np.asarray(self.A, float))
        b = np.atleast_1d(np.asarray(self.b, float))
        if a.shape[0] != b.shape[0]:
            raise ValueError(f"Polytope: A has {a.shape[0]} rows, b has {b.shape[0]}")
        object.__setattr__(self, "A", a)
        object.__setattr__(self, "b", b)

    @property
    def dim(self) -> int:
        """Dimension n of the space."""
        return self.A.shape[1]

    @property
    def n_facets(self) -> int:
        """Number of rows m (the facets once redundant rows are removed)."""
        return self.A.shape[0]

    def contains(self, x: np.ndarray, tol: float = 1e-9) -> np.ndarray | bool:
        """Whether the point(s) ``x`` (shape (n,) or (p, n)) satisfy A x ≤ b + tol."""
        x = np.asarray(x, float)
        ok = np.all(x @ self.A.T <= self.b + tol, axis=-1)
        return bool(ok) if x.ndim == 1 else ok

    def intersect(self, other: Polytope) -> Polytope:
        """The intersection (rows stacked, nothing removed)."""
        return Polytope(np.vstack([self.A, other.A]), np.concatenate([self.b, other.b]))

    def normalized(self) -> Polytope:
        """The same set with unit-norm rows (zero rows dropped if 0 ≤ b, kept otherwise)."""
        norms = np.linalg.norm(self.A, axis=1)
        zero = norms <= 1e-300
        keep = ~zero | (self.b < 0.0)  # an infeasible 0 ≤ b < 0 row is kept: the set is empty
        scale = np.where(zero, 1.0, norms)[keep]
        return Polytope(self.A[keep] / scale[:, None], self.b[keep] / scale)


@dataclass(frozen=True)
class InvariantSet:
    """Outcome of :func:`maximal_invariant_set`.

    Attributes
    ----------
    polytope : Polytope
        O_k* without redundant rows (or the last O_k if not converged); rows are unit-norm in
        the scaled coordinates of :func:`maximal_invariant_set`.
    iterations : int
        k*: the largest power of A_cl whose rows define the set (0: X itself is invariant).
    converged : bool
        True when the finite-determination test passed within ``max_iterations``.
    solve_time_s : float
        Wall time of the computation, s.
    lps : int
        Number of support-function LPs of the iteration (bounding box and finite-determination
        tests; the redundancy removal of X and of the result is not counted).
    """

    polytope: Polytope
    iterations: int
    converged: bool
    solve_time_s: float
    lps: int = 0


class EmptyPolytope(ValueError):
    """The polytope has no point (an LP was infeasible)."""


def support(p: Polytope, directions: np.ndarray, caps: np.ndarray | None = None
            ) -> np.ndarray:
    """Support function h_P(c) = max {cᵀη : η ∈ P} for every row c of ``directions``.

    The rows are solved as block-diagonal HiGHS LPs of up to ``_BATCH`` blocks (module docstring).

    Parameters
    ----------
    p : Polytope
    directions : ndarray, shape (q, n)
    caps : ndarray, shape (q,), optional
        Each LP also gets cᵀη ≤ cap, so it stays bounded; a value equal to its cap means "at
        least cap" (use it when only the comparison with a threshold below the cap matters).
        Without caps an unbounded direction returns +inf.

    Returns
    -------
    ndarray, shape (q,)

    Raises
    ------
    EmptyPolytope
        When ``p`` is empty.
    """
    c = np.atleast_2d(np.asarray(directions, float))
    cap = None if caps is None else np.asarray(caps, float)
    return _max_blocks(p.A, p.b, c, cap, None)


def _max_blocks(a: np.ndarray, b: np.ndarray, c: np.ndarray, caps: np.ndarray | None,
                relax: np.ndarray | None) -> np.ndarray:
    """max cⱼᵀη s.t. a η ≤ b (row ``relax[j]`` loosened by 1), cⱼᵀη ≤ capⱼ, for every j.

    Batches of ``_BATCH`` blocks, one HiGHS call each; a batch HiGHS fails on (it sometimes calls
    a big bounded block LP "unbounded") is solved block by block.
    """
    a, c = _clean(a), _clean(c)
    q, n = c.shape
    m = a.shape[0]
    out = np.empty(q)
    for lo in range(0, q, _BATCH):
        j = np.arange(lo, min(q, lo + _BATCH))
        k = j.size
        mat = sp.kron(sp.identity(k, format="csr"), sp.csr_matrix(a), format="csr")
        rhs = np.tile(b, k)
        if relax is not None:
            rhs[np.arange(k) * m + relax[j]] += 1.0
        if caps is not None:
            mat = sp.vstack([mat, sp.block_diag([sp.csr_matrix(ci) for ci in c[j]])], format="csr")
            rhs = np.concatenate([rhs, caps[j]])
        res = linprog(-c[j].ravel(), A_ub=mat, b_ub=rhs, bounds=(None, None), method="highs")
        if res.status == 0:
            out[j] = np.einsum("qn,qn->q", c[j], res.x.reshape(k, n))
        elif res.status == 2:
            raise EmptyPolytope("the polytope is empty (infeasible LP)")
        elif k > 1:
            out[j] = [_max_blocks(a, b, c[i:i + 1], None if caps is None else caps[i:i + 1],
                                  None if relax is None else relax[i:i + 1])[0] for i in j]
        elif res.status == 3:
            out[j] = np.inf
        else:
            raise RuntimeError(f"HiGHS failed on a support LP: {res.message}")
    return out


def bounding_box(p: Polytope) -> tuple[np.ndarray, np.ndarray]:
    """The smallest box [lo, hi] containing ``p`` (2n LPs in one batch; ±inf if unbounded)."""
    n = p.dim
    eye = np.eye(n)
    s = support(p, np.vstack([eye, -eye]))
    return -s[n:], s[:n]


def _box_support(c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """max cᵀη over the box [lo, hi] for every row c (an upper bound of the support of a subset)."""
    with np.errstate(invalid="ignore"):  # 0 * inf
        val = np.where(c > 0, c * hi, 0.0) + np.where(c < 0, c * lo, 0.0)
    return np.nan_to_num(val, nan=0.0).sum(axis=1)


def _implied(p: Polytope, c: np.ndarray, d: np.ndarray, tol: float,
             box: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, int]:
    """Which rows cᵀη ≤ d are implied by ``p`` (support ≤ d + tol), and the LPs solved.

    Rows implied by a box containing ``p`` are decided without an LP.
    """
    implied = np.zeros(c.shape[0], bool)
    if box is not None:
        implied = _box_support(c, *box) <= d + tol
    todo = np.flatnonzero(~implied)
    if todo.size:
        implied[todo] = support(p, c[todo], caps=d[todo] + 1.0) <= d[todo] + tol
    return implied, int(todo.size)


def _dedupe(p: Polytope, decimals: int = 12) -> Polytope:
    """Unit-norm rows with one row per direction (the smallest b); zero rows dropped."""
    p = p.normalized()
    if p.n_facets == 0:
        return p
    key = np.round(p.A, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    b = np.full(first.size, np.inf)
    np.minimum.at(b, inverse.ravel(), p.b)
    return Polytope(p.A[first], b)


def remove_redundant(p: Polytope, tol: float = 1e-9) -> Polytope:
    """The same polytope without redundant rows (rows are made unit-norm first).

    Row i is redundant when max {a_iᵀη : the other rows} ≤ b_i + tol. Steps:

    1. unit-norm rows, zero rows dropped, duplicate directions merged (smallest b);
    2. every row is tested against all the others at once (batched LPs): a row that is *not*
       implied is a facet and is kept;
    3. the rows found implied are tested against the facets only: those implied are dropped
       together; the few left (rows that imply each other, e.g. near-duplicates) are decided one
       at a time against everything not yet dropped.

    Parameters
    ----------
    p : Polytope
    tol : float
        Redundancy tolerance on the unit-norm rows (a distance in the units of η).

    Returns
    -------
    Polytope
        Unit-norm rows, each one a facet (within ``tol``).

    Raises
    ------
    EmptyPolytope
        When ``p`` is empty.
    """
    p = _dedupe(p)
    m = p.n_facets
    if m <= 1:
        return p
    # each row against all the others (row i relaxed by 1 is its own cap)
    facet = _max_blocks(p.A, p.b, p.A, None, np.arange(m)) > p.b + tol
    cand = np.flatnonzero(~facet)
    if cand.size == 0:
        return p
    keep = np.ones(m, bool)
    kept = Polytope(p.A[facet], p.b[facet])
    implied = np.zeros(cand.size, bool)
    if kept.n_facets:
        implied, _ = _implied(kept, p.A[cand], p.b[cand], tol)
    keep[cand[implied]] = False
    for i in cand[~implied]:  # mutually implying rows: one at a time
        others = keep.copy()
        others[i] = False
        rest_p = Polytope(p.A[others], p.b[others])
        if _implied(rest_p, p.A[i:i + 1], p.b[i:i + 1], tol)[0][0]:
            keep[i] = False
    return Polytope(p.A[keep], p.b[keep])


def is_subset(inner: Polytope, outer: Polytope, tol: float = 1e-9) -> bool:
    """Whether ``inner`` ⊆ ``outer``: max over ``inner`` of every row of ``outer`` ≤ its bound."""
    h = support(inner, outer.A)
    return bool(np.all(h <= outer.b + tol * np.maximum(1.0, np.abs(outer.b))))


def invariance_violation(p: Polytope, a_cl: np.ndarray) -> np.ndarray:
    """max_{η ∈ P} a_iᵀ A_cl η − b_i for every row i of ``p`` (all ≤ 0: A_cl P ⊆ P)."""
    return support(p, p.A @ np.asarray(a_cl, float)) - p.b


def is_invariant(p: Polytope, a_cl: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether η ∈ P ⇒ A_cl η ∈ P (positive invariance), one support LP per facet."""
    return bool(np.all(invariance_violation(p, a_cl) <= tol * np.maximum(1.0, np.abs(p.b))))


def maximal_invariant_set(
    a_cl: np.ndarray,
    constraints: Polytope,
    *,
    max_iterations: int = 200,
    tol: float = 1e-9,
    scale: bool = True,
) -> InvariantSet:
    """The maximal positively invariant set O_∞ of η⁺ = A_cl η in ``constraints`` (Gilbert–Tan).

    O_0 = X = ``constraints`` (redundant rows removed); O_{k+1} = O_k ∩ {H A_cl^{k+1} η ≤ h},
    where only the rows of H A_cl^{k+1} not implied by O_k are added; the iteration stops at the
    first k with every new row implied (then O_k = O_∞, k* = k). This is the terminal set X_N of
    the standard MPC, eq. (3.88), when A_cl = A_N + B_N K_N.

    Finite determination needs A_cl asymptotically stable and X bounded with 0 in its interior;
    otherwise the iteration may run to ``max_iterations`` (or stop when O_k becomes numerically
    flat) and return ``converged = False`` with the last O_k (an outer approximation of O_∞, not
    invariant). With an unstable A_cl and a bounded X, O_∞ lies in the stable subspace and has
    no interior.

    Parameters
    ----------
    a_cl : ndarray, shape (n, n)
        Closed-loop matrix.
    constraints : Polytope
        X = {H η ≤ h}.
    max_iterations : int
        Largest k tried.
    tol : float
        Redundancy tolerance, absolute on unit-norm rows in the (scaled) coordinates.
    scale : bool
        Work in ζ = D⁻¹η, D = diag of the half-widths of X's bounding box (bounded coordinates
        only), so that mixed units (kg, m, rad) do not spoil ``tol``; the rows returned are
        unit-norm in ζ, i.e. rows of the ζ-polytope times D⁻¹.

    Returns
    -------
    InvariantSet
    """
    t0 = time.perf_counter()
    a_cl = np.asarray(a_cl, float)
    x_set = remove_redundant(constraints, tol)
    box = bounding_box(x_set)  # O_k ⊆ X: rows implied by X's box are implied by O_k
    lps = 2 * x_set.dim
    d = np.ones(a_cl.shape[0])
    if scale:
        half = np.maximum(box[1], -box[0])
        d = np.where(np.isfinite(half) & (half > 0.0), half, 1.0)
        a_cl = a_cl * d[None, :] / d[:, None]  # D⁻¹ A_cl D
        x_set = Polytope(x_set.A * d[None, :], x_set.b).normalized()
        box = (box[0] / d, box[1] / d)
    h_rows, h = x_set.A, x_set.b
    g_rows, g = h_rows, h
    rows = h_rows
    converged = False
    k = 0
    while k < max_iterations:
        rows = rows @ a_cl  # H A_cl^{k+1}
        norm = np.maximum(np.linalg.norm(rows, axis=1), 1e-300)
        cand, bound = rows / norm[:, None], h / norm  # unit-norm rows: tol is a distance
        try:
            implied, n_lp = _implied(Polytope(g_rows, g), cand, bound, tol, box)
        except EmptyPolytope:  # numerically flat O_k (A_cl not stable): give up, say so
            break
        lps += n_lp
        if np.all(implied):
            converged = True
            break
        g_rows = np.vstack([g_rows, cand[~implied]])
        g = np.concatenate([g, bound[~implied]])
        k += 1
    try:
        result = remove_redundant(Polytope(g_rows, g), tol)
    except EmptyPolytope:
        result, converged = Polytope(g_rows, g), False
    result = Polytope(result.A / d[None, :], result.b)  # back to η
    return InvariantSet(polytope=result, iterations=k, converged=converged,
                        solve_time_s=time.perf_counter() - t0, lps=lps)
