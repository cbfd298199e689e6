"""Plants from TOML files, and parameter overrides of any plant.

A plant file (``--plant FILE.toml`` on every command)::

    [plant]
    name = "myrig"                  # a C identifier: the prefix ncsgs_myrig_
    description = "..."
    f = "k_f*(k_DA*u + u_0)**2/(m_k*(x1 - x_0)**2) - K_Fv/m_k*x2 - g"   # SymPy, in x1, x2, u
    h = "k_AD*k_x*x1 + y_MU0"                                          # in x1
    alpha_range = [0.0, 1.0]
    u_range = [0.0, 0.5]
    x1_range = [0.0, 0.0063]        # optional: the mechanical stops
    safe_u = 0.0                    # optional: the node's safe command (default 0 in u_range)
    units = { x1 = "m", x2 = "m/s", u = "MU", y = "MU", t = "s" }      # optional
    labels = { y = "position", u = "coil command" }                    # optional: for figures

    [parameters]
    m_k = { value = 0.0086, unit = "kg", description = "ball mass" }
    g = 9.81                        # a bare number is allowed

f and h are parsed into the package's own symbols (x1, x2, u real; each parameter
positive unless its value is negative or zero), so the derivation sees exactly
what the built-in plants give it.  Everything that would fail later fails here,
with one line: a missing key, a name that is not a C identifier, an unknown
symbol, an f without u, no unique equilibrium in the range, a linearisation that
loses controllability (b2 = 0) or observability (c1 = 0) somewhere in the range.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import sympy as sp

from ncsgs.errors import PlantError

from . import tomlfile
from .numeric import lambdify
from .plant import Parameter, Plant, alpha, u, x1, x2

C_IDENTIFIER = re.compile(r"[a-z_][a-z0-9_]*\Z")


def _number(where, v) -> str:
    """A parameter value as the exact decimal string ``Parameter`` keeps."""
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise PlantError(f"{where} must be a number, got {v!r}")
    text = str(v).strip()
    try:
        value = sp.Rational(text)
    except (TypeError, ValueError, SyntaxError):
        raise PlantError(f"{where} must be a number, got {v!r}") from None
    if not value.is_finite:
        raise PlantError(f"{where} must be finite, got {v!r}")
    return text


def _range(where, v, optional=False):
    if v is None and optional:
        return None
    if (not isinstance(v, list) or len(v) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise PlantError(f"{where} must be [low, high] (two numbers), got {v!r}")
    return (float(v[0]), float(v[1]))


def _number_or_none(where, v):
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise PlantError(f"{where} must be a finite number, got {v!r}")
    return float(v)


def _expr(where, text, names):
    if not isinstance(text, str) or not text.strip():
        raise PlantError(f"{where} must be an expression in SymPy syntax, got {text!r}")
    if "__" in text or any(c in text for c in ";\n"):
        raise PlantError(f"{where} is not a plain expression: {text!r}")
    try:
        e = sp.parse_expr(text, local_dict=names)
    except (SyntaxError, TypeError, ValueError, sp.SympifyError) as exc:
        raise PlantError(f"{where} does not parse: {text!r} ({type(exc).__name__})") from None
    if not isinstance(e, sp.Expr):
        raise PlantError(f"{where} must be an expression, got {text!r}")
    return e


def load_plant(path) -> Plant:
    """The plant described by the TOML file ``path`` (see the module doc)."""
    path = Path(path)
    data = tomlfile.read(path, "plant", PlantError)
    try:
        return _plant(data, str(path))
    except PlantError as exc:
        raise PlantError(f"plant file {path}: {exc}") from None


#: the keys a plant file may have, at each level
TOP_KEYS = ("plant", "parameters")
PLANT_KEYS = ("name", "description", "f", "h", "alpha_range", "u_range", "x1_range", "units",
              "labels", "source", "safe_u")
PARAMETER_KEYS = ("value", "unit", "description")
UNIT_KEYS = ("x1", "x2", "u", "y", "t")
LABEL_KEYS = ("y", "u")


def _known_keys(where: str, table: dict, allowed) -> None:
    """A ``PlantError`` naming the first key of ``table`` not in ``allowed``, and the allowed
    key nearest to it (a typo is then one glance away)."""
    for key in table:
        if key not in allowed:
            near = difflib.get_close_matches(key, allowed, n=1)
            hint = f" (did you mean {where}{near[0]}?)" if near else \
                f" (allowed: {', '.join(allowed)})"
            raise PlantError(f"unknown key {where}{key}{hint}")


def _plant(data, path) -> Plant:
    _known_keys("", data, TOP_KEYS)
    top = data.get("plant")
    if not isinstance(top, dict):
        raise PlantError("missing table [plant]")
    _known_keys("plant.", top, PLANT_KEYS)
    for key in ("name", "f", "h", "alpha_range", "u_range"):
        if key not in top:
            raise PlantError(f"missing key plant.{key}")
    name = top["name"]
    if not isinstance(name, str) or not C_IDENTIFIER.match(name):
        raise PlantError(f"plant.name must be a C identifier (lower-case letters, digits, _; "
                         f"it becomes the prefix ncsgs_<name>_), got {name!r}")
    params = []
    for pname, spec in (data.get("parameters") or {}).items():
        if not C_IDENTIFIER.match(pname.lower()) or pname in ("x1", "x2", "u", "alpha"):
            raise PlantError(f"parameter name {pname!r} is not allowed")
        if isinstance(spec, dict):
            _known_keys(f"parameters.{pname}.", spec, PARAMETER_KEYS)
            if "value" not in spec:
                raise PlantError(f"parameters.{pname} needs a value")
            params.append(Parameter(pname, _number(f"parameters.{pname}.value", spec["value"]),
                                    str(spec.get("unit", "")), str(spec.get("description", ""))))
        else:
            params.append(Parameter(pname, _number(f"parameters.{pname}", spec), "", ""))
    names = {"x1": x1, "x2": x2, "u": u, **{p.name: p.symbol for p in params}}
    f = _expr("plant.f", top["f"], names)
    h = _expr("plant.h", top["h"], names)
    if u not in f.free_symbols:
        raise PlantError("plant.f must depend on u (the input), or nothing controls the plant")
    if h.free_symbols & {x2, u}:
        raise PlantError("plant.h must depend on x1 only (y = h(x1))")
    units = top.get("units") or {}
    if not isinstance(units, dict):
        raise PlantError(f"plant.units must be a table, got {units!r}")
    _known_keys("plant.units.", units, UNIT_KEYS)
    labels = top.get("labels") or {}
    if not isinstance(labels, dict):
        raise PlantError(f"plant.labels must be a table, got {labels!r}")
    _known_keys("plant.labels.", labels, LABEL_KEYS)
    plant = Plant(name=name, description=str(top.get("description", "")), parameters=tuple(params),
                  f=f, h=h, alpha_range=_range("plant.alpha_range", top["alpha_range"]),
                  u_range=_range("plant.u_range", top["u_range"]),
                  x1_range=_range("plant.x1_range", top.get("x1_range"), optional=True),
                  units={k: str(v) for k, v in units.items()}, source=str(top.get("source", "")),
                  path=path, labels={k: str(v) for k, v in labels.items()},
                  safe_u=_number_or_none("plant.safe_u", top.get("safe_u")))
    return checked(plant)


def checked(plant: Plant) -> Plant:
    """``plant`` if its equilibrium is unique, inside the stops (``x1_range``) and the actuator's
    range (``u_range``), and its linearisation controllable and observable at 9 points of the
    design range; a ``PlantError`` naming the fault otherwise."""
    plant.equilibrium                                    # raises if not unique
    lin = plant.linearisation_numeric
    b2 = lambdify([alpha], lin["b2"])
    c1 = lambdify([alpha], lin["c1"])
    x1ss, uss = (lambdify([alpha], e) for e in plant.equilibrium_numeric)
    for a in np.linspace(*plant.alpha_range, 9):
        with np.errstate(all="ignore"):
            vb, vc = complex(b2(a)), complex(c1(a))
            vx, vu = complex(x1ss(a)), complex(uss(a))
        if plant.x1_range is not None and not (
                plant.x1_range[0] - 1e-12 <= vx.real <= plant.x1_range[1] + 1e-12):
            raise PlantError(f"alpha_range {list(plant.alpha_range)} reaches past the stops: "
                             f"at alpha = {a:g} the equilibrium x1_ss = {vx.real:g} is outside "
                             f"x1_range {list(plant.x1_range)}")
        if not (np.isfinite(vu) and abs(vu.imag) < 1e-12
                and plant.u_range[0] <= vu.real <= plant.u_range[1]):
            shown = f"{vu.real:.6g}" if abs(vu.imag) < 1e-12 else f"{vu:.3g}"
            raise PlantError(f"at alpha = {a:g} the equilibrium needs u_ss = {shown}, outside "
                             f"u_range {list(plant.u_range)}: widen u_range or narrow "
                             "alpha_range")
        if not (np.isfinite(vb) and abs(vb.imag) < 1e-12 and vb.real != 0):
            raise PlantError(f"the linearisation loses controllability at alpha = {a:g} "
                             f"(b2 = df/du = {vb.real:g})")
        if not (np.isfinite(vc) and abs(vc.imag) < 1e-12 and vc.real != 0):
            raise PlantError(f"the linearisation loses observability at alpha = {a:g} "
                             f"(c1 = dh/dx1 = {vc.real:g})")
    return plant


def with_parameters(plant: Plant, overrides: dict) -> Plant:
    """``plant`` with some parameter values replaced (``{name: value}``); it keeps its name.

    Derived parameters (a ``formula``) are recomputed from the new values; overriding
    one directly is refused (override what it is derived from).
    """
    if not overrides:
        return plant
    by_name = {p.name: p for p in plant.parameters}
    new = {}
    for name, value in overrides.items():
        if name not in by_name:
            raise PlantError(f"plant {plant.name} has no parameter {name!r}; its parameters: "
                             f"{', '.join(sorted(by_name))}")
        if by_name[name].formula is not None:
            raise PlantError(f"{name} is derived ({by_name[name].formula}): override what it "
                             "is derived from")
        new[name] = _number(f"--param {name}", value)
        was, now = by_name[name].symbol, replace(by_name[name], value=new[name]).symbol
        if was != now:        # its sign class is part of the plant's equations (positive=True)
            raise PlantError(f"--param {name}={value}: {name} is "
                             f"{'positive' if was.is_positive else 'not positive'} in plant "
                             f"{plant.name} ({by_name[name].value}); a value that changes its "
                             "sign is another plant (write a plant file)")
    params = [replace(p, value=new.get(p.name, p.value)) for p in plant.parameters]
    moved = {by_name[n].symbol for n in new}
    while True:          # derived from what moved (transitively): recomputed, exactly
        values = {p.symbol: p.exact for p in params}
        todo = [i for i, p in enumerate(params) if p.formula is not None
                and p.symbol not in moved and p.formula.free_symbols & moved]
        if not todo:
            break
        for i in todo:
            params[i] = replace(params[i], value=str(sp.nsimplify(params[i].formula.subs(values))))
            moved.add(params[i].symbol)
    changed = ", ".join(f"{k} = {v}" for k, v in sorted(new.items()))
    return checked(replace(plant, parameters=tuple(params),
                           description=f"{plant.description} ({changed})",
                           overrides=plant.overrides + tuple(sorted(new.items()))))


def parse_overrides(items) -> dict:
    """``["m_k=0.0086", ...]`` (``--param``, ``--scale``) as a dict; one line on a malformed item."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise PlantError(f"expected NAME=VALUE, got {item!r}")
        out[name.strip()] = value.strip()
    return out
