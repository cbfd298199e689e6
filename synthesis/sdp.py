"""A small semidefinite-programming front end on Clarabel.

    sdp = SDP()
    P = sdp.symmetric(4)                     # a symmetric matrix variable
    sdp.lmi(lambda x: P(x) - np.eye(4), [P])  # P >= I (x is a batch: P(x) is (k, 4, 4))
    x = sdp.solve()                          # the variables, or None if infeasible
    P(x)                                     # the matrix
    sdp.feasible()                           # only whether a strictly feasible point exists

An LMI is any function of the variable vector that is affine and returns a
symmetric matrix; its coefficients are found by evaluating it, in one batch,
at zero and at the unit vectors of the variables it names: the function
receives an array of shape (k, n) and returns (k, m, m), so it must be
written with batch-aware operations (``@``, ``bmat``, ``T``).  Building a
few hundred LMIs this way takes a fraction of a second where a modelling
layer spends seconds compiling.
Clarabel's PSD cone takes the upper triangle by columns with sqrt(2) on the
off-diagonal entries (``svec``).

``point`` (and ``feasible``, whether it found one) answers faster than ``solve``: a
feasibility problem's iterates satisfy the constraints strictly several iterations before
the duality gap closes (measured on the switched synthesis: the primal residual is below
1e-9 at iteration 17 of 22), so it stops there and checks the LMIs at that point itself;
where the check fails it solves to the end.
"""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sps

SQRT2 = np.sqrt(2.0)
#: ``feasible`` stops at this primal residual (Clarabel's scaled measure) and checks
EARLY_RESIDUAL = 1e-9

#: Clarabel's settings, pinned (the defaults of clarabel 0.11 where not changed): a newer
#: release with other defaults solves the same problem the same way.  One thread (the
#: default, 0, uses every core, and a parallel reduction's order moves the last digits) and
#: the QDLDL factorisation (``auto`` may pick another one where it is installed).
#: Iterative refinement of the KKT solves is each solve's (``refine``): ``feasible`` goes
#: without, a fifth less time for every SDP of the switched syntheses' searches, with the
#: same answer at every node of every committed table.
SETTINGS = {"verbose": False, "max_threads": 1, "direct_solve_method": "qdldl",
            "max_iter": 200, "presolve_enable": True, "equilibrate_enable": True,
            "equilibrate_max_iter": 10, "chordal_decomposition_enable": True,
            "static_regularization_enable": True, "dynamic_regularization_enable": True,
            "tol_infeas_abs": 1e-8, "tol_infeas_rel": 1e-8,
            "tol_ktratio": 1e-6, "max_step_fraction": 0.99}


def svec_index(n):
    """(rows, cols, weights) of svec: upper triangle by columns, sqrt(2) off the diagonal."""
    rows, cols, w = [], [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
            w.append(1.0 if i == j else SQRT2)
    return np.array(rows), np.array(cols), np.array(w)


def T(M):
    """The transpose of the last two axes (a batch of matrices)."""
    return np.swapaxes(M, -1, -2)


def bmat(rows):
    """A block matrix of batches: ``rows`` of arrays (..., m_i, n_j), broadcast on the batch."""
    rows = [np.broadcast_arrays(*r) if len(r) > 1 else r for r in rows]
    return np.concatenate([np.concatenate(r, axis=-1) for r in rows], axis=-2)


class Variable:
    """A block of the variable vector: ``idx`` its entries; calling it builds the value
    (of a batch of vectors: the leading axes are kept)."""

    def __init__(self, idx, build):
        self.idx, self._build = idx, build

    def __call__(self, x):
        return self._build(np.asarray(x)[..., self.idx])


class SDP:
    """Feasibility (or a linear objective) subject to LMIs, solved by Clarabel."""

    def __init__(self):
        self.n = 0
        self._rows, self._cols, self._vals, self._b, self._cones = [], [], [], [], []
        self._m = 0
        self.c = None

    # -- variables -------------------------------------------------------------
    def _new(self, k):
        idx = np.arange(self.n, self.n + k)
        self.n += k
        return idx

    def symmetric(self, n) -> Variable:
        """An n x n symmetric matrix (n (n + 1) / 2 unknowns)."""
        r, c, _ = svec_index(n)
        idx = self._new(len(r))

        def build(v):
            M = np.zeros(v.shape[:-1] + (n, n))
            M[..., r, c] = v
            M[..., c, r] = v
            return M
        return Variable(idx, build)

    def matrix(self, m, n) -> Variable:
        """An m x n matrix (m n unknowns)."""
        idx = self._new(m * n)
        return Variable(idx, lambda v: v.reshape(v.shape[:-1] + (m, n)))

    def scalar(self) -> Variable:
        """One unknown, as a (..., 1, 1) matrix."""
        idx = self._new(1)
        return Variable(idx, lambda v: v[..., None])

    # -- constraints -------------------------------------------------------------
    def lmi(self, F, uses):
        """F(x) >= 0 for an affine, symmetric-valued F of the variables in ``uses``.

        F is evaluated once on a batch: zero and the unit vector of every variable used.
        """
        idx = np.unique(np.concatenate([v.idx for v in uses]))
        X = np.zeros((len(idx) + 1, self.n))
        X[np.arange(1, len(idx) + 1), idx] = 1.0
        Fs = np.asarray(F(X), float)
        F0 = Fs[0]
        k = F0.shape[0]
        r, c, w = svec_index(k)
        self._b.append(F0[r, c] * w)
        cols = (Fs[1:, r, c] - F0[r, c]) * w             # (variables, svec entries)
        vi, ei = np.nonzero(cols)
        self._rows.append(self._m + ei)
        self._cols.append(idx[vi])
        self._vals.append(-cols[vi, ei])                 # A x + s = b, s in the cone
        self._cones.append(k)
        self._m += len(r)

    def minimize(self, c: dict):
        """Objective sum of coefficient * variable entry ({Variable: array of coefficients})."""
        self.c = c

    # -- solving ---------------------------------------------------------------
    def _matrix(self):
        """A of the constraints A x + s = b (sparse)."""
        return sps.csc_matrix((np.concatenate(self._vals), (np.concatenate(self._rows),
                               np.concatenate(self._cols))), shape=(self._m, self.n))

    def _solver(self, tol, refine):
        A = self._matrix()
        q = np.zeros(self.n)
        if self.c:
            for v, coef in self.c.items():
                q[v.idx] += coef
        st = clarabel.DefaultSettings()
        for name, value in {**SETTINGS, "tol_gap_abs": tol, "tol_gap_rel": tol,
                            "tol_feas": tol, "iterative_refinement_enable": refine}.items():
            setattr(st, name, value)
        return A, clarabel.DefaultSolver(sps.csc_matrix((self.n, self.n)), q, A,
                                         np.concatenate(self._b),
                                         [clarabel.PSDTriangleConeT(k) for k in self._cones],
                                         st)

    def solve(self, tol=1e-9, refine=True):
        """The variable vector at the solution, or None (infeasible or failed); ``refine``:
        iterative refinement of the KKT solves (Clarabel's default)."""
        _, solver = self._solver(tol, refine)
        res = solver.solve()
        self.status = str(res.status)
        if self.status not in ("Solved", "AlmostSolved"):
            return None
        return np.array(res.x)

    def _holds_strictly(self, A, x) -> bool:
        """Whether every LMI holds strictly at ``x`` (the slacks b - A x, unpacked)."""
        s = np.concatenate(self._b) - A @ x
        start, blocks = 0, {}
        for k in self._cones:
            r, c, w = svec_index(k)
            M = np.zeros((k, k))
            M[r, c] = s[start:start + len(r)] / w
            M[c, r] = M[r, c]
            blocks.setdefault(k, []).append(M)
            start += len(r)
        return all(np.linalg.eigvalsh(np.array(Ms))[:, 0].min() > 0 for Ms in blocks.values())

    def point(self, tol=1e-9):
        """A point where every LMI holds strictly, or None (infeasible or failed).

        Stops once the primal residual is below ``EARLY_RESIDUAL`` and keeps that point when
        every LMI holds strictly there; otherwise as ``solve``.  With no objective the
        iterates are near the analytic centre by then: a certificate's Lyapunov matrices
        from here prove the rates the solution's do to within 3e-4 (measured on the CE152's
        certificates and its parameter box), in three quarters of the iterations.
        """
        A, solver = self._solver(tol, refine=False)
        solver.set_termination_callback(lambda info: info.res_primal < EARLY_RESIDUAL)
        res = solver.solve()
        if str(res.status) == "CallbackTerminated":
            x = np.array(res.x)
            if self._holds_strictly(A, x):
                self.status = "Feasible"
                return x
            return self.solve(tol)
        self.status = str(res.status)
        return np.array(res.x) if self.status in ("Solved", "AlmostSolved") else None

    def feasible(self, tol=1e-9) -> bool:
        """Whether the LMIs have a strictly feasible point (of the objective nothing is asked):
        ``point``'s, where every LMI holds strictly.  A solve to the end may return a solution
        on the boundary (some LMI singular: with G = 0 the slack LMIs at a zero rate are all
        met that way), which is not one."""
        x = self.point(tol)
        return x is not None and (self.status == "Feasible" or
                                  self._holds_strictly(self._matrix(), x))
