"""The a-posteriori check: what a set of Lyapunov matrices proves, outside the solver.

For P_i = R_i^T R_i (Cholesky), the decay rate proved over cell i towards
successor j is

    rho_ij = max_v |R_j M_iv R_i^{-1}|_2 + sum_ab (E_i)_ab |R_j e_a|_2 |e_b^T R_i^{-1}|_2,

where E_i bounds, entrywise, what rounding adds to the vertices (``Cell``):
a perturbation sum_ab d_ab e_a e_b^T with |d_ab| <= (E_i)_ab moves the norm by
at most the second term (each entry is a rank-one term).
The factorisations are computed in mpmath at ``DIGITS`` digits from the
float64 inputs (exact binary numbers), the norms in float64 with rigorous
bounds on every rounding, so a solver's tolerance never becomes a false
certificate: a P that does not satisfy the LMIs simply proves a larger rho,
or none.  ``proved`` returns max_ij rho_ij.
"""

from __future__ import annotations

import mpmath
import numpy as np

DIGITS = 34


def _mpm(A):
    return mpmath.matrix([[mpmath.mpf(float(x)) for x in row] for row in np.asarray(A)])


def _spectral_norm(X):
    """|X|_2 = sqrt(lambda_max(X^T X)) in mpmath (symmetric eigensolver)."""
    G = X.T * X
    ev = mpmath.eigsy(G, eigvals_only=True)
    return mpmath.sqrt(max(max(ev), mpmath.mpf(0)))


def estimate(P, cells) -> float:
    """The same maximum in float64 (no guarantee: for choosing among candidates)."""
    R = [np.linalg.cholesky(p).T for p in P]
    Ri = [np.linalg.inv(r) for r in R]
    succ = sorted({id(p): j for j, p in enumerate(P)}.values())
    X = np.array([R[j] @ V @ Ri[i] for i, verts in enumerate(cells) for V in verts
                  for j in succ])
    return float(np.max(np.linalg.norm(X, 2, axis=(-2, -1))))


#: unit roundoff of float64
U = 2.0 ** -53


def _gamma(k):
    return k * U / (1 - k * U)


def proved(P, cells, E, transform=None, successors=None) -> float:
    """The decay rate that ``P`` proves for the vertex matrices ``cells`` (inf if none).

    The Cholesky factors R_i of the P_i and their inverses are computed in
    mpmath, then rounded to float64 with a bound on that rounding; every
    norm |R_j M R_i^-1| is then evaluated in float64 with the standard bounds
    of floating-point matrix products (|fl(ABC) - ABC| <= gamma_2n |A| |B| |C|)
    and of the SVD's largest singular value (backward stable: relative error
    below 100 n u), so that the result bounds the exact value from above.

    Parameters
    ----------
    P : list of ndarray (n, n)
        Lyapunov matrix per cell, in the coordinates ``transform`` maps to.
    cells : list of list of ndarray (n, n)
        Vertex loop matrices per cell, in the loop's own coordinates.
    E : list of ndarray (n, n)
        Entrywise rounding bound per cell, in the loop's own coordinates.
    transform : ndarray (n, n), optional
        The change of coordinates W of ``P`` (its factors are R W).
    successors : list of sequences of int, optional
        The cells that may follow each cell (default: every cell).

    Returns
    -------
    float
        max over cells, vertices and successors of the proved rate; ``inf``
        when a P is not positive definite.
    """
    n = P[0].shape[0]
    W = np.eye(n) if transform is None else np.asarray(transform, float)
    factors = {}
    with mpmath.workdps(DIGITS):
        Wm = _mpm(W)
        for Pi in P:
            if id(Pi) in factors:
                continue
            try:
                Ch = mpmath.cholesky(_mpm(Pi))       # P = Ch Ch^T: R = Ch^T
            except (ValueError, ZeroDivisionError):
                return float("inf")
            Rm = Ch.T * Wm                           # the factor in the loop's coordinates
            Rinv = mpmath.inverse(Rm)
            Rf = np.array(Rm.tolist(), dtype=float)
            Rif = np.array(Rinv.tolist(), dtype=float)
            # column norms |R e_a| and row norms |e_b^T R^-1|, rounded up
            col = np.array([float(mpmath.norm(Rm[:, a])) for a in range(n)]) * (1 + 4 * U)
            row = np.array([float(mpmath.norm(Rinv[b, :])) for b in range(n)]) * (1 + 4 * U)
            factors[id(Pi)] = (Rf, Rif, col, row)
    # |R - Rf| <= U |Rf| and |R^-1 - Rif| <= U |Rif| (rounding to nearest), products of three
    rel = (2 * U + _gamma(2 * n)) * (1 + 8 * U) * 1.01
    every = sorted({id(p): j for j, p in enumerate(P)}.values())
    worst = 0.0
    for i, verts in enumerate(cells):
        Rf_i, Rif_i, _, row_i = factors[id(P[i])]
        succ = every if successors is None else successors[i]
        for V in verts:
            right = V @ Rif_i
            right_abs = np.abs(V) @ np.abs(Rif_i)
            for j in succ:
                Rf_j, _, col_j, _ = factors[id(P[j])]
                X = Rf_j @ right
                err = rel * np.linalg.norm(np.abs(Rf_j) @ right_abs, "fro")
                sigma = np.linalg.norm(X, 2) * (1 + 100 * n * U)
                pert = float(col_j @ E[i] @ row_i) * (1 + 4 * n * U)
                worst = max(worst, sigma + err + pert)
    return worst * (1 + 1e-12)
