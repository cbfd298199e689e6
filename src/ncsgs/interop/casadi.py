"""The derived model and controllers as CasADi Functions (``pip install ncsgs[casadi]``).

``functions(plant, **design_options)`` returns ``{name: casadi.Function}``:

======================  ===============================  ==================================
name                    inputs                           outputs
======================  ===============================  ==================================
``f``                   x (2), u                         xdot (2): the nonlinear plant
``h``                   x (2)                            y
``linearisation``       alpha                            a1, a2, b2, c1
``equilibrium``         alpha                            x1ss, uss
``zoh``                 alpha                            Phi (2x2), Gamma (2x1)
``delay_input``         alpha, tau                       Gd0 (2x1), Gd1 (2x1)
``gains_<design>``      as the C's (alpha[, tau])        K or L (1 x nk), H (nh x 1)
``init``                y0, r0                           state (n), status
``step_<design>``       state, y, r[, tau | tau_prev]    u, state, status
``step_<design>_ex``    ... , flags                      u, state, status
======================  ===============================  ==================================

Every Function is built from the expressions the generated C comes from: the plant's
f and h, the linearisation family and the equilibrium (``Plant``), Phi, Gamma, Gd0, Gd1 in
closed form (``symbolic.discretise``), the gain kernels' expressions (``codegen.kernels``:
K = Kx adj(Tc)/det(Tc), the observers' closed forms) and the committed tables of the
switched syntheses, interpolated as the C does.  The step functions run the generated C's
step core (``casadi_step``) in ``if_else`` form; ``state`` is the C struct's state fields in
the model card's order (``state_fields``).  A status is the C's (0 ok, > 0 warning bits,
< 0 an error: then u is NaN and the state is returned unchanged).

``CASADI`` is the target of ``symbolic.walk`` that turns SymPy into CasADi ``SX``
(``sx(expr, env)``): the entire functions of ``symbolic.discretise`` on every branch of q
(cosh/cos, sinh/sin through one expm1, as the C; their q = 0 limits through ``if_else``)
and the ZOH integral as a series where its closed form would cancel.
"""

from __future__ import annotations

from functools import lru_cache

from ncsgs.codegen.kernels import gain_assignments
from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic import discretise as dz
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.numeric import SERIES_TERMS, SERIES_THRESHOLD
from ncsgs.symbolic.plant import Plant, alpha, u, x1, x2
from ncsgs.symbolic.plant_file import with_parameters
from ncsgs.symbolic.plants import get_plant
from ncsgs.symbolic.spec import DesignSpec
from ncsgs.symbolic.walk import Target, evaluate
from ncsgs.synthesis.store import tables

from .casadi_step import step_functions


def _casadi():
    try:
        import casadi
    except ImportError:
        raise NcsgsValueError("ncsgs.interop.casadi needs CasADi: pip install ncsgs[casadi]") \
            from None
    return casadi


def available() -> bool:
    """Whether CasADi can be imported (``ncsgs[casadi]``)."""
    try:
        _casadi()
    except NcsgsValueError:
        return False
    return True


def _target():
    ca = _casadi()

    def r_of(q):
        return ca.sqrt(ca.fabs(q))

    def chs(q, t):
        """(cosh(r t), sinh(r t)/r) for q > 0 from one expm1 (the C's chs), cos/sin for q < 0,
        (1, t) at q = 0."""
        r = r_of(q)
        safe = ca.if_else(r > 0, r, 1.0)
        em = ca.expm1(r * t)
        den = 2.0 * (1.0 + em)
        return (ca.if_else(q > 0, 1.0 + em * em / den, ca.if_else(q < 0, ca.cos(r * t), 1.0)),
                ca.if_else(q > 0, em * (2.0 + em) / (den * safe),
                           ca.if_else(q < 0, ca.sin(r * t) / safe, t)))

    def zoh_integral(lam, a2, t):
        q = lam * lam - a2
        safe = ca.if_else(a2 != 0, a2, 1.0)
        c, s = chs(q, t)
        closed = (1 - ca.exp(-lam * t) * (c + lam * s)) / safe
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
        "cosh_q": lambda q, t: chs(q, t)[0], "sinh_q": lambda q, t: chs(q, t)[1],
        "zoh_integral": zoh_integral})


@lru_cache(maxsize=1)
def target() -> Target:
    """The CasADi target of ``symbolic.walk`` (made once)."""
    return _target()


def sx(expr, env: dict, memo: dict | None = None):
    """``expr`` (SymPy) as a CasADi expression, symbols from ``env`` ({symbol: SX})."""
    return evaluate(expr, env, target(), memo)


class Expressions:
    """The model's closed forms as CasADi expressions of CasADi values (one model).

    Parameters
    ----------
    model : Model
    """

    def __init__(self, model):
        self.ca = _casadi()
        self.model = model
        self.T = float(model.spec.T)
        plant = model.plant
        lin = plant.linearisation_numeric
        x1ss, uss = plant.equilibrium_numeric
        self._lin = [lin[k] for k in ("a1", "a2", "b2", "c1")] + [x1ss, uss]
        self._phi, self._gam = dz.transition(dz.T), dz.input_integral(dz.T)
        self.dynamics = plant.f.subs(plant.values)
        self.output = plant.h.subs(plant.values)

    def lin(self, a) -> dict:
        """{a1, a2, b2, c1, x1ss, uss} at alpha ``a``."""
        memo, env = {}, {alpha: a}
        return dict(zip(("a1", "a2", "b2", "c1", "x1ss", "uss"),
                        (sx(e, env, memo) for e in self._lin)))

    def phigam(self, m, t):
        """(Phi(t) as [P11, P12, P21, P22], Gamma(t) as [G1, G2]) of the linearisation ``m``."""
        env = {dz.a1: m["a1"], dz.a2: m["a2"], dz.b2: m["b2"], dz.T: t}
        memo = {}
        return [sx(v, env, memo) for v in self._phi], [sx(v, env, memo) for v in self._gam]

    def delay(self, m, tau):
        """(Gd0, Gd1) at ``tau``: Gamma(T - tau), Phi(T - tau) Gamma(tau) (the C's order)."""
        Pr, D0 = self.phigam(m, self.T - tau)
        Gt = self.phigam(m, tau)[1]
        return D0, [Pr[0] * Gt[0] + Pr[1] * Gt[1], Pr[2] * Gt[0] + Pr[3] * Gt[1]]

    def f(self, x, uu):
        """x2' = f(x1, x2, u) with the parameters' values."""
        return sx(self.dynamics, {x1: x[0], x2: x[1], u: uu})

    def h(self, x):
        return sx(self.output, {x1: x[0], x2: x[1]})


def _index_pick(rows, i):
    """rows[i] for a CasADi integer-valued ``i`` (an exact select, no arithmetic)."""
    ca = _casadi()
    out = rows[-1]
    for k in range(len(rows) - 2, -1, -1):
        out = ca.if_else(i == k, rows[k], out)
    return out


class Gains:
    """The gains of one design as the generated C computes them (closed forms or tables).

    Parameters
    ----------
    ex : Expressions
    design : Design
        A registered design as the spec resolves it (``designs.for_spec``).
    """

    def __init__(self, ex: Expressions, design):
        self.ex, self.design = ex, design
        spec = ex.model.spec
        self.assign = gain_assignments(ex.model, design)
        self.table = None
        if design.tabulated(spec):
            tab = tables(ex.model, design.synthesis(spec))
            self.table = [[[float(v) for v in cell] for cell in node] for node in tab["L"]]

    def _entries(self, m, tau, PG):
        Phi, Gam = PG
        env = {"c1": m["c1"], "a1": m["a1"], "a2": m["a2"], "b2": m["b2"]}
        env.update({f"P[{i}]": Phi[i] for i in range(4)})
        env.update({f"G[{i}]": Gam[i] for i in range(2)})
        if tau is not None:
            D0, D1 = self.ex.delay(m, tau)
            env.update({f"D0[{i}]": D0[i] for i in range(2)})
            env.update({f"D1[{i}]": D1[i] for i in range(2)})
        return env

    def of(self, m, a, tau=None, PG=None):
        """(K or L as nk values, H as nh values) at alpha ``a`` (linearisation ``m``), the
        delay ``tau`` for a design whose gains depend on it; ``PG`` = Phi(T), Gamma(T)."""
        d = self.design
        PG = PG if PG is not None else self.ex.phigam(m, self.ex.T)
        uses_tau = d.gains_in_tau and self.table is None
        names = self._entries(m, tau if uses_tau else None, PG)
        env = {s: names[str(s)] for _, e in self.assign for s in e.free_symbols}
        memo = {}
        out = {t: sx(e, env, memo) for t, e in self.assign}
        H = [out[f"H[{i}]"] for i in range(d.nh)]
        if self.table is None:
            return [out[f"K[{i}]"] for i in range(d.nk)], H
        return self._table_row(a, tau), H

    def _table_row(self, a, tau):
        """L of the cell of ``tau`` at ``a``, interpolated between the nodes around it."""
        ca = _casadi()
        lo, hi = (float(v) for v in self.ex.model.plant.alpha_range)
        tab = self.table
        nodes, cells = len(tab), len(tab[0])
        s = (a - lo) * ((nodes - 1) / (hi - lo))
        i = ca.fmin(ca.fmax(ca.floor(s), 0), nodes - 2)
        th = s - i
        j = 0 if cells == 1 or tau is None else ca.fmin(ca.floor(tau * (cells / self.ex.T)),
                                                        cells - 1)
        row = []
        for m in range(4):
            low = _index_pick([_index_pick([ca.SX(tab[n][c][m]) for c in range(cells)], j)
                               for n in range(nodes - 1)], i)
            high = _index_pick([_index_pick([ca.SX(tab[n][c][m]) for c in range(cells)], j)
                                for n in range(1, nodes)], i)
            row.append(low + th * (high - low))
        return row


def _model(plant, params, design_options):
    if not isinstance(plant, (str, Plant)):
        raise NcsgsValueError(f"plant must be a plant's name, a plant file or a Plant; got "
                              f"{type(plant).__name__}")
    if isinstance(plant, str):
        plant = get_plant(plant, params)
    elif params:
        plant = with_parameters(plant, params)
    return Model(plant, DesignSpec().replace(**design_options) if design_options else None)


def functions(plant="ce152", params: dict | None = None, **design_options) -> dict:
    """The model and every controller of ``plant`` as ``casadi.Function`` (module doc).

    Parameters
    ----------
    plant : str or Plant
        A built-in plant, a plant file ``FILE.toml`` or a ``Plant``.
    params : dict, optional
        Parameter overrides {name: value} (as ``--param``).
    **design_options
        ``DesignSpec`` fields (``T``, ``overshoot``, ``settling_time``, ``beta0`` ...,
        ``synthesis``), as the command line's design flags.

    Returns
    -------
    dict
        {name: casadi.Function}: ``f``, ``h``, ``linearisation``, ``equilibrium``, ``zoh``,
        ``delay_input``, ``gains_<design>`` for every design, ``init``, ``step_<design>`` and
        ``step_<design>_ex`` for every design with a per-sample controller.

    Raises
    ------
    NcsgsValueError
        If CasADi is missing, ``plant`` is not a plant or a design option is unknown.
    """
    return functions_of(_model(plant, params, design_options))


def functions_of(model, designs=None) -> dict:
    """``functions`` of a ``Model`` (a plant and a design spec put together).

    Parameters
    ----------
    model : Model
    designs : iterable of str, optional
        Only these designs' ``gains_<d>`` and ``step_<d>`` (default: every design).

    Returns
    -------
    dict
        {name: casadi.Function}, as ``functions``.
    """
    ca = _casadi()
    ex = Expressions(model)
    SX = ca.SX
    out = {}
    x, uu, a, tau = SX.sym("x", 2), SX.sym("u"), SX.sym("alpha"), SX.sym("tau")
    out["f"] = ca.Function("f", [x, uu], [ca.vertcat(x[1], ex.f([x[0], x[1]], uu))],
                           ["x", "u"], ["xdot"])
    out["h"] = ca.Function("h", [x], [ex.h([x[0], x[1]])], ["x"], ["y"])
    m = ex.lin(a)
    out["linearisation"] = ca.Function("linearisation", [a], [m[k] for k in ("a1", "a2", "b2", "c1")],
                                       ["alpha"], ["a1", "a2", "b2", "c1"])
    out["equilibrium"] = ca.Function("equilibrium", [a], [m["x1ss"], m["uss"]], ["alpha"],
                                     ["x1ss", "uss"])
    Phi, Gam = ex.phigam(m, ex.T)
    out["zoh"] = ca.Function("zoh", [a], [ca.reshape(ca.vertcat(*Phi), 2, 2).T, ca.vertcat(*Gam)],
                             ["alpha"], ["Phi", "Gamma"])
    D0, D1 = ex.delay(m, tau)
    out["delay_input"] = ca.Function("delay_input", [a, tau], [ca.vertcat(*D0), ca.vertcat(*D1)],
                                     ["alpha", "tau"], ["Gd0", "Gd1"])
    gains = {}
    chosen = registry.for_spec(model.spec)
    if designs is not None:
        wanted = {registry.get(d).name for d in designs}
        chosen = [d for d in chosen if d.name in wanted]
    for d in chosen:
        g = gains[d.name] = Gains(ex, d)
        K, H = g.of(m, a, tau if d.gains_in_tau else None, (Phi, Gam))
        out[f"gains_{d.name}"] = ca.Function(      # the C's arguments: alpha[, tau]
            f"gains_{d.name}", [a, tau][:len(d.gain_args)], [ca.horzcat(*K), ca.vertcat(*H)],
            list(d.gain_args), ["K" if d.continuous else "L", "H"])
    out.update(step_functions(ex, gains))
    return out


def generate_c(fns: dict, prefix: str) -> str:
    """The C of ``fns`` ({name: casadi.Function}) by CasADi's own code generator
    (``casadi.CodeGenerator``), each Function as ``<prefix>_<name>`` with CasADi's calling
    convention (``(const casadi_real **arg, casadi_real **res, casadi_int *iw,
    casadi_real *w, int mem)``).  Text only: nothing is written.

    Parameters
    ----------
    fns : dict
        {name: casadi.Function} (``functions``), in the order they are emitted.
    prefix : str
        A C identifier, e.g. ``ncsgs_casadi_ce152``.

    Returns
    -------
    str
        One C source file.
    """
    ca = _casadi()
    if not prefix.isidentifier():
        raise NcsgsValueError(f"prefix must be a C identifier, got {prefix!r}")
    cg = ca.CodeGenerator(f"{prefix}.c", {"with_header": False, "verbose": False})
    for name, f in fns.items():
        ins = f.sx_in()
        cg.add(ca.Function(f"{prefix}_{name}", ins, f.call(ins), f.name_in(), f.name_out()))
    return cg.dump()


__all__ = ["available", "functions", "functions_of", "generate_c", "sx", "target", "Expressions", "Gains"]
