"""The tv's gains solved again with its estimator in the loop, over a box of plants.

The shipped tv's gains come from the state feedback's LMIs on the nominal plant
(``synthesis.switched``); its current estimator is designed apart and the whole loop is
proved afterwards.  Near the coil a rig's error then breaks it (docs/rig.md).  Here the
gains of one alpha are synthesised on the loop as the C runs it (``loops.loop_matrix``:
the C's estimator gain H, its model's split of each delay) around the corner plants of a
parameter box and the nominal one (``synthesis.loop_gains``; a Lyapunov function per plant,
the nominal one optionally held to its own decay), in coordinates where the
plant's states are the estimator's errors (e = x - x^, u_h - u^p), so that the LMIs'
structured slack costs little.  The vertices are each corner plant's split paired with the
C's (``enclosure.delay_pair``) at the cells of the gain table.  The synthesis samples the box
at its corners; ``certify_box`` of a C with these gains proves what they do for every plant
of the box (``retuned_tables`` makes the tables to generate it).

Measured (docs/rig.md): it buys the box near the coil; with the nominal plant held to about
the shipped decay it still proves ±10 % at alpha = 0.75, while at alpha = 1 it costs speed.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl

from ncsgs.errors import CertifyError
from ncsgs.symbolic.model import Model
from ncsgs.synthesis import loop_gains
from ncsgs.synthesis.enclosure import delay_pair

from .box import box_points, scaled_plant
from .loops import N_STATE, loop_matrix

#: the loop's states the gain reads (x^1, x^2, u^p, x_a: ``loops`` module docstring)
READS = (3, 4, 5, 6)


def error_coordinates() -> np.ndarray:
    """E with E z = [x1 - x^1, x2 - x^2, u_h - u^p, x^1, x^2, u^p, x_a] (the gain's states
    kept)."""
    E = np.eye(N_STATE)
    E[0, 3] = E[1, 4] = E[2, 5] = -1.0
    return E


def box_cells(loop, a, box: dict, edges, tau_max):
    """[[(A, b, plant)] per cell]: the loop z+ = (A - b L S) z of each vertex of each cell of
    ``edges`` (within [0, tau_max]) at the nominal plant (plant 0) and every corner of ``box``
    (``box_points``' order), in ``error_coordinates``."""
    model, T = loop.model, loop.T
    nominal = tuple(float(v) for v in model.linearisation(a)[:3])
    c1c = float(model.linearisation(a)[3])
    Gam_c = loop.backend.zoh(a)[1]
    E = error_coordinates()
    Ei = np.linalg.inv(E)
    plants = []
    for _, factors in box_points(box):
        m = Model(scaled_plant(model.plant, factors), model.spec) if factors else model
        a1, a2, b2, c1 = (float(v) for v in m.linearisation(a))
        plants.append(((a1, a2, b2), c1, *model.zoh_of(a1, a2, b2)))
    cells = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        lo, hi = min(lo, tau_max), min(hi, tau_max)
        Phi_c, _, _, _, H = loop.controller(a, 0.5 * (lo + hi))
        cell = []
        for p, (q, c1, Phi, Gam) in enumerate(plants):
            V, _ = delay_pair(q, nominal, T, lo, hi)
            for Gp, Gm in V:
                args = (Phi, Gp, c1, Phi_c, Gm, Gam_c - Gm)
                A = loop_matrix(*args, np.zeros(4), H, Gam, current=True, c1c=c1c)
                # u = -L S z enters as the column b: L = e_0 moves exactly -b on x^1's column
                b = A[:, READS[0]] - loop_matrix(*args, np.eye(4)[0], H, Gam, current=True,
                                                 c1c=c1c)[:, READS[0]]
                cell.append((E @ A @ Ei, E @ b, p))
        cells.append(cell)
    return cells


def scale(loop, a, tau) -> np.ndarray:
    """Diagonal weights of the LMIs: the square roots of the diagonal of the shipped loop's
    Lyapunov matrix at ``tau`` (in ``error_coordinates``), at a rate halfway to 1."""
    E = error_coordinates()
    M = E @ loop.matrix(a, tau) @ np.linalg.inv(E)
    r = 0.5 * (np.max(np.abs(np.linalg.eigvals(M))) + 1.0)
    P = sl.solve_discrete_lyapunov((M / r).T, np.eye(N_STATE))
    d = np.diag(P)
    return np.sqrt(d / np.max(d))


def box_gains(loop, a, box: dict, tau_max, groups=1, nominal_rate=None):
    """The tv's gains at ``a`` for every cell of its table, synthesised over ``box``'s corner
    plants with the C's estimator in the loop (``synthesis.loop_gains.LoopGains``), or None.
    Each plant has Lyapunov matrices of its own (a plant of the box does not switch to
    another); ``nominal_rate`` holds the nominal plant to that decay while the corners'
    is searched.

    Parameters
    ----------
    loop : loops.PredictionLoop
        The tv's loop of the C whose estimator and split the gains go with.
    a : float
    box : dict
        {parameter: relative half-width}.
    tau_max : float
        The delays [0, tau_max] the gains are for [s].
    groups : int
        Lyapunov matrices of a plant over the cells.
    nominal_rate : float, optional
        The decay the nominal plant's loop must keep, in (0, 1).
    """
    # a gain per cell of tau, a current estimator, the loop of one sample (no hold)
    if not (loop.per_cell and loop.reads_next_sample and loop.n_state == N_STATE):
        raise CertifyError(f"retuning needs a design told tau with a current estimator and "
                           f"tabulated gains, without a hold (the certified tv), got "
                           f"{loop.design.name}")
    edges = loop.table_edges
    cells = box_cells(loop, a, box, edges, tau_max)
    floor = float(np.exp(-loop.model.spec.sigma * loop.T))
    return loop_gains.synthesise(cells, READS, floor=floor, scale=scale(loop, a, 0.5 * tau_max),
                                 groups=groups,
                                 rates=None if nominal_rate is None else {0: nominal_rate})


def retuned_tables(tables: dict, gains: dict) -> dict:
    """``tables`` (``synthesis.store.tables``' of the tv) with the rows of the alpha nodes in
    ``gains`` ({alpha: (cells, 4)}) replaced, for ``codegen.generate(model, tables=...)``."""
    out = {**tables, "L": [list(map(list, r)) for r in tables["L"]]}
    nodes = np.asarray(tables["alpha"], float)
    for a, L in gains.items():
        i = int(np.argmin(np.abs(nodes - a)))
        if abs(nodes[i] - a) > 1e-12:
            raise CertifyError(f"alpha = {a:g} is no node of the table (nodes: "
                               f"{', '.join(f'{v:g}' for v in nodes)})")
        L = np.asarray(L, float)
        if L.shape != np.shape(out["L"][i]):
            raise CertifyError(f"the gains at alpha = {a:g} must have shape "
                               f"{np.shape(out['L'][i])}, got {L.shape}")
        out["L"][i] = L.tolist()
    return out


__all__ = ["READS", "box_cells", "box_gains", "error_coordinates", "retuned_tables", "scale"]
