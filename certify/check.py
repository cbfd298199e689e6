"""The a-posteriori check: what a set of Lyapunov matrices proves, outside the solver.

For P_i = R_i^T R_i (Cholesky), the decay rate proved over cell i towards
successor j is

    rho_ij = max_v |R_j M_iv R_i^{-1}|_2 + |R_j|_2 |R_i^{-1}|_2 |E_i|_2,

where E_i bounds, entrywise, what rounding adds to the vertices (``Cell``).
Everything is computed in mpmath at ``DIGITS`` digits from the float64 inputs
(which are exact binary numbers), so a solver's tolerance never becomes a
false certificate: a P that does not satisfy the LMIs simply proves a larger
rho, or none.  ``proved`` returns max_ij rho_ij.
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
    return max(np.linalg.norm(R[j] @ V @ Ri[i], 2) for i, verts in enumerate(cells)
               for V in verts for j in succ)


def proved(P, cells, E, transform=None) -> float:
    """The decay rate that ``P`` proves for the vertex matrices ``cells`` (inf if none).

    Parameters
    ----------
    P : list of ndarray (n, n)
        Lyapunov matrix per cell, in the coordinates ``transform`` maps to.
    cells : list of list of ndarray (n, n)
        Vertex loop matrices per cell, in the loop's own coordinates.
    E : list of ndarray (n, n)
        Entrywise rounding bound per cell, in the loop's own coordinates.
    transform : ndarray (n, n), optional
        The change of coordinates W of ``P`` (M -> W M W^-1); its inverse is
        computed in mpmath, so the transformed matrices are exactly similar to
        the loop's (to DIGITS digits).

    Returns
    -------
    float
        max over cells, vertices and successors of the proved rate; ``inf``
        when a P is not positive definite.
    """
    n = P[0].shape[0]
    W = np.eye(n) if transform is None else np.asarray(transform, float)
    with mpmath.workdps(DIGITS):
        Wm = _mpm(W)
        try:
            Wi = mpmath.inverse(Wm)
        except ZeroDivisionError:
            return float("inf")
        Wa = _mpm(np.abs(W))
        Wia = mpmath.matrix([[abs(Wi[i, j]) for j in range(n)] for i in range(n)])
        unique = {}
        R, Ri, nR, nRi = [], [], [], []
        for Pi in P:
            key = id(Pi)
            if key not in unique:
                try:
                    Ch = mpmath.cholesky(_mpm(Pi))       # P = Ch Ch^T: R = Ch^T
                except (ValueError, ZeroDivisionError):
                    return float("inf")
                Rm = Ch.T
                Rinv = mpmath.inverse(Rm)
                unique[key] = (Rm, Rinv, _spectral_norm(Rm), _spectral_norm(Rinv))
            Rm, Rinv, a, b = unique[key]
            R.append(Rm)
            Ri.append(Rinv)
            nR.append(a)
            nRi.append(b)
        succ = sorted({id(p): j for j, p in enumerate(P)}.values())
        worst = mpmath.mpf(0)
        for i, verts in enumerate(cells):
            Ei = _spectral_norm(Wa * _mpm(E[i]) * Wia)      # |W dM W^-1| <= |W| E |W^-1|
            for V in verts:
                left = Wm * _mpm(V) * Wi * Ri[i]
                for j in succ:
                    rho = _spectral_norm(R[j] * left) + nR[j] * nRi[i] * Ei
                    if rho > worst:
                        worst = rho
        return float(worst) * (1 + 1e-12)           # one last outward rounding to float
