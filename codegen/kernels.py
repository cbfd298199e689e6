"""Gain kernels: what SymPy emits for each design, and the template that frames it.

``kernel(model, design)`` returns a ``Kernel`` whose ``template`` (under
``templates/kernels/``) defines the macros ``functions``, ``gains``,
``op_gains`` and, for tau-scheduled gains, ``step``; the fields fill them.
The C statements here are SymPy's CSE output only; the C around them lives
in the templates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import re

import sympy as sp

from ncsgs.symbolic import canonical as cf
from ncsgs.symbolic import discretise as dz
from ncsgs.symbolic.designs import Design
from ncsgs.synthesis.store import tables

from .cprinter import count_ops, cse_block, split_cse_block

#: C spelling of the entry symbols: arrays P (Phi), G (Gamma), D0, D1 (Gd0, Gd1), scalars.
ENTRY_C = {cf.P11: "P[0]", cf.P12: "P[1]", cf.P21: "P[2]", cf.P22: "P[3]",
           cf.G1: "G[0]", cf.G2: "G[1]", cf.D01: "D0[0]", cf.D02: "D0[1]",
           cf.D11: "D1[0]", cf.D12: "D1[1]", dz.c1: "c1", dz.a1: "a1", dz.a2: "a2", dz.b2: "b2"}
#: The kernel parameters each group of entries gives, in the pinned order of the signature.
PARAMS = (("P", "const ncsgs_real P[4]"), ("G", "const ncsgs_real G[2]"),
          ("D0", "const ncsgs_real D0[2]"), ("D1", "const ncsgs_real D1[2]"),
          ("a1", "ncsgs_real a1"), ("a2", "ncsgs_real a2"), ("b2", "ncsgs_real b2"),
          ("c1", "ncsgs_real c1"))
#: The slow (alpha-only) entries of a tau-scheduled kernel.
ALPHA_ONLY = ("P", "c1")


def gain_assignments(model, design: Design):
    """[(C target, expression)] computing K and H of ``design`` from its entries.

    The state feedback is written as K = Kx adj(Tc) / det(Tc) through the
    entries of Tc (not the expanded rational function of ``designs``): the
    same exact value, far fewer operations after CSE.
    """
    st = design.structure
    cm = {k: sp.Float(v, 17) for k, v in model.coefficients(design).items()}
    ren = {s: sp.Symbol(c) for s, c in ENTRY_C.items()}
    # xreplace, not subs: symbols for numbers or symbols need no pattern matching (the same
    # expressions; generated/ is unchanged), in a fraction of the time
    H = [(f"H[{i}]", h.xreplace(ren)) for i, h in enumerate(st.H.xreplace(cm))]
    if st.feedback is None:                    # a table design: only the observer is closed form
        return H
    Tc = st.feedback.Tc
    tsym = sp.Matrix(Tc.rows, Tc.cols,
                     lambda i, j: Tc[i, j] if Tc[i, j].is_number else sp.Symbol(f"Tc{i}{j}"))
    adj = tsym.adjugate(method="berkowitz")
    # det by Laplace expansion along the first column, from the cofactors adj holds
    det = sum(tsym[i, 0] * adj[0, i] for i in range(Tc.rows))
    Kx = st.feedback.Kx.xreplace(cm)
    back = {tsym[i, j]: Tc[i, j] for i in range(Tc.rows) for j in range(Tc.cols)
            if not Tc[i, j].is_number}
    K = [(sum(Kx[k] * adj[k, j] for k in range(Tc.rows)) / det).xreplace(back)
         for j in range(Tc.cols)]
    out = [(f"K[{i}]", k.xreplace(ren)) for i, k in enumerate(K)] + H
    return out


def _groups(entries) -> list:
    """The parameter groups (P, G, D0, ..., c1) that ``entries`` use, in signature order."""
    used = {ENTRY_C[e].split("[")[0] for e in entries}
    return [g for g, _ in PARAMS if g in used]


def _params(groups, extra) -> str:
    decl = dict(PARAMS)
    return ", ".join([decl[g] for g in groups] + list(extra))


def _unused(groups, body) -> list:
    """Parameters the CSE'd body never reads (they are marked ``(void)``)."""
    used = set(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", body))
    return [g for g in groups if g not in used]


@dataclass
class Kernel:
    """What a kernel template needs (see the module docstring)."""

    design: Design
    template: str
    prefix: str
    params: str
    body: str
    unused: list
    groups: list
    ops: int
    cache_size: int = 0
    prep_params: str = ""
    prep_body: str = ""
    prep_unused: list = field(default_factory=list)
    cache_offset: int = 0

    # -- naming --------------------------------------------------------------
    @property
    def name(self):
        return self.design.name

    @property
    def NAME(self):
        return self.design.name.upper()

    @property
    def nk(self):
        return self.design.nk

    @property
    def nh(self):
        return self.design.nh

    @property
    def P(self):
        return self.prefix.upper()

    # -- call sites ------------------------------------------------------------
    @property
    def from_lin(self) -> bool:
        """The entries are the linearisation itself (continuous design)."""
        return self.design.continuous

    @property
    def out_k(self) -> str:
        return "K" if self.design.continuous else "L"

    def _arg(self, group, d0="D0", d1="D1"):
        P = self.P
        return {"P": f"op + {P}_OP_PHI", "G": f"op + {P}_OP_GAM", "c1": f"op[{P}_OP_C1]",
                "D0": d0, "D1": d1, "a1": "m.a1", "a2": "m.a2", "b2": "m.b2"}[group]

    @property
    def args(self):
        """Kernel arguments from the operating point (``op``) or the linearisation (``m``)."""
        if self.from_lin:
            return ", ".join(f"m.{g}" for g in self.groups)
        if self.step_macro:
            return lambda d0, d1: ", ".join(self._arg(g, d0, d1) for g in self.groups)
        return ", ".join(self._arg(g) for g in self.groups)

    @property
    def prep_args(self):
        return ", ".join(self._arg(g) for g in ALPHA_ONLY)

    @property
    def cache(self) -> str:
        off = f" + {self.cache_offset}" if self.cache_offset else ""
        return f"op + {self.P}_OP_A{off}"

    @property
    def step_macro(self) -> bool:
        """The gains depend on the delay tau: the template's ``step`` macro picks them every
        step (from the cell of tau, or the closed form at tau)."""
        return self.design.gains_in_tau

    # -- where K and H go in the step law -------------------------------------
    @property
    def identity_slots(self) -> bool:
        return self.design.slots() == ((0, 1, 2, 3), (0, 1, 2))

    @property
    def k_slots(self):
        """For each of the 4 slots of L, the index in K that fills it (None: 0)."""
        ks = self.design.slots()[0]
        return [ks.index(s) if s in ks else None for s in range(4)]

    @property
    def h_slots(self):
        hs = self.design.slots()[1]
        return [hs.index(s) if s in hs else None for s in range(3)]


@dataclass
class TableKernel(Kernel):
    """Gains from the tables of a switched synthesis (``ncsgs.synthesis``); the observer's
    closed form is the ``prep`` function (alpha only)."""

    nodes: int = 0
    cells: int = 0
    table: str = ""
    rho: list = field(default_factory=list)
    alpha_range: tuple = (0.0, 1.0)
    T: float = 0.0
    data: dict = field(default_factory=dict)      # the tables themselves (model card)

    @property
    def node_scale(self) -> str:
        lo, hi = self.alpha_range
        return repr((self.nodes - 1) / (hi - lo))

    @property
    def cell_scale(self) -> str:
        return repr(self.cells / self.T)

    @property
    def rho_text(self) -> str:
        return f"{min(self.rho):.3f} .. {max(self.rho):.3f}"


def _table_text(L, per_cell=True) -> str:
    """The C initialiser of the tables (nodes x cells x 4, or nodes x 4), one row per line."""
    def lit(v):
        txt = repr(float(v))
        return f"NCSGS_LIT({txt if ('e' in txt or '.' in txt) else txt + '.0'})"

    def row(r, indent):
        return indent + "{" + ", ".join(lit(v) for v in r) + "}"
    if not per_cell:
        return ",\n".join(row(node[0], "    ") for node in L)
    return ",\n".join("    {\n" + ",\n".join(row(cell, "        ") for cell in node) + "\n    }"
                      for node in L)


def table_kernel(model, design: Design, prefix: str, cache_offset: int = 0,
                 tab: dict | None = None) -> TableKernel:
    """The gains of ``design`` from its synthesis' tables (``tab``, default: ``store.tables``),
    the observer in closed form.

    A gain per cell of tau (the controller is told tau: ``table_tau``), or one per
    operating point for every delay (``table_alpha``, cached like closed-form gains).
    """
    synthesis = design.synthesis(model.spec)
    tab = tab if tab is not None else tables(model, synthesis)
    obs = [(t, e) for t, e in gain_assignments(model, design) if t.startswith("H")]
    body = cse_block(obs)
    groups = list(ALPHA_ONLY)
    per_cell = design.gains_in_tau
    return TableKernel(design, f"kernels/table_{'tau' if per_cell else 'alpha'}.c.j2", prefix,
                       "", "", [], groups, count_ops(obs),
                       cache_size=4 * synthesis.gain_cells if per_cell else 0,
                       prep_params=_params(groups, [f"ncsgs_real H[{design.nh}]"]), prep_body=body,
                       prep_unused=_unused(groups, body), cache_offset=cache_offset,
                       nodes=synthesis.alpha_nodes, cells=synthesis.gain_cells,
                       table=_table_text(tab["L"], per_cell), rho=tab["rho"],
                       alpha_range=tuple(float(v) for v in model.plant.alpha_range), T=model.spec.T,
                       data={k: tab[k] for k in ("key", "alpha", "edges", "L", "rho", "rho_best")})


def kernel(model, design: Design, prefix: str, cache_offset: int = 0,
           tables_of: dict | None = None) -> Kernel:
    """The gain kernel of ``design`` for ``model``: tables of its switched synthesis
    (``tables_of[synthesis name]`` if given, else solved or looked up), or closed forms
    through Tc and To."""
    if design.tabulated(model.spec):
        tab = (tables_of or {}).get(design.synthesis(model.spec).name)
        return table_kernel(model, design, prefix, cache_offset, tab)
    assign = gain_assignments(model, design)
    groups = _groups(design.structure.entries)
    outs = [f"ncsgs_real K[{design.nk}]", f"ncsgs_real H[{design.nh}]"]
    ops = count_ops(assign)
    if not design.gains_in_tau:
        body = cse_block(assign)
        return Kernel(design, "kernels/closed_alpha.c.j2", prefix, _params(groups, outs), body,
                      _unused(groups, body), groups, ops)
    slow, fast, n_cache = split_cse_block(assign, [sp.Symbol(s) for s in
                                                   ("P[0]", "P[1]", "P[2]", "P[3]", "c1")])
    fast_params = _params(groups, ["const ncsgs_real A[]", f"ncsgs_real K[{design.nk}]"])
    prep_params = _params(list(ALPHA_ONLY), ["ncsgs_real A[]", f"ncsgs_real H[{design.nh}]"])
    return Kernel(design, "kernels/closed_tau.c.j2", prefix, fast_params, fast,
                  _unused(groups + ["A"], fast), groups, ops, n_cache, prep_params, slow,
                  _unused(list(ALPHA_ONLY), slow), cache_offset)
