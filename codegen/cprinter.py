"""SymPy -> C99 text for the generated controllers.

Literals go through ``NCSGS_LIT(x)`` (an ``f`` suffix in float builds) and
math functions through ``NCSGS_EXP`` etc. (``expf`` in float builds), so the
same text compiles without any double arithmetic when ``NCSGS_REAL`` is float.
Small integer powers are written as products.  ``cse_block`` turns a list of
(target, expression) pairs into C statements with common subexpressions
eliminated, in a pinned order so that the output is reproducible.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.c import C99CodePrinter

MATH = {"exp": "NCSGS_EXP", "sqrt": "NCSGS_SQRT", "sin": "NCSGS_SIN", "cos": "NCSGS_COS",
        "sinh": "NCSGS_SINH", "cosh": "NCSGS_COSH", "asin": "NCSGS_ASIN", "acos": "NCSGS_ACOS",
        "atan": "NCSGS_ATAN", "log": "NCSGS_LOG", "tan": "NCSGS_TAN", "Abs": "NCSGS_FABS"}


class NcsgsCPrinter(C99CodePrinter):
    """C99 printer with precision-neutral literals and math macros."""

    def __init__(self, settings=None):
        super().__init__(dict(settings or {}, strict=False))
        # Known C functions go through the precision macros, never bare asin() etc.
        self.known_functions = {name: macro for name, macro in MATH.items()}

    def _lit(self, value: float) -> str:
        txt = repr(float(value))
        if "e" not in txt and "." not in txt and "inf" not in txt and "nan" not in txt:
            txt += ".0"
        return f"NCSGS_LIT({txt})"

    def _print_Float(self, expr):
        return self._lit(float(expr))

    def _print_Rational(self, expr):
        return self._lit(float(expr))

    def _print_Integer(self, expr):
        return self._lit(float(expr))

    def _print_Half(self, expr):
        return self._lit(0.5)

    def _print_One(self, expr):
        return self._lit(1.0)

    def _print_NegativeOne(self, expr):
        return self._lit(-1.0)

    def _print_Zero(self, expr):
        return self._lit(0.0)

    def _print_Pi(self, expr):
        return self._lit(float(sp.pi))

    def _print_Pow(self, expr):
        base, e = expr.base, expr.exp
        if e == sp.S.Half:
            return f"NCSGS_SQRT({self._print(base)})"
        if e == -sp.S.Half:
            return f"({self._lit(1.0)}/NCSGS_SQRT({self._print(base)}))"
        if e.is_Integer and 1 <= abs(int(e)) <= 4:
            b = self.parenthesize(base, sp.printing.precedence.PRECEDENCE["Mul"] + 1)
            prod = "*".join([b] * abs(int(e)))
            # parenthesised: the printer places a power as one factor (a/x**2 -> a/(x*x))
            return f"({prod})" if e > 0 else f"({self._lit(1.0)}/({prod}))"
        return f"NCSGS_POW({self._print(base)}, {self._print(e)})"

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name in MATH:
            return f"{self.known_functions[name]}({', '.join(self._print(a) for a in expr.args)})"
        return super()._print_Function(expr)

    def _print_Abs(self, expr):
        return f"{self.known_functions['Abs']}({self._print(expr.args[0])})"


_printer = NcsgsCPrinter()


class DoubleCPrinter(NcsgsCPrinter):
    """C99 in double whatever NCSGS_REAL is (the compiled loop's plant): plain literals and
    the double functions of <math.h>."""

    def __init__(self, settings=None):
        super().__init__(settings)
        self.known_functions = {name: ("fabs" if name == "Abs" else name) for name in MATH}

    def _lit(self, value: float) -> str:
        txt = repr(float(value))
        return txt + ".0" if txt.lstrip("-").isdigit() else txt

    def _print_Pow(self, expr):
        return super()._print_Pow(expr).replace("NCSGS_SQRT", "sqrt").replace("NCSGS_POW", "pow")


def ccode(expr) -> str:
    """C text of ``expr`` (precision-neutral)."""
    return _printer.doprint(expr)


def ccode_double(expr) -> str:
    """C text of ``expr`` in double (``DoubleCPrinter``)."""
    return DoubleCPrinter().doprint(expr)


def cse_block(assignments, indent="    ", tmp_prefix="t") -> str:
    """C statements computing each (target_text, expr) with CSE.

    Temporaries are ``const ncsgs_real tN``; targets are assigned in order.
    """
    targets = [t for t, _ in assignments]
    exprs = [sp.sympify(e) for _, e in assignments]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols(tmp_prefix), order="canonical")
    lines = [f"{indent}const ncsgs_real {s} = {ccode(e)};" for s, e in reps]
    lines += [f"{indent}{t} = {ccode(e)};" for t, e in zip(targets, reduced)]
    return "\n".join(lines)


def split_cse_block(assignments, slow_symbols, cache="A", indent="    "):
    """CSE, then split the statements into a slow part (depends on ``slow_symbols`` only)
    and a fast part.

    Returns ``(slow_code, fast_code, n_cache)``: the slow code computes the slow
    temporaries, stores those the fast part needs into ``cache[0..n_cache-1]`` and
    assigns the targets whose value is slow; the fast code reads ``cache[j]`` and
    assigns the other targets.  Used to compute once per operating point what does not
    depend on tau.
    """
    targets = [t for t, _ in assignments]
    exprs = [sp.sympify(e) for _, e in assignments]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), order="canonical")
    slow = set(slow_symbols)
    slow_tmp = []
    for s, e in reps:
        if e.free_symbols <= slow:
            slow.add(s)
            slow_tmp.append(s)
    fast_reps = [(s, e) for s, e in reps if s not in slow]
    fast_out = [(t, e) for t, e in zip(targets, reduced) if not e.free_symbols <= slow]
    slow_out = [(t, e) for t, e in zip(targets, reduced) if e.free_symbols <= slow]
    used = set().union(*[e.free_symbols for _, e in fast_reps + fast_out]) if fast_reps or fast_out else set()
    needed = [s for s in slow_tmp if s in used]
    cache_of = {s: sp.Symbol(f"{cache}[{j}]") for j, s in enumerate(needed)}
    slow_lines = [f"{indent}const ncsgs_real {s} = {ccode(e)};" for s, e in reps if s in slow_tmp]
    slow_lines += [f"{indent}{cache}[{j}] = {s};" for j, s in enumerate(needed)]
    slow_lines += [f"{indent}{t} = {ccode(e)};" for t, e in slow_out]
    fast_lines = [f"{indent}const ncsgs_real {s} = {ccode(e.subs(cache_of))};" for s, e in fast_reps]
    fast_lines += [f"{indent}{t} = {ccode(e.subs(cache_of))};" for t, e in fast_out]
    return "\n".join(slow_lines), "\n".join(fast_lines), len(needed)


def count_ops(assignments) -> int:
    """Operations after CSE (the arithmetic floor the generated code reaches)."""
    exprs = [sp.sympify(e) for _, e in assignments]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("t"), order="canonical")
    return int(sum(sp.count_ops(e) for _, e in reps) + sum(sp.count_ops(e) for e in reduced))
