"""Switched quadratic Lyapunov functions by semidefinite programming (cvxpy).

For a loop z+ = M(tau_k) z whose matrices over cell i of tau lie in the
convex hull of vertices M_iv, a mode-dependent Lyapunov function
V(k) = z_k^T P_{c(tau_k)} z_k (Daafouz & Bernussou, 2001) proves the decay
rate rho for every delay sequence when

    [[rho^2 P_i, M_iv^T P_j], [P_j M_iv, P_j]] >= 0     for all i, v and every successor j,

i.e. M_iv^T P_j M_iv <= rho^2 P_i; the condition is affine in M, so the
vertices cover the cells.  ``lyapunov='common'`` uses one P for every cell
(N V constraints instead of N^2 V).

``solve`` tries a few target rates, tightest first (just above a known lower
bound, then halfway to 1, then just below 1), one feasibility SDP each, and
returns the first matrices found; what they prove is decided by ``check``,
which never trusts the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.errors import SolverError

#: condition-number bound of every Lyapunov matrix: I <= P_i <= KAPPA I
KAPPA = 1e8


@dataclass
class LyapunovSolution:
    """The solver's matrices and the rate they were asked to prove."""

    P: list            # (n, n) per cell (common: one object repeated)
    rho: float         # the target rate of the feasible SDP
    solves: int        # SDPs solved


def _solver():
    import cvxpy as cp
    installed = cp.installed_solvers()
    for name in ("CLARABEL", "SCS"):
        if name in installed:
            return name
    raise SolverError("no SDP solver: pip install clarabel (or scs)")


class LyapunovProblem:
    """The LMIs of ``cells`` with the rate as a parameter (compiled once, solved per target)."""

    def __init__(self, cells, lyapunov="switched"):
        import cvxpy as cp
        n = cells[0][0].shape[0]
        self.N = N = len(cells)
        self.common = lyapunov == "common" or N == 1
        P = [cp.Variable((n, n), symmetric=True)]
        P = P * N if self.common else P + [cp.Variable((n, n), symmetric=True) for _ in range(N - 1)]
        self.P, self.r2 = P, cp.Parameter(nonneg=True)
        cons = []
        for Pi in (P[:1] if self.common else P):
            cons += [Pi >> np.eye(n), Pi << KAPPA * np.eye(n)]
        succ = [0] if self.common else range(N)
        for i, verts in enumerate(cells):
            for M in verts:
                for j in succ:
                    X = cp.bmat([[self.r2 * P[i], M.T @ P[j]], [P[j] @ M, P[j]]])
                    cons.append(0.5 * (X + X.T) >> 0)
        self.problem = cp.Problem(cp.Minimize(0), cons)
        self.solver = _solver()
        self.solves = 0

    def feasible(self, rho):
        """The Lyapunov matrices for ``rho``, or None."""
        import cvxpy as cp
        self.r2.value = rho * rho
        self.solves += 1
        try:
            self.problem.solve(solver=self.solver)
        except cp.error.SolverError:
            return None
        if self.problem.status != cp.OPTIMAL:
            return None
        if self.common:                # one object for every cell: check sees one P
            return [np.array(0.5 * (self.P[0].value + self.P[0].value.T))] * self.N
        return [np.array(0.5 * (p.value + p.value.T)) for p in self.P]


def targets(rho_lower, rho_max=0.9995):
    """The rates tried, tightest first: just above the lower bound, halfway to 1, just below 1."""
    tight = min(rho_lower * 1.01 + 0.003, rho_max)
    return sorted({tight, min(0.5 * (tight + 1.0), rho_max), rho_max})


def candidates(cells, lyapunov="switched", rho_lower=0.0):
    """Lyapunov matrices for each feasible target of ``targets(rho_lower)``, tightest first.

    A generator: the caller checks each and stops at the first that proves enough
    (a solver's "optimal" at a tight target can still violate the LMIs slightly).
    """
    prob = LyapunovProblem(cells, lyapunov)
    for rho in targets(rho_lower):
        P = prob.feasible(rho)
        if P is not None:
            yield LyapunovSolution(P, rho, prob.solves)


def solve(cells, lyapunov="switched", rho_lower=0.0) -> LyapunovSolution | None:
    """Lyapunov matrices for the tightest of ``targets(rho_lower)`` that is feasible.

    Parameters
    ----------
    cells : list of list of ndarray (n, n)
        The vertex matrices of each cell (in the coordinates the P live in).
    lyapunov : {'switched', 'common'}
    rho_lower : float
        A lower bound of the worst growth (no certificate can be tighter).

    Returns
    -------
    LyapunovSolution or None
        None when no target below 1 is feasible.
    """
    return next(candidates(cells, lyapunov, rho_lower), None)
