"""What a synthesis' tables prove by themselves: the state feedback's decay, re-checked.

The switched synthesis (``ncsgs.synthesis``) returns gains and the rate its LMIs were solved
for; nothing of it is trusted.  ``feedback_decay`` proves, at each alpha node, a decay rate
of the state feedback xi+ = (A(tau) - B(tau) L_i) xi for every delay sequence over the
synthesis' cells: the closed loop over each cell lies in the convex hull of its values at
the vertices of the cell's enclosure (A, B and A - B L are affine in Gd0), a switched
Lyapunov function is found by an SDP of its own (``lmi``) and ``check.proved`` bounds what
it proves outside the solver, rounding of the vertex matrices included.

It is the property a table must have on any machine, whatever digits its solver produced
(tests/test_runtime.py); the whole loop, observer included, is what ``certify`` proves.
"""

from __future__ import annotations

import numpy as np

from ncsgs.synthesis.problem import Problem
from ncsgs.synthesis.switched import cell_vertices, coordinates

from . import check, lmi, search

#: unit roundoff of float64, times the terms of one entry of A - B L (4 products)
ROUNDING = 8 * 2.0 ** -53


def closed_loops(vertex_cells, gains):
    """(cells, E): per cell, the vertices A - B L_i of the state feedback (``vertex_cells``:
    [(A, B), ...] per cell, ``gains``: L_i per cell) and the entrywise bound of their
    float64 rounding."""
    cells, E = [], []
    for cell, Li in zip(vertex_cells, gains):
        cells.append([A - np.outer(B, Li) for A, B in cell])
        E.append(ROUNDING * np.max([np.abs(A) + np.outer(np.abs(B), np.abs(Li))
                                    for A, B in cell], axis=0))
    return cells, E


def proved_rate(cells, E, W, target, rho_lower, lyapunov="switched", successors=None) -> float:
    """The decay rate proved for the vertex matrices ``cells`` (``inf`` if none below 1),
    with Lyapunov matrices solved in the coordinates ``W``: first at ``target`` (the rate a
    synthesis promises; None: none), then at the rates ``lmi.candidates`` tries above
    ``rho_lower``.  ``lyapunov`` and ``successors`` as ``lmi.feasible``'s."""
    Wi = np.linalg.inv(W)
    scaled = [[W @ M @ Wi for M in c] for c in cells]
    if target is not None:
        P = lmi.feasible(scaled, float(target), lyapunov, successors)
        if P is not None:
            rho = check.proved(P, cells, E, W, successors)
            if rho < 1.0:
                return rho
    for sol in lmi.candidates(scaled, lyapunov, rho_lower, successors):
        rho = check.proved(sol.P, cells, E, W, successors)
        if rho < 1.0:
            return rho
    return float("inf")


def node_decay(node, prob: Problem, L, target=None) -> float:
    """The decay rate proved for gains ``L`` (cells, 4; one row: common) at ``node``
    (``inf`` if none below 1): first at ``target`` (the rate the synthesis promises), then at
    the rates ``lmi.candidates`` tries."""
    L = np.atleast_2d(np.asarray(L, float))
    vertex_cells = cell_vertices(node, prob.T, np.asarray(prob.edges))
    cells, E = closed_loops(vertex_cells, [L[min(i, len(L) - 1)]
                                           for i in range(len(vertex_cells))])
    rho_lower = max(search.spectral_radius(M) for c in cells for M in c)
    return proved_rate(cells, E, coordinates(node, prob.digits), target, rho_lower)


def feedback_decay(prob: Problem, table: dict) -> np.ndarray:
    """(nodes,) the decay rate proved at every node of ``table`` (``store.tables``'s answer
    for ``prob``), aiming at the rate the table promises there (its ``rho``)."""
    return np.array([node_decay(n, prob, L, rho)
                     for n, L, rho in zip(prob.nodes, table["L"], table["rho"])])
