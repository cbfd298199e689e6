"""The derived model and controllers as CasADi expressions (``pip install ncsgs[casadi]``).

``CASADI`` is the target of ``symbolic.walk`` that turns the package's SymPy expressions
into CasADi ``SX``: the entire functions of ``symbolic.discretise`` on every branch of q
(cosh/cos, sinh/sin, their q = 0 limits, through ``if_else``) and the ZOH integral as a
series where its closed form would cancel (``numeric.zoh_integral``).  ``sx(expr, env)``
translates one expression.
"""

from __future__ import annotations

from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic.numeric import SERIES_TERMS, SERIES_THRESHOLD
from ncsgs.symbolic.walk import Target, evaluate


def _casadi():
    try:
        import casadi
    except ImportError:
        raise NcsgsValueError("ncsgs.interop.casadi needs CasADi: pip install ncsgs[casadi]") \
            from None
    return casadi


def _target():
    ca = _casadi()

    def r_of(q):
        return ca.sqrt(ca.fabs(q))

    def cosh_q(q, t):
        r = r_of(q)
        return ca.if_else(q > 0, ca.cosh(r * t), ca.if_else(q < 0, ca.cos(r * t), 1.0))

    def sinh_q(q, t):
        r = r_of(q)
        safe = ca.if_else(r > 0, r, 1.0)
        return ca.if_else(q > 0, ca.sinh(r * t) / safe,
                          ca.if_else(q < 0, ca.sin(r * t) / safe, t))

    def zoh_integral(lam, a2, t):
        q = lam * lam - a2
        safe = ca.if_else(a2 != 0, a2, 1.0)
        closed = (1 - ca.exp(-lam * t) * (cosh_q(q, t) + lam * sinh_q(q, t))) / safe
        # the series of numeric.zoh_integral: I = t sum w_n/(n+1), w_n = f_n t^n/n!
        w_prev, w, acc = 0.0, t, t / 2.0
        for n in range(SERIES_TERMS - 1):
            w_prev, w = w, (-2.0 * lam * t * w) / (n + 2) - a2 * t * t * w_prev / ((n + 1) * (n + 2))
            acc = acc + w / (n + 3)
        return ca.if_else(ca.fabs(a2) * t * t < SERIES_THRESHOLD, t * acc, closed)

    return Target("CasADi", float, {
        "exp": ca.exp, "log": ca.log, "sqrt": ca.sqrt, "sin": ca.sin, "cos": ca.cos,
        "tan": ca.tan, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh, "asin": ca.asin,
        "acos": ca.acos, "atan": ca.atan, "Abs": ca.fabs, "pow": lambda b, x: b ** x,
        "cosh_q": cosh_q, "sinh_q": sinh_q, "zoh_integral": zoh_integral})


_TARGET = []


def target() -> Target:
    """The CasADi target of ``symbolic.walk`` (made once)."""
    if not _TARGET:
        _TARGET.append(_target())
    return _TARGET[0]


def sx(expr, env: dict, memo: dict | None = None):
    """``expr`` (SymPy) as a CasADi expression, symbols from ``env`` ({symbol: SX})."""
    return evaluate(expr, env, target(), memo)
