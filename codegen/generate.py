"""Generate the C99 controller library of one plant and design.

``generate(model)`` returns ``{filename: text}`` (no side effects);
``write(files, out_dir)`` writes them.  The output is deterministic: symbol
order is pinned, CSE runs in canonical order, and nothing time- or
machine-dependent enters the text.

Files for plant ``p``:

* ``ncsgs_p.h``  -- the C API of DESIGN.md (types, status codes, size and
  range constants, the controller struct, prototypes, documented equations);
* ``ncsgs_p.c``  -- design functions and per-sample controllers;
* ``ncsgs_p_model.json`` -- what the NumPy reference backend of ``runtime``
  needs (ranges, T, desired poles, the linearisation as NumPy expressions);
* ``__init__.py`` -- so that the folder installs as the package ``ncsgs.generated``.
"""

from __future__ import annotations

import json
from pathlib import Path

import sympy as sp

from ncsgs import __version__
from ncsgs.symbolic import design as ds
from ncsgs.symbolic import discretise as dz
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.numeric import SERIES_TERMS, SERIES_THRESHOLD
from ncsgs.symbolic.plant import alpha

from . import templates
from .cprinter import cse_block, count_ops, split_cse_block

REALS = ("double", "float")


class GenerateError(ValueError):
    """Invalid generation request (unknown precision, unwritable folder)."""


def _entry_arrays(name):
    """C names of the entry symbols of design ``name``: P[0..3], G[..], D0[..], D1[..], c1."""
    names = {ds.P11: "P[0]", ds.P12: "P[1]", ds.P21: "P[2]", ds.P22: "P[3]",
             ds.G1: "G[0]", ds.G2: "G[1]", ds.D01: "D0[0]", ds.D02: "D0[1]",
             ds.D11: "D1[0]", ds.D12: "D1[1]", dz.c1: "c1", dz.a1: "a1", dz.a2: "a2",
             dz.b2: "b2"}
    return names


def gain_assignments(model: Model, name: str):
    """[(C target, expression)] computing K and H of ``name`` from its entries.

    The state feedback is written as K = Kx adj(Tc) / det(Tc) through the
    entries of Tc (not the expanded rational function of ``design``): the
    same exact value, far fewer operations after CSE.
    """
    d = ds.design(name)
    cm = {k: sp.Float(v, 17) for k, v in model.coefficients[name].items()}
    Tc = d.feedback.Tc
    tsym = sp.Matrix(Tc.rows, Tc.cols,
                     lambda i, j: Tc[i, j] if Tc[i, j].is_number else sp.Symbol(f"Tc{i}{j}"))
    adj = tsym.adjugate(method="berkowitz")
    # det by Laplace expansion along the first column, from the cofactors adj holds
    det = sum(tsym[i, 0] * adj[0, i] for i in range(Tc.rows))
    Kx = d.feedback.Kx.subs(cm)
    back = {tsym[i, j]: Tc[i, j] for i in range(Tc.rows) for j in range(Tc.cols)
            if not Tc[i, j].is_number}
    K = [(sum(Kx[k] * adj[k, j] for k in range(Tc.rows)) / det).subs(back)
         for j in range(Tc.cols)]
    H = list(d.H.subs(cm))
    ren = {s: sp.Symbol(c) for s, c in _entry_arrays(name).items()}
    out = [(f"K[{i}]", k.subs(ren)) for i, k in enumerate(K)]
    out += [(f"H[{i}]", h.subs(ren)) for i, h in enumerate(H)]
    return out


def lin_assignments(model: Model):
    """[(C target, expression)] of the linearisation family and operating point at ``a``."""
    lin = model.plant.linearisation_numeric
    x1s, us = model.plant.equilibrium_numeric
    a = sp.Symbol("a")
    return [(f"m->{k}", v.subs(alpha, a))
            for k, v in (("a1", lin["a1"]), ("a2", lin["a2"]), ("b2", lin["b2"]),
                         ("c1", lin["c1"]), ("x1ss", x1s), ("uss", us))]


#: |a2| t^2 below which the generated C sums the ZOH integral as a series. Above it
#: the closed form (1 - Phi11)/a2 loses log10(2/threshold) digits: 2.3 of double's 16
#: (relative error < 5e-14), 0.9 of float's 7; the series is short below it.
C_SERIES_THRESHOLD = {"double": 0.01, "float": 0.25}


def series_terms(model: Model, eps: float, threshold: float = SERIES_THRESHOLD) -> int:
    """Terms of the ZOH-integral series (numeric.zoh_integral) enough for ``eps``.

    The series runs where |a2| t^2 < threshold; its terms are bounded by
    s^n / n! with s = sqrt(threshold) + 2 max |lambda| T over the design range.
    """
    import math

    import numpy as np
    lo, hi = model.plant.alpha_range
    lam = max(abs(float(model.linearisation(a)[0])) / 2 for a in np.linspace(lo, hi, 21))
    s = math.sqrt(threshold) + 2 * lam * model.spec.T
    n, term = 1, s
    while term > eps / 16:
        n += 1
        term *= s / n
    return min(n, SERIES_TERMS)


def series_tables(n: int) -> dict:
    """C initialisers of the series coefficients 1/(k+2), 1/((k+1)(k+2)), 1/(k+3), k < n.

    The float build uses the first of them (``SERIES_TERMS`` is smaller there).
    """
    def lits(f):
        return ", ".join(f"NCSGS_LIT({f(k)!r})" for k in range(n))
    return {"series_c1": lits(lambda k: 1.0 / (k + 2)),
            "series_c2": lits(lambda k: 1.0 / ((k + 1) * (k + 2))),
            "series_c3": lits(lambda k: 1.0 / (k + 3))}


def generate(model: Model, real: str = "double") -> dict:
    """Return ``{filename: text}`` of the C library for ``model`` (see module doc)."""
    if real not in REALS:
        raise GenerateError(f"real must be one of {', '.join(REALS)}, got {real!r}")
    plant, spec = model.plant, model.spec
    prefix = f"ncsgs_{plant.name}"
    P = prefix.upper()
    kernels = {name: gain_assignments(model, name) for name in ds.DESIGN_NAMES}
    ops = {name: count_ops(a) for name, a in kernels.items()}
    # time-varying: what depends on alpha only (H, parts of Tc) once per operating point
    tv_slow, tv_fast, n_tv_cache = split_cse_block(
        kernels["tv"], [sp.Symbol(s) for s in ("P[0]", "P[1]", "P[2]", "P[3]", "c1")])
    ctx = dict(
        prefix=prefix, P=P, plant=plant, spec=spec, real=real, version=__version__,
        ops=ops,
        lin=cse_block(lin_assignments(model)),
        kernels={name: cse_block(a) for name, a in kernels.items() if name != "tv"},
        tv_slow=tv_slow, tv_fast=tv_fast, n_tv_cache=n_tv_cache,
        series_threshold_double=repr(C_SERIES_THRESHOLD["double"]),
        series_threshold_float=repr(C_SERIES_THRESHOLD["float"]),
        series_terms_double=series_terms(model, 2.0**-53, C_SERIES_THRESHOLD["double"]),
        series_terms_float=series_terms(model, 2.0**-24, C_SERIES_THRESHOLD["float"]),
        **series_tables(max(series_terms(model, 2.0**-53, C_SERIES_THRESHOLD["double"]),
                            series_terms(model, 2.0**-24, C_SERIES_THRESHOLD["float"]))),
    )
    files = {
        "__init__.py": '"""Generated C of ncsgs (never edited by hand): `ncsgs generate` writes this folder."""\n',
        f"{prefix}.h": templates.header(ctx),
        f"{prefix}.c": templates.source(ctx),
        f"{prefix}_model.json": model_card(model),
    }
    return files


def model_card(model: Model) -> str:
    """JSON for the NumPy reference backend: no SymPy needed to read it."""
    from sympy.printing.numpy import NumPyPrinter
    plant, spec = model.plant, model.spec
    pr = NumPyPrinter({"fully_qualified_modules": True})
    lin = plant.linearisation_numeric
    x1s, us = plant.equilibrium_numeric
    card = {
        "generator": f"ncsgs {__version__}",
        "plant": plant.name,
        "prefix": f"ncsgs_{plant.name}",
        "T": spec.T,
        "alpha_range": list(map(float, plant.alpha_range)),
        "u_range": list(map(float, plant.u_range)),
        "design": spec.as_dict(),
        "poles": {k: [[float(p.real), float(p.imag)] for p in spec.poles(k)]
                  for k in ("digital", "digital_observer", "ndc", "ndc_observer",
                            "tv_observer", "continuous", "continuous_observer")},
        "numpy": {k: pr.doprint(v) for k, v in (("a1", lin["a1"]), ("a2", lin["a2"]),
                                                 ("b2", lin["b2"]), ("c1", lin["c1"]),
                                                 ("x1ss", x1s), ("uss", us))},
    }
    return json.dumps(card, indent=2, sort_keys=True) + "\n"


def write(files: dict, out_dir) -> list:
    """Write ``files`` into ``out_dir`` (created if needed); return the paths."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name in sorted(files):
            p = out / name
            p.write_text(files[name])
            paths.append(p)
    except OSError as exc:
        raise GenerateError(f"cannot write into {out}: {exc.strerror}") from None
    return paths
