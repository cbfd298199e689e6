"""Pole placement through canonical forms, as the thesis does it.

* state feedback: the controllable canonical form (CCF) of the augmented
  pair (A, B) has the same characteristic polynomial s^n + a_1 s^(n-1) + ...;
  ``Tc = Cm(A, B) Cm(Abar, Bbar)^{-1}`` maps it back, ``Kx = d - a`` places
  the poles and ``K = Kx Tc^{-1}`` (2.51)-(2.58), (3.33)-(3.40), (4.45)-(4.51),
  (4.66);
* observers: the observable canonical form (OCF) of (A, C) with
  ``To = Om(A, C)^{-1} Om(Abar, Cbar)``, ``Hx = p - a`` and ``H = To Hx``
  (2.65)-(2.71), (3.48)-(3.54), (4.56)-(4.61), (4.69).

The designs (``designs``) write their matrices in *entry symbols* (``P11`` ..
``P22`` for Phi, ``G1, G2`` for Gamma, ``D01, D02`` / ``D11, D12`` for Gd0 /
Gd1, ``c1``, ``d1..d4`` and ``p1..p3`` for the desired polynomials) so that
the gains are exact rational functions of a few quantities.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from . import discretise as dz

P11, P12, P21, P22 = sp.symbols("P11 P12 P21 P22", real=True)
G1, G2 = sp.symbols("G1 G2", real=True)
D01, D02, D11, D12 = sp.symbols("D01 D02 D11 D12", real=True)
d1, d2, d3, d4 = sp.symbols("d1 d2 d3 d4", real=True)
p1, p2, p3 = sp.symbols("p1 p2 p3", real=True)
a1, a2, b2, c1 = dz.a1, dz.a2, dz.b2, dz.c1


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
