"""Special second-order nonlinear plants and their linearisation family.

A plant of the thesis's class (2.33) is

    x1' = x2,   x2' = f(x1, x2, u),   y = h(x1),

given symbolically with named parameters.  Scheduling on alpha = y_ss, the
equilibrium family (2.34) is x1_ss(alpha), x2_ss = 0, u_ss(alpha), and the
linearisation (2.35) is A = [[0, 1], [-a2, -a1]], B = [0, b2]^T, C = [c1, 0].
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import sympy as sp

from ncsgs.errors import PlantError

x1, x2, u = sp.symbols("x1 x2 u", real=True)
alpha = sp.Symbol("alpha", real=True)


@lru_cache(maxsize=256)
def _solve(equation, var) -> tuple:
    """The roots of ``equation`` in ``var`` (SymPy), once per expression: the plants of a
    parameter box or an override share their symbolic f and h."""
    return tuple(sp.solve(equation, var))


@lru_cache(maxsize=1024)
def _simplify(expr):
    """``sympy.simplify``, once per expression (as ``_solve``)."""
    return sp.simplify(expr)


@dataclass(frozen=True)
class Parameter:
    """A named plant parameter.

    ``value`` is a decimal string so that it enters SymPy exactly.  A derived
    parameter carries ``formula`` (a SymPy expression in other parameters)
    and is checked against its printed value (see ``Plant.derived_mismatch``).
    """

    name: str
    value: str
    unit: str = ""
    description: str = ""
    formula: sp.Expr | None = None

    def __post_init__(self):
        if isinstance(self.value, bool) or not isinstance(self.value, (str, int, float)):
            raise PlantError(f"parameter {self.name}: value must be a number, got {self.value!r}")
        if not isinstance(self.value, str):             # a number: its shortest exact decimal
            object.__setattr__(self, "value", repr(self.value))
        try:
            sp.Rational(self.value)
        except (TypeError, ValueError, SyntaxError):
            raise PlantError(f"parameter {self.name}: value must be a number, "
                             f"got {self.value!r}") from None

    @property
    def symbol(self) -> sp.Symbol:
        return sp.Symbol(self.name, positive=True) if not self.value.startswith("-") \
            and sp.Rational(self.value) != 0 else sp.Symbol(self.name, real=True)

    @property
    def exact(self) -> sp.Rational:
        return sp.Rational(self.value)

    @property
    def decimal(self) -> str:
        """The value for people: as written, or a derived fraction in 10 significant digits."""
        return f"{float(self.exact):.10g}" if "/" in self.value else self.value


@dataclass(frozen=True)
class Plant:
    """A plant of the special second-order class with its design data.

    Parameters
    ----------
    name : str
        Short identifier, used as the C prefix ``ncsgs_<name>_``.
    description : str
        One line for humans.
    parameters : tuple of Parameter
        Every named constant used by ``f`` and ``h``.
    f, h : sympy.Expr
        Right-hand side of x2' (in ``x1, x2, u`` and parameter symbols) and
        the output map (in ``x1``).
    alpha_range : (float, float)
        Design range of the scheduling variable alpha = y_ss.
    u_range : (float, float)
        Actuator range [U_MIN, U_MAX] of the plant input.
    x1_range : (float, float) or None
        Mechanical stops of the position x1 (used by the simulator).
    safe_u : float, optional
        The command the node at the plant applies when no valid command came for its
        ``safe_after`` samples (default: 0 clamped into ``u_range``, the actuator off).
    units : dict
        Units of ``x1``, ``x2``, ``u``, ``y``, ``t``.
    labels : dict
        What ``y`` and ``u`` are, for figures (``{"y": "position"}``; default "output" and
        "command").
    source : str
        Where its numbers come from (a citation; a plant file's ``source``).
    path : str
        The plant file it was read from, as given (empty for a built-in plant).
    overrides : tuple of (str, str)
        The parameter overrides applied to it (``--param``), in order.
    """

    name: str
    description: str
    parameters: tuple
    f: sp.Expr
    h: sp.Expr
    alpha_range: tuple
    u_range: tuple
    x1_range: tuple | None = None
    units: dict = field(default_factory=dict)
    source: str = ""
    safe_u: float | None = None
    path: str = ""
    overrides: tuple = ()
    labels: dict = field(default_factory=dict)

    def __post_init__(self):
        lo, hi = self.alpha_range
        if not lo < hi:
            raise PlantError(f"alpha_range must be increasing, got {self.alpha_range}")
        if not self.u_range[0] < self.u_range[1]:
            raise PlantError(f"u_range must be increasing, got {self.u_range}")
        if self.safe_u is not None and not self.u_range[0] <= self.safe_u <= self.u_range[1]:
            raise PlantError(f"safe_u must be in u_range {list(self.u_range)}, got {self.safe_u!r}")
        free = (self.f.free_symbols | self.h.free_symbols) - {x1, x2, u}
        known = {p.symbol for p in self.parameters}
        missing = free - known
        if missing:
            raise PlantError(f"plant {self.name}: unknown symbols {sorted(map(str, missing))}")

    @property
    def safe_command(self) -> float:
        """The node's safe command: ``safe_u``, else 0 clamped into ``u_range``."""
        if self.safe_u is not None:
            return float(self.safe_u)
        return min(max(0.0, float(self.u_range[0])), float(self.u_range[1]))

    # -- parameters --------------------------------------------------------
    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise PlantError(f"plant {self.name} has no parameter {name!r}")

    def symbol(self, name: str) -> sp.Symbol:
        return self.parameter(name).symbol

    @cached_property
    def values(self) -> dict:
        """Exact values of the parameters, ``{symbol: Rational}``."""
        return {p.symbol: p.exact for p in self.parameters}

    def derived_mismatch(self) -> list:
        """Derived parameters whose printed value disagrees with their formula.

        Returns a list of ``(name, printed, computed, relative_error)``; the
        relative error is measured against the printed digits' resolution
        by the caller.
        """
        computed_values = dict(self.values)
        for p in self.parameters:      # derived-from-derived: use computed values
            if p.formula is not None:
                computed_values[p.symbol] = p.formula.subs(computed_values)
        out = []
        for p in self.parameters:
            if p.formula is None:
                continue
            computed = float(computed_values[p.symbol])
            printed = float(p.exact)
            out.append((p.name, printed, computed, abs(computed - printed) / abs(printed)))
        return out

    # -- equilibrium family -------------------------------------------------
    @cached_property
    def equilibrium(self) -> tuple:
        """(x1_ss(alpha), u_ss(alpha)) with parameters symbolic, from (2.34).

        Of several solutions, the branch that is real at the middle of the
        design range with x1 inside the stops and u inside the actuator range
        is chosen; it is then checked at both ends of the range.
        """
        mid = sum(sp.Rational(str(a)) for a in self.alpha_range) / 2
        x1_roots = _solve(sp.Eq(self.h, alpha), x1)
        x1_ss = self._pick(x1_roots, mid, self._x1_ok, "h(x1) = alpha", "x1",
                           f"x1_range {list(self.x1_range)}" if self.x1_range else "")
        u_roots = _solve(sp.Eq(self.f.subs({x1: x1_ss, x2: 0}), 0), u)
        u_ss = self._pick(u_roots, mid, self._u_ok, "f(x1_ss, 0, u) = 0", "u",
                          f"u_range {list(self.u_range)}")
        return _simplify(x1_ss), _simplify(u_ss)

    def _x1_ok(self, v):
        return self.x1_range is None or self.x1_range[0] - 1e-12 <= v <= self.x1_range[1] + 1e-12

    def _u_ok(self, v):
        return self.u_range[0] <= v <= self.u_range[1]

    def _pick(self, roots, mid, ok, what, var, where):
        """The one root real at alpha = ``mid`` and inside ``where``; else a ``PlantError``
        listing every solution there and the range they must lie in."""
        good, seen = [], []
        for r in roots:
            try:
                val = complex(r.subs(self.values).subs(alpha, mid).evalf())
            except (TypeError, ValueError, ZeroDivisionError):
                seen.append("undefined")
                continue
            real = abs(val.imag) < 1e-12
            seen.append(f"{val.real:.6g}" if real else f"{val:.3g} (complex)")
            if real and ok(val.real):
                good.append(r)
        if len(good) != 1:
            sols = f"{var} = {', '.join(seen)}" if seen else "no solution"
            inside = f", inside {where}" if where else ""
            raise PlantError(f"plant {self.name}: {what} has {len(good)} admissible "
                             f"solutions at alpha={float(mid):g}, expected 1 ({sols}{inside}; "
                             "check the parameters' values and signs, and the ranges)")
        return good[0]

    # -- linearisation -------------------------------------------------------
    @cached_property
    def linearisation(self) -> dict:
        """{'a1', 'a2', 'b2', 'c1'} as functions of alpha (parameters symbolic)."""
        x1_ss, u_ss = self.equilibrium
        at = {x1: x1_ss, x2: 0, u: u_ss}
        return {
            "a1": _simplify(-sp.diff(self.f, x2).subs(at)),
            "a2": _simplify(-sp.diff(self.f, x1).subs(at)),
            "b2": _simplify(sp.diff(self.f, u).subs(at)),
            "c1": _simplify(sp.diff(self.h, x1).subs({x1: x1_ss})),
        }

    @cached_property
    def linearisation_numeric(self) -> dict:
        """The linearisation with the parameter values substituted (exact)."""
        return {k: sp.simplify(v.subs(self.values)) for k, v in self.linearisation.items()}

    @cached_property
    def equilibrium_numeric(self) -> tuple:
        return tuple(sp.simplify(e.subs(self.values)) for e in self.equilibrium)
