"""Gains that no delay schedule can destabilise: switched state feedback over cells of tau.

The state feedback of the time-varying design, on its augmented model (4.16)

    xi = [x1, x2, u(k-1), x_a],   xi+ = A(tau) xi + B(tau) u,   u = -L_i xi  (tau in cell i)
    A(tau) = [[Phi, Gd1(tau), 0], [0, 0, 0], [C, 0, 1]],   B(tau) = [Gd0(tau); 1; 0]

gets one gain L_i per cell of tau and a switched Lyapunov function
V = xi^T Q_{c(tau_k)}^-1 xi.  With Y_i = L_i Q_i, for every cell i, every vertex
(A_v, B_v) of the cell's enclosure (``enclosure.delay_parallelogram``: A and B are affine
in Gd0) and every successor cell j (neighbouring cells may share their Lyapunov matrix:
``Problem.lyapunov_cells``):

    [[rho^2 Q_i, (A_v Q_i - B_v Y_i)^T], [A_v Q_i - B_v Y_i, Q_j]] >= 0

implies (A_v - B_v L_i)^T Q_j^-1 (A_v - B_v L_i) <= rho^2 Q_i^-1: the decay rate rho
for every delay sequence.  (Daafouz & Bernussou's slack G_i in place of Q_i in the
off-diagonal block, Syst. Control Lett. 2001, is no less conservative here: the cell's
vertices share Q_i, so a feasible slack point gives its L_i a feasible point of these
LMIs with Y_i = L_i Q_i, and conversely; measured, the same decay at every node, with 128
fewer unknowns and a tenth less time per SDP.)  ``switched_gains`` searches rho for the
fastest certified decay (``fastest``, on these LMIs, with the Lyapunov matrices shared as
the problem says), then solves once more a little slower (``RHO_MARGIN``), with the slack
and one Lyapunov matrix per cell (unless the gain is common): an interior-point solution
of a strictly feasible problem sits at its analytic centre, away from the boundary, so its
gains are moderate and vary gently between cells and operating points.

Everything here is numeric and works on a ``problem.Problem`` (the plant at each alpha
node, rounded to ``problem.INPUT_DIGITS``): the solver sees the same data on every
machine as far as the numbers upstream agree to that many digits, and its answer is
rounded to ``OUTPUT_DIGITS`` (docs/architecture.md, "What is reproducible").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl

from .enclosure import delay_parallelogram
from .sdp import SDP, T, bmat

#: the margin above the fastest decay at which the gains are chosen (rate per sample)
RHO_MARGIN = 0.01
#: bound on the Lyapunov matrices' condition (Q_i between I and KAPPA I, scaled coordinates)
KAPPA = 1e6
#: the search's resolution on rho
RHO_TOL = 2.5e-3
#: the slowest decay looked for
RHO_MAX = 0.999
#: significant digits of the gains kept (the certificate proves the rounded gains)
OUTPUT_DIGITS = 9


def rounded(x, digits):
    """``x`` (array) with every entry rounded to ``digits`` significant digits."""
    a = np.asarray(x, float)
    return np.array([float(f"{v:.{digits}g}") for v in a.ravel()]).reshape(a.shape)


@dataclass
class CellGains:
    """The synthesis at one alpha: gains per cell and the decay rate they were made for."""

    edges: np.ndarray        # (N + 1,) cell boundaries in tau
    L: np.ndarray            # (N, 4) gains [L1, L2, Ld, La] per cell (one row if common)
    rho: float               # the rate the LMIs were solved for
    rho_best: float          # the fastest feasible rate of the bisection


def plant_matrices(node, G0):
    """(A, B) of the augmented model (4.16) at ``node`` for the delayed-input part ``G0``."""
    A = np.zeros((4, 4))
    A[:2, :2], A[:2, 2], A[3, 0], A[3, 3] = node.Phi, node.Gam - G0, node.c1, 1.0
    return A, np.r_[G0, 1.0, 0.0]


def cell_vertices(node, T_, edges):
    """[(A_v, B_v) per vertex] per cell: (4.16) at the corners of each cell's enclosure."""
    return [[plant_matrices(node, G0) for G0 in
             delay_parallelogram(node.a1, node.a2, node.b2, T_, lo, hi)]
            for lo, hi in zip(edges[:-1], edges[1:])]


def coordinates(node, digits):
    """W such that the LMIs in W xi are well conditioned: the Cholesky factor of the Lyapunov
    matrix of the NDC design's loop at the node (the same augmented state at tau = T), at a
    rate halfway between its spectral radius and 1, normalised to a unit largest diagonal and
    rounded to ``digits`` significant digits (LAPACK's last bits differ between CPUs)."""
    A, _ = plant_matrices(node, np.zeros(2))            # Gd0(T) = 0, Gd1(T) = Gamma
    Acl = A - np.outer([0.0, 0.0, 1.0, 0.0], node.K_ndc)
    rho = 0.5 * (np.max(np.abs(np.linalg.eigvals(Acl))) + 1.0)
    P = sl.solve_discrete_lyapunov((Acl / rho).T, np.eye(4))
    P = 0.5 * (P + P.T)
    return rounded(np.linalg.cholesky(P / np.max(np.diag(P))).T, digits)


def _lmis(cells, rho, common=False, lyapunov_cells=None, slack=False):
    """The SDP of the LMIs at ``rho`` and a function of its solution that gives the gains.

    ``common``: one gain for every cell (Y_i = Y; the Lyapunov matrices must then be one,
    ``lyapunov_cells`` = 1), for a controller that is not told the delay.
    ``lyapunov_cells``: Lyapunov matrices Q over the cells (default one per cell), each
    shared by neighbouring cells; every successor is one of them.  ``slack``: Daafouz &
    Bernussou's slack G_i in place of Q_i in the off-diagonal block (and rho^2 (G_i + G_i^T
    - Q_i) in the first), whose analytic centre gives the shipped gains.
    """
    n, N = 4, len(cells)
    groups = lyapunov_cells or N
    if common and groups != 1:
        raise ValueError("a common gain needs one common Lyapunov matrix (lyapunov_cells=1)")
    sdp = SDP()
    Qs = [sdp.symmetric(n) for _ in range(groups)]
    Q = [Qs[i * groups // N] for i in range(N)]          # the Lyapunov matrix of cell i
    if slack:
        G = [sdp.matrix(n, n)] * N if common else [sdp.matrix(n, n) for _ in range(N)]
    else:
        G = Q
    Y = [sdp.matrix(1, n)] * N if common else [sdp.matrix(1, n) for _ in range(N)]
    eye = np.eye(n)
    r2 = rho * rho
    for q in Qs:
        sdp.lmi(lambda x, q=q: q(x) - eye, [q])
        sdp.lmi(lambda x, q=q: KAPPA * eye - q(x), [q])
    for i in range(N):
        for A, B in cells[i]:
            for q in Qs:                                 # every successor's matrix
                def F(x, i=i, q=q, A=A, B=B):
                    Gi = G[i](x)
                    AG = A @ Gi - B[:, None] * Y[i](x)          # B (n,) times Y (..., 1, n)
                    top = r2 * (Gi + T(Gi) - Q[i](x)) if slack else r2 * Gi
                    return bmat([[top, T(AG)], [AG, q(x)]])
                uses = [Q[i], Y[i]] + ([G[i]] if slack else [])
                sdp.lmi(F, uses + ([] if q is Q[i] else [q]))

    def gains(x):                                        # L_i = Y_i G_i^-1
        return [np.linalg.solve(G[i](x).T, Y[i](x).ravel()) for i in range(1 if common else N)]
    return sdp, gains


def fastest(feasible, floor, guess=None):
    """The fastest rate in [floor, RHO_MAX] at which ``feasible`` holds, to ``RHO_TOL``
    (None if none): the smallest known-feasible rate of a bracket [infeasible, feasible]
    no wider than RHO_TOL, or the floor itself when feasible (no faster than the spec asks).

    With a ``guess`` (a neighbouring operating point's answer) it walks down while feasible
    or up while not, doubling its step from RHO_TOL, then bisects: a good guess costs two
    problems.  Without one it brackets [floor, 0.92] (or up to RHO_MAX) and bisects.
    Deterministic: the same answers give the same path.
    """
    if guess is None:
        if feasible(floor):
            return floor
        lo, hi = floor, min(max(0.92, floor + RHO_TOL), RHO_MAX)
        if not feasible(hi):
            lo, hi = hi, RHO_MAX
            if not feasible(hi):
                return None
    else:
        x = min(max(floor, guess), RHO_MAX)
        lo = hi = None                   # known infeasible / known feasible
        step = RHO_TOL
        if feasible(x):
            hi = x
            while hi > floor:
                y = max(hi - step, floor)
                if not feasible(y):
                    lo = y
                    break
                hi, step = y, 2 * step
            if lo is None:
                return hi                # feasible at the floor
        else:
            lo = x
            while hi is None:
                if lo >= RHO_MAX:
                    return None
                y = min(lo + step, RHO_MAX)
                if feasible(y):
                    hi = y
                else:
                    lo, step = y, 2 * step
    while hi - lo > RHO_TOL:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def switched_gains(node, problem, guess=None) -> CellGains | None:
    """Gains per cell at ``node`` for the fastest certifiable decay (+ margin), or None.

    The LMIs are posed in coordinates W xi (``coordinates``); the gains returned act on
    the plain state.  No faster than the design spec asks (``problem.floor``, the decay of
    its dominant pair); ``guess`` (a neighbouring operating point's rate) starts the search.
    """
    W = coordinates(node, problem.digits)
    Wi = np.linalg.inv(W)
    edges = np.asarray(problem.edges)
    cells = [[(rounded(W @ A @ Wi, problem.digits), rounded(W @ B, problem.digits))
              for A, B in cell] for cell in cell_vertices(node, problem.T, edges)]

    def solve(rho):
        # The gains, with a Lyapunov matrix per cell: shared ones find the same decay, but
        # their centre's gains lost the tv's parameter box at alpha = 0.5 (docs/rig.md).
        sdp, gains = _lmis(cells, rho, problem.common, 1 if problem.common else None,
                           slack=True)
        x = sdp.solve()
        return None if x is None else gains(x)

    def feasible(rho):
        return _lmis(cells, rho, problem.common, problem.lyapunov_cells)[0].feasible()

    best = fastest(feasible, problem.floor, guess)
    if best is None:
        return None
    rho = min(best + RHO_MARGIN, RHO_MAX)
    L = solve(rho)
    if L is None:
        L, rho = solve(best), best
    return CellGains(edges, rounded(np.array(L) @ W, OUTPUT_DIGITS), rho, best)


def solve_run(args):
    """A contiguous run of alpha nodes, each bisection narrowed by its neighbour's rate:
    [{'L', 'rho', 'rho_best'} or None per node]."""
    problem, nodes = args
    out, found = [], []
    for node in nodes:
        # the next node's rate extrapolated from the last two (their trend in alpha)
        guess = (2 * found[-1] - found[-2]) if len(found) > 1 else (found[-1] if found else None)
        g = switched_gains(node, problem, guess=guess)
        out.append(None if g is None else {"L": g.L.tolist(), "rho": g.rho,
                                           "rho_best": g.rho_best})
        found = [] if g is None else found + [g.rho_best]
    return out
