"""One walker from a SymPy expression to another arithmetic (CasADi, interval arithmetic).

``evaluate(expr, env, target)`` evaluates ``expr`` bottom up: a symbol is looked up in
``env``, a number becomes ``target.number(value)``, a sum, product or integer power uses the
target values' own + * ** (so any type with those operators is a target), and a function is
``target.functions[name](*args)`` by the name of its SymPy class (``exp``, ``sqrt``,
``cosh_q``, ...).  A function the target has no entry for is a ``TargetError`` naming it.
Common subexpressions are evaluated once (a memo by expression).

The C printer (``codegen.cprinter``) is SymPy's own printer machinery; everything that turns
an expression into values of another type goes through here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import sympy as sp

from ncsgs.errors import NcsgsValueError


class TargetError(NcsgsValueError):
    """The target arithmetic has no implementation of a function the expression uses."""


@dataclass(frozen=True)
class Target:
    """An arithmetic to evaluate SymPy expressions in.

    Attributes
    ----------
    name : str
        For messages.
    number : callable
        A SymPy number (Integer, Rational, Float, pi, E) -> a value of the target.
    functions : dict
        {name of a SymPy function class: callable of the target's values}; ``sqrt`` also
        serves x**(1/2), ``pow`` (if given) a non-integer power.
    """

    name: str
    number: Callable
    functions: dict = field(default_factory=dict)


def evaluate(expr, env: dict, target: Target, memo: dict | None = None):
    """``expr`` (SymPy) in ``target``'s arithmetic, with ``env`` {symbol: value}."""
    memo = {} if memo is None else memo
    return _eval(sp.sympify(expr), env, target, memo)


def _eval(e, env, target, memo):
    if e in env:
        return env[e]
    if e in memo:
        return memo[e]
    if e.is_Number or e in (sp.pi, sp.E):
        out = target.number(e)
    elif isinstance(e, sp.Symbol):
        raise TargetError(f"{target.name}: no value for the symbol {e}")
    elif e.is_Add or e.is_Mul:
        args = [_eval(a, env, target, memo) for a in e.args]
        out = args[0]
        for v in args[1:]:
            out = out + v if e.is_Add else out * v
    elif e.is_Pow:
        base, ex = e.args
        b = _eval(base, env, target, memo)
        if ex.is_Integer:
            out = b ** int(ex)
        elif ex == sp.S.Half and "sqrt" in target.functions:
            out = target.functions["sqrt"](b)
        elif ex == -sp.S.Half and "sqrt" in target.functions:
            out = 1 / target.functions["sqrt"](b)
        elif "pow" in target.functions:
            out = target.functions["pow"](b, _eval(ex, env, target, memo))
        else:
            raise TargetError(f"{target.name}: no non-integer power (x**{ex})")
    else:
        name = type(e).__name__
        fn = target.functions.get(name)
        if fn is None:
            raise TargetError(f"{target.name}: no implementation of {name}")
        out = fn(*(_eval(a, env, target, memo) for a in e.args))
    memo[e] = out
    return out
