"""Switched quadratic Lyapunov functions by semidefinite programming.

For a loop z+ = M(tau_k) z whose matrices over cell i of tau lie in the
convex hull of vertices M_iv, a mode-dependent Lyapunov function
V(k) = z_k^T P_{c(tau_k)} z_k (Daafouz & Bernussou, 2001) proves the decay
rate rho for every delay sequence when

    rho^2 P_i - M_iv^T P_j M_iv >= 0     for all i, v and every successor j;

the condition is convex in M (M^T P M is), so the vertices cover the cells.  The
matrices M are numbers here, so the condition is linear in the P's as it stands: an
n x n LMI, not the 2n x 2n Schur complement [[rho^2 P_i, M^T P_j], [P_j M, P_j]] that a
synthesis needs (where M holds unknowns).  The same condition for every P_j > 0, a
quarter of the entries: measured on the parameter box at alpha = 0.5 (1024 LMIs of the
7-state loop) 4-5 s an SDP instead of 27 s, and the proved rates the same or better
in the fourth digit (0.94825 against 0.9485).  ``lyapunov='common'`` uses one P for
every cell (N V constraints instead of N^2 V).

``candidates`` tries a few target rates, tightest first (just above a known
lower bound, then halfway to 1, then just below 1), one feasibility SDP each
(``sdp``, Clarabel); what the matrices prove is decided by ``check``, which
never trusts the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.synthesis.sdp import SDP

#: condition-number bound of every Lyapunov matrix: I <= P_i <= KAPPA I
KAPPA = 1e8


@dataclass
class LyapunovSolution:
    """The solver's matrices and the rate they were asked to prove."""

    P: list            # (n, n) per cell (common: one object repeated)
    rho: float         # the target rate of the feasible SDP
    solves: int        # SDPs solved
    blocks: tuple = None   # a block-diagonal P's (P_xi per cell, P_e): P = diag(P_xi, mu P_e)


def _one_matrix(cells, lyapunov) -> bool:
    """Whether one Lyapunov matrix serves every cell (asked for, or one cell)."""
    return lyapunov == "common" or len(cells) == 1


def feasible(cells, rho, lyapunov="switched", successors=None):
    """Lyapunov matrices proving ``rho`` for the vertex matrices ``cells``, or None.

    ``successors``: the cells that may follow each cell (default every cell: arbitrary
    switching; a constrained switching, as the modes of ``synthesis.long_delay``, lists them).
    """
    n = cells[0][0].shape[0]
    N = len(cells)
    common = _one_matrix(cells, lyapunov)
    sdp = SDP()
    P = [sdp.symmetric(n)]
    P = P * N if common else P + [sdp.symmetric(n) for _ in range(N - 1)]
    eye = np.eye(n)
    for Pi in (P[:1] if common else P):
        sdp.lmi(lambda x, Pi=Pi: Pi(x) - eye, [Pi])
        sdp.lmi(lambda x, Pi=Pi: KAPPA * eye - Pi(x), [Pi])
    r2 = rho * rho
    for i, verts in enumerate(cells):
        succ = [0] if common else (range(N) if successors is None else successors[i])
        for M in verts:
            for j in succ:
                def F(x, Pi=P[i], Pj=P[j], M=M):
                    return r2 * Pi(x) - M.T @ Pj(x) @ M
                sdp.lmi(F, [P[i]] if P[i] is P[j] else [P[i], P[j]])
    x = sdp.point()                # what it proves is ``check``'s to say, not the solver's
    if x is None:
        return None
    if common:                     # one object for every cell: check sees one P
        return [P[0](x)] * N
    return [p(x) for p in P]


#: where the rung after the tightest target sits, as a fraction of the way to 1
RUNG = 0.1


def targets(rho_lower, rho_max=0.9995, closest=False):
    """The rates tried, tightest first: just above the lower bound, a tenth of the way from
    there to 1 (``RUNG``), halfway, just below 1; ``closest``: first a rate closer still (0.2 %
    above the bound).  The rung is for an SDP that fails at the tightest target numerically
    rather than for want of a point: the tv behind a hold of d = 2 at alpha = 0.5 ends in
    Clarabel's NumericalError at 0.752 and is feasible at 0.76, where the halfway target
    proved 0.875."""
    tight = min(rho_lower * 1.01 + 0.003, rho_max)
    out = {tight, min(tight + RUNG * (1.0 - tight), rho_max), min(0.5 * (tight + 1.0), rho_max),
           rho_max}
    if closest:
        out.add(min(rho_lower * 1.002 + 0.0005, rho_max))
    return sorted(out)


def candidates(cells, lyapunov="switched", rho_lower=0.0, successors=None):
    """Lyapunov matrices for each feasible target of ``targets(rho_lower)``, tightest first
    (``successors`` as ``feasible``'s).

    A generator: the caller checks each and stops at the first that proves enough
    (a solver's "solved" at a tight target can still violate the LMIs slightly).  With one
    Lyapunov matrix for every cell the SDP is small and, where the loop hardly switches
    (digital, ndc), its rate is the loop's own: the closest target goes first (measured on
    the CE152 at the worst alpha: digital 0.6773 -> 0.6719, ndc 0.6780 -> 0.6721).  A switched
    function is asked it too rarely to pay (tv's never reach it: +80 % time).
    """
    solves = 0
    for rho in targets(rho_lower, closest=_one_matrix(cells, lyapunov)):
        solves += 1
        P = feasible(cells, rho, lyapunov, successors)
        if P is not None:
            yield LyapunovSolution(P, rho, solves)


def solve(cells, lyapunov="switched", rho_lower=0.0) -> LyapunovSolution | None:
    """Lyapunov matrices for the tightest of ``targets(rho_lower)`` that is feasible."""
    return next(candidates(cells, lyapunov, rho_lower), None)
