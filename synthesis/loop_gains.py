"""Switched gains of a whole loop: the gain reads some of the loop's states, every cell its own.

``switched`` synthesises state feedback on the plant's augmented state; a real loop has
more (the estimator's states) and the gain reads those, not the plant's.  Here the loop of
a cell is affine in its gain,

    z+ = (A_v - b_v L_i S) z      (every vertex v of cell i's enclosure),

with S the rows of the states the gain reads, and the decay rho is proved for every
switching of the cells by Daafouz & Bernussou's slack LMIs

    [[rho^2 (G_i + G_i^T - Q_i), (A_v G_i - b_v Y_i S)^T], [A_v G_i - b_v Y_i S, Q_j]] >= 0,

linear once G_i has no entry in the rows S and the other states' columns: then
S G_i = G_i[S, S] S and L_i = Y_i G_i[S, S]^-1.  That structure is a restriction; in
coordinates where the states outside S are errors (estimate minus plant: ``certify.retune``)
it costs little, since there the nominal loop is block-triangular.  The Lyapunov matrices
Q are shared by ``groups`` runs of neighbouring cells (one: a common function), and a
vertex may belong to a *family* (a plant of a box: it does not switch to another) with
Lyapunov matrices of its own and, if asked, a rate of its own (the nominal plant held to
its speed while the others are searched).

Nothing here is trusted: the caller's certificate proves the gains again outside the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.errors import NcsgsValueError

from .sdp import SDP, T as transpose, bmat
from .switched import KAPPA, RHO_MAX, fastest


@dataclass
class LoopGains:
    """The gains of every cell and the rates of their search."""

    L: np.ndarray          # (cells, len(S))
    rho: float             # the rate the gains were solved for
    rho_best: float        # the fastest feasible rate found


def _vertex(v):
    """(A, b, family) of a vertex given as (A, b) (family 0) or (A, b, family)."""
    return (v[0], v[1], 0) if len(v) == 2 else (v[0], v[1], int(v[2]))


def _checked(cells, reads, scale):
    if not cells or any(not c for c in cells):
        raise NcsgsValueError("cells must each have at least one vertex (A, b)")
    n = np.asarray(cells[0][0][0]).shape[0]
    reads = [int(i) for i in reads]
    if not reads or len(set(reads)) != len(reads) or min(reads) < 0 or max(reads) >= n:
        raise NcsgsValueError(f"reads must be distinct state indices in [0, {n}), got {reads}")
    w = np.ones(n) if scale is None else np.asarray(scale, float)
    if w.shape != (n,) or np.any(w <= 0) or not np.all(np.isfinite(w)):
        raise NcsgsValueError(f"scale must be {n} positive numbers, got {scale!r}")
    return n, reads, w


def lmis(cells, reads, rho, scale=None, groups=1, rates=None):
    """The SDP of the LMIs (module docstring) at ``rho`` and a function of its solution giving
    every cell's gain (acting on the plain states ``reads``).

    Parameters
    ----------
    cells : list of list of (A (n, n), b (n,)[, family])
        Each cell's vertices; a family (int, default 0) has Lyapunov matrices of its own.
    reads : sequence of int
        S: the states the gain reads.
    rho : float
    scale : (n,) array, optional
        Positive weights w: the LMIs are posed in the coordinates diag(w) z.
    groups : int
        Lyapunov matrices of a family over the cells (a divisor of their number).
    rates : dict, optional
        {family: rate}: families held to a rate of their own instead of ``rho``.
    """
    n, reads, w = _checked(cells, reads, scale)
    N = len(cells)
    if groups < 1 or N % groups:
        raise NcsgsValueError(f"groups must divide the {N} cells, got {groups}")
    rates = dict(rates or {})
    families = sorted({_vertex(v)[2] for c in cells for v in c})
    bad = {f: r for f, r in rates.items() if f not in families or not 0.0 < r < 1.0}
    if bad:
        raise NcsgsValueError(f"rates must give families of the vertices rates in (0, 1), "
                              f"got {bad}")
    others = [i for i in range(n) if i not in reads]
    free = np.ones((n, n), bool)
    free[np.ix_(reads, others)] = False
    free = np.flatnonzero(free.ravel())
    sdp = SDP()
    Q = {f: [sdp.symmetric(n) for _ in range(groups)] for f in families}
    G, Y = [], []
    for _ in range(N):
        g = sdp.matrix(1, len(free))

        def build(x, g=g):
            v = g(x)[..., 0, :]
            out = np.zeros(v.shape[:-1] + (n * n,))
            out[..., free] = v
            return out.reshape(v.shape[:-1] + (n, n))
        G.append((build, g))
        Y.append(sdp.matrix(1, len(reads)))
    S = np.eye(n)[reads]
    W, Wi = np.diag(w), np.diag(1.0 / w)
    eye = np.eye(n)
    for q in (q for f in families for q in Q[f]):
        sdp.lmi(lambda x, q=q: q(x) - eye, [q])
        sdp.lmi(lambda x, q=q: KAPPA * eye - q(x), [q])
    for i, cell in enumerate(cells):
        (Gi, gi), Yi = G[i], Y[i]
        for v in cell:
            A, b, f = _vertex(v)
            Qi, r2 = Q[f][i * groups // N], rates.get(f, rho) ** 2
            As, bs = W @ np.asarray(A, float) @ Wi, W @ np.asarray(b, float)
            for Qj in Q[f]:
                def F(x, As=As, bs=bs, Gi=Gi, Yi=Yi, Qi=Qi, Qj=Qj, r2=r2):
                    Gx = Gi(x)
                    AG = As @ Gx - bs[:, None] * (Yi(x) @ S)
                    return bmat([[r2 * (Gx + transpose(Gx) - Qi(x)), transpose(AG)],
                                 [AG, Qj(x)]])
                sdp.lmi(F, [Qi, gi, Yi] + ([] if Qj is Qi else [Qj]))

    def gains(x):
        out = []
        for (Gi, _), Yi in zip(G, Y):
            Gs = Gi(x)[np.ix_(reads, reads)]
            out.append(np.linalg.solve(Gs.T, Yi(x).ravel()) * w[reads])
        return np.array(out)
    return sdp, gains


def synthesise(cells, reads, *, floor, scale=None, groups=1, rates=None,
               margin=0.01) -> LoopGains | None:
    """The fastest certifiable decay's gains (+ ``margin``), or None (none up to
    ``switched.RHO_MAX``).

    Parameters
    ----------
    cells, reads, scale, groups, rates
        As ``lmis``' (the families of ``rates`` keep their rates; the others' is searched).
    floor : float
        The fastest decay looked for, in (0, 1).
    margin : float
        The gains are solved this much slower than the fastest decay found (their analytic
        centre is then away from the boundary).

    Returns
    -------
    LoopGains or None
    """
    if not 0.0 < floor < 1.0:
        raise NcsgsValueError(f"floor must be in (0, 1), got {floor!r}")
    best = fastest(lambda r: lmis(cells, reads, r, scale, groups, rates)[0].feasible(), floor)
    if best is None:
        return None
    for rho in (min(best + margin, RHO_MAX), best):
        sdp, gains = lmis(cells, reads, rho, scale, groups, rates)
        x = sdp.solve()
        if x is not None:
            return LoopGains(gains(x), rho, best)
    return None


__all__ = ["LoopGains", "lmis", "synthesise"]
