"""ctypes runtime and NumPy reference vs the symbolic layer; controllers; sanitizers."""

import re
import subprocess
import sys

import numpy as np
import pytest

from helpers import GENERATED, ROOT, STRICT, cc

from ncsgs.errors import CompileError, CompilerNotFoundError, MissingGeneratedError
from ncsgs.linalg import charpoly
from ncsgs.runtime import (AlphaRangeError, ClampedWarning, Library, NonFiniteError,
                           ReferenceLibrary, TauRangeError)
from ncsgs.runtime.build import build_shared

DESIGN_FUNCS = ("zoh", "delay", "continuous", "digital", "ndc", "tv")
#: float32 bound, normwise relative: measured max 2.3e-6 over 1000 random (alpha, tau)
#: (worst: the tv gain, through adj(Tc)/det(Tc) with cond(Tc) <= 2.5e3); 1e-5 keeps margin.
FLOAT_BOUND = 1e-5


@pytest.fixture(scope="module")
def flib():
    return Library("ce152", real="float")


@pytest.fixture(scope="module")
def ref():
    return ReferenceLibrary("ce152")


def _all(backend, a, tau):
    out = {"zoh": backend.zoh(a), "delay": backend.delay_input(a, tau)}
    for d in ("continuous", "digital", "ndc", "tv"):
        out[d] = backend.gains(d, a, tau)
    return out


def _rel(x, y, scale=None):
    x, y = np.asarray(x, float), np.asarray(y, float)
    den = np.maximum(np.abs(y), 1e-300) if scale is None else scale
    return float(np.max(np.abs(x - y) / den))


def test_c_matches_symbolic_and_reference(poles_lib, ce152_model):
    """Every design function of the pole-placement C against the symbolic closed forms and the
    NumPy backend (expm + Ackermann)."""
    lib, ref = poles_lib, ReferenceLibrary("ce152", source_dir=poles_lib.source_dir)
    rng = np.random.default_rng(2026)
    T = lib.T
    alphas = np.r_[0.0, 1.0, rng.uniform(0, 1, 150)]
    taus = np.r_[0.0, T, rng.uniform(0, T, 150)]
    worst = dict.fromkeys(DESIGN_FUNCS, 0.0)
    worst_ref = dict.fromkeys(DESIGN_FUNCS, 0.0)
    for a, tau in zip(alphas, taus):
        c, r = _all(lib, a, tau), _all(ref, a, tau)
        s = {"zoh": ce152_model.zoh(a), "delay": ce152_model.delay_input(a, tau)}
        for d in ("continuous", "digital", "ndc", "tv"):
            s[d] = ce152_model.gains(d, a, tau)
        for k in DESIGN_FUNCS:
            for x, y, z in zip(c[k], s[k], r[k]):
                worst[k] = max(worst[k], _rel(x, y))
                worst_ref[k] = max(worst_ref[k], _rel(x, z))
    assert max(worst.values()) <= 1e-12, worst
    assert max(worst_ref.values()) <= 1e-12, worst_ref


def test_float_build_within_stated_bound(lib, flib):
    rng = np.random.default_rng(7)
    worst = 0.0
    for a, f in zip(rng.uniform(0, 1, 300), rng.uniform(0, 1, 300)):
        a, tau = float(np.float32(a)), min(float(np.float32(f * lib.T)), float(np.float32(lib.T)))
        Gscale = np.max(np.abs(lib.zoh(a)[1]))
        c, s = _all(flib, a, tau), _all(lib, a, tau)
        for k in DESIGN_FUNCS:
            for x, y in zip(c[k], s[k]):
                scale = Gscale if k == "delay" else np.max(np.abs(y))
                worst = max(worst, _rel(x, y, scale))
    assert worst <= FLOAT_BOUND, worst


def test_switched_tv_gains_are_the_synthesis_tables(lib, ref, ce152_model):
    """The shipped tv: its C gains are the certified tables (to 1e-12 at the nodes, cell by cell)
    and agree with the NumPy backend's interpolation everywhere; the observer is the current
    estimator the switched synthesis pairs with (Design.resolved)."""
    from ncsgs.synthesis.store import tables
    from ncsgs.symbolic.designs import TV
    tab = tables(ce152_model, TV.synthesis(ce152_model.spec))
    L = np.array(tab["L"])
    edges = np.array(tab["edges"])
    for i, a in enumerate(tab["alpha"]):
        for j in range(len(edges) - 1):
            Lc, Hc = lib.gains("tv", a, 0.5 * (edges[j] + edges[j + 1]))
            np.testing.assert_allclose(Lc, L[i, j], rtol=1e-12)
            np.testing.assert_allclose(Hc, ce152_model.gains(TV.resolved(ce152_model.spec), a,
                                                                0.3 * lib.T)[1], rtol=1e-12)
    rng = np.random.default_rng(8)
    for a, tau in zip(rng.uniform(0, 1, 200), rng.uniform(0, lib.T, 200)):
        np.testing.assert_allclose(lib.gains("tv", a, tau)[0], ref.gains("tv", a, tau)[0], rtol=1e-12)
    # every frozen loop of a cell's gains is stable with the rate the synthesis asked for
    i = 7
    for j in range(len(edges) - 1):
        tau = 0.5 * (edges[j] + edges[j + 1])
        Phi, _ = lib.zoh(tab["alpha"][i])
        Gd0, Gd1 = lib.delay_input(tab["alpha"][i], tau)
        c1 = ref.lin(tab["alpha"][i])["c1"]
        A = np.zeros((4, 4)); A[:2, :2] = Phi; A[:2, 2] = Gd1; A[3, 0] = c1; A[3, 3] = 1
        M = A - np.outer(np.r_[Gd0, 1.0, 0.0], L[i, j])
        assert np.max(np.abs(np.linalg.eigvals(M))) <= tab["rho"][i]


@pytest.mark.slow
@pytest.mark.parametrize("design", ["tv", "robust"])
def test_synthesis_from_scratch_is_certified(ce152_model, lib, design, tmp_path):
    """Tables solved from scratch on this machine are certified, not equal digit for digit.

    An interior-point solver promises a feasible point to its tolerance, not the digits of
    another machine's (BLAS kernels and the order of reductions differ by CPU), so this
    checks what the synthesis promises:

    * the state feedback of every node decays at the rate the table claims (``rho``),
      proved outside the solver (``certify.feedback``), for the fresh and the committed
      tables alike;
    * the fastest rate found is the committed one to within the bisection's resolution:
      where two solvers disagree on the feasibility of a rate, that rate lies within
      ``RHO_TOL`` of the feasibility boundary of each, so their answers differ by less
      than ``2 RHO_TOL``;
    * the whole loop of the C generated from the fresh tables (the observer, the
      interpolation in alpha, rounding) is certified for every delay sequence of the
      design's range, no more than 0.02 per sample slower than the shipped C.
    """
    from ncsgs.certify.certificate import certify
    from ncsgs.certify.feedback import feedback_decay
    from ncsgs.codegen.generate import generate, write
    from ncsgs.symbolic.designs import get
    from ncsgs.synthesis.problem import problem
    from ncsgs.synthesis.store import tables
    from ncsgs.synthesis.switched import RHO_TOL
    d = get(design)
    syn = d.synthesis(ce152_model.spec)
    prob = problem(ce152_model, syn)
    committed = lib.card["designs"][design]["table"]
    fresh = tables(ce152_model, syn, fresh=True)
    assert fresh["key"] == committed["key"] == prob.key and fresh["alpha"] == committed["alpha"]
    # the same numbers need one proof (13 s a table); on a machine whose solver's last
    # digits differ, each is proved
    same = fresh["L"] == committed["L"] and fresh["rho"] == committed["rho"]
    for tab in (fresh,) if same else (fresh, committed):
        proved = feedback_decay(prob, tab)
        assert np.all(proved <= np.array(tab["rho"])), (proved, tab["rho"])
    np.testing.assert_allclose(fresh["rho_best"], committed["rho_best"], atol=2 * RHO_TOL)
    write(generate(ce152_model, tables={syn.name: fresh}), tmp_path)
    T = ce152_model.spec.T
    tau = (d.delays[0] * T, d.delays[1] * T)
    shipped = certify(ce152_model, d, tau, 3, dense=False)
    mine = certify(ce152_model, d, tau, 3, dense=False, source_dir=tmp_path)
    assert shipped.certified and mine.certified, mine.table()
    worst = max(r.rho_upper for r in shipped.results)
    assert max(r.rho_upper for r in mine.results) <= worst + 0.02


def test_committed_tables_keep_their_promise(ce152_model, lib):
    """The committed tables' state feedback decays at the rate each claims (three nodes of
    each table design: the ends and the middle; the slow test above checks every node)."""
    from ncsgs.certify.feedback import node_decay
    from ncsgs.symbolic.designs import get
    from ncsgs.synthesis.problem import problem
    for design in ("tv", "robust"):
        tab = lib.card["designs"][design]["table"]
        prob = problem(ce152_model, get(design).synthesis(ce152_model.spec))
        assert tab["key"] == prob.key
        for i in (0, len(prob.nodes) // 2, len(prob.nodes) - 1):
            assert node_decay(prob.nodes[i], prob, tab["L"][i], tab["rho"][i]) <= tab["rho"][i]


def test_committed_tables_are_those_the_code_poses():
    """synthesis/tables holds exactly the current problems' tables (their keys hash the
    solver's code): a change of that code without ``make tables`` would leave every fresh
    clone solving them again, unnoticed (it did, from 782da66 to this test)."""
    from ncsgs.synthesis.store import COMMITTED, built_in_models
    from ncsgs.synthesis.problem import problem
    from ncsgs.symbolic.designs import REGISTRY
    probs = [problem(m, d.synthesis(m.spec)) for m in built_in_models() for d in REGISTRY
             if d.tabulated(m.spec)]
    assert {p.name for p in probs} == {"ce152", "pendulum"}
    want = {f"{p.name}-{p.key}.json" for p in probs}
    assert {p.name for p in COMMITTED.glob("*.json")} == want, "run make tables"


def test_placed_eigenvalues_from_c_gains(poles_lib, ref):
    lib = poles_lib
    for a in (0.0, 0.37, 1.0):
        for tau in (0.0, 0.3 * lib.T, lib.T):
            Phi, Gam = lib.zoh(a)
            Gd0, Gd1 = lib.delay_input(a, tau)
            c1 = ref.lin(a)["c1"]
            A = np.zeros((4, 4)); A[:2, :2] = Phi; A[:2, 2] = Gd1; A[3, 0] = c1; A[3, 3] = 1
            B = np.r_[Gd0, 1.0, 0.0]
            L, H = lib.gains("tv", a, tau)
            want = np.real(np.poly(ref.design("tv").poles["feedback"]))[1:]  # same poles as poles_lib
            np.testing.assert_allclose(charpoly(A - np.outer(B, L)), want, atol=1e-12)
            Ao = A[:3, :3]
            wo = np.real(np.poly(lib.design("tv").poles["observer"]))[1:]   # the thesis's observer
            np.testing.assert_allclose(charpoly(Ao - np.outer(H, [c1, 0, 0])), wo, atol=1e-12)


def test_errors_name_the_argument_and_change_nothing(lib):
    with pytest.raises(AlphaRangeError, match=r"alpha must be in \[0, 1\], got 1.5"):
        lib.zoh(1.5)
    with pytest.raises(TauRangeError, match=r"tau must be in \[0, 0.01\], got 0.02"):
        lib.gains("tv", 0.5, 0.02)
    with pytest.raises(NonFiniteError, match="alpha must be finite"):
        lib.gains("ndc", float("nan"))
    ctrl = lib.controller("tv", 0.3, 0.3)
    ctrl.step(0.3, 0.4, 0.002)
    before = ctrl.state_bytes()
    for args, err in (((float("nan"), 0.4, 0.002), NonFiniteError),
                      ((0.3, float("inf"), 0.002), NonFiniteError),
                      ((0.3, 0.4, -1e-9), TauRangeError), ((0.3, 0.4, 0.0100001), TauRangeError)):
        with pytest.raises(err):
            ctrl.step(*args)
        assert ctrl.state_bytes() == before
    with pytest.raises(ValueError, match="needs tau"):
        ctrl.step(0.3, 0.4)
    u = ctrl.step(0.3, 7.0, 0.002)           # out of range r: clamped, valid u
    assert ctrl.status == 1 and lib.u_range[0] <= u <= lib.u_range[1]
    with pytest.warns(ClampedWarning):
        lib.controller("digital", 0.3, 0.3, warn=True).step(0.3, -5.0)


def test_same_steps_as_reference_backend(lib, ref):
    """C and NumPy step for step on the nonlinear plant, through reference steps, a glitch
    inside the sensor's range, one outside it and a real jump (re-acquired)."""
    from ncsgs.simulation.plant import NonlinearPlant
    from ncsgs.symbolic.plants import ce152
    plant = NonlinearPlant(ce152(), lib.T)
    rng = np.random.default_rng(3)
    offsets = {100: 0.3, 150: 2.0, **{k: -0.4 for k in range(230, 300)}}
    for design in ("digital", "ndc", "tv", "robust"):
        c, r = lib.controller(design, 0.2, 0.2), ref.controller(design, 0.2, 0.2)
        x, seen = np.array([0.2 / (0.2 * 797.4603), 0.0]), set()      # y = k_AD k_x x1
        for k in range(300):
            rr = 0.2 + 0.1 * (k >= 50) + 0.3 * (k >= 200)
            tau = rng.uniform(0, lib.T / 2)
            y = plant.output(x) + 1e-3 * rng.standard_normal() + offsets.get(k, 0.0)
            told = tau if c.design.told else None
            uc, ur = c.step(y, rr, told), r.step(y, rr, told)
            assert uc == pytest.approx(ur, rel=1e-10, abs=1e-12), (design, k)
            assert c.status == r.status, (design, k)
            cs, rs = c.state, r.state
            for name in cs:
                np.testing.assert_allclose(cs[name], rs[name], rtol=1e-10, atol=1e-13,
                                           err_msg=f"{design} {k} {name}")
            # the controller alone may be unstable (the plant is): resynchronise, so that
            # each step is compared from the same state
            r.load_state(cs)
            seen.add(c.status & 4)
            x = plant.advance(x, uc, lib.T)
        assert seen == {0, 4}, design


def test_a_delay_outside_the_certified_range_is_flagged_and_counted(lib, ref):
    """#25: told a delay outside the range its design is certified on ([0, 0.9T] tv, [0, T/2]
    robust), the step runs and sets NCSGS_UNCERTIFIED, and the struct counts it; C and twin
    alike.  A missing acknowledgement is not a delay told; the designs told nothing never flag."""
    from ncsgs.codes import Status
    T = lib.T
    taus = np.random.default_rng(8).uniform(0.0, T, 200)
    for design, hi in (("tv", 0.9 * T), ("robust", 0.5 * T), ("digital", None), ("ndc", None)):
        for backend in (lib, ref):
            c = backend.controller(design, 0.3, 0.3)
            flagged = []
            for k, tau in enumerate(taus):
                told = None if design in ("digital", "ndc") or (design == "robust" and k % 7 == 0) \
                    else tau
                c.step(0.3, 0.3 + 0.2 * (k >= 20), told)
                flagged.append(bool(c.status & Status.UNCERTIFIED))
            expected = [hi is not None and t is not None and t > hi for t in
                        (None if design == "robust" and k % 7 == 0 else tau
                         for k, tau in enumerate(taus))]
            assert flagged == expected and sum(flagged) == c.state["uncertified"], (design, backend)
            assert (sum(flagged) > 10) == (hi is not None), design
    assert lib.card["designs"]["tv"]["traits"]["certified"] == [0.0, 0.9 * T]


def _linear_plant_run(lib, ref, design, r_seq, taus, shaped=False):
    """The C controller on the linearisation at alpha = 0.5, ZOH with delay, exact discretisation
    (by default with r as a step: the placed poles show)."""
    m = ref.lin(0.5)
    T = lib.T
    x = np.array([m["x1ss"], 0.0])
    u_prev = m["uss"]
    ctrl = lib.controller(design, m["c1"] * x[0], 0.5, shaped=shaped)
    ys = []
    for k, (r, tau) in enumerate(zip(r_seq, taus)):
        y = m["c1"] * x[0]
        ys.append(y)
        u = ctrl.step(y, r, tau) if design == "tv" else ctrl.step(y, r)
        d = T if design == "ndc" else tau
        Pr, g0 = ref._block(m, T - d)        # Gamma(T - d): applied u
        Pt, gt = ref._block(m, d)
        Phi, _ = ref._block(m, T)
        dx = x - [m["x1ss"], 0.0]
        dx = Phi @ dx + Pr @ gt * (u_prev - m["uss"]) + g0 * (u - m["uss"])
        x = dx + [m["x1ss"], 0.0]
        u_prev = u
    return np.array(ys)


@pytest.mark.parametrize("design,synthesis,overshoot_range,max_settle", [
    ("digital", "poles", (0.02, 0.08), 0.14), ("ndc", "poles", (0.02, 0.08), 0.14),
    ("tv", "poles", (0.02, 0.08), 0.14),          # designed: 5 % (zeta = 0.69), 0.1 s
    ("tv", "switched", (0.0, 0.01), 0.16)])       # certified: no overshoot, a little slower
def test_controllers_converge_on_the_linearised_loop(lib, poles_lib, ref, design, synthesis,
                                                     overshoot_range, max_settle):
    c_lib = poles_lib if synthesis == "poles" else lib
    n = 150
    rng = np.random.default_rng(11)
    taus = rng.uniform(0, lib.T, n) if design == "tv" else np.zeros(n)
    r = np.full(n, 0.5)
    r[10:] = 0.502
    ys = _linear_plant_run(c_lib, ref, design, r, taus)
    assert abs(ys[-1] - 0.502) < 1e-7
    step = ys[10:]
    overshoot = (step.max() - 0.502) / 0.002
    assert overshoot_range[0] <= overshoot < overshoot_range[1]
    settle = np.max(np.nonzero(np.abs(step - 0.502) > 0.02 * 0.002)) + 1
    assert settle * lib.T <= max_settle


def test_compile_errors_keep_stderr(tmp_path, monkeypatch):
    bad = tmp_path / "ncsgs_bad.c"
    bad.write_text("int f(void) { return undeclared; }\n")
    monkeypatch.setenv("NCSGS_CACHE", str(tmp_path / "cache"))
    with pytest.raises(CompileError, match="undeclared"):
        build_shared([bad])
    with pytest.raises(CompilerNotFoundError, match="no C compiler found"):
        monkeypatch.setenv("PATH", str(tmp_path))
        monkeypatch.delenv("CC", raising=False)
        build_shared([bad])


def test_cache_is_keyed_by_content(tmp_path, monkeypatch):
    monkeypatch.setenv("NCSGS_CACHE", str(tmp_path / "cache"))
    src = tmp_path / "gen"
    src.mkdir()
    for f in GENERATED.glob("ncsgs_ce152*"):
        (src / f.name).write_bytes(f.read_bytes())
    a = Library("ce152", source_dir=src).path
    assert a.parent == tmp_path / "cache"
    assert Library("ce152", source_dir=src).path == a
    (src / "ncsgs_ce152.c").write_text((src / "ncsgs_ce152.c").read_text() + "\n/* x */\n")
    assert Library("ce152", source_dir=src).path != a


def test_runtime_never_imports_symbolic_layers():
    code = ("import sys, ncsgs.runtime as r; lib = r.Library('ce152'); r.ReferenceLibrary('ce152');"
            "bad = [m for m in ('sympy', 'casadi', 'ncsgs.symbolic', 'ncsgs.codegen') "
            "if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
def test_long_random_run_under_sanitizers(tmp_path, real):
    exe = tmp_path / "san"
    cc("-std=c99", "-g", "-O1", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
       f"-DNCSGS_REAL={real}", f"-I{GENERATED}", ROOT / "tests" / "c" / "sanitize_run.c",
       GENERATED / "ncsgs_ce152.c", "-lm", "-o", exe)
    r = subprocess.run([str(exe), "300000"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and "violations 0" in r.stdout, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr


def test_readme_c_example_compiles_and_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Using the generated C \(firmware\).*?```c\n(.*?)```", text, re.S).group(1)
    assert 10 <= len(block.strip().splitlines()) <= 25
    main = tmp_path / "main.c"
    main.write_text(block + """
#include <stdio.h>
int main(void)
{
    ncsgs_real y = (ncsgs_real)0.2, u = (ncsgs_real)0.0;
    int k;
    control_start(y, (ncsgs_real)0.2);
    for (k = 0; k < 200; ++k) u = control_tick(y, (ncsgs_real)0.25, (ncsgs_real)0.004);
    printf("%g\\n", (double)u);
    return !(u >= NCSGS_CE152_U_MIN && u <= NCSGS_CE152_U_MAX);
}
""")
    for real in ("double", "float"):
        exe = tmp_path / f"ex_{real}"
        cc(*STRICT, f"-DNCSGS_REAL={real}", f"-I{GENERATED}", main, GENERATED / "ncsgs_ce152.c",
           "-lm", "-o", exe)
        assert subprocess.run([str(exe)]).returncode == 0


def test_runtime_reads_the_model_card(lib, tmp_path):
    """Constants, designs and the ctypes declarations come from the card, not the header."""
    assert lib.T == lib.card["T"] == 0.01 and lib.alpha_range == (0.0, 1.0)
    assert set(lib.functions) == {f["name"] for f in lib.card["api"]}
    assert {n for n, d in lib.designs.items() if d.step} == {"digital", "ndc", "tv", "robust"}
    assert lib.designs["tv"].told == ("tau",) and lib.designs["ndc"].told == ()
    assert lib.designs["robust"].told == ("tau_prev",) and lib.designs["robust"].traits["current"]
    assert lib.designs["robust"].flags == ("NO_ACK",) and lib.designs["tv"].flags == ()
    with pytest.raises(MissingGeneratedError, match="no generated C for plant 'x'"):
        Library("x", source_dir=tmp_path)
    with pytest.raises(ValueError, match="has no per-sample controller"):
        lib.controller("continuous", 0.3, 0.3)
