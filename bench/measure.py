"""What one control step of the generated C costs: the tight C loop, callgrind, the floor.

Instruction counts come from ``valgrind --tool=callgrind`` (deterministic for one binary and
one libm), times from ``CLOCK_MONOTONIC`` in ``step_loop.c`` (noisy: read the ratios).
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np
import sympy as sp

from ncsgs.codegen.kernels import gain_assignments
from ncsgs.interop.casadi import functions_of
from ncsgs.interop.casadi_check import source_file
from ncsgs.runtime import generated_dir
from ncsgs.runtime.capi import load_card
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152
from ncsgs.symbolic.spec import DesignSpec

HERE = Path(__file__).resolve().parent
HEADLINE = registry.TV.name
#: the per-sample controllers measured (step_loop.c's design argument), headline first
DESIGNS = tuple(d.name for d in sorted((d for d in registry.REGISTRY if d.has_step),
                                       key=lambda d: d.name != HEADLINE))
#: step_loop.c's reference: it moves every MOVING samples (the plan at work about half of
#: the time) or never (FIXED: only tau changes, the steady state and the arithmetic floor's case)
MOVING, FIXED = 50, 0


def poles_model():
    """CE152 with the thesis's pole-placement tv (``--synthesis poles``), for comparison."""
    return Model(ce152(), DesignSpec(synthesis="poles"))


def plant_header(card: dict) -> str:
    """bench_plant.h for ``step_loop.c``: the plant's names, T and two reference levels
    (30 % and 40 % of its design range), from the model card."""
    lo, hi = card["alpha_range"]
    return (f'/* written by bench/measure.py for step_loop.c */\n#include "{card["prefix"]}.h"\n'
            f"#define BENCH(name) {card['prefix']}_##name\n"
            f"#define BENCH_TS {float(card['T'])!r}\n"
            f"#define BENCH_R_LO {lo + 0.3 * (hi - lo)!r}\n"
            f"#define BENCH_R_HI {lo + 0.4 * (hi - lo)!r}\n")


def build_loop(out: Path, real: str, gen: Path | None = None, plant: str = "ce152") -> Path:
    """The step loop on the generated C of ``plant`` in ``gen`` (default: the shipped
    ``generated/``)."""
    gen = Path(gen) if gen is not None else generated_dir()
    card = load_card(gen, plant)
    inc = out / f"bench_{gen.name}_{plant}"
    inc.mkdir(parents=True, exist_ok=True)
    (inc / "bench_plant.h").write_text(plant_header(card))
    exe = out / f"step_loop_{real}_{gen.name}_{plant}"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-DNCSGS_REAL={real}", f"-I{gen}", f"-I{inc}",
                    str(HERE / "step_loop.c"), str(gen / f"{card['prefix']}.c"), "-lm", "-o",
                    str(exe)], check=True, capture_output=True, text=True)
    return exe


def build_casadi_loop(out: Path, model) -> Path:
    """``casadi_loop.c`` on CasADi's own C of ``model``'s init and steps
    (``ncsgs.interop.casadi_check.source_file``), with ``step_loop.c``'s workload."""
    fns = functions_of(model)
    names = ["init", *(f"step_{d}" for d in DESIGNS)]
    prefix = f"ncsgs_casadi_{model.plant.name}"
    src = source_file({n: fns[n] for n in names}, prefix)
    sizes = [fns[n].sz_w() for n in names]
    lo, hi = (float(v) for v in model.plant.alpha_range)
    decl = "\n".join(f"int {prefix}_{n}(const double **arg, double **res, long long *iw, "
                     f"double *w, int mem);" for n in names)
    inc = out / f"bench_casadi_{model.plant.name}"
    inc.mkdir(parents=True, exist_ok=True)
    (inc / "bench_casadi.h").write_text(
        f"/* written by bench/measure.py for casadi_loop.c */\n{decl}\n"
        f"#define BENCH_STEP(d) {prefix}_step_##d\n#define BENCH_INIT {prefix}_init\n"
        f"#define BENCH_NSTATE {fns['init'].size1_out(0)}\n"
        f"#define BENCH_WORK {max(sizes) + 1}\n"
        f"#define BENCH_IWORK {max(fns[n].sz_iw() for n in names) + 1}\n"
        f"#define BENCH_TS {float(model.spec.T)!r}\n"
        f"#define BENCH_R_LO {lo + 0.3 * (hi - lo)!r}\n#define BENCH_R_HI {lo + 0.4 * (hi - lo)!r}\n")
    exe = out / f"casadi_loop_{model.plant.name}"
    subprocess.run(["gcc", "-std=c99", "-O2", f"-I{inc}", str(HERE / "casadi_loop.c"), str(src),
                    "-lm", "-o", str(exe)], check=True, capture_output=True, text=True)
    return exe


def c_loop_ns(exe: Path, design: str, n=1_000_000, repeats=3, period=MOVING) -> float:
    """Nanoseconds per step in the tight loop (best of ``repeats``)."""
    best = np.inf
    for _ in range(repeats):
        out = subprocess.run([str(exe), design, str(n), str(period)], capture_output=True, text=True,
                             check=True).stdout.split()
        best = min(best, float(out[2]))
    return best


def _callgrind_total(exe: Path, *args) -> int:
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={Path(d) / 'cg'}",
                            str(exe), *map(str, args)], capture_output=True, text=True, check=True)
    return int(re.search(r"Collected : (\d+)", r.stderr).group(1))


def callgrind_instructions(exe: Path, design: str, n=20000, period=MOVING) -> float:
    """Instructions of one controller call: the loop with the call minus the loop without
    it (same n, same inputs), per step; the reference moves every ``period`` samples."""
    return (_callgrind_total(exe, design, n, period) - _callgrind_total(exe, "none", n, period)) / n


def libm_instructions(out: Path) -> dict:
    """callgrind instructions of one exp / expm1 call (for the arithmetic floor)."""
    src = out / "libm_loop.c"
    src.write_text("""#include <math.h>
#include <stdio.h>
#include <stdlib.h>
int main(int argc, char **argv) {
    long n = atol(argv[2]), k; double s = 0.0, x = 0.0123;
    int which = atoi(argv[1]);
    for (k = 0; k < n; ++k) { x += 1e-7; s += which ? expm1(x) : exp(-x); }
    printf("%g\\n", s); return 0; }
""")
    exe = out / "libm_loop"
    subprocess.run(["gcc", "-O2", str(src), "-lm", "-o", str(exe)], check=True)
    res = {}
    for which, name in ((0, "exp"), (1, "expm1")):
        counts = [_callgrind_total(exe, which, k) for k in (0, 20000)]
        res[name] = (counts[1] - counts[0]) / 20000 - 4   # minus the loop's own add/compare/branch
    return res


def floor_ops(model) -> dict:
    """Arithmetic one time-varying step needs when only tau changed.

    Counted after CSE: the tau-dependent part of Gd0, Gd1 (closed-form ZOH
    integral) plus, for closed-form gains, the tv gain kernel (tabulated gains
    cost a row pick, no arithmetic); transcendental calls: e^(-lambda tau)
    and one expm1 for each of cosh/sinh(psi tau) and cosh/sinh(psi (T - tau)).
    """
    lam, q, r, a2, b2, E_T, tau, T = sp.symbols("lam q r a2 b2 E_T tau T", positive=True)
    em1, em2, Et = sp.symbols("em1 em2 Et")        # the three transcendental results

    def chs(em):
        den = 2 * (1 + em)
        return 1 + em * em / den, em * (2 + em) / (den * r)

    def phigam(E, c, s):
        Phi = [E * (c + lam * s), E * s, -a2 * E * s, E * (c - lam * s)]
        G = [b2 * (1 - Phi[0]) / a2, b2 * E * s]
        return Phi, G
    Er = E_T / Et
    Pr, D0 = phigam(Er, *chs(em2))
    Pt, Gt = phigam(Et, *chs(em1))
    D1 = [Pr[0] * Gt[0] + Pr[1] * Gt[1], Pr[2] * Gt[0] + Pr[3] * Gt[1]]
    kern = [] if registry.TV.tabulated(model.spec) else gain_assignments(model, registry.TV)
    sub = {sp.Symbol("D0[0]"): D0[0], sp.Symbol("D0[1]"): D0[1], sp.Symbol("D1[0]"): D1[0],
           sp.Symbol("D1[1]"): D1[1]}
    exprs = [e.subs(sub) for t, e in kern if t.startswith("K")] + D0 + D1   # H: alpha only
    reps, red = sp.cse(exprs, order="canonical")
    slow = {sp.Symbol(s) for s in ("P[0]", "P[1]", "P[2]", "P[3]", "c1")} | {lam, q, r, a2, b2, E_T}
    tau_ops = 0
    for s, e in reps:              # operations that depend on alpha only are not per-step work
        if e.free_symbols <= slow:
            slow.add(s)
        else:
            tau_ops += sp.count_ops(e)
    flops = int(tau_ops + sum(sp.count_ops(e) for e in red))
    # the step's own update (source.c.j2, step): bumpless shift, law, integral action,
    # observer prediction, acceptance of y; L, H, Gd0, Gd1 as symbols
    L1, L2, Ld, La, H1, H2, H3 = sp.symbols("L1 L2 Ld La H1 H2 H3")
    w0, us0, xs0, us, xs, y, a, x1, x2, up, u, c1 = sp.symbols("w0 us0 xs0 us xs y a x1 x2 up u c1")
    P = sp.symbols("P0:4")
    g0, g1, h0, h1 = sp.symbols("g0 g1 h0 h1")
    dx1, dup = x1 - xs, up - us
    w = w0 + (us0 - us) * (1 + Ld) + L1 * (xs0 - xs)
    # the acceptance of y (symbolic.supervision): the gate against the decayed envelope,
    # the new envelope, the bound of w
    G, Wg, Dg, env, Wm, y_lo, y_hi = sp.symbols("G Wg Dg env Wm y_lo y_hi")
    e = y - a - c1 * dx1
    update = [us - L1 * dx1 - L2 * x2 - Ld * dup + w, sp.Min(sp.Max(w - La * (y - a), -Wm), Wm),
              xs + P[0] * dx1 + P[1] * x2 + h0 * dup + g0 * (u - us) + H1 * e,
              P[2] * dx1 + P[3] * x2 + h1 * dup + g1 * (u - us) + H2 * e,
              u + H3 * e, sp.Abs(e) - sp.Max(G, Wg * Dg * env), sp.Max(Dg * env, sp.Abs(e)),
              y - y_lo, y_hi - y]
    reps, red = sp.cse(update, order="canonical")
    update_ops = int(sum(sp.count_ops(e) for _, e in reps) + sum(sp.count_ops(e) for e in red))
    return {"flops": flops + update_ops, "gain_and_delay_flops": flops, "update_flops": update_ops,
            "transcendental": {"exp": 1, "expm1": 2}}


def toolchain() -> dict:
    """What an instruction count depends on besides the generated code: the compiler that
    built the loop and the C library whose libm it calls."""
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return {"gcc": gcc, "libc": " ".join(platform.libc_ver()).strip()}


def machine() -> dict:
    """The machine and the versions a benchmark ran with."""
    cpu = ""
    try:
        cpu = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text()).group(1)
    except (OSError, AttributeError):
        pass
    vg = subprocess.run(["valgrind", "--version"], capture_output=True, text=True).stdout.strip()

    def version(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return "not installed"
    return {"platform": platform.platform(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), **toolchain(), "valgrind": vg,
            **{d: version(d) for d in ("numpy", "scipy", "sympy", "control", "casadi")}}
