"""Gains that no delay schedule can destabilise: switched state feedback over cells of tau.

The state feedback of the time-varying design, on its augmented model (4.16)

    xi = [x1, x2, u(k-1), x_a],   xi+ = A(tau) xi + B(tau) u,   u = -L_i xi  (tau in cell i)
    A(tau) = [[Phi, Gd1(tau), 0], [0, 0, 0], [C, 0, 1]],   B(tau) = [Gd0(tau); 1; 0]

gets one gain L_i per cell of tau and a switched Lyapunov function
V = xi^T Q_{c(tau_k)}^-1 xi.  With slack matrices G_i and Y_i = L_i G_i
(Daafouz & Bernussou, Syst. Control Lett. 2001), for every cell i, every
vertex (A_v, B_v) of the cell's enclosure (``enclosure.delay_parallelogram``:
A and B are affine in Gd0) and every successor cell j:

    [[rho^2 (G_i + G_i^T - Q_i), (A_v G_i - B_v Y_i)^T], [A_v G_i - B_v Y_i, Q_j]] >= 0

implies (A_v - B_v L_i)^T Q_j^-1 (A_v - B_v L_i) <= rho^2 Q_i^-1: the decay rate rho
for every delay sequence.  ``switched_gains`` bisects on rho for the fastest
certified decay, then solves once more a little slower (``RHO_MARGIN``): an
interior-point solution of a strictly feasible problem sits at its analytic
centre, away from the boundary, so its gains are moderate and vary gently
between cells and operating points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .enclosure import delay_parallelogram
from .sdp import SDP, T, bmat

#: the margin above the fastest decay at which the gains are chosen (rate per sample)
RHO_MARGIN = 0.01
#: bound on the Lyapunov matrices' condition (Q_i between I and KAPPA I, scaled coordinates)
KAPPA = 1e6


@dataclass
class CellGains:
    """The synthesis at one alpha: gains per cell and the decay rate they were made for."""

    edges: np.ndarray        # (N + 1,) cell boundaries in tau
    L: np.ndarray            # (N, 4) gains [L1, L2, Ld, La] per cell
    rho: float               # the rate the LMIs were solved for
    rho_best: float          # the fastest feasible rate of the bisection


def augmented_vertices(model, a, edges, W):
    """(W A_v W^-1, W B_v) per cell: the vertices of (4.16) over each cell of tau, in the
    coordinates ``W`` (see ``coordinates``)."""
    a1, a2, b2, c1 = (float(v) for v in model.linearisation(a))
    Phi, Gam = model.zoh(a)
    S = np.asarray(W, float)
    Si = np.linalg.inv(S)
    cells = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        verts = []
        for G0 in delay_parallelogram(a1, a2, b2, model.spec.T, lo, hi):
            A = np.zeros((4, 4))
            A[:2, :2], A[:2, 2], A[3, 0], A[3, 3] = Phi, Gam - G0, c1, 1.0
            B = np.r_[G0, 1.0, 0.0]
            verts.append((S @ A @ Si, S @ B))
        cells.append(verts)
    return cells


def _problem(cells, rho, common=False):
    """The gains L_i of a feasible point of the LMIs at ``rho``, or None.

    ``common``: one gain for every cell (G_i = G, Y_i = Y; the Lyapunov matrices Q_i
    still switch with the cell), for a controller that is not told the delay.
    """
    n, N = 4, len(cells)
    sdp = SDP()
    Q = [sdp.symmetric(n) for _ in range(N)]
    if common:
        G, Y = [sdp.matrix(n, n)] * N, [sdp.matrix(1, n)] * N
    else:
        G = [sdp.matrix(n, n) for _ in range(N)]
        Y = [sdp.matrix(1, n) for _ in range(N)]
    eye = np.eye(n)
    r2 = rho * rho
    for i in range(N):
        sdp.lmi(lambda x, i=i: Q[i](x) - eye, [Q[i]])
        sdp.lmi(lambda x, i=i: KAPPA * eye - Q[i](x), [Q[i]])
        for A, B in cells[i]:
            for j in range(N):
                def F(x, i=i, j=j, A=A, B=B):
                    Gi = G[i](x)
                    AG = A @ Gi - B[:, None] * Y[i](x)          # B (n,) times Y (..., 1, n)
                    return bmat([[r2 * (Gi + T(Gi) - Q[i](x)), T(AG)], [AG, Q[j](x)]])
                sdp.lmi(F, [Q[i], G[i], Y[i]] + ([] if j == i else [Q[j]]))
    x = sdp.solve()
    if x is None:
        return None
    return [np.linalg.solve(G[i](x).T, Y[i](x).ravel())                     # L_i = Y_i G_i^-1
            for i in range(1 if common else N)]


def switched_gains(model, a, edges, W, rho_max=0.999, tol=5e-3, guess=None,
                   common=False) -> CellGains | None:
    """Gains per cell of ``edges`` at alpha ``a`` for the fastest certifiable decay (+ margin).

    ``W`` (4, 4) is the coordinate change the LMIs are posed in (``coordinates``);
    the gains returned act on the plain state.  No faster than the design spec
    asks: the bisection starts at the decay of its dominant pair, e^(-zeta omega_n T),
    and looks up to 0.92 first, up to ``rho_max`` when that is infeasible;
    ``guess`` (a neighbouring operating point's rate) narrows it first.  ``common``:
    one gain for all cells (``L`` then has one row).
    """
    cells = augmented_vertices(model, a, edges, W)

    def solve(rho):
        return _problem(cells, rho, common)

    floor = float(np.exp(-model.spec.sigma * model.spec.T))
    lo, hi = floor, min(max(0.92, floor + 0.05), rho_max)
    lo_known = hi_known = False            # lo known infeasible, hi known feasible
    if guess is not None and floor < guess - 0.02 and guess + 0.02 < hi:
        if solve(guess + 0.02) is not None:
            hi, hi_known = guess + 0.02, True
            if solve(guess - 0.02) is None:
                lo, lo_known = guess - 0.02, True
            else:
                hi = guess - 0.02
    if not lo_known:
        if solve(lo) is not None:       # as fast as the spec asks
            hi = lo
        elif not hi_known and solve(hi) is None:
            lo, hi = hi, rho_max
            if solve(hi) is None:
                return None
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if solve(mid) is None:
            lo = mid
        else:
            hi = mid
    rho = min(hi + RHO_MARGIN, rho_max)
    L = solve(rho)
    if L is None:
        L, rho = solve(hi), hi
    return CellGains(np.asarray(edges, float), np.array(L) @ np.asarray(W, float), rho, hi)


# -- the tables of a design: every alpha node, cached --------------------------------

#: version of the synthesis: part of the cache key (change it when the method changes)
METHOD = "switched-daafouz-v4"
#: the alpha nodes are solved in this many contiguous runs (each narrowing its bisections
#: from the previous node's rate)
RUNS = 2


def coordinates(model, a):
    """W such that the LMIs in W xi are well conditioned: the Cholesky factor of the Lyapunov
    matrix of the NDC design's loop at alpha (the same augmented state at tau = T), at a rate
    halfway between its spectral radius and 1, normalised to a unit largest diagonal."""
    import scipy.linalg as sl

    from ncsgs.symbolic.designs import NDC
    a1, a2, b2, c1 = (float(v) for v in model.linearisation(a))
    Phi, Gam = model.zoh(a)
    A = np.zeros((4, 4))
    A[:2, :2], A[:2, 2], A[3, 0], A[3, 3] = Phi, Gam, c1, 1.0
    Acl = A - np.outer([0.0, 0.0, 1.0, 0.0], model.gains(NDC, a)[0])
    rho = 0.5 * (np.max(np.abs(np.linalg.eigvals(Acl))) + 1.0)
    P = sl.solve_discrete_lyapunov((Acl / rho).T, np.eye(4))
    P = 0.5 * (P + P.T)
    return np.linalg.cholesky(P / np.max(np.diag(P))).T


def _nodes(args):
    """A contiguous run of alpha nodes, each bisection narrowed by its neighbour's rate."""
    plant, spec, alphas, edges, common = args
    from ncsgs.symbolic.model import Model
    model = Model(plant, spec)
    out, guess = [], None
    for a in alphas:
        g = switched_gains(model, a, np.asarray(edges), coordinates(model, a), guess=guess,
                           common=common)
        out.append(None if g is None else {"L": g.L.tolist(), "rho": g.rho,
                                           "rho_best": g.rho_best})
        guess = None if g is None else g.rho_best
    return out


def _key(model, synthesis) -> str:
    import hashlib
    import json
    plant = model.plant
    h = hashlib.sha256(json.dumps({
        "method": METHOD, "plant": plant.name, "f": str(plant.f), "h": str(plant.h),
        "parameters": sorted((p.name, p.value) for p in plant.parameters),
        "alpha_range": [float(v) for v in plant.alpha_range],
        # which synthesis the spec picks for the time-varying design does not change this one
        "spec": {k: v for k, v in model.spec.as_dict().items() if k != "synthesis"},
        "cells": synthesis.cells, "nodes": synthesis.alpha_nodes, "margin": RHO_MARGIN,
        "kappa": KAPPA, **({"delays": list(synthesis.delays), "common": True}
                           if synthesis.common_gain or synthesis.delays != (0.0, 1.0) else {})},
        sort_keys=True).encode())
    return h.hexdigest()[:20]


def _shipped(model, key):
    """The tables of the installed ``ncsgs.generated`` if they were made with ``key``."""
    from ncsgs.errors import MissingGeneratedError
    from ncsgs.runtime.capi import load_card
    try:
        card = load_card(None, model.plant.name)
    except MissingGeneratedError:
        return None
    for d in card.get("designs", {}).values():
        table = d.get("table") or {}
        if table.get("key") == key:
            return table
    return None


def tables(model, synthesis, workers=None, progress=None, fresh=False, shipped=True) -> dict:
    """The switched synthesis at every alpha node: {'alpha', 'edges', 'L' (NA, N, 4), 'rho', 'key'}.

    Computed in worker processes and kept in ``$NCSGS_CACHE/synthesis``.  The
    tables of the shipped C are used when their key (plant, spec, method) is this
    one: an interior-point solver's last digits may differ between machines, so
    the committed tables, not a re-run, are what ``generated/`` is regenerated
    from byte for byte (``fresh=True`` re-solves and returns without caching, for tests
    that compare the two; ``shipped=False`` ignores the shipped tables, solves and caches).

    Raises
    ------
    CertifyError
        If no certified gains exist at some alpha (the delay range is too long for
        the plant, or the cells too coarse).
    """
    import json
    import os
    from concurrent.futures import ProcessPoolExecutor

    from ncsgs.errors import CertifyError
    from ncsgs.runtime.build import cache_dir
    key = _key(model, synthesis)
    path = cache_dir() / "synthesis" / f"{model.plant.name}-{key}.json"
    if not fresh:
        if path.exists():
            return {**json.loads(path.read_text()), "key": key}
        made = _shipped(model, key) if shipped else None
        if made is not None:
            return made
    lo, hi = (float(v) for v in model.plant.alpha_range)
    alphas = np.linspace(lo, hi, synthesis.alpha_nodes)
    edges = synthesis.edges(model.spec.T)
    # RUNS contiguous runs whatever the machine: the bisections (and so the tables) must not
    # depend on the number of cores
    runs = [list(map(float, chunk)) for chunk in np.array_split(alphas, RUNS) if len(chunk)]
    workers = min(workers or os.cpu_count() or 1, len(runs))
    jobs = [(model.plant, model.spec, run, edges.tolist(), synthesis.common_gain) for run in runs]
    with ProcessPoolExecutor(workers) as ex:
        rows = []
        for r in ex.map(_nodes, jobs):
            rows += r
            if progress:
                progress(len(r))
    bad = [float(a) for a, r in zip(alphas, rows) if r is None]
    if bad:
        lo_t, hi_t = synthesis.delays
        raise CertifyError(f"no gains of the {synthesis.name} synthesis are certified at alpha = "
                           f"{', '.join(f'{a:g}' for a in bad)} for delays in "
                           f"[{lo_t:g} T, {hi_t:g} T]")
    out = {"method": METHOD, "key": key, "alpha": alphas.tolist(), "edges": edges.tolist(),
           "L": [r["L"] for r in rows], "rho": [r["rho"] for r in rows],
           "rho_best": [r["rho_best"] for r in rows]}
    if fresh:
        return out
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(out))
    os.replace(tmp, path)
    return out
