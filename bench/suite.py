"""``ncsgs bench``: what one control step costs, side by side with the alternatives.

Every comparison is measured in the same run and reported as a ratio;
instruction counts come from ``valgrind --tool=callgrind`` (deterministic),
times from ``time.perf_counter`` / ``CLOCK_MONOTONIC`` (noisy: read the ratios).

(a) the generated C in a tight C loop (``step_loop.c``), -O2, double and float;
(b) the same through the ctypes runtime;
(c) the NumPy reference backend;
(d) what a user writes without ncsgs: each step ``scipy.linalg.expm`` for Phi,
    Gd0, Gd1 and python-control's ``acker`` for L and H, then the update;
(e) a CasADi ``Function`` of the same closed form (gains), called from Python.
"""

from __future__ import annotations

import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ncsgs.errors import ToolMissingError
from ncsgs.symbolic import designs as registry

HERE = Path(__file__).resolve().parent
#: the per-sample controllers measured (step_loop.c's design argument), headline first
HEADLINE = registry.TV.name
DESIGNS = tuple(d.name for d in sorted((d for d in registry.REGISTRY if d.has_step),
                                       key=lambda d: d.name != HEADLINE))


def poles_model():
    """CE152 with the thesis's pole-placement tv (``--synthesis poles``), for comparison."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    from ncsgs.symbolic.spec import DesignSpec
    return Model(ce152(), DesignSpec(synthesis="poles"))


def plant_header(card: dict) -> str:
    """bench_plant.h for ``step_loop.c``: the plant's names, T and two reference levels
    (30 % and 40 % of its design range), from the model card."""
    lo, hi = card["alpha_range"]
    return (f'/* written by bench/suite.py for step_loop.c */\n#include "{card["prefix"]}.h"\n'
            f"#define BENCH(name) {card['prefix']}_##name\n"
            f"#define BENCH_TS {float(card['T'])!r}\n"
            f"#define BENCH_R_LO {lo + 0.3 * (hi - lo)!r}\n"
            f"#define BENCH_R_HI {lo + 0.4 * (hi - lo)!r}\n")


def build_loop(out: Path, real: str, gen: Path | None = None, plant: str = "ce152") -> Path:
    """The step loop on the generated C of ``plant`` in ``gen`` (default: the shipped
    ``generated/``)."""
    from ncsgs.runtime import generated_dir
    from ncsgs.runtime.capi import load_card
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


#: step_loop.c's reference: it moves every MOVING samples (the plan at work about half of
#: the time) or never (FIXED: only tau changes, the steady state and the arithmetic floor's case)
MOVING, FIXED = 50, 0


def c_loop_ns(exe: Path, design: str, n=1_000_000, repeats=3, period=MOVING) -> float:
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
    import sympy as sp

    from ncsgs.codegen.kernels import gain_assignments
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


# -- Python-side alternatives --------------------------------------------------------

def _per_call(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def ctypes_step_ns(lib, design, n=200_000):
    c = lib.controller(design, 0.3, 0.3)
    rng = np.random.default_rng(0)
    taus = rng.uniform(0, lib.T, 1024).tolist()
    state = {"k": 0}
    step = c.raw()
    extra = bool(c.design.told)

    def one():
        k = state["k"] = state["k"] + 1
        if extra:
            step(0.3, 0.35, taus[k & 1023])
        else:
            step(0.3, 0.35)
    return _per_call(one, n) * 1e9


def controller_api_ns(lib, design, n=100_000):
    c = lib.controller(design, 0.3, 0.3)
    told = 0.004 if c.design.told else None
    return _per_call(lambda: c.step(0.3, 0.35, told), n) * 1e9


def reference_step_ns(ref, design, n=2000):
    c = ref.controller(design, 0.3, 0.3)
    told = 0.004 if c.design.told else None
    return _per_call(lambda: c.step(0.3, 0.35, told), n) * 1e9


def naive_tv_step_ns(n=200):
    """Without ncsgs: expm for Phi, Gd0, Gd1 and python-control acker, every step."""
    import control
    import scipy.linalg as sl

    from ncsgs.runtime import ReferenceLibrary
    ref = ReferenceLibrary("ce152")
    tv = ref.design(registry.TV)
    poles_k = tv.poles["feedback"]
    poles_h = tv.poles["observer"][tv.poles["observer"] != 0]
    T = ref.T
    state = {"x": np.array([ref.lin(0.3)["x1ss"], 0.0]), "up": ref.lin(0.3)["uss"], "w": 0.0}

    def step(y=0.3, r=0.35, tau=0.004):
        m = ref.lin(r)
        A = np.array([[0, 1], [-m["a2"], -m["a1"]]])
        M = np.zeros((3, 3)); M[:2, :2] = A; M[1, 2] = m["b2"]
        E = sl.expm(M * T)
        Phi = E[:2, :2]
        Gd0 = sl.expm(M * (T - tau))[:2, 2]
        Gd1 = sl.expm(A * (T - tau)) @ sl.expm(M * tau)[:2, 2]
        Aa = np.zeros((4, 4)); Aa[:2, :2] = Phi; Aa[:2, 2] = Gd1; Aa[3, 0] = m["c1"]; Aa[3, 3] = 1
        L = np.ravel(control.acker(Aa, np.r_[Gd0, 1, 0][:, None], poles_k))
        H = np.ravel(control.acker(Phi.T, np.array([[m["c1"]], [0]]), poles_h))
        dx = state["x"] - [m["x1ss"], 0]
        u = np.clip(m["uss"] - L[0] * dx[0] - L[1] * dx[1] - L[2] * (state["up"] - m["uss"])
                    + state["w"], *ref.u_range)
        state["w"] -= L[3] * (y - r)
        e = y - r - m["c1"] * dx[0]
        state["x"] = [m["x1ss"], 0] + Phi @ dx + Gd1 * (state["up"] - m["uss"]) \
            + Gd0 * (u - m["uss"]) + H * e
        state["up"] = u
    step()
    return _per_call(step, n) * 1e9


def casadi_tv_function(model):
    """A CasADi Function (alpha, tau) -> (L, H) of the closed forms (SymPy -> SX)."""
    import casadi as ca
    import sympy as sp

    from ncsgs.symbolic import discretise as dz
    a_sx, tau_sx = ca.SX.sym("alpha"), ca.SX.sym("tau")
    lin = model.linear
    K, H = model.gain_expressions(registry.TV)
    emap = registry.TV.entry_closed_forms()
    T = model.spec.T

    def conv(e, env):
        if e in env:
            return env[e]
        if e.is_Number:
            return float(e)
        if isinstance(e, sp.Symbol):
            raise KeyError(e)
        args = [conv(x, env) for x in e.args]
        f = type(e).__name__
        if e.is_Add:
            out = args[0]
            for x in args[1:]:
                out = out + x
            return out
        if e.is_Mul:
            out = args[0]
            for x in args[1:]:
                out = out * x
            return out
        if e.is_Pow:
            return args[0] ** args[1]
        if f == "exp":
            return ca.exp(args[0])
        if f == "sqrt":
            return ca.sqrt(args[0])
        if f == "cosh_q":      # CE152: q > 0 on the whole design range
            return ca.cosh(ca.sqrt(args[0]) * args[1])
        if f == "sinh_q":
            return ca.sinh(ca.sqrt(args[0]) * args[1]) / ca.sqrt(args[0])
        if f == "zoh_integral":
            lam, a2, t = args
            qq = lam * lam - a2
            return (1 - ca.exp(-lam * t) * (ca.cosh(ca.sqrt(qq) * t)
                                            + lam * ca.sinh(ca.sqrt(qq) * t) / ca.sqrt(qq))) / a2
        raise NotImplementedError(f)
    env = {sp.Symbol("alpha", real=True): a_sx, dz.tau: tau_sx, dz.T: T}
    lin_sx = {k: conv(v, env) for k, v in lin.items()}
    env.update(lin_sx)
    entries = {s: conv(v.subs(dz.T, T), env) for s, v in emap.items()}
    env.update(entries)
    env[dz.c1] = lin_sx[dz.c1]
    L = ca.vertcat(*[conv(k, env) for k in K])
    Hh = ca.vertcat(*[conv(h, env) for h in H])
    return ca.Function("gains_tv", [a_sx, tau_sx], [L, Hh])


def casadi_step_ns(model, n=5000):
    f = casadi_tv_function(model)
    return _per_call(lambda: f(0.35, 0.004), n) * 1e9, f


# -- generation, simulation ------------------------------------------------------------

def generation_seconds(plant: str) -> dict:
    """derive + verify + synthesis + generate from scratch: a fresh interpreter and an empty
    cache; every synthesis' SDPs are re-solved on every core (not read from the committed card)."""
    code = (f"import time; t0 = time.perf_counter()\n"
            f"from ncsgs.symbolic.model import Model\nfrom ncsgs.symbolic.plants import get_plant\n"
            f"from ncsgs.symbolic import verify\nfrom ncsgs.symbolic.derive import derivation\n"
            f"from ncsgs.symbolic.designs import REGISTRY\n"
            f"from ncsgs.synthesis.store import tables\n"
            f"from ncsgs.codegen.generate import generate\n"
            f"m = Model(get_plant('{plant}')); t1 = time.perf_counter()\n"
            f"derivation(m); t2 = time.perf_counter()\n"
            f"assert all(r.ok for r in verify.run(m)); t3 = time.perf_counter()\n"
            f"[tables(m, d.synthesis(m.spec), shipped=False) for d in REGISTRY if d.tabulated(m.spec)]\n"
            f"t4 = time.perf_counter()\n"
            f"generate(m); t5 = time.perf_counter()\n"
            f"print(t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)")
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True, env={**os.environ, "NCSGS_CACHE": cache})
    setup, derive, verify_, synth, gen = map(float, out.stdout.split())
    return {"import+model": setup, "derive": derive, "verify": verify_, "synthesis": synth,
            "generate": gen, "total": setup + derive + verify_ + synth + gen}


#: per-process model, library and plant of the batch workers (built on first use)
_WORKER: dict = {}


def _one_run(seed, substeps=20, duration=10.0):
    from ncsgs.runtime import Library
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.network import RandomDelay
    from ncsgs.simulation.plant import NonlinearPlant
    from ncsgs.simulation.scenarios import ramp, summary
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    cache = _WORKER
    if "model" not in cache:
        cache["model"] = Model(ce152())
        cache["lib"] = Library("ce152")
        cache["plant"] = NonlinearPlant(cache["model"].plant, cache["model"].spec.T, substeps)
    m = cache["model"]
    ref = ramp()
    res = simulate(m, registry.TV, ref, duration, RandomDelay(0.0, 0.9 * m.spec.T, seed),
                   library=cache["lib"], plant=cache["plant"])
    return summary(res)["max_error"]


def run_batch(seeds, backend="process", workers=None, progress=None):
    """Run ``_one_run`` for every seed: 'serial', 'process' (all cores) or 'dask'.

    'dask' uses the ``distributed.Client`` of the caller's environment (a
    LocalCluster here, a real cluster for large sweeps): the same function is
    mapped, nothing is scheduled by hand.
    """
    seeds = list(seeds)
    if backend == "serial":
        out = []
        for s in seeds:
            out.append(_one_run(s))
            if progress:
                progress(1)
        return out
    if backend == "process":
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(max_workers=workers or os.cpu_count()) as ex:
            out = []
            for v in ex.map(_one_run, seeds, chunksize=max(1, len(seeds) // (4 * (workers or os.cpu_count())))):
                out.append(v)
                if progress:
                    progress(1)
            return out
    if backend == "dask":
        from distributed import Client, LocalCluster
        with LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1,
                          processes=True, dashboard_address=None) as cluster, Client(cluster) as client:
            futures = client.map(_one_run, seeds)
            return client.gather(futures)
    raise ValueError(f"backend must be 'serial', 'process' or 'dask', got {backend!r}")


def sim_throughput(substeps=40):
    """Samples per second of the closed loop, and the share of the controller call."""
    from ncsgs.runtime import Library
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.network import RandomDelay
    from ncsgs.simulation.plant import NonlinearPlant
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    m = Model(ce152())
    lib = Library("ce152")
    plant = NonlinearPlant(m.plant, m.spec.T, substeps)
    t0 = time.perf_counter()
    simulate(m, registry.TV, lambda t: 0.5 + 0 * t, 10.0, RandomDelay(0, 0.9 * m.spec.T, 1), library=lib,
             plant=plant)
    wall = time.perf_counter() - t0
    return {"substeps": substeps, "wall_10s_s": wall, "samples_per_s": 1000 / wall}


def certify_seconds() -> dict:
    """Wall time of ``ncsgs certify`` for each design on its documented range (21 alphas and
    the 20 midpoints, all cores), with the verdict."""
    from ncsgs.certify.certificate import certify
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    model = Model(ce152())
    out = {}
    for d in registry.REGISTRY:
        if d.delays is None or not d.has_step:
            continue
        tau = (d.delays[0] * model.spec.T, d.delays[1] * model.spec.T)
        t0 = time.perf_counter()
        cert = certify(model, d, tau, 21)
        ups = [r.rho_upper for r in cert.results + cert.dense]
        out[d.name] = {"tau": list(tau), "wall_s": time.perf_counter() - t0,
                       "certified": cert.certified, "alphas": len(ups),
                       "rho_upper_max": None if None in ups else max(ups),
                       "rho_lower_max": max(r.rho_lower for r in cert.results)}
    return out


def toolchain() -> dict:
    """What an instruction count depends on besides the generated code: the compiler that
    built the loop and the C library whose libm it calls."""
    gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return {"gcc": gcc, "libc": " ".join(platform.libc_ver()).strip()}


def machine() -> dict:
    cpu = ""
    try:
        cpu = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text()).group(1)
    except (OSError, AttributeError):
        pass
    tc = toolchain()
    vg = subprocess.run(["valgrind", "--version"], capture_output=True, text=True).stdout.strip()
    import casadi
    import control
    import scipy
    import sympy
    return {"platform": platform.platform(), "cpu": cpu, "cores": os.cpu_count(),
            "python": platform.python_version(), **tc, "valgrind": vg,
            "numpy": np.__version__, "scipy": scipy.__version__, "sympy": sympy.__version__,
            "control": control.__version__, "casadi": casadi.__version__}


def run(out_dir: Path, quick=False, batch_runs=1000, log=print) -> dict:
    """The whole suite; writes BENCHMARKS.md into ``out_dir``; returns the numbers."""
    from ncsgs.runtime import Library, ReferenceLibrary
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    if shutil.which("valgrind") is None:
        raise ToolMissingError("valgrind not found (Debian: apt-get install valgrind)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = {"machine": machine()}
    from ncsgs.codegen.cache import generated_for
    poles_dir = generated_for(poles_model())
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        exes = {real: build_loop(d, real) for real in ("double", "float")}
        nt, ni = (200_000, 5000) if quick else (1_000_000, 20000)

        def measure(exe, des):
            return {"ns": c_loop_ns(exe, des, nt), "instructions": callgrind_instructions(exe, des, ni),
                    "ns_fixed": c_loop_ns(exe, des, nt, period=FIXED),
                    "instructions_fixed": callgrind_instructions(exe, des, ni, period=FIXED)}
        res["c"] = {real: {des: measure(exes[real], des) for des in DESIGNS}
                    for real in ("double", "float")}
        poles = {real: build_loop(d, real, poles_dir) for real in ("double", "float")}
        res["c_poles"] = {real: measure(poles[real], HEADLINE) for real in ("double", "float")}
        log("C loop done")
        if quick:
            return res
        res["libm"] = libm_instructions(d)
    model = Model(ce152())
    lib, ref = Library("ce152"), ReferenceLibrary("ce152")
    res["ctypes_ns"] = {des: ctypes_step_ns(lib, des) for des in DESIGNS}
    res["controller_api_ns"] = {des: controller_api_ns(lib, des) for des in DESIGNS}
    res["reference_ns"] = {des: reference_step_ns(ref, des) for des in DESIGNS}
    res["naive_tv_ns"] = naive_tv_step_ns()
    res["casadi_tv_ns"], f = casadi_step_ns(poles_model())
    L_ca = np.array(f(0.35, 0.004)[0]).ravel()
    L_c = Library("ce152", source_dir=poles_dir).gains(registry.TV, 0.35, 0.004)[0]
    res["casadi_check_rel"] = float(np.max(np.abs(L_ca - L_c) / np.abs(L_c)))
    log("Python-side alternatives done")
    for key, m in (("floor", model), ("floor_poles", poles_model())):
        fl = floor_ops(m)
        fl["instructions"] = fl["flops"] + sum(res["libm"][k] * v
                                               for k, v in fl["transcendental"].items())
        res[key] = fl
    res["generation"] = {p: generation_seconds(p) for p in ("ce152", "pendulum")}
    log("generation timing done")
    res["sim"] = {s: sim_throughput(s) for s in (40, 20)}
    res["certify"] = certify_seconds()
    log("certificates done")
    t0 = time.perf_counter()
    errs = run_batch(range(batch_runs), "process")
    res["batch"] = {"runs": batch_runs, "wall_s": time.perf_counter() - t0, "substeps": 20,
                    "max_ramp_error": float(np.max(errs)), "workers": os.cpu_count()}
    log("batch done")
    (out_dir / "BENCHMARKS.md").write_text(format_markdown(res))
    (out_dir / "benchmarks.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    return res


def run_plant(out_dir: Path, model, quick=False, log=print) -> dict:
    """The generated C of ``model`` (any plant, design options) in the tight C loop: ns and
    callgrind instructions per step of every design, double and float, with the reference
    moving and at rest.  Writes BENCHMARKS_<plant>.md into ``out_dir``; the comparisons with
    the other implementations are the CE152's (``run``)."""
    from ncsgs.codegen.cache import generated_for
    if shutil.which("valgrind") is None:
        raise ToolMissingError("valgrind not found (Debian: apt-get install valgrind)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = generated_for(model)
    name = model.plant.name
    res = {"machine": machine(), "plant": name, "regenerate": None}
    from ncsgs.runtime.capi import load_card
    res["regenerate"] = load_card(gen, name)["regenerate"]
    nt, ni = (200_000, 5000) if quick else (1_000_000, 20000)
    with tempfile.TemporaryDirectory() as d:
        exes = {real: build_loop(Path(d), real, gen, name) for real in ("double", "float")}
        res["c"] = {real: {des: {"ns": c_loop_ns(exes[real], des, nt),
                                 "instructions": callgrind_instructions(exes[real], des, ni),
                                 "instructions_fixed": callgrind_instructions(
                                     exes[real], des, ni, period=FIXED)}
                           for des in DESIGNS} for real in ("double", "float")}
    log("C loop done")
    lines = [f"# ncsgs benchmarks: {name}", "",
             f"Generated by `ncsgs bench` for the C of `{res['regenerate']}`: one control step "
             "in a tight C loop (-O2; the reference moves every 50 samples, or stays), "
             "instructions from `valgrind --tool=callgrind`, times wall clock on a shared "
             "machine. The comparisons with the other implementations are in BENCHMARKS.md "
             "(CE152).", "", "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in res["machine"].items()]
    lines += ["", "| design | double: ns | instructions (moving / at rest) | float: ns | "
              "instructions (moving / at rest) |", "|---|---|---|---|---|"]
    for des in DESIGNS:
        cd, cf = res["c"]["double"][des], res["c"]["float"][des]
        lines.append(f"| step_{des} | {cd['ns']:.0f} | {cd['instructions']:.0f} / "
                     f"{cd['instructions_fixed']:.0f} | {cf['ns']:.0f} | {cf['instructions']:.0f} / "
                     f"{cf['instructions_fixed']:.0f} |")
    (out_dir / f"BENCHMARKS_{name}.md").write_text("\n".join(lines) + "\n")
    return res


def format_markdown(r) -> str:
    from ncsgs.codegen.generate import C_SERIES_THRESHOLD, series_context
    c, m = r["c"], r["machine"]
    tv = c["double"][HEADLINE]
    others = [d for d in DESIGNS if d != HEADLINE]
    lines = ["# ncsgs benchmarks", "",
             "Generated by `make bench` (`ncsgs bench`). Times are wall clock on a shared, "
             "noisy machine: compare the ratios, measured side by side in one run; "
             "instruction counts are from `valgrind --tool=callgrind` and repeatable.", "",
             "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in m.items()]
    lines += ["", "## One control step (CE152, default design)", "",
              f"| implementation | step_{HEADLINE} | ratio to generated C | "
              + " | ".join(f"step_{d}" for d in others) + " |",
              "|---|---|---|" + "---|" * len(others)]
    base = tv["ns"]

    def f(v):
        return "–" if v is None else (f"{v / 1e3:.3g} µs" if v >= 1e3 else f"{v:.3g} ns")

    def row(name, per_design):
        head = per_design.get(HEADLINE)
        lines.append(f"| {name} | {f(head)} | {head / base:.3g}× | "
                     + " | ".join(f(per_design.get(d)) for d in others) + " |")
    row("(a) generated C, tight C loop, -O2, double", {d: c["double"][d]["ns"] for d in DESIGNS})
    row("(a) generated C, tight C loop, -O2, float", {d: c["float"][d]["ns"] for d in DESIGNS})
    row("(a) the same, double, r constant (only τ changes: the plan at rest)",
        {d: c["double"][d]["ns_fixed"] for d in DESIGNS})
    row("(b) through ctypes (raw call)", r["ctypes_ns"])
    row("(b) through `Controller.step` (argument checks, status)", r["controller_api_ns"])
    row("(c) NumPy reference backend", r["reference_ns"])
    row("(d) without ncsgs: scipy expm ×4 + python-control acker ×2 per step",
        {HEADLINE: r["naive_tv_ns"]})
    row("(e) CasADi Function of the closed-form gains, from Python", {HEADLINE: r["casadi_tv_ns"]})
    dig = registry.DIGITAL.name
    lines += ["", f"ctypes call overhead: {r['ctypes_ns'][HEADLINE] - tv['ns']:.0f} ns per step_{HEADLINE} "
              f"({r['ctypes_ns'][dig] - c['double'][dig]['ns']:.0f} ns per step_{dig}); "
              f"(d)/(a) = {r['naive_tv_ns'] / tv['ns']:.0f}×; (d)/(b) = "
              f"{r['naive_tv_ns'] / r['controller_api_ns'][HEADLINE]:.0f}×. The CasADi gains agree with "
              f"the C to {r['casadi_check_rel']:.1e} relative.", "",
              "## Instructions per step (callgrind, x86-64, -O2)", "",
              f"Two workloads of `step_loop.c`: r moving between 0.3 and 0.4 every {MOVING} "
              "samples (the reference plan integrates the plant model about half of the time: "
              "the times above), and r constant (only τ changes; the plan rests and the step is "
              "the thesis's: the steady state, and the case of the arithmetic floor below).", "",
              "| design | double, r moving | float, r moving | double, r constant | float, r constant |",
              "|---|---|---|---|---|"]

    def counts(v):
        return (f"{v['double']['instructions']:.0f} | {v['float']['instructions']:.0f} | "
                f"{v['double']['instructions_fixed']:.0f} | {v['float']['instructions_fixed']:.0f}")
    for d in DESIGNS:
        lines.append(f"| step_{d} | {counts({k: c[k][d] for k in c})} |")
    cp_ = r["c_poles"]
    lines.append(f"| step_{HEADLINE} of the thesis's pole placement (`--synthesis poles`) | "
                 f"{counts(cp_)} |")
    fl, fp = r["floor"], r["floor_poles"]
    lines += ["", "## Distance to the arithmetic floor", "",
              f"When only τ changes (α cached in the controller), the thesis's time-varying step "
              f"(`--synthesis poles`) needs {fp['flops']} arithmetic operations after CSE "
              f"({fp['gain_and_delay_flops']} for the τ-dependent part of Γd0, Γd1 and of the gain "
              f"kernel, {fp['update_flops']} for the law, the integral action, the observer "
              f"update and the acceptance of y) and 3 transcendental calls (one exp, two expm1; callgrind: exp "
              f"{r['libm']['exp']:.0f}, expm1 {r['libm']['expm1']:.0f} instructions each): a floor of "
              f"about {fp['instructions']:.0f} instructions. Its generated step executes "
              f"{cp_['double']['instructions_fixed']:.0f} with r constant: "
              f"{cp_['double']['instructions_fixed'] / fp['instructions']:.2f}× the floor. "
              "The rest: the ZOH-integral series where its closed form would cancel (|a2| t² < "
              f"{C_SERIES_THRESHOLD['double']:g}, {series_context(poles_model())['terms_double']} "
              "terms in double), the argument checks, the saturation and the final check that "
              "nothing non-finite leaves the step, and the gain kernel's loads and stores (about "
              "1.7 instructions per arithmetic operation at -O2). Everything that depends on α only "
              "(linearisation, √q, e^(−λT), Φ, Γ, the digital/NDC gains, the time-varying observer "
              "gain, the α-only part of the state-feedback kernel or the α-row of the gain tables) "
              "is computed once per operating point and cached in the controller struct. The "
              f"shipped (certified) step_tv picks its gains from a table: {fl['flops']} operations "
              f"({fl['gain_and_delay_flops']} for Γd0, Γd1), a floor of about "
              f"{fl['instructions']:.0f} instructions; it executes {tv['instructions_fixed']:.0f} "
              f"({tv['instructions_fixed'] / fl['instructions']:.2f}× its floor: the fixed costs above "
              "weigh more on less arithmetic). While r moves, the reference plan adds its RK4 "
              "integrations of the plant model (up to three segments a sample) and, for tv, the "
              f"plan's gain for the expected hold: {tv['instructions']:.0f} on the moving workload.", "",
              "## Targets", "", "| target | measured | met |", "|---|---|---|"]
    tgt = [("generated step_tv ≤ 300 ns (x86-64, -O2, double)", f"{tv['ns']:.0f} ns", tv["ns"] <= 300),
           ("generated step_tv ≤ 2000 instructions", f"{tv['instructions']:.0f}", tv["instructions"] <= 2000),
           ("certified step_tv no dearer than the thesis's",
            f"{tv['instructions']:.0f} vs {cp_['double']['instructions']:.0f}",
            tv["instructions"] <= cp_["double"]["instructions"]),
           ("the closed-form kernel (thesis step_tv, r constant) within 2× of its arithmetic floor",
            f"{cp_['double']['instructions_fixed'] / fp['instructions']:.2f}×",
            cp_["double"]["instructions_fixed"] <= 2 * fp["instructions"]),
           ("≥ 1000× faster than (d), per step", f"{r['naive_tv_ns'] / tv['ns']:.0f}×",
            r["naive_tv_ns"] >= 1000 * tv["ns"]),
           ("simulation cost dominated by the plant, not the controller call",
            f"controller {r['controller_api_ns'][HEADLINE] / 1e3:.1f} µs of "
            f"{1e6 / r['sim'][40]['samples_per_s']:.0f} µs per sample",
            r["controller_api_ns"][HEADLINE] < 0.2 * 1e9 / r["sim"][40]["samples_per_s"]),
           (f"{r['batch']['runs']} × 10 s random-delay runs < 60 s on {r['batch']['workers']} cores",
            f"{r['batch']['wall_s']:.1f} s", r["batch"]["wall_s"] < 60),
           ("certify one design over 21 α (and the midpoints) < 60 s",
            f"{max(v['wall_s'] for v in r['certify'].values()):.1f} s (slowest)",
            max(v["wall_s"] for v in r["certify"].values()) < 60)]
    lines += [f"| {a} | {b} | {'yes' if ok else 'NO'} |" for a, b, ok in tgt]
    g = r["generation"]
    lines += ["", "## Derive, verify, synthesise, generate from scratch (fresh interpreter, "
              "empty cache)", "",
              "| plant | import + model | derive | verify | syntheses (tv, robust SDPs) | generate | "
              "total |", "|---|---|---|---|---|---|---|"]
    for p, v in g.items():
        lines.append(f"| {p} | {v['import+model']:.1f} s | {v['derive']:.1f} s | {v['verify']:.1f} s | "
                     f"{v['synthesis']:.1f} s | {v['generate']:.1f} s | {v['total']:.1f} s |")
    lines += ["", "## Certificates (`ncsgs certify`, 21 α and their 20 midpoints, "
              f"{m['cores']} cores)", "",
              "| design | delays [s] | wall time | certified | max ρ upper | max ρ lower |",
              "|---|---|---|---|---|---|"]
    for name, v in r["certify"].items():
        up = "—" if v["rho_upper_max"] is None else f"{v['rho_upper_max']:.4f}"
        lines.append(f"| {name} | [{v['tau'][0]:g}, {v['tau'][1]:g}] | {v['wall_s']:.1f} s | "
                     f"{'yes' if v['certified'] else 'no'} | {up} | {v['rho_lower_max']:.4f} |")
    s = r["sim"]
    lines += ["", "## Closed-loop simulation", "",
              f"- nonlinear CE152 + time-varying C controller + random delay every sample: "
              f"{s[40]['samples_per_s']:.0f} samples/s with 40 RK4 steps per sample "
              f"({s[40]['wall_10s_s']:.2f} s for 10 simulated seconds), {s[20]['samples_per_s']:.0f} "
              "samples/s with 20;",
              f"- batch of {r['batch']['runs']} runs × 10 s (ramp, random delay, 20 RK4 steps per sample, "
              f"{r['batch']['workers']} worker processes): {r['batch']['wall_s']:.1f} s; largest ramp "
              f"error over the batch {r['batch']['max_ramp_error']:.4f} MU.",
              "- `ncsgs.bench.run_batch(seeds, backend='dask')` maps the same function on a "
              "`distributed` cluster (tested on a LocalCluster).", ""]
    return "\n".join(lines)
