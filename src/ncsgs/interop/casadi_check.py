"""A second, independent code path: CasADi's own C of the Functions, compiled, against ours.

``compiled(fns, prefix)`` compiles ``casadi.generate_c`` (cached by content, like the
generated C) and loads each Function back with ``casadi.external``; ``checks(model)`` returns
the ``ncsgs verify`` rows that hold it equal to the C generated for ``model``, on a grid of
(alpha, tau) for the kernels and sample by sample (from the C's state) for the steps.
"""

from __future__ import annotations

import hashlib

import numpy as np

from ncsgs.codegen.cache import generated_for
from ncsgs.codes import Flag
from ncsgs.paths import cache_dir
from ncsgs.runtime import Library
from ncsgs.runtime.build import build_shared
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.verify import Check

from .casadi import _casadi, functions_of, generate_c

#: the Functions CasADi's C is checked on (and ``bench`` counts): the kernels and the steps
KERNELS = ("zoh", "delay_input")


def kernel_names(designs) -> list:
    """``zoh``, ``delay_input``, ``gains_<d>`` of every design and ``step_<d>`` of those with
    a step, for ``designs`` (``Design`` objects)."""
    return [*KERNELS, *(f"gains_{d.name}" for d in designs),
            *(f"step_{d.name}" for d in designs if d.has_step)]


def compiled(fns: dict, prefix: str) -> dict:
    """{name: casadi.Function} of ``fns`` through CasADi's C (``generate_c``), compiled into a
    cached shared library and loaded with ``casadi.external``.

    Parameters
    ----------
    fns : dict
        {name: casadi.Function}.
    prefix : str
        The C prefix of every symbol.

    Returns
    -------
    dict
    """
    ca = _casadi()
    path = source_file(fns, prefix)
    so = build_shared([path])
    return {n: ca.external(f"{prefix}_{n}", str(so)) for n in fns}


def source_file(fns: dict, prefix: str):
    """CasADi's C of ``fns`` as a file in the cache, named by its content."""
    text = generate_c(fns, prefix)
    folder = cache_dir() / "casadi"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{prefix}-{hashlib.sha256(text.encode()).hexdigest()[:16]}.c"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path


def _rel(x, ref) -> float:
    x, ref = np.ravel(np.asarray(x, float)), np.ravel(np.asarray(ref, float))
    den = np.where(ref == 0, 1.0, np.abs(ref))
    return float(np.max(np.abs(x - ref) / den)) if x.size else 0.0


def checks(model, n_alpha: int = 11, n_tau: int = 5, samples: int = 200) -> list:
    """The ``ncsgs verify`` rows of CasADi's C against the generated C of ``model``.

    Parameters
    ----------
    model : Model
    n_alpha, n_tau : int
        The grid of the kernels (alpha over the design range, tau over [0, T]).
    samples : int
        Samples of the step comparison (a first-order loop around each step, the reference
        moving, tau random, a lost sample and a missing acknowledgement now and then).

    Returns
    -------
    list of symbolic.verify.Check
    """
    designs = registry.for_spec(model.spec)
    fns = functions_of(model)
    names = kernel_names(designs)
    theirs = compiled({n: fns[n] for n in names}, f"ncsgs_casadi_{model.plant.name}")
    lib = Library(model.plant.name, source_dir=generated_for(model))
    lo, hi = lib.alpha_range
    err = 0.0
    for a in np.linspace(lo, hi, n_alpha):
        err = max(err, *(_rel(v, c) for v, c in zip(theirs["zoh"](a), lib.zoh(a))))
        for t in np.linspace(0, lib.T, n_tau):
            err = max(err, *(_rel(v, c) for v, c in zip(theirs["delay_input"](a, t),
                                                       lib.delay_input(a, t))))
            for d in designs:
                told = (t,) if d.gains_in_tau else ()
                err = max(err, *(_rel(v, c) for v, c in zip(theirs[f"gains_{d.name}"](a, *told),
                                                           lib.gains(d.name, a, *told))))
    rows = [Check("CasADi's C = ours: zoh, delay_input, gains", "-",
                  f"alpha {n_alpha} x tau {n_tau}", err, tol=1e-12)]
    rng = np.random.default_rng(5)
    err = 0.0
    for d in (d for d in designs if d.has_step):
        step, c = lib.stepper(lib.design(d.name)), lib.new_state()
        y = lo + 0.3 * (hi - lo)
        lib.init(c, y, y)
        tau_prev = None
        for k in range(samples):
            r = lo + (0.3 + 0.1 * ((k // 50) % 2)) * (hi - lo)
            tau = float(rng.uniform(0, lib.T))
            v = d.told(tau, tau_prev)        # None: told nothing, or no acknowledgement
            told = (float("nan") if v is None else v,) if d.step_args else ()
            flags = (Flag.NO_ACK if d.step_args and v is None else 0) | (
                Flag.NO_MEASUREMENT if rng.random() < 0.02 else 0)
            before = lib.state_values(c)
            st, u = step(c, y, r, told, int(flags))
            if not flags:    # CasADi's plain step (its _ex variant is not compiled here)
                uc, sc, stc = theirs[f"step_{d.name}"](before, y, r, *told)
                err = max(err, _rel(uc, u), _rel(sc, lib.state_values(c)),
                          0.0 if int(stc) == st else np.inf)
            y += 0.2 * (r - y)
            tau_prev = tau
    rows.append(Check("CasADi's C = ours: step (u, state, status)", "-",
                      f"{samples} samples a design", err, tol=1e-12))
    return rows
