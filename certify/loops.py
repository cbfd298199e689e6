"""The closed loop as the generated C runs it, linearised at a frozen alpha.

State (deviations about the operating point of alpha):

    z = [x1, x2, u_h, x1^, x2^, u^p, x_a]

x the plant, u_h the command the actuator holds at kT (u(k-1)), x^ and u^p the
observer, x_a the integral of y - alpha (the C keeps w = -La x_a; it rescales
w when La changes at a fixed alpha, so that x_a is what carries over).  One
sample of the step function (``codegen/templates/source.c.j2``, anti-windup
and saturation inactive):

    u     = -L1 x1^ - L2 x2^ - Ld u^p - La x_a
    x+    = Phi x + Gd1p u_h + Gd0p u          (the plant: the delay it really sees)
    u_h+  = u
    x^+   = Phi^ x^ + D1 u^p + D0 u + H[0..1] c1 (x1 - x1^)
    u^p+  = u + Hd c1 (x1 - x1^)
    x_a+  = x_a + c1 x1

(D0, D1) is the design's own model of the split: (Gamma, 0) without delay,
(0, Gamma) with the NDC buffer, (Gd0(tau), Gd1(tau)) for the time-varying
design, which is told tau.  With the buffer the plant sees tau = T whatever
the network does: that loop is time-invariant.

A current estimator (the robust design) keeps x^ = x^(k|k) and knows u(k-1):
told tau_k one sample late, it completes the prediction and corrects it with
the next sample, so that

    x^+   = (I - H C) (Phi^ x^ + D1 u^p + D0 u) + H C x+,     u^p+ = u

with (D0, D1) = (Gd0(tau_k), Gd1(tau_k)) as the C computes them; u^p = u_h.

A lost command (``lost=True``): u never reaches the actuator, which holds u_h for the
whole sample, and the next sample's acknowledgement tells the controller so
(NCSGS_COMMAND_LOST: ``held_back`` replaces u by u_h in what it predicted):

    x+    = Phi x + Gamma u_h,    u_h+ = u_h
    x^+   = Phi^ x^ + D1 u^p + D0 u_h + H[0..1] c1 (x1 - x1^),   u^p+ = u_h + Hd c1 (x1 - x1^)
    (current: x^+ = (I - H C) (Phi^ x^ + (D0 + D1) u^p) + H C x+,   u^p+ = u_h)

A lost sample: the observer is not corrected (H -> 0) and the integral not advanced
(x_a+ = x_a).  A prediction observer's sample k does both; a current estimator's
transition k -> k+1 is corrected with sample k+1 (which also carries the acknowledgement
of tau_k: without it robust completes with its assumed delay) and integrates sample k
(``PredictionLoop.flags``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import mpmath
import numpy as np
import sympy as sp

from ncsgs.errors import CertifyError
from ncsgs.symbolic.designs import Design, Split

from ncsgs.synthesis.enclosure import Dual, centred, delay_parallelogram, delay_slope_box

N_STATE = 7
#: error bounds of the C's design functions, relative (Phi, H, closed-form gains) or relative
#: to |Gamma| (Gd0, Gd1): tests/test_runtime.py holds double to 1e-12; the float build measured
#: 4e-7 (Phi), 1.2e-6 (Gd0, Gd1 / |Gamma|), 3.6e-7 (the observer gain), 2.3e-6 (the thesis's
#: tv gains) over 2000 random (alpha, tau); the float bounds here are 2.5x those.
C_ROUNDING = {"double": {"phi": 1e-12, "gamma": 1e-12, "h": 1e-12, "gains": 1e-12},
              "float": {"phi": 1e-6, "gamma": 3e-6, "h": 1e-6, "gains": 6e-6}}
#: unit roundoff of the step's own arithmetic, times the longest sum of products (8 terms)
ARITHMETIC = {"double": 8 * 2.0 ** -53, "float": 8 * 2.0 ** -24}
#: relative error of the plant's closed forms in float64 (symbolic.verify: < 1e-13)
PLANT_ROUNDING = 1e-13


def loop_matrix(Phi, G0p, c1, Phi_c, D0, D1, L, H, Gam, absolute=False, current=False,
                c1c=None, lost=False, corrected=True, integrated=True):
    """The 7 x 7 loop matrix of one sample (see the module docstring).

    With ``absolute=True`` every term enters by its absolute value: the sums of
    |terms| that bound what relative rounding of the inputs can move an entry.

    Parameters
    ----------
    Phi : (2, 2)  plant transition
    G0p : (2,)    plant's Gd0 of this sample (its Gd1 = Gam - G0p)
    c1 : float    output gain
    Phi_c, D0, D1 : (2, 2), (2,), (2,)   the controller's model
    L : (4,)  [L1, L2, Ld, La]
    H : (3,)  [H1, H2, Hd]
    Gam : (2,)  Gamma(T) of the plant
    current : bool
        A current estimator (the robust design), see the module docstring.
    c1c : float, optional
        The controller's model of c1 (default: the plant's).
    lost : bool
        This sample's command is lost (the module docstring); ``G0p`` is then unused.
    corrected, integrated : bool
        False: the observer is not corrected, the integral not advanced (a lost sample:
        ``PredictionLoop.flags`` says which sample each reads).
    """
    f = np.abs if absolute else (lambda v: v)
    c1c = c1 if c1c is None else c1c
    M = np.zeros((N_STATE, N_STATE))
    k = np.zeros(N_STATE)                 # u = k . z
    k[3], k[4], k[5], k[6] = -L[0], -L[1], -L[2], -L[3]
    e = np.zeros(N_STATE)                 # c1 (x1 - x1^)
    e[0], e[3] = c1, -c1c
    # what reaches the plant's input in this sample, as a row over z: u, or u_h if lost
    applied = np.eye(N_STATE)[2] if lost else k
    M[0:2, 0:2] = f(Phi)
    if lost:
        M[0:2, 2] = f(Gam)
    else:
        M[0:2, 2] = f(Gam - G0p)
        M[0:2] += f(np.outer(G0p, k))
    M[2] = f(applied)
    M[3:5, 3:5] = f(Phi_c)
    if current and lost:           # the completion with Gd0 (u - u_h) is dropped
        M[3:5, 5] = f(D0 + D1)
    else:
        M[3:5, 5] = f(D1)
        M[3:5] += f(np.outer(D0, applied))
    if current:
        # x^+ = J pred + H c1 x1+, J = I - H [c1, 0]; absolute: |J| |pred| + |H c1| |x1+ row|
        if corrected:
            J = np.eye(2) - np.outer(H[:2], [c1c, 0.0])
            pred = M[3:5].copy()
            M[3:5] = f(J) @ pred + f(np.outer(H[:2] * c1, M[0]))
        M[5] = f(applied)
    elif corrected:
        M[3:5] += f(np.outer(H[:2], e))
        M[5] = f(applied) + f(H[2] * e)
    else:
        M[5] = f(applied)
    M[6, 6] = 1.0
    M[6, 0] = f(c1) if integrated else 0.0
    return M


def buffered_loop_matrix(Phi, c1, Phi_c, Gam_c, L, H, Gam, buffer, absolute=False, c1c=None,
                         lost=False, corrected=True, integrated=True):
    """The loop matrix of one sample behind an NDC buffer of ``buffer`` = d > 1 samples.

    State: ``loop_matrix``'s seven, then the d - 1 commands in the buffer, q_0 (in force
    from the next sample) ... q_(d-2) (the last sent).  The step (``codegen`` source, the
    ``buffer`` trait) runs the law on the state predicted for (k + d - 1) T:

        p     = Phi^ x^ + Gamma^ u^p + H[0..1] e,   e = c1 x1 - c1^ x1^   (x^+ = p)
        s     = p, then s = Phi^ s + Gamma^ q_j for j = 0 .. d - 3
        u     = -L1 s1 - L2 s2 - Ld q_(d-2) - La x_a
        x+    = Phi x + Gamma u_h,  u_h+ = q_0,  u^p+ = q_0 (known exactly),  q+ = (q_1 .. u)
        x_a+  = x_a + c1^ s1 + e

    A lost command (``lost``): q_0 never arrives, the actuator holds u_h and the next step
    is told (u_h+ = u^p+ = u_h).  A lost sample: e = 0 (``corrected``) and the integral holds
    (``integrated``).  With ``absolute=True`` every product and sum is taken of absolute
    values (a bound on what relative errors of the inputs can move each entry).

    Returns
    -------
    ndarray, shape (7 + d - 1, 7 + d - 1)
    """
    f = np.abs if absolute else (lambda v: v)
    c1c = c1 if c1c is None else c1c
    d = int(buffer)
    n = N_STATE + d - 1
    unit = np.eye(n)
    q = [N_STATE + j for j in range(d - 1)]
    e = np.zeros(n)
    if corrected:
        e[0], e[3] = f(c1), f(-c1c)
    p = f(Phi_c) @ unit[3:5] + np.outer(f(Gam_c), unit[5]) + np.outer(f(H[:2]), e)
    S = p
    for j in range(d - 2):
        S = f(Phi_c) @ S + np.outer(f(Gam_c), unit[q[j]])
    sign = 1.0 if absolute else -1.0        # u = -L . (s, q_(d-2), x_a)
    k = sign * (f(L[0]) * S[0] + f(L[1]) * S[1] + f(L[2]) * unit[q[-1]] + f(L[3]) * unit[6])
    M = np.zeros((n, n))
    M[0:2, 0:2] = f(Phi)
    M[0:2, 2] = f(Gam)
    nxt = unit[2] if lost else unit[q[0]]
    M[2] = nxt
    M[3:5] = p
    M[5] = nxt
    M[6, 6] = 1.0
    if integrated:
        M[6] += f(c1c) * S[0] + e
    for j in range(d - 2):
        M[q[j]] = unit[q[j + 1]]
    M[q[-1]] = k
    return M


def held_loop_matrix(Phi, G0p, c1, Phi_c, D0, D1, L, H, Gam, buffer, absolute=False,
                     c1c=None, lost=False, corrected=True, integrated=True):
    """The loop matrix of one sample of the tv behind a hold of d - 1 > 0 samples.

    The node applies command k at (k + d - 1) T + sigma_k (sigma_k = max(tau_k - (d - 1) T,
    0) in [0, T]), so the commands never overtake each other and the plant's state d - 1
    samples on is fixed by the commands already sent.  The step (``codegen`` source, the
    ``held`` design) keeps the predictions of x1 at kT ... (k + d - 2) T and of the state at
    (k + d - 1) T; with them and the plant's the loop depends on sigma_k alone.  State:

        z = [X1, X2, u_h, P1, P2, u^p, x_a, x1(k) ... x1(k+d-2), p(k) ... p(k+d-2)]

    X the plant's state at (k + d - 1) T, u_h = u(k-1) (the command that lands just before
    it), P the prediction of X (the step's dev, completed), u^p = u_h (known exactly),
    x_a the integral, x1(k + j) the plant's x1 and p(k + j) their predictions.  One step:

        e     = c1 x1(k) - c1^ p(k)                      (the innovation; 0 without a sample)
        P~    = P + Phi^(d-1) H e,   p~(k+j) = p(k+j) + (Phi^j H)_1 e
        u     = -L1 P~1 - L2 P~2 - Ld u^p - La x_a
        X+    = Phi X + Gd0(sigma) u + Gd1(sigma) u_h,   P+ = Phi^ P~ + D0 u + D1 u^p
        u_h+  = u^p+ = u,   x_a+ = x_a + c1^ P~1 + e   (held without a sample)
        x1+   = (x1(k+1) ... x1(k+d-2), X1),   p+ = (p~(k+1) ... p~(k+d-2), P~1)

    A lost command (``lost``): it never lands, so the actuator holds u_h over the whole
    sample (X+ = Phi X + Gamma u_h, u_h+ = u_h); the step is not told (behind the hold there
    is no such flag), so u^p+ = u, and its innovation finds the difference d - 1 samples
    later.  With ``absolute=True`` every product and sum is taken of absolute values, the
    C's completion of P (Phi^ P~ + Gamma^ u^p + Gd0 (u - u^p)) included (a bound on what
    relative errors of the inputs can move each entry).

    Returns
    -------
    ndarray, shape (7 + 2 (d - 1), 7 + 2 (d - 1))
    """
    f = np.abs if absolute else (lambda v: v)
    c1c = c1 if c1c is None else c1c
    d = int(buffer)
    n = N_STATE + 2 * (d - 1)
    unit = np.eye(n)
    px = [N_STATE + j for j in range(d - 1)]            # the plant's x1(k + j)
    pc = [N_STATE + d - 1 + j for j in range(d - 1)]    # their predictions
    e = np.zeros(n)
    if corrected:
        e[px[0]], e[pc[0]] = f(c1), f(-c1c)
    h = [np.asarray(H[:2], float)]
    for _ in range(d - 1):
        h.append(Phi_c @ h[-1])
    if absolute:                  # the C's Phi^j H, each product of absolute values
        h = [np.abs(H[:2])]
        for _ in range(d - 1):
            h.append(np.abs(Phi_c) @ h[-1])
    Pt = unit[3:5] + np.outer(h[d - 1], e)             # the corrected prediction P~
    sign = 1.0 if absolute else -1.0
    k = sign * (f(L[0]) * Pt[0] + f(L[1]) * Pt[1] + f(L[2]) * unit[5] + f(L[3]) * unit[6])
    M = np.zeros((n, n))
    if lost:
        M[0:2] = f(Phi) @ unit[0:2] + np.outer(f(Gam), unit[2])
        M[2] = unit[2]
    else:
        M[0:2] = f(Phi) @ unit[0:2] + np.outer(f(G0p), k) + np.outer(f(Gam - G0p), unit[2])
        M[2] = k
    if absolute:                  # as the C completes it: Gamma^ u^p + Gd0 (u - u^p)
        M[3:5] = (f(Phi_c) @ Pt + np.outer(np.abs(D0) + np.abs(D1), unit[5])
                  + np.outer(np.abs(D0), k + unit[5]))
    else:
        M[3:5] = Phi_c @ Pt + np.outer(D0, k) + np.outer(D1, unit[5])
    M[5] = k
    M[6, 6] = 1.0
    if integrated:
        M[6] += f(c1c) * Pt[0] + e
    for j in range(d - 2):
        M[px[j]] = unit[px[j + 1]]
        M[pc[j]] = unit[pc[j + 1]] + f(h[j + 1][0]) * e
    M[px[-1]] = unit[0]
    M[pc[-1]] = Pt[0]
    return M


def affine_margin(matrix, args, moves):
    """Entrywise bound on |matrix(*args') - matrix(*args)| over every args' that moves each of
    ``moves`` = [(b, {argument index: direction})] by at most b times its direction (the
    moves independent; ``matrix`` affine in them, as the loop matrices are in the plant's
    Phi, Gamma, Gd0 and in the C's split): the sum of b |the move's unit difference|, each
    widened by a bound on its rounding (``matrix(..., absolute=True)``, the sums of
    |terms|)."""
    base, base_abs = matrix(*args), matrix(*args, absolute=True)
    E = np.zeros_like(base)
    for b, delta in moves:
        moved = list(args)
        for i, v in delta.items():
            moved[i] = np.asarray(args[i], float) + v
        E += b * (np.abs(matrix(*moved) - base)
                  + 1e-12 * (matrix(*moved, absolute=True) + base_abs))
    return E


@dataclass
class Cell:
    """One interval of tau with the loop matrices at the vertices of its enclosure."""

    lo: float
    hi: float
    vertices: list            # (7, 7) arrays: the loop over the cell is in their convex hull
    rounding: np.ndarray      # (7, 7) entrywise bound on what rounding adds to any of them


class PredictionLoop:
    """The loop of a design of the common step core (digital, NDC, time-varying).

    Parameters
    ----------
    model : Model
        The plant's exact linearisation family (plant side).
    backend : runtime Library
        The generated C whose gains and model matrices close the loop (controller side).
    design : Design
    real : {'double', 'float'}
        Precision the C was built in (sets the rounding margin).
    """

    def __init__(self, model, backend, design: Design, real="double"):
        self.model, self.backend, self.design = model, backend, design
        self.T = model.spec.T
        self.eps = C_ROUNDING[real]
        self.arith = ARITHMETIC[real]
        self._sym = None
        self._plants = {}
        # gains from tables: constant on each cell of tau; the C picks the cell by
        # (int)(tau CELLS / T), which rounding can move across an edge by a few ulps
        self.tabulated = design.tabulated(model.spec)
        self.per_cell = self.tabulated and design.needs_tau      # a gain per cell of tau
        self.table_edges = design.synthesis(model.spec).edges(self.T) if self.per_cell else None
        self.edge_slack = 8 * np.finfo(np.float32 if real == "float" else np.float64).eps * self.T
        #: the d of the NDC's buffer (``buffered_loop_matrix`` for d > 1) or of the tv's hold
        #: (``held``: ``held_loop_matrix``), 0 for a design without one
        self.buffer = design.step_traits(model.spec)["buffer"]
        self.held = design.held
        #: the loop's state dimension
        self.n_state = N_STATE + (2 if self.held else 1) * max(self.buffer - 1, 0)

    def cell_edges(self, lo, hi, n_cells):
        """Edges of the certificate's cells over [lo, hi]: the tables' cells where the gains
        are tabulated (they are constant there), else ``n_cells`` equal ones."""
        if not self.per_cell:
            return np.linspace(lo, hi, n_cells + 1)
        hold = self.T * (self.buffer - 1) if self.held else 0.0   # tau = hold + sigma
        inner = [hold + e for e in self.table_edges if lo < hold + e < hi]
        return np.array([lo, *inner, hi])

    # -- the plant and the controller at a point ------------------------------
    def _plant(self, a):
        # kept per alpha: the searches ask for hundreds of matrices at one alpha, and the
        # closed forms cost more than the loop matrix built from them
        key = float(a)
        if key not in self._plants:
            a1, a2, b2, c1 = (float(v) for v in self.model.linearisation(a))
            Phi, Gam = self.model.zoh(a)
            self._plants[key] = ((a1, a2, b2, c1), Phi, Gam)
        return self._plants[key]

    def plant_tau(self, tau):
        """The delay within its sample the plant sees when the network delays the command by
        ``tau``: T behind the NDC's buffer, sigma behind the tv's hold."""
        return self.T if self.design.split is Split.BUFFERED else self.design.sigma(tau, self.T)

    def controller(self, a, tau):
        """(Phi^, D0, D1, L (4,), H (3,)) as the C computes them for a command of delay ``tau``
        (a current estimator is told it one sample late)."""
        b = self.backend
        Phi_c, Gam_c = b.zoh(a)
        d = self.design
        if d.split is Split.SCHEDULED:
            D0, D1 = b.delay_input(a, tau)
        elif d.split is Split.BUFFERED:
            D0, D1 = np.zeros(2), Gam_c
        else:
            D0, D1 = Gam_c, np.zeros(2)
        K, Hk = b.gains(d, a, tau if d.needs_tau else None)
        L, H = np.zeros(4), np.zeros(3)
        ks, hs = d.slots()
        L[list(ks)], H[list(hs)] = K, Hk
        return Phi_c, D0, D1, L, H

    @property
    def reads_next_sample(self) -> bool:
        """Transition k -> k+1 is corrected with sample k+1 (a current estimator), so a lost
        sample touches the transition before it as well (``flags``)."""
        return bool(self.design.current)

    def flags(self, sample_lost=False, next_lost=False) -> dict:
        """``loop_matrix``'s (corrected, integrated) of the transition k -> k+1 when sample k
        (``sample_lost``) or sample k+1 (``next_lost``) is lost, and whether tau_k is
        acknowledged to a design told it one sample late (see the module docstring)."""
        if self.reads_next_sample and not self.held:
            return {"corrected": not next_lost, "integrated": not sample_lost,
                    "acknowledged": not next_lost}
        return {"corrected": not sample_lost, "integrated": not sample_lost, "acknowledged": True}

    def _told(self, tau, acknowledged):
        """The delay the controller's model of this command is computed with."""
        if acknowledged or not self.design.step_traits(self.model.spec)["told_prev"]:
            return tau
        return self.design.step_traits(self.model.spec)["assumed"]

    def matrix(self, a, tau, lost=False, sample_lost=False, next_lost=False):
        """The loop matrix at alpha ``a`` for a command delayed by ``tau`` (the C's gains), or
        for one that is lost (``lost``: the controller was told ``tau``), with sample k or
        sample k+1 lost (``flags``)."""
        return self.matrices(a, [tau], lost, sample_lost, next_lost)[0]

    def matrices(self, a, taus, lost=False, sample_lost=False, next_lost=False) -> list:
        """``matrix(a, tau, ...)`` for each of ``taus``, the plant's split of all of them in one
        evaluation of its closed forms (a search asks for hundreds at one alpha)."""
        (a1, a2, b2, c1), Phi, Gam = self._plant(a)
        fl = self.flags(sample_lost, next_lost)
        if self.buffer > 1 and not self.held:   # time-invariant: every delay to d T, one loop
            Phi_c, _, Gam_c, L, H = self.controller(a, self.T)
            M = buffered_loop_matrix(Phi, c1, Phi_c, Gam_c, L, H, Gam, self.buffer,
                                     c1c=self.controller_c1(a), lost=lost,
                                     corrected=fl["corrected"], integrated=fl["integrated"])
            return [M] * len(taus)
        G0s = self.model.delay_input(a, np.array([self.plant_tau(t) for t in taus], float))[0]
        if self.held:
            fl.pop("acknowledged")
            out = []
            for t, G0p in zip(taus, G0s):
                Phi_c, D0, D1, L, H = self.controller(a, self.plant_tau(t))
                out.append(held_loop_matrix(Phi, G0p, c1, Phi_c, D0, D1, L, H, Gam, self.buffer,
                                            c1c=self.controller_c1(a), lost=lost, **fl))
            return out
        return [loop_matrix(Phi, G0p, c1, *self.controller(a, self._told(t, fl["acknowledged"])),
                            Gam, current=self.design.current, c1c=self.controller_c1(a),
                            lost=lost, corrected=fl["corrected"], integrated=fl["integrated"])
                for t, G0p in zip(taus, G0s)]

    def controller_c1(self, a):
        """The controller's c1 at ``a`` (None: the plant's; they differ on another plant)."""
        return None

    @property
    def time_invariant(self) -> bool:
        """The loop does not depend on the network's delay (the NDC buffer)."""
        return self.design.split is Split.BUFFERED

    # -- rigorous enclosures over cells of tau ---------------------------------
    def plant_vertices(self, a, lo, hi):
        """[(Phi, Gam, c1, G0 vertices (m, 2))] whose loop matrices span the plant's over
        delays in [lo, hi] (the plant sees ``plant_tau``); ``plant_margin`` bounds what they
        miss (``certify.box`` encloses a box of plants this way)."""
        (a1, a2, b2, c1), Phi, Gam = self._plant(a)
        if self.time_invariant:
            return [(Phi, Gam, c1, [self.model.delay_input(a, self.T)[0]])]
        return [(Phi, Gam, c1, list(delay_parallelogram(a1, a2, b2, self.T, lo, hi)))]

    def plant_margin(self, a, L, H):
        """Entrywise bound on the loop matrix's error that ``plant_vertices`` leaves (none:
        its vertices enclose the plant exactly)."""
        return 0.0

    def split_vertices(self, a, lo, hi):
        """[(Phi, Gam, c1, [(G0, (D0, D1))], r)] for a design told the delay, over delays in
        [lo, hi]: each plant's vertices ``G0`` paired with the C's split (D0, D1) of the same
        delay, every such pair in their hull to within r (4,), a bound on each component of
        (G0, D0) that the hull leaves out (None: nothing; ``split_margin`` carries it).  Here
        the plant is the model: the C's split is the plant's own, to rounding."""
        return [(Phi, Gam, c1, [(G0, (G0, Gam - G0)) for G0 in G0s], None)
                for Phi, Gam, c1, G0s in self.plant_vertices(a, lo, hi)]

    def split_margin(self, matrix, args, r):
        """Entrywise bound on what moving (G0, D0) of ``matrix(*args)`` (``loop_matrix``'s
        first nine arguments) by at most ``r`` (4,) per component moves in it (D1 = Gamma^ -
        D0 moves with D0)."""
        e = np.eye(2)
        return affine_margin(matrix, args, [(r[0], {1: e[0]}), (r[1], {1: e[1]}),
                                            (r[2], {4: e[0], 5: -e[0]}),
                                            (r[3], {4: e[1], 5: -e[1]})])

    def plant_moves(self, a) -> list:
        """``affine_margin``'s moves of the plant's (Phi, Gd0, Gamma) that its vertices leave
        out (none: they enclose the plant exactly; ``certify.box`` interpolates a box)."""
        return []

    def carried(self, E, H, c1):
        """``E`` (7, 7), an entrywise bound on the error of the plant's rows (0, 1), with what
        the controller's rows inherit of it: a current estimator's correction H c1 x1+ reads
        the plant's next x1 (``|c1|`` bounds the plant's c1)."""
        if not self.design.current:
            return E
        E = np.array(E, float)
        E[3:5] += np.outer(np.abs(H[:2]) * abs(c1), E[0])
        return E

    def cells(self, a, edges, max_split=4, lost=False, sample_lost=False, next_lost=False):
        """``Cell`` per interval [edges[i], edges[i+1]]: vertex loop matrices and a margin.

        Where the enclosure of a tau-dependent gain is not finite (the centred form
        needs narrow cells), the interval is halved, up to ``max_split`` times; a cell
        that stays unbounded has no vertices (nothing can be certified over it).
        ``lost``, ``sample_lost``, ``next_lost``: the loop of a lost command (its controller
        told a delay in the cell), of a lost sample k or k+1 (``matrix``).
        """
        if self.held:
            return [self._held_cell(a, lo, hi, lost, sample_lost)
                    for lo, hi in zip(edges[:-1], edges[1:])]
        if self.buffer > 1:
            return [self._buffered_cell(a, lo, hi, lost, sample_lost, next_lost)
                    for lo, hi in zip(edges[:-1], edges[1:])]
        out = []
        todo = [(lo, hi, 0) for lo, hi in zip(edges[:-1], edges[1:])]
        cur = self.design.current
        c1c = self.controller_c1(a)
        fl = self.flags(sample_lost, next_lost)
        ack = fl.pop("acknowledged")
        mode = dict(lost=lost, **fl)
        while todo:
            lo, hi, depth = todo.pop(0)
            mid = 0.5 * (lo + hi)
            Phi_c, D0c, D1c, L0, H = self.controller(a, self._told(mid, ack))
            gains = [None] if self.time_invariant else self._gain_vertices(a, lo, hi)
            elo, ehi = lo, hi
            if self.per_cell and not self.time_invariant:   # the delays the C may give these gains
                elo, ehi = max(0.0, lo - self.edge_slack), min(self.T, hi + self.edge_slack)
            if any(g is not None and not np.all(np.isfinite(g)) for g in gains):
                if depth < max_split:
                    todo[:0] = [(lo, mid, depth + 1), (mid, hi, depth + 1)]
                    continue
                out.append(Cell(lo, hi, [], np.full((N_STATE, N_STATE), np.inf)))
                continue
            verts, E, S = [], np.zeros((N_STATE, N_STATE)), np.zeros((N_STATE, N_STATE))
            if self.design.split is Split.SCHEDULED and ack:   # told: the C's split of its delay
                plants = self.split_vertices(a, elo, ehi)
            else:
                plants = [(Phi, Gam, c1, [(G0, (D0c, D1c)) for G0 in G0s], None)
                          for Phi, Gam, c1, G0s in self.plant_vertices(a, elo, ehi)]
            for Phi, Gam, c1, pairs, r in plants:
                for Lv in gains:
                    L = L0 if Lv is None else Lv
                    for G0, D in pairs:
                        verts.append(loop_matrix(Phi, G0, c1, Phi_c, *D, L, H, Gam, current=cur,
                                                 c1c=c1c, **mode))
                        E = np.maximum(E, self._rounding(Phi, G0, c1, Phi_c, *D, L, H, Gam, c1c,
                                                         mode))
                    if r is not None:           # the same for every pair: the loop is affine
                        G0, D = pairs[0]
                        S = np.maximum(S, self.split_margin(
                            partial(loop_matrix, current=cur, c1c=c1c, **mode),
                            (Phi, G0, c1, Phi_c, *D, L, H, Gam), r))
            # rounding of the vertices, and on top what they leave out of the loop
            E = E + S + np.max([np.broadcast_to(self.plant_margin(a, L0 if Lv is None else Lv, H),
                                            E.shape) for Lv in gains], axis=0)
            out.append(Cell(lo, hi, verts, E))
        return out

    def _buffered_cell(self, a, lo, hi, lost, sample_lost, next_lost) -> Cell:
        """The one loop behind a buffer of d > 1 samples, with a bound on its rounding: the
        plant's rows as ``_rounding``'s; each controller row is a sum of products of at most
        d + 3 quantities of the C (gains, H, Phi^ and Gamma^ up to d - 1 times, c1), each
        within its relative bound (``C_ROUNDING``), and of the step's arithmetic, which
        grows with the prediction's d - 1 stages."""
        fl = self.flags(sample_lost, next_lost)
        fl.pop("acknowledged")
        Phi_c, _, Gam_c, L, H = self.controller(a, self.T)
        c1c = self.controller_c1(a)
        eps = max(self.eps.values())
        n = self.n_state
        verts, R = [], np.zeros((n, n))
        for Phi, Gam, c1, _ in self.plant_vertices(a, lo, hi):
            args = (Phi, c1, Phi_c, Gam_c, L, H, Gam, self.buffer)
            verts.append(buffered_loop_matrix(*args, c1c=c1c, lost=lost, **fl))
            M_abs = buffered_loop_matrix(*args, absolute=True, c1c=c1c, lost=lost, **fl)
            Rv = self.arith * (self.buffer + 1) * M_abs
            Rv[0:2] = (self.arith + 3.0 * PLANT_ROUNDING) * M_abs[0:2]
            Rv[3:] += ((1.0 + eps) ** (self.buffer + 3) - 1.0) * M_abs[3:]
            R = np.maximum(R, Rv)
        # what the plant's vertices miss: a bound on the seven states' rows and columns (the
        # plant's rows read x and u_h only; the bound of the seven covers them)
        margin = np.broadcast_to(self.plant_margin(a, L, H), (N_STATE, N_STATE))
        R[:N_STATE, :N_STATE] += margin
        return Cell(lo, hi, verts, R)

    def _held_cell(self, a, lo, hi, lost, sample_lost) -> Cell:
        """The loop behind the tv's hold over the delays [lo, hi] (sigma over the cell's
        image, within one cell of the gains' table), of a delivered or a ``lost`` command,
        with a bound on its rounding: the plant's rows as ``_rounding``'s; each controller row
        a sum of products of at most d + 3 quantities of the C (the gains, H, Phi^ up to d - 1
        times, Gd0, c1), each within its relative bound (``C_ROUNDING``), and of the step's
        arithmetic over the d - 1 stages; plus what ``split_vertices`` and ``plant_moves``
        leave out (a parameter box: ``certify.box``)."""
        fl = self.flags(sample_lost)
        fl.pop("acknowledged")
        s_lo, s_hi = self.plant_tau(lo), self.plant_tau(hi)
        Phi_c, _, _, L, H = self.controller(a, 0.5 * (s_lo + s_hi))
        c1c = self.controller_c1(a)
        eps = max(self.eps.values())
        n, d = self.n_state, self.buffer
        # the delays the C may give these gains (its cell index rounds across an edge by ulps)
        e_lo, e_hi = max(0.0, s_lo - self.edge_slack), min(self.T, s_hi + self.edge_slack)
        def matrix(*args, absolute=False):
            return held_loop_matrix(*args, d, absolute=absolute, c1c=c1c, lost=lost, **fl)
        verts, R, margin = [], np.zeros((n, n)), np.zeros((n, n))
        moves = self.plant_moves(a)
        # told tau: each plant's Gd0 paired with the C's own split of the same delay
        for Phi, Gam, c1, pairs, r in self.split_vertices(a, e_lo, e_hi):
            for G0, (D0, D1) in pairs:
                args = (Phi, G0, c1, Phi_c, D0, D1, L, H, Gam)
                verts.append(matrix(*args))
                M_abs = matrix(*args, absolute=True)
                Rv = self.arith * (d + 2) * M_abs
                Rv[0:2] = (self.arith + 3.0 * PLANT_ROUNDING) * M_abs[0:2]
                Rv[3:] += ((1.0 + eps) ** (d + 3) - 1.0) * M_abs[3:]
                R = np.maximum(R, Rv)
            # what the vertices leave out, the same for every pair (the loop is affine)
            extra = affine_margin(matrix, args, moves)
            if r is not None:
                extra = extra + self.split_margin(matrix, args, r)
            margin = np.maximum(margin, extra)
        return Cell(lo, hi, verts, R + margin)

    def _rounding(self, Phi, G0, c1, Phi_c, D0, D1, L, H, Gam, c1c=None, mode=None):
        """Entrywise bound on what rounding moves in the loop matrix.

        The plant's rows by PLANT_ROUNDING; every entry by the step's arithmetic;
        the controller's model quantities (Phi^, Gd0, Gd1, H, closed-form gains) by
        the C's error bounds (``C_ROUNDING``).  Tabulated gains are exact data.
        """
        eps = self.eps
        mode = mode or {}
        M_abs = loop_matrix(Phi, G0, c1, Phi_c, D0, D1, L, H, Gam, absolute=True,
                            current=self.design.current, c1c=c1c, **mode)
        c1c = c1 if c1c is None else c1c
        R = self.arith * M_abs
        R[0:2] += 3.0 * PLANT_ROUNDING * M_abs[0:2]
        if self.design.current:
            # every controller row is a sum of products of at most three quantities of the
            # C (H, Phi^ or Gd0/Gd1 or Gamma, the gains' data): their relative errors add;
            # Gd0, Gd1 err relative to |Gamma|, which may exceed |Gd0|
            J = np.abs(np.eye(2) - np.outer(H[:2], [c1c, 0.0])) if mode.get("corrected", True) \
                else np.eye(2)
            k = np.abs(np.r_[0.0, 0.0, 0.0, L[0], L[1], L[2], L[3]])
            g = np.maximum(np.abs(Gam), np.abs(D0) + np.abs(D1))   # the C's Gamma, or the plant's
            R[3:5] += (eps["phi"] + eps["h"] + eps["gamma"]) * M_abs[3:5]
            R[3:5, 5] += eps["gamma"] * (J @ g)
            R[3:5] += eps["gamma"] * np.outer(J @ g, k)
            return R
        k = np.abs(np.r_[0.0, 0.0, 0.0, L[0], L[1], L[2], L[3]])
        e = np.abs(np.r_[c1, 0.0, 0.0, c1c, 0.0, 0.0, 0.0])
        g = np.maximum(np.abs(Gam), np.abs(D0) + np.abs(D1))
        R[3:5, 3:5] += eps["phi"] * np.abs(Phi_c)
        R[3:5, 5] += eps["gamma"] * g                     # Gd1 = Gamma - Gd0
        R[3:5] += eps["gamma"] * np.outer(g, k)           # Gd0 u
        R[3:5] += eps["h"] * np.outer(np.abs(H[:2]), e)
        R[5] += eps["h"] * abs(H[2]) * e
        if not self.tabulated:                            # closed-form gains carry an error
            eg = eps["gains"] * k
            R[2] += eg
            R[5] += eg
            R[3:5] += np.outer(np.abs(D0), eg)
        return R

    def _gain_vertices(self, a, lo, hi):
        """Corners of a box that contains L(tau) over the cell (None: L is constant on it)."""
        if not self.design.needs_tau or self.tabulated:
            return [None]
        lo_b, hi_b = self._gain_box(a, lo, hi)
        ks = self.design.slots()[0]
        L_lo, L_hi = np.zeros(4), np.zeros(4)
        L_lo[list(ks)], L_hi[list(ks)] = lo_b, hi_b
        moving = [i for i in range(4) if L_hi[i] > L_lo[i]]
        out = []
        for mask in range(2 ** len(moving)):
            L = L_lo.copy()
            for j, i in enumerate(moving):
                if mask >> j & 1:
                    L[i] = L_hi[i]
            out.append(L)
        return out

    def _gain_evaluator(self):
        """f(entries as Duals) -> K as Duals, through K = Kx adj(Tc) / det(Tc) (as the C does)."""
        if self._sym is None:
            st = self.design.structure
            n = st.feedback.Tc.rows
            Tc_f = sp.lambdify(list(st.entries), st.feedback.Tc.tolist(), "math")
            t = sp.Matrix(n, n, lambda i, j: sp.Symbol(f"t{i}{j}"))
            adj = t.adjugate(method="berkowitz")
            det = sum(t[i, 0] * adj[0, i] for i in range(n))
            adj_f = sp.lambdify(list(t), [adj.tolist(), det], "math")
            cm = self.model.coefficients(self.design)
            Kx_f = sp.lambdify(list(st.entries), list(st.feedback.Kx.subs(cm)), "math")

            def f(args):
                T_ = [x for row in Tc_f(*args) for x in row]
                A, D = adj_f(*T_)
                Kx = Kx_f(*args)
                return [sum(Kx[k] * A[k][j] for k in range(n)) / D for j in range(n)]
            self._sym = f
        return self._sym

    def _gain_box(self, a, lo, hi):
        """[lo, hi] of the tau-dependent gain over the cell: centred form, then the C's rounding."""
        f = self._gain_evaluator()
        entries = self.design.structure.entries
        a1, a2, b2, c1 = (float(v) for v in self.model.linearisation(a))
        mid, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        centre = [float(v) for v in self.model.entries(self.design, a, mid)]
        P = delay_parallelogram(a1, a2, b2, self.T, lo, hi)
        slope = delay_slope_box(a1, a2, b2, self.T, lo, hi)
        Gam = self.model.zoh(a)[1]
        iv = mpmath.iv
        D0 = [Dual(iv.mpf([P[:, i].min(), P[:, i].max()]), iv.mpf(list(slope[i]))) for i in range(2)]
        ranged = []
        for sym, c in zip(entries, centre):
            name = str(sym)
            if name in ("D01", "D02"):
                ranged.append(D0[int(name[-1]) - 1])
            elif name in ("D11", "D12"):                 # Gd1 = Gamma - Gd0: keep the correlation
                ranged.append(Gam[int(name[-1]) - 1] - D0[int(name[-1]) - 1])
            else:
                ranged.append(Dual(iv.mpf(c), 0))
        L_lo, L_hi = centred(f, centre, ranged, h)
        pad = self.eps["gains"] * np.maximum(np.abs(L_lo), np.abs(L_hi))
        return L_lo - pad, L_hi + pad
