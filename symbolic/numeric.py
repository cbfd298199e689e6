"""Numeric evaluation of the symbolic closed forms (NumPy, vectorised).

The entire functions of ``discretise`` get implementations that are exact on
every branch (q > 0, q < 0, q = 0) and free of cancellation as t -> 0;
``lambdify`` turns any closed form into a NumPy function with them.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from ncsgs.errors import DesignSpecError


#: |a2| t^2 below which I(t) is summed as a series instead of (1 - Phi11)/a2;
#: above it the closed form loses at most log10(2 / 0.05) ~ 1.6 digits.
SERIES_THRESHOLD = 0.05
#: Terms of that series: (2 + 0.23)^30/30! < 1e-22 for |2 lambda t| <= 2 (see check_sampling).
SERIES_TERMS = 30


def cosh_q(q, t):
    """cosh(sqrt(q) t), also for q <= 0 (cos(sqrt(-q) t))."""
    q, t = np.broadcast_arrays(np.asarray(q, float), np.asarray(t, float))
    r = np.sqrt(np.abs(q)) * t
    return np.where(q >= 0, np.cosh(r), np.cos(r))


def sinh_q(q, t):
    """sinh(sqrt(q) t)/sqrt(q), also for q <= 0; equal to t at q = 0."""
    q, t = np.broadcast_arrays(np.asarray(q, float), np.asarray(t, float))
    w = np.sqrt(np.abs(q))
    r = w * t
    with np.errstate(invalid="ignore", divide="ignore"):
        val = np.where(q >= 0, np.sinh(r), np.sin(r)) / w
    return np.where(w == 0, t, val)


def zoh_integral(lam, a2, t):
    """I(t) = int_0^t e^{-lam s} sinh_q(lam^2 - a2, s) ds, without cancellation."""
    lam, a2, t = np.broadcast_arrays(*(np.asarray(v, float) for v in (lam, a2, t)))
    q = lam * lam - a2
    with np.errstate(invalid="ignore", divide="ignore"):
        closed = (1.0 - np.exp(-lam * t) * (cosh_q(q, t) + lam * sinh_q(q, t))) / a2
    # Series: I = t sum_n w_n/(n+1), w_n = f_n t^n/n! with f'' + 2 lam f' + a2 f = 0.
    w_prev, w = np.zeros_like(t), t.copy()
    acc = w / 2.0
    for n in range(SERIES_TERMS - 1):
        w_prev, w = w, (-2.0 * lam * t * w) / (n + 2) - a2 * t * t * w_prev / ((n + 1) * (n + 2))
        acc = acc + w / (n + 3)
    series = t * acc
    return np.where(np.abs(a2) * t * t < SERIES_THRESHOLD, series, closed)


NUMPY_FUNCTIONS = {"cosh_q": cosh_q, "sinh_q": sinh_q, "zoh_integral": zoh_integral}


#: integers beyond this leave NumPy's int64 (an object array has no sqrt, exp, ...)
EXACT_LIMIT = 2 ** 62


def _inexact_large(expr):
    """``expr`` with every rational whose numerator or denominator exceeds ``EXACT_LIMIT``
    as a 40-digit float: a parameter given with many digits (0.007560000000000001) becomes
    such a rational, and NumPy cannot take its square root exactly anyway."""
    if isinstance(expr, (list, tuple)):
        return type(expr)(_inexact_large(e) for e in expr)
    if not isinstance(expr, sp.Basic):
        return expr
    big = {r: sp.Float(r, 40) for r in expr.atoms(sp.Rational)
           if abs(r.p) > EXACT_LIMIT or r.q > EXACT_LIMIT}
    return expr.xreplace(big) if big else expr


def lambdify(args, expr):
    """``sympy.lambdify`` with the entire functions of ``discretise`` (vectorised NumPy)."""
    return sp.lambdify(args, _inexact_large(expr), modules=[NUMPY_FUNCTIONS, "numpy"])


def check_sampling(a1_value, T_value):
    """Raise DesignSpecError if |lambda| T > 1, where the I(t) series is not guaranteed."""
    if abs(a1_value) / 2 * T_value > 1.0:
        raise DesignSpecError(f"|a1/2| T = {abs(a1_value) / 2 * T_value:.3g} > 1: "
                         "the sampling period is too long for this plant's damping")

