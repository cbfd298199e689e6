"""State feedback for commands up to d samples late: how far the method can go beyond T.

The model of a sample (``ncsgs.symbolic.long_delay``): command j arrives at jT + tau_j,
tau_j in [0, d T], the actuator applies the newest that has arrived, so with the boundaries
e_0 >= ... >= e_{d-1} of the sample (e_0 = min(tau_k, T), e_i = min(e_{i-1},
clamp(tau_{k-i} - i T, 0, T)))

    x(k+1) = Phi x(k) + Gd0(e0) u(k) + sum_{i=1..d} (Gd0(e_i) - Gd0(e_{i-1})) u(k-i),

e_d = 0 (Gd0(0) = Gamma), on the augmented state xi = [x1, x2, u(k-1), ..., u(k-d), x_a]
(x_a+ = x_a + c1 x1, as (4.16)).  For d = 2 the matrices depend on the two newest delays,
so the loop switches between *modes* (cell of tau_k, class of tau_{k-1}): the class is
"arrived" for tau_{k-1} < T (then e1 = 0 and u(k-2) no longer acts, whatever the cell) or
the cell of tau_{k-1} above T.  The next mode's class is the cell of this tau_k: a mode's
successors are the modes whose class is its cell (constrained switching).  For d > 2 the
history would multiply the modes, so a mode is the cell of tau_k alone, every older
boundary ranges over [0, e_0] and one Lyapunov matrix serves every mode (``Mode.lyapunov``;
for slow plants, whose delay the method has room for).  Over a mode, (A, B) is affine in
each Gd0(e_i), each of which lies in the parallelogram that encloses Gd0 over its interval
(``enclosure.delay_parallelogram``), so the products of their vertices cover it (4^d of
them for d > 2: ``MAX_SAMPLES``).

The gains are the tv's (u = -L xi, L per mode: told tau_k, it remembers tau_{k-1}), the
robust design's (L per class of tau_{k-1}, which the actuator acknowledged) or one common
gain.  For every mode m, vertex (A, B) and successor s, with a Lyapunov matrix Q per mode
(or one) and Daafouz & Bernussou's slack G per gain (so that modes sharing a gain keep their
own Q):

    [[rho^2 (G + G^T - Q_m), (A G - B Y)^T], [A G - B Y, Q_s]] >= 0,     L = Y G^-1

proves the decay rho of the state feedback for every delay sequence in [lo, hi].  Nothing
is trusted: ``ncsgs.certify.long_delay`` proves the gains again outside the solver.  The
observer does not change the answer: a current estimator told the delays (tv told tau_k,
robust acknowledged tau_{k-1}) predicts with the exact split, so its error
e+ = (I - H C Phi) e is autonomous and the loop is a cascade of two stable systems.

Behind a node that holds every command ``hold`` samples (``held_modes``) the commands keep
their order and a sample depends on the one delay beyond the hold: a mode per cell of it.
A gain of these modes is a step of the tv's held kind that assumes the delay of the command
landing in the sample ahead (``guess_form``).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np
import scipy.linalg as sl
from scipy.optimize import brentq

from ncsgs.errors import NcsgsValueError

from .enclosure import delay_parallelogram
from .sdp import SDP, T as transpose, bmat
from .switched import KAPPA, RHO_MAX, fastest, rounded
from .switched import coordinates as switched_coordinates

#: the most samples of delay (4^d vertices a mode beyond 2)
MAX_SAMPLES = 5
#: the gains a design can be scheduled on (what its step is told)
GAINS = ("mode", "previous", "common")


@dataclass(frozen=True)
class Mode:
    """One mode of the loop: tau_k in cell ``cell``, tau_{k-1} in class ``before``
    (-1: arrived before kT, or not told apart (d > 2); else the cell of tau_{k-1}, above T)."""

    cell: int
    before: int
    vertices: tuple          # ((A (3 + d, 3 + d), B (3 + d,)), ...)
    successors: tuple        # indices of the modes that can follow
    lyapunov: int            # the index of its Lyapunov matrix


@dataclass
class LongDelayGains:
    """The synthesis at one alpha."""

    edges: np.ndarray        # (N + 1,) cells of tau [s]
    modes: list              # [Mode]
    L: np.ndarray            # (modes, 3 + d) the gain of each mode
    rho: float               # the rate its LMIs were solved for
    rho_best: float          # the fastest feasible rate found


def check_edges(edges, T) -> np.ndarray:
    """``edges`` as an increasing array within [0, MAX_SAMPLES T] (NcsgsValueError otherwise)."""
    e = np.asarray(edges, float)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0):
        raise NcsgsValueError(f"edges must be increasing, got {list(e)}")
    top = MAX_SAMPLES * T
    if e[0] < 0 or e[-1] > top * (1 + 1e-12):
        raise NcsgsValueError(f"edges must lie in [0, {MAX_SAMPLES}T] = [0, {top:g}] s, got "
                              f"[{e[0]:g}, {e[-1]:g}]")
    return e


def samples(edges, T) -> int:
    """d: the samples of delay the cells reach (at least 2: the state keeps u(k-2))."""
    return max(2, int(np.ceil(edges[-1] / T - 1e-9)))


def _clamp(t, T):
    return min(max(t, 0.0), T)


def _gd0_vertices(node, T, lo, hi):
    """Points enclosing Gd0 over [lo, hi] in [0, T]: Gamma at 0 and 0 at T exactly, else the
    parallelogram's four vertices."""
    if hi <= 0.0:
        return [np.asarray(node.Gam, float)]
    if lo >= T:
        return [np.zeros(2)]
    return list(delay_parallelogram(node.a1, node.a2, node.b2, T, lo, hi))


def plant_matrices(node, gs):
    """(A, B) of the augmented model (module docstring) for [Gd0(e_0), ..., Gd0(e_{d-1})]
    = ``gs``: A (3 + d, 3 + d), B (3 + d,)."""
    d = len(gs)
    n = 3 + d
    A, B = np.zeros((n, n)), np.zeros(n)
    A[:2, :2] = node.Phi
    full = [np.asarray(g, float) for g in gs] + [np.asarray(node.Gam, float)]
    for i in range(1, d + 1):                    # u(k-i) acts over [e_i, e_{i-1})
        A[:2, 1 + i] = full[i] - full[i - 1]
    for i in range(1, d):                        # u(k-i) becomes u(k-i-1)
        A[2 + i, 1 + i] = 1.0
    A[n - 1, 0], A[n - 1, n - 1] = node.c1, 1.0
    B[:2], B[2] = full[0], 1.0
    return A, B


def modes(node, T, edges) -> list:
    """Every ``Mode`` of the loop over the cells ``edges`` (in [0, MAX_SAMPLES T]) at ``node``
    (module docstring: by the two newest delays up to 2T, by tau_k alone beyond)."""
    edges = check_edges(edges, T)
    d = samples(edges, T)
    cells = list(zip(edges[:-1], edges[1:]))
    if d > 2:
        out = []
        for i, (lo, hi) in enumerate(cells):
            e0 = (_clamp(lo, T), _clamp(hi, T))
            older = _gd0_vertices(node, T, 0.0, e0[1])
            verts = tuple(plant_matrices(node, (g0, *rest)) for g0 in
                          _gd0_vertices(node, T, *e0) for rest in product(older, repeat=d - 1))
            out.append(Mode(i, -1, verts, tuple(range(len(cells))), 0))
        return out
    late = [j for j, (lo, hi) in enumerate(cells) if hi > T]    # can arrive after the next kT
    classes = ([-1] if cells[0][0] < T else []) + late
    out = []
    for i, (lo, hi) in enumerate(cells):
        e0 = (_clamp(lo, T), _clamp(hi, T))
        for c in classes:
            if c == -1:
                e1 = (0.0, 0.0)
            else:
                lj, hj = cells[c]
                e1 = (min(e0[0], _clamp(lj - T, T)), min(e0[1], _clamp(hj - T, T)))
            verts = tuple(plant_matrices(node, (g0, g1)) for g0, g1 in
                          product(_gd0_vertices(node, T, *e0), _gd0_vertices(node, T, *e1)))
            out.append((i, c, verts))
    # tau_k in cell i makes the next class i if that cell reaches beyond T, "arrived" if it
    # lies below (a cell across T can be either)
    index = {(i, c): n for n, (i, c, _) in enumerate(out)}
    result = []
    for n, (i, c, verts) in enumerate(out):
        lo, hi = cells[i]
        nxt = ([i] if hi > T else []) + ([-1] if lo < T else [])
        succ = tuple(index[(m, k)] for m in range(len(cells)) for k in nxt)
        result.append(Mode(i, c, verts, succ, n))
    return result


def held_modes(node, T, hold, edges) -> list:
    """Every ``Mode`` of the loop behind a hold of ``hold`` >= 1 samples (d = hold + 1): the
    node applies command j at (j + hold) T + sigma_j, sigma_j in the cells ``edges`` (within
    [0, T]), so the commands keep their order and sample k sees u(k - d) until sigma_{k-hold},
    then u(k - hold); u(k) and the younger commands wait.  One mode per cell of that sigma,
    each with its Lyapunov matrix, any after any.  (The tv's own C behind its hold is
    ``certify.loops.held_loop_matrix``; this is the state feedback of any design on it.)"""
    if not (isinstance(hold, int) and 1 <= hold < MAX_SAMPLES):
        raise NcsgsValueError(f"hold must be a whole number in [1, {MAX_SAMPLES - 1}], "
                              f"got {hold!r}")
    edges = check_edges(edges, T)
    if edges[-1] > T * (1 + 1e-12):
        raise NcsgsValueError(f"the delay beyond the hold lies in [0, T] = [0, {T:g}] s, got "
                              f"edges up to {edges[-1]:g}")
    cells = list(zip(edges[:-1], edges[1:]))
    waiting = [np.zeros(2)] * hold                   # Gd0(T) = 0: not in force yet
    return [Mode(i, -1, tuple(plant_matrices(node, (*waiting, g))
                              for g in _gd0_vertices(node, T, lo, hi)),
                 tuple(range(len(cells))), i)
            for i, (lo, hi) in enumerate(cells)]


def _gd0(node, T, sigma):
    """Gd0(sigma) = Gamma(T - sigma) at ``node`` (the part of a sample after sigma)."""
    M = np.zeros((3, 3))
    M[:2, :2] = [[0.0, 1.0], [-node.a2, -node.a1]]
    M[1, 2] = node.b2
    return sl.expm(M * (T - sigma))[:2, 2]


def guess_form(node, T, L) -> tuple:
    """A gain of the held modes (hold = 1) as the step of the tv behind its hold computes
    one: (guess, K).

    L = [Lx1, Lx2, L1, L2, La] acts on x(kT), u(k-1), u(k-2) and x_a (``held_modes``).  The
    tv's held step (``certify.loops.held_loop_matrix``) predicts X = x((k+1)T) = Phi x
    + Gd0(sigma_{k-1}) u(k-1) + (Gamma - Gd0(sigma_{k-1})) u(k-2), integrates x_a on to
    (k+1)T and sends u(k) = -Kx X - Kd u(k-1) - Ka (x_a + c1 x1).  A step that is not told
    sigma_{k-1} (robust: its acknowledgement comes a sample later) assumes ``guess``; the
    gain L is that law exactly when Ka = La, Kx = (Lx - Ka c1 e1) Phi^-1,
    Kx (Gamma - Gd0(guess)) = L2 and Kd = L1 - Kx Gd0(guess).

    Returns
    -------
    guess : float
        The assumed delay beyond the hold, in [0, T] [s].
    K : ndarray, shape (4,)
        [Kx1, Kx2, Kd, Ka].

    Raises
    ------
    NcsgsValueError
        If ``L`` has not 5 entries, or no guess in [0, T] gives it.
    """
    L = np.asarray(L, float)
    if L.shape != (5,):
        raise NcsgsValueError(f"L must be a gain on x(kT), u(k-1), u(k-2), x_a (5 entries), "
                              f"got shape {L.shape}")
    Ka = L[4]
    Kx = np.linalg.solve(np.asarray(node.Phi, float).T, L[:2] - Ka * node.c1 * np.r_[1.0, 0.0])
    gam = np.asarray(node.Gam, float)

    def miss(s):
        return float(Kx @ (gam - _gd0(node, T, s))) - L[3]
    grid = np.linspace(0.0, T, 65)
    miss_grid = [miss(s) for s in grid]
    for a, b, fa, fb in zip(grid, grid[1:], miss_grid, miss_grid[1:]):
        if fa == 0.0 or fa * fb < 0.0:
            g = a if fa == 0.0 else brentq(miss, a, b, xtol=1e-15 * T, rtol=1e-15)
            return g, np.r_[Kx, L[2] - Kx @ _gd0(node, T, g), Ka]
    raise NcsgsValueError("no delay beyond the hold in [0, T] puts this gain in the held "
                          "step's form (its u(k-2) entry is out of reach)")


def coordinates(node, d=2) -> np.ndarray:
    """W (3 + d, 3 + d): well-conditioned LMI coordinates W xi, ``switched.coordinates`` (from
    the NDC design's loop on [x1, x2, u(k-1), x_a]) with every older command weighted like
    u(k-1)."""
    W4 = switched_coordinates(node, 12)
    n = 3 + d
    W = np.zeros((n, n))
    keep = [0, 1, 2, n - 1]
    W[np.ix_(keep, keep)] = W4
    for i in range(3, n - 1):
        W[i, i] = W4[2, 2]
    return W


def state_size(mode_list) -> int:
    """3 + d: the augmented state's size of these modes."""
    return mode_list[0].vertices[0][0].shape[0]


def scaled(node, mode_list) -> list:
    """Every mode's vertices (A, B) in the LMI coordinates W xi (``coordinates``)."""
    W = coordinates(node, state_size(mode_list) - 3)
    Wi = np.linalg.inv(W)
    return [[(W @ A @ Wi, W @ B) for A, B in m.vertices] for m in mode_list]


def gain_groups(mode_list, gains) -> list:
    """The gain index of every mode: its own (``mode``), its class of tau_{k-1}
    (``previous``) or one for all (``common``)."""
    if gains not in GAINS:
        raise NcsgsValueError(f"gains must be one of {', '.join(GAINS)}, got {gains!r}")
    if gains == "mode":
        return list(range(len(mode_list)))
    if gains == "common":
        return [0] * len(mode_list)
    keys = sorted({m.before for m in mode_list})
    return [keys.index(m.before) for m in mode_list]


def lmis(scaled, mode_list, rho, groups):
    """The SDP of the LMIs (module docstring) at ``rho``, on the vertices ``scaled`` (per
    mode, in LMI coordinates), and a function of its solution giving each group's gain."""
    n = state_size(mode_list)
    sdp = SDP()
    Q = [sdp.symmetric(n) for _ in range(max(m.lyapunov for m in mode_list) + 1)]
    ng = max(groups) + 1
    G = [sdp.matrix(n, n) for _ in range(ng)]
    Y = [sdp.matrix(1, n) for _ in range(ng)]
    eye, r2 = np.eye(n), rho * rho
    for q in Q:
        sdp.lmi(lambda x, q=q: q(x) - eye, [q])
        sdp.lmi(lambda x, q=q: KAPPA * eye - q(x), [q])
    for m, mode in enumerate(mode_list):
        g, qm = groups[m], Q[mode.lyapunov]
        for A, B in scaled[m]:
            for qs in {mode_list[s].lyapunov: Q[mode_list[s].lyapunov]
                       for s in mode.successors}.values():
                def F(x, g=g, qm=qm, qs=qs, A=A, B=B):
                    Gx = G[g](x)
                    AG = A @ Gx - B[:, None] * Y[g](x)
                    return bmat([[r2 * (Gx + transpose(Gx) - qm(x)), transpose(AG)],
                                 [AG, qs(x)]])
                sdp.lmi(F, [qm, G[g], Y[g]] + ([] if qs is qm else [qs]))

    def gains(x):
        return [np.linalg.solve(G[g](x).T, Y[g](x).ravel()) for g in range(ng)]
    return sdp, gains


def synthesise(node, T, edges, gains="mode", *, floor, margin=0.01,
               hold=0) -> LongDelayGains | None:
    """The fastest certifiable decay's gains (+ ``margin``) at ``node``, or None.

    Parameters
    ----------
    node : synthesis.problem.Node
        The plant at one operating point.
    T : float
        Sampling period [s].
    edges : array_like, shape (N + 1,)
        The cells of tau [s], within [0, MAX_SAMPLES T].
    gains : {'mode', 'previous', 'common'}
        What the gain is scheduled on (``gain_groups``).
    floor : float
        The fastest decay looked for, in (0, 1) (the spec's exp(-sigma T)); at 0 the slack
        G = 0 would meet every LMI.
    margin : float
        The gains are solved this much slower than the fastest decay (their analytic
        centre is then away from the boundary).
    hold : int
        0: commands applied on arrival (``modes``); else the node holds every command
        ``hold`` samples and ``edges`` are the cells of the delay beyond the hold
        (``held_modes``).

    Returns
    -------
    LongDelayGains or None
        None when no decay up to ``switched.RHO_MAX`` is feasible.
    """
    if not 0.0 < floor < 1.0:
        raise NcsgsValueError(f"floor must be in (0, 1), got {floor!r}")
    mode_list = held_modes(node, T, hold, edges) if hold else modes(node, T, edges)
    groups = gain_groups(mode_list, gains)
    vertices = scaled(node, mode_list)
    best = fastest(lambda r: lmis(vertices, mode_list, r, groups)[0].feasible(), floor)
    if best is None:
        return None
    for rho in (min(best + margin, RHO_MAX), best):
        sdp, gain_of = lmis(vertices, mode_list, rho, groups)
        x = sdp.solve()
        if x is not None:
            L = np.array(gain_of(x)) @ coordinates(node, state_size(mode_list) - 3)
            return LongDelayGains(np.asarray(edges, float), mode_list,
                                  rounded(L[groups], 9), rho, best)
    return None


__all__ = ["Mode", "LongDelayGains", "modes", "held_modes", "guess_form", "scaled",
           "synthesise", "gain_groups", "plant_matrices", "samples", "state_size",
           "MAX_SAMPLES", "GAINS"]
