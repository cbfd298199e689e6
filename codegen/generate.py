"""Generate the C99 controller library of one plant and design.

``generate(model)`` returns ``{filename: text}`` (no side effects);
``write(files, out_dir)`` writes them.  The output is deterministic: symbol
order is pinned, CSE runs in canonical order, and nothing time- or
machine-dependent enters the text.

The C lives in Jinja2 templates (``templates/``); SymPy emits only the
kernels (linearisation, gains, ``kernels``); the C API is one table
(``capi``) that renders the prototypes, the definitions' signatures, the API
reference and the runtime's ctypes declarations (through the model card).

Files for plant ``p``:

* ``ncsgs_p.h``  -- the C API (types, status codes, size and range
  constants, the controller struct, prototypes, documented equations);
* ``ncsgs_p.c``  -- design functions and per-sample controllers;
* ``ncsgs_p_node.h``, ``ncsgs_p_node.c`` -- both ends of the wire: the node at the plant,
  the controller's link and the authenticated frame (``ncsgs.wire``);
* ``ncsgs_p_sim.h``, ``ncsgs_p_sim.c`` -- the compiled closed loop (host only): the nonlinear
  plant, the node and a design's controller, run after run (``simulation.closed_loop``);
* ``ncsgs_p_model.json`` -- the model card: constants, the API table, the
  designs and what the NumPy reference backend needs;
* ``ncsgs_p_api.md`` -- the API reference.

No Python: the folder is a user's C folder (the package ships its own as data).
"""

from __future__ import annotations

import json
import math
from dataclasses import fields
from pathlib import Path

import jinja2
import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from ncsgs import __version__, wire
from ncsgs.codes import FLAGS, REASONS, STATUS
from ncsgs.errors import GenerateError
from ncsgs.provenance import digest
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.numeric import SERIES_TERMS, SERIES_THRESHOLD
from ncsgs.symbolic import shaping
from ncsgs.symbolic.plant import alpha, x1, x2
from ncsgs.symbolic.plants import PLANTS
from ncsgs.symbolic.spec import DesignSpec
from ncsgs.symbolic.supervision import SENSOR_MARGIN, supervision
from ncsgs.symbolic.traits import STEP_TRAITS
from ncsgs.synthesis import store

from . import checks
from .capi import QUEUE_FIELDS, SIM_FIELDS, api, op_layout, sim_fields, state_fields
from .cprinter import ccode_double, cse_block
from .kernels import kernel

REALS = ("double", "float")
TEMPLATES = Path(__file__).resolve().parent / "templates"
#: The C math functions the generated code may call, as NCSGS_<NAME> (float: <name>f).
MATH = (("EXP", "exp"), ("EXPM1", "expm1"), ("SQRT", "sqrt"), ("SIN", "sin"), ("COS", "cos"),
        ("SINH", "sinh"), ("COSH", "cosh"), ("ASIN", "asin"), ("ACOS", "acos"),
        ("ATAN", "atan"), ("LOG", "log"), ("TAN", "tan"), ("FABS", "fabs"), ("POW", "pow"))
#: |a2| t^2 below which the generated C sums the ZOH integral as a series. Above it
#: the closed form (1 - Phi11)/a2 loses at most log10(2/threshold) digits: 3.3 of double's
#: 16 (bound 5e-13 relative, inside the certificate's 1e-12; measured 5.5e-15 over 3000
#: random (alpha, tau) against the symbolic layer), 0.9 of float's 7.  The series runs
#: rarely (tau or T - tau within 0.3 ms for CE152) and is short: 0.001 rather than 0.01
#: cut the thesis's step_tv from 1125 to 1084 instructions (uniform tau).
C_SERIES_THRESHOLD = {"double": 0.001, "float": 0.25}


def source_key(model: Model) -> str:
    """A hash of everything the generated text depends on: the plant and design, the
    templates, and the code of every ncsgs module ``generate`` reaches through its imports
    (``provenance``: computed, so a cached library never outlives a change of any of them)."""
    data = json.dumps({"version": __version__, **model.description(),
                       "supervision": supervision(model.plant).as_dict()},
                      sort_keys=True).encode()
    return digest([__name__], files=sorted(TEMPLATES.rglob("*.j2")), data=data)[:20]


def lin_assignments(model: Model):
    """[(C target, expression)] of the linearisation family and operating point at ``a``."""
    lin = model.plant.linearisation_numeric
    x1s, us = model.plant.equilibrium_numeric
    a = sp.Symbol("a")
    return [(f"m->{k}", v.subs(alpha, a))
            for k, v in (("a1", lin["a1"]), ("a2", lin["a2"]), ("b2", lin["b2"]),
                         ("c1", lin["c1"]), ("x1ss", x1s), ("uss", us))]


def regenerate_command(model: Model) -> str:
    """The ``ncsgs generate`` command line that makes this text again: the plant (built-in
    name or plant file), its parameter overrides and every design value off its default."""

    plant, spec = model.plant, model.spec
    parts = ["ncsgs generate"]
    if not plant.path and plant.name in PLANTS:
        parts.append(f"--plant {plant.name}")
        built = {p.name: p.value for p in PLANTS[plant.name]().parameters}
        parts += [f"--param {p.name}={p.value}" for p in plant.parameters
                  if built.get(p.name) != p.value and p.formula is None]
    else:        # a plant file, as it was given, and the overrides applied to it
        parts.append(f"--plant {plant.path or plant.name + '.toml'}")
        parts += [f"--param {k}={v}" for k, v in plant.overrides]
    default = DesignSpec()
    for f in fields(spec):
        v = getattr(spec, f.name)
        if v != getattr(default, f.name):
            parts.append(f"--{f.name.replace('_', '-')} {v}")
    return " ".join(parts)


def series_terms(model: Model, eps: float, threshold: float = SERIES_THRESHOLD) -> int:
    """Terms of the ZOH-integral series (numeric.zoh_integral) enough for ``eps``.

    The series runs where |a2| t^2 < threshold; its terms are bounded by
    s^n / n! with s = sqrt(threshold) + 2 max |lambda| T over the design range.
    """
    lo, hi = model.plant.alpha_range
    lam = max(abs(float(model.linearisation(a)[0])) / 2 for a in np.linspace(lo, hi, 21))
    s = math.sqrt(threshold) + 2 * lam * model.spec.T
    n, term = 1, s
    while term > eps / 16:
        n += 1
        term *= s / n
    return min(n, SERIES_TERMS)


def series_context(model: Model) -> dict:
    """Terms, thresholds and the coefficient tables 1/(k+2), 1/((k+1)(k+2)), 1/(k+3).

    The float build uses the first of the tables' entries (it needs fewer terms).
    """
    terms = {r: series_terms(model, eps, C_SERIES_THRESHOLD[r])
             for r, eps in (("double", 2.0**-53), ("float", 2.0**-24))}
    n = max(terms.values())

    def lits(f):
        return ", ".join(f"NCSGS_LIT({f(k)!r})" for k in range(n))
    return {"terms_double": terms["double"], "terms_float": terms["float"],
            "threshold_double": repr(C_SERIES_THRESHOLD["double"]),
            "threshold_float": repr(C_SERIES_THRESHOLD["float"]),
            "c1": lits(lambda k: 1.0 / (k + 2)), "c2": lits(lambda k: 1.0 / ((k + 1) * (k + 2))),
            "c3": lits(lambda k: 1.0 / (k + 3))}


#: the node's default safe_after [samples], and the samples a command may answer
SAFE_AFTER = 20
NODE_HISTORY = 16


def node_context(model: Model, designs) -> dict:
    """The node's constants and its design table (``templates/node.*.j2``, the model card)."""
    T = model.spec.T
    period_us = round(T * 1e6)
    if abs(T * 1e6 - period_us) > 1e-6 * max(T * 1e6, 1.0) or period_us < 1:
        raise GenerateError(f"T must be a whole number of microseconds for the node's clock, "
                            f"got {T!r} s")
    rows = []
    for i, d in enumerate(d for d in designs if d.has_step):
        act = d.actuator
        rows.append({"name": d.name, "index": i, "buffer": act.buffer,
                     "deadline_us": round(act.deadline(T) * 1e6),
                     "certified_us": round(d.certified_delays(T)[1] * 1e6),
                     "acknowledges": act.acknowledges})
    return {"period_us": period_us, "safe_u": model.plant.safe_command, "safe_after": SAFE_AFTER,
            "history": NODE_HISTORY,
            "pending": max(d.actuator.reach for d in designs if d.has_step) + 1,
            "designs": rows, "width": max(len(r["name"]) for r in rows)}


#: commands in flight at once in the compiled loop (a run that needs more fails with E_TAU)
SIM_IN_FLIGHT = 64


def held_parts(expr, state) -> tuple:
    """``expr`` with every largest part that does not depend on ``state`` (the symbols of
    x1, x2) replaced by w[0], w[1], ...: (the new expression, [the parts in order]).  RK4
    holds u over an interval, so those parts are made once per interval, not four times
    per sub-step (factors of a product and terms of a sum are grouped)."""
    state, parts = set(state), []

    def held(e):
        if e.is_Atom or (e.is_Mul and len(e.args) == 2 and e.args[0] == -1 and e.args[1].is_Atom):
            return e                         # nothing to save
        parts.append(e)
        return sp.Symbol(f"w[{len(parts) - 1}]")

    def split(e):
        if not e.free_symbols & state:
            return held(e)
        if e.is_Atom:                        # x1 or x2
            return e
        if e.is_Add or e.is_Mul:
            free = [a for a in e.args if not a.free_symbols & state]
            rest = [split(a) for a in e.args if a.free_symbols & state]
            return e.func(*([held(e.func(*free))] if free else []), *rest, evaluate=False)
        return e.func(*[split(a) for a in e.args], evaluate=False)
    return split(expr), parts


def sim_context(model: Model, designs) -> dict:
    """The compiled closed loop's plant (in double, its parameters an input, in the plant's
    order) and the step of each design (``templates/sim.*.j2``)."""
    plant = model.plant
    p = {q.symbol: sp.Symbol(f"p[{i}]") for i, q in enumerate(plant.parameters)}
    f, held = held_parts(plant.f.xreplace(p), (x1, x2))
    return {"parameters": [q.name for q in plant.parameters],
            "f": ccode_double(f), "held": [ccode_double(e) for e in held],
            "h": ccode_double(plant.h.xreplace(p)),
            "stops": [float(v) for v in plant.x1_range] if plant.x1_range else None,
            "designs": [{"name": d.name, "told": list(d.step_args),
                         "acknowledged": "NO_ACK" in d.step_flags}
                        for d in designs if d.has_step],
            "fields": sim_fields(), "in_flight": SIM_IN_FLIGHT}


def wire_context(key: str) -> dict:
    """The frame's constants (``ncsgs.wire``) and this build's ``build`` field."""
    return {"size": wire.SIZE, "signed": wire.SIGNED, "version": wire.VERSION,
            "sample": wire.SAMPLE, "command": wire.COMMAND, "ack": wire.ACK, "safe": wire.SAFE,
            "key_size": wire.KEY_SIZE, "reasons": len(REASONS), "build": wire.build_of(key),
            "value_exponent": wire.VALUE_EXPONENT}


def _environment() -> jinja2.Environment:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True,
                             undefined=jinja2.StrictUndefined, autoescape=False)
    env.filters["pyrepr"] = lambda v: repr(float(v))
    env.filters["block"] = lambda text: str(text).strip("\n")     # a macro's lines, no blank ends
    return env


def context(model: Model, real: str, tables: dict | None = None) -> dict:
    """Everything the templates need (see ``templates/``); ``tables`` as ``generate``'s."""
    plant, spec = model.plant, model.spec
    prefix = f"ncsgs_{plant.name}"
    kernels, offset = [], 0
    designs = registry.for_spec(spec)
    for d in designs:
        k = kernel(model, d, prefix, offset, tables)
        offset += k.cache_size
        kernels.append(k)
    layout, nop = op_layout(offset)
    fns = api(designs)
    protos = [{"group": f.group, "prototype": f.prototype(prefix)} for f in fns]
    width = max(len(d.name) for d in designs)

    step = [k for k in kernels if k.design.has_step]
    queue = max(d.step_traits(spec)["buffer"] for d in designs if d.has_step) - 1
    queue = max(queue, 0)
    # the C's design table holds the traits its step reads: the buffer's only behind one
    read = {n for n, _, _ in STEP_TRAITS if n != "buffer" or queue}
    key = source_key(model)
    return dict(
        prefix=prefix, P=prefix.upper(), plant=plant, spec=spec, real=real, version=__version__,
        units=plant.units, alpha_range=[float(v) for v in plant.alpha_range],
        u_range=[float(v) for v in plant.u_range], nop=nop, layout=layout,
        series=series_context(model), designs=designs, width=width, api=protos,
        sig={f.name: f.prototype(prefix)[:-1] for f in fns}, state_fields=[
            (n, c, doc.format(u=plant.units.get("u", ""))) for n, c, doc in state_fields(queue)],
        queue=queue, arrays=[n for n, _ in QUEUE_FIELDS],
        math=MATH, lin=cse_block(lin_assignments(model)), kernels=kernels, step_kernels=step,
        tau_kernels=[k for k in step if k.step_macro],
        told={f.name[5:]: (f.told or (None,))[0] for f in fns if f.name.startswith("step_")},
        trait_fields=[(n, *C_TRAIT_TYPES[t], doc) for n, t, doc in STEP_TRAITS if n in read],
        traits=[{n: _c_value(v) for n, v in k.design.step_traits(spec).items() if n in read}
                for k in step],
        status_codes=STATUS, flag_codes=FLAGS, observer_forms=registry.observer_forms(designs),
        acknowledged=[d for d in designs if "NO_ACK" in d.step_flags],
        f=cse_block([("f", shaping.dynamics(plant))]), plan_substeps=shaping.PLAN_SUBSTEPS,
        plan_snap=shaping.PLAN_SNAP * (float(plant.alpha_range[1]) - float(plant.alpha_range[0])),
        functions=fns, sup=supervision(plant), sup_margin=SENSOR_MARGIN,
        regenerate=regenerate_command(model), source_key=key, node=node_context(model, designs),
        wire=wire_context(key), wire_fields=wire.offsets(), sim=sim_context(model, designs),
        parameter_text=", ".join(f"{p.name} = {p.decimal} {p.unit}".strip() for p in plant.parameters))


#: C type and array dimension of the ``STEP_TRAITS`` kinds
C_TRAIT_TYPES = {"real": ("ncsgs_real", ""), "int": ("int", ""), "real[2]": ("ncsgs_real", "[2]")}


def _c_value(v) -> str:
    """A trait's value as a C initialiser (a real as NCSGS_LIT, an array in braces)."""
    if isinstance(v, (list, tuple)):
        return "{" + ", ".join(_c_value(x) for x in v) + "}"
    return str(v) if isinstance(v, int) else f"NCSGS_LIT({float(v)!r})"


def generate(model: Model, real: str = "double", check: bool = True,
             tables: dict | None = None) -> dict:
    """The C library of ``model``, as text (see the module docstring): nothing is written.

    Parameters
    ----------
    model : Model
        The plant and the design spec.
    real : {'double', 'float'}
        The default precision of ``ncsgs_real`` (``-DNCSGS_REAL`` overrides it).
    check : bool
        Verify the design first and check the text after (``checks``; default).
    tables : dict, optional
        {synthesis name: tables of ``ncsgs.synthesis.store.tables``}: the gains of table
        designs, instead of the committed, cached or solved ones.

    Returns
    -------
    dict
        {filename: text}: ``ncsgs_<plant>.h``, ``.c``, ``_node.h``, ``_node.c``, ``_sim.h``,
        ``_sim.c``,
        ``_model.json``, ``_api.md``.

    Raises
    ------
    GenerateError
        If the design fails its verification, a constant is not finite or a literal is not
        a normal float; nothing is made.
    """
    if real not in REALS:
        raise GenerateError(f"real must be one of {', '.join(REALS)}, got {real!r}")
    given = tables or {}
    syntheses = [s for s in registry.table_syntheses(model.spec) if s.name not in given]
    # a T that does not fit the plant's speed is most likely refused: checked before any SDP
    # starts, so a refusal costs no solving (on a busy machine that is time, not just CPU)
    fits = not checks.why(model)
    if check and not fits:
        checks.check_model(model)
    with store.solving(model, syntheses) as solved:      # the SDPs run while it verifies
        if check and fits:
            checks.check_model(model)
        tables = {**solved(), **given}
    ctx = context(model, real, tables)
    if check:
        checks.check_constants({"T": model.spec.T, **{f"supervision {k}": v for k, v in
                                                      ctx["sup"].as_dict().items()}})
    files = _render(model, ctx)
    if check:
        checks.check_literals(files)
    return files


def _render(model, ctx) -> dict:
    env = _environment()
    prefix = ctx["prefix"]
    return {
        f"{prefix}.h": env.get_template("header.h.j2").render(ctx),
        f"{prefix}.c": env.get_template("source.c.j2").render(ctx),
        f"{prefix}_node.h": env.get_template("node.h.j2").render(ctx),
        f"{prefix}_node.c": env.get_template("node.c.j2").render(ctx),
        f"{prefix}_sim.h": env.get_template("sim.h.j2").render(ctx),
        f"{prefix}_sim.c": env.get_template("sim.c.j2").render(ctx),
        f"{prefix}_api.md": env.get_template("api.md.j2").render(ctx),
        f"{prefix}_model.json": model_card(model, ctx),
    }


def model_card(model: Model, ctx: dict) -> str:
    """JSON read by the runtime (constants, the API table, designs) and its NumPy backend."""
    plant, spec = model.plant, model.spec
    pr = NumPyPrinter({"fully_qualified_modules": True})
    lin = plant.linearisation_numeric
    x1s, us = plant.equilibrium_numeric

    def poles(p):
        return [[float(z.real), float(z.imag)] for z in p]
    card = {
        "generator": f"ncsgs {__version__}",
        "plant": plant.name,
        "prefix": ctx["prefix"],
        "source_key": ctx["source_key"],
        "regenerate": ctx["regenerate"],
        "f": str(plant.f), "h": str(plant.h),
        "parameters": [{"name": p.name, "value": p.value, "unit": p.unit,
                        "description": p.description} for p in plant.parameters],
        "T": spec.T,
        "alpha_range": ctx["alpha_range"],
        "u_range": ctx["u_range"],
        "design": spec.as_dict(),
        "designs": {k.design.name: {
            "nk": k.nk, "nh": k.nh, "gain_args": list(k.design.gain_args),
            "step": k.design.has_step, "told": list(k.design.step_args),
            "flags": list(k.design.step_flags),
            "slots": [list(s) for s in k.design.slots()],
            "synthesis": k.design.synthesis(spec).name,
            "table": getattr(k, "data", None) or None,
            "traits": k.design.step_traits(spec) if k.design.has_step else None,
            "poles": {"feedback": poles(k.design.feedback_poles(spec)) if k.design.placed else [],
                      "observer": poles(k.design.observer_poles(spec))}}
            for k in ctx["kernels"]},
        "supervision": ctx["sup"].as_dict(),
        "node": {**{k: v for k, v in ctx["node"].items() if k != "width"},
                 "build": ctx["wire"]["build"]},
        "sim": {"parameters": ctx["sim"]["parameters"], "in_flight": ctx["sim"]["in_flight"],
                "fields": [[n, t] for n, t, _ in SIM_FIELDS]},
        "api": [f.card() for f in ctx["functions"]],
        "state_fields": [[n, c] for n, c, _ in ctx["state_fields"]],
        "plan": {"substeps": ctx["plan_substeps"], "snap": ctx["plan_snap"],
                 "f": pr.doprint(shaping.dynamics(plant))},
        "numpy": {k: pr.doprint(v) for k, v in (("a1", lin["a1"]), ("a2", lin["a2"]),
                                                 ("b2", lin["b2"]), ("c1", lin["c1"]),
                                                 ("x1ss", x1s), ("uss", us))},
    }
    return json.dumps(card, indent=2, sort_keys=True) + "\n"


def write(files: dict, out_dir) -> list:
    """Write ``files`` into ``out_dir`` (created if needed).

    Parameters
    ----------
    files : dict
        {filename: text}, as ``generate`` returns.
    out_dir : path

    Returns
    -------
    list of Path
        The files written, sorted by name.

    Raises
    ------
    GenerateError
        If the folder cannot be written.
    """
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
