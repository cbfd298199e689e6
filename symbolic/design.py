"""Augmented models, canonical-form transformations and gains of the four designs.

Every gain is derived as the thesis does it, by canonical forms:

* state feedback: the controllable canonical form (CCF) of the augmented
  pair (A, B) has the same characteristic polynomial s^n + a_1 s^(n-1) + ...;
  ``Tc = Cm(A, B) Cm(Abar, Bbar)^{-1}`` maps it back, ``Kx = d - a`` places
  the poles and ``K = Kx Tc^{-1}`` (2.51)-(2.58), (3.33)-(3.40), (4.45)-(4.51),
  (4.66);
* observers: the observable canonical form (OCF) of (A, C) with
  ``To = Om(A, C)^{-1} Om(Abar, Cbar)``, ``Hx = p - a`` and ``H = To Hx``
  (2.65)-(2.71), (3.48)-(3.54), (4.56)-(4.61), (4.69).

The matrices are written in *entry symbols* (``P11`` .. ``P22`` for Phi,
``G1, G2`` for Gamma, ``D01, D02`` / ``D11, D12`` for Gd0 / Gd1, ``c1``,
``d1..d4`` and ``p1..p3`` for the desired polynomials) so that the gains are
exact rational functions of a few quantities; ``entry_map`` substitutes the
closed forms of ``discretise`` for them, giving the gains in alpha, tau, T.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

from . import discretise as dz

P11, P12, P21, P22 = sp.symbols("P11 P12 P21 P22", real=True)
G1, G2 = sp.symbols("G1 G2", real=True)
D01, D02, D11, D12 = sp.symbols("D01 D02 D11 D12", real=True)
d1, d2, d3, d4 = sp.symbols("d1 d2 d3 d4", real=True)
p1, p2, p3 = sp.symbols("p1 p2 p3", real=True)
a1, a2, b2, c1 = dz.a1, dz.a2, dz.b2, dz.c1

DESIGN_NAMES = ("continuous", "digital", "ndc", "tv")


def charpoly_coefficients(A: sp.Matrix, var=dz.z) -> list:
    """[a_1, ..., a_n] of det(var I - A) = var^n + a_1 var^(n-1) + ... + a_n."""
    poly = sp.Poly(sp.expand((var * sp.eye(A.rows) - A).det(method="berkowitz")), var)
    return [sp.expand(c) for c in poly.all_coeffs()[1:]]


def controllability_matrix(A, B):
    cols = [B]
    for _ in range(A.rows - 1):
        cols.append(A * cols[-1])
    return sp.Matrix.hstack(*cols)


def observability_matrix(A, C):
    rows = [C]
    for _ in range(A.rows - 1):
        rows.append(rows[-1] * A)
    return sp.Matrix.vstack(*rows)


def ccf(abar: list):
    """Controllable canonical form (Abar, Bbar) of s^n + abar_1 s^(n-1) + ..., as (2.48), (3.31)."""
    n = len(abar)
    A = sp.zeros(n, n)
    for j in range(n):
        A[0, j] = -abar[j]
    for i in range(1, n):
        A[i, i - 1] = 1
    B = sp.zeros(n, 1)
    B[0] = 1
    return A, B


def ocf(abar: list):
    """Observable canonical form (Abar, Cbar), as (2.63), (3.45), (4.54)."""
    n = len(abar)
    A = sp.zeros(n, n)
    for i in range(n):
        A[i, 0] = -abar[i]
    for i in range(n - 1):
        A[i, i + 1] = 1
    C = sp.zeros(1, n)
    C[0] = 1
    return A, C


@dataclass
class StateFeedback:
    """CCF pole placement of (A, B): ``K = Kx Tc^{-1}`` with ``Tc^{-1} = adj / det``."""

    A: sp.Matrix
    B: sp.Matrix
    abar: list
    Tc: sp.Matrix
    Tc_adj: sp.Matrix
    Tc_det: sp.Expr
    Kx: sp.Matrix
    K: sp.Matrix

    @classmethod
    def place(cls, A, B, d):
        abar = charpoly_coefficients(A)
        Abar, Bbar = ccf(abar)
        Cm, Cmx = controllability_matrix(A, B), controllability_matrix(Abar, Bbar)
        Tc = (Cm * Cmx.inv()).applyfunc(sp.expand)
        adj = Tc.adjugate(method="berkowitz").applyfunc(sp.expand)
        det = sp.factor(sp.expand(Tc.det(method="berkowitz")))
        Kx = sp.Matrix([[d[i] - abar[i] for i in range(len(abar))]])
        K = (Kx * adj).applyfunc(lambda e: sp.expand(e) / det)
        return cls(A, B, abar, Tc, adj, det, Kx, K)

    @property
    def Tc_inv(self):
        return self.Tc_adj / self.Tc_det


@dataclass
class Observer:
    """OCF pole placement of (A, C): ``H = To Hx`` with ``To = Om^{-1} Omx``."""

    A: sp.Matrix
    C: sp.Matrix
    abar: list
    To: sp.Matrix
    To_inv: sp.Matrix
    Hx: sp.Matrix
    H: sp.Matrix

    @classmethod
    def place(cls, A, C, p):
        abar = charpoly_coefficients(A)
        Abar, Cbar = ocf(abar)
        Om, Omx = observability_matrix(A, C), observability_matrix(Abar, Cbar)
        To = (Om.inv(method="ADJ") * Omx).applyfunc(sp.cancel)
        To_inv = (Omx.inv() * Om).applyfunc(sp.expand)        # polynomial: Omx is unit triangular
        Hx = sp.Matrix([p[i] - abar[i] for i in range(len(abar))])
        H = (To * Hx).applyfunc(sp.cancel)
        return cls(A, C, abar, To, To_inv, Hx, H)


@dataclass
class Design:
    """One of the four designs: augmented model, its state feedback and observer.

    ``entries`` lists the entry symbols the gains depend on (beside the
    polynomial coefficients), in the pinned order used by code generation.
    """

    name: str
    A: sp.Matrix          # augmented (2.36)/(3.27)/(4.23)/(4.16)
    B: sp.Matrix
    C: sp.Matrix
    feedback: StateFeedback
    observer: Observer
    entries: tuple
    poly: str             # DesignSpec polynomial of the state feedback
    obs_poly: str         # DesignSpec polynomial of the observer

    @property
    def K(self):
        return self.feedback.K

    @property
    def H(self):
        return self.observer.H


def _phi():
    return sp.Matrix([[P11, P12], [P21, P22]])


@lru_cache(maxsize=None)
def design(name: str) -> Design:
    """The symbolic design ``name`` in {'continuous', 'digital', 'ndc', 'tv'}."""
    if name == "continuous":
        A, B, C = dz.continuous_model()
        Aa = sp.Matrix(sp.BlockMatrix([[A, sp.zeros(2, 1)], [C, sp.zeros(1, 1)]]))  # (2.37)
        Ba = B.col_join(sp.zeros(1, 1))
        Ca = C.row_join(sp.zeros(1, 1))
        fb = StateFeedback.place(Aa, Ba, [d1, d2, d3])
        ob = Observer.place(A, C, [p1, p2])
        return Design(name, Aa, Ba, Ca, fb, ob, (a1, a2, b2, c1),
                      "continuous", "continuous_observer")
    Phi, Cx = _phi(), sp.Matrix([[c1, 0]])
    if name == "digital":
        Gam = sp.Matrix([G1, G2])
        Aa = sp.Matrix(sp.BlockMatrix([[Phi, sp.zeros(2, 1)], [Cx, sp.ones(1, 1)]]))  # (3.27)
        Ba = Gam.col_join(sp.zeros(1, 1))
        fb = StateFeedback.place(Aa, Ba, [d1, d2, d3])
        ob = Observer.place(Phi, Cx, [p1, p2])
        return Design(name, Aa, Ba, Cx.row_join(sp.zeros(1, 1)), fb, ob,
                      (P11, P12, P21, P22, G1, G2, c1), "digital", "digital_observer")
    if name in ("ndc", "tv"):
        if name == "ndc":   # delay buffered to tau = T: Gd0 = 0, Gd1 = Gamma (4.17)
            g0, g1 = sp.zeros(2, 1), sp.Matrix([G1, G2])
            entries = (P11, P12, P21, P22, G1, G2, c1)
        else:
            g0, g1 = sp.Matrix([D01, D02]), sp.Matrix([D11, D12])
            entries = (P11, P12, P21, P22, D01, D02, D11, D12, c1)
        Phit = Phi.row_join(g1).col_join(sp.zeros(1, 3))                          # (4.9)
        Gamt = g0.col_join(sp.ones(1, 1))
        Ct = sp.Matrix([[c1, 0, 0]])
        Aa = sp.Matrix(sp.BlockMatrix([[Phit, sp.zeros(3, 1)],
                                       [Ct, sp.ones(1, 1)]]))                       # (4.16)/(4.23)
        Ba = Gamt.col_join(sp.zeros(1, 1))
        fb = StateFeedback.place(Aa, Ba, [d1, d2, d3, d4])
        ob = Observer.place(Phit, Ct, [p1, p2, p3])
        if name == "tv":
            # The delay-state pole must sit at the origin: at tau = 0 the
            # delayed input is unobservable with eigenvalue 0, and any finite
            # gain leaves it there (ERRATA.md, section 4.8.2).  With p3 = 0
            # the gain is the finite limit, free of 1/(Phi12 D12 - Phi22 D11).
            H = ob.H.subs(p3, 0).applyfunc(sp.factor)
            ob = Observer(ob.A, ob.C, ob.abar, ob.To, ob.To_inv, ob.Hx.subs(p3, 0), H)
        return Design(name, Aa, Ba, Ct.row_join(sp.zeros(1, 1)), fb, ob, entries,
                      "ndc", "ndc_observer" if name == "ndc" else "tv_observer")
    raise ValueError(f"design must be one of {', '.join(DESIGN_NAMES)}; got {name!r}")


def entry_map(name: str) -> dict:
    """{entry symbol: closed form in a1, a2, b2, c1, T, tau} for design ``name``."""
    if name == "continuous":
        return {}
    Phi, Gam = dz.zoh()
    m = {P11: Phi[0, 0], P12: Phi[0, 1], P21: Phi[1, 0], P22: Phi[1, 1]}
    if name in ("digital", "ndc"):
        m.update({G1: Gam[0], G2: Gam[1]})
    elif name == "tv":
        Gd0, Gd1 = dz.delay_input()
        m.update({D01: Gd0[0], D02: Gd0[1], D11: Gd1[0], D12: Gd1[1]})
    return m


def coefficient_map(name: str, spec) -> dict:
    """{d_i, p_i: numeric coefficient} of the desired polynomials for ``spec``."""
    dd = design(name)
    ds = spec.coefficients(dd.poly)
    ps = spec.coefficients(dd.obs_poly)
    m = dict(zip((d1, d2, d3, d4), ds))
    m.update(zip((p1, p2, p3), ps))
    return m
