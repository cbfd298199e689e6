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
#: the bisection's resolution on rho
RHO_TOL = 5e-3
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


def _lmis(cells, rho, common=False):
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


def switched_gains(node, problem, guess=None) -> CellGains | None:
    """Gains per cell at ``node`` for the fastest certifiable decay (+ margin), or None.

    The LMIs are posed in coordinates W xi (``coordinates``); the gains returned act on
    the plain state.  No faster than the design spec asks: the bisection starts at the decay
    of its dominant pair (``problem.floor``) and looks up to 0.92 first, up to ``RHO_MAX``
    when that is infeasible; ``guess`` (a neighbouring operating point's rate) narrows it
    first.
    """
    W = coordinates(node, problem.digits)
    Wi = np.linalg.inv(W)
    edges = np.asarray(problem.edges)
    cells = [[(rounded(W @ A @ Wi, problem.digits), rounded(W @ B, problem.digits))
              for A, B in cell] for cell in cell_vertices(node, problem.T, edges)]

    def solve(rho):
        return _lmis(cells, rho, problem.common)

    floor = problem.floor
    lo, hi = floor, min(max(0.92, floor + 0.05), RHO_MAX)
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
            lo, hi = hi, RHO_MAX
            if solve(hi) is None:
                return None
    while hi - lo > RHO_TOL:
        mid = 0.5 * (lo + hi)
        if solve(mid) is None:
            lo = mid
        else:
            hi = mid
    rho = min(hi + RHO_MARGIN, RHO_MAX)
    L = solve(rho)
    if L is None:
        L, rho = solve(hi), hi
    return CellGains(edges, rounded(np.array(L) @ W, OUTPUT_DIGITS), rho, hi)


def solve_run(args):
    """A contiguous run of alpha nodes, each bisection narrowed by its neighbour's rate:
    [{'L', 'rho', 'rho_best'} or None per node]."""
    problem, nodes = args
    out, guess = [], None
    for node in nodes:
        g = switched_gains(node, problem, guess=guess)
        out.append(None if g is None else {"L": g.L.tolist(), "rho": g.rho,
                                           "rho_best": g.rho_best})
        guess = None if g is None else g.rho_best
    return out
