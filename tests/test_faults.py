"""Bad input and faults: the C contract exhaustively, network faults, robustness, hardening."""

import ctypes
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import GENERATED, ROOT, cc, require

from ncsgs.runtime import Library, ReferenceLibrary
from ncsgs.errors import FaultError
from ncsgs.codes import Flag, Status
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.faults import Faults
from ncsgs.simulation.network import NoDelay, RandomDelay
from ncsgs.simulation.plant import NonlinearPlant
from ncsgs.simulation.robustness import sweeps, tolerated
from ncsgs.simulation.scenarios import staircase, summary

OK, CLAMPED, PREDICTED, REJECTED = Status.OK, Status.CLAMPED, Status.PREDICTED, Status.REJECTED
E_NONFINITE, E_TAU, E_ALPHA, E_NULL, E_FLAGS = (Status.E_NONFINITE, Status.E_TAU, Status.E_ALPHA,
                                                Status.E_NULL, Status.E_FLAGS)
T = 0.01
BAD_REALS = (float("nan"), float("inf"), float("-inf"))


@pytest.fixture(scope="module", params=["double", "float"])
def lib(request):
    return Library("ce152", real=request.param)


def _real(lib):
    return ctypes.c_float if lib.real == "float" else ctypes.c_double


def _arr(lib, n, fill=-7777.0):
    a = (_real(lib) * n)()
    for i in range(n):
        a[i] = fill
    return a


DESIGN_FUNCS = {   # name: (real arguments, output sizes)
    "zoh": (("alpha",), (4, 2)), "delay_input": (("alpha", "tau"), (2, 2)),
    "gains_continuous": (("alpha",), (3, 2)), "gains_digital": (("alpha",), (3, 2)),
    "gains_ndc": (("alpha",), (4, 3)), "gains_tv": (("alpha", "tau"), (4, 3)),
    "gains_robust": (("alpha",), (4, 2)),
}
VALID = {"alpha": 0.5, "tau": 0.004}
OUT_OF_RANGE = {"alpha": (-1e-6, 1.0 + 1e-6, 1.3174044156, 1e30, -1e30),
                "tau": (-1e-9, 0.0100001, 1.0, -1e30)}


@pytest.mark.parametrize("name", list(DESIGN_FUNCS))
def test_design_functions_contract(lib, name):
    args, outs = DESIGN_FUNCS[name]
    fn = lib.functions[name]

    def call(vals, bufs):
        return fn(*vals, *bufs)
    for i, arg in enumerate(args):
        for bad, code in [(b, E_NONFINITE) for b in BAD_REALS] + \
                         [(v, E_ALPHA if arg == "alpha" else E_TAU) for v in OUT_OF_RANGE[arg]]:
            vals = [VALID[a] for a in args]
            vals[i] = bad
            bufs = [_arr(lib, n) for n in outs]
            assert call(vals, bufs) == code, (name, arg, bad)
            assert all(b[j] == -7777.0 for b in bufs for j in range(len(b))), "written on error"
    for j in range(len(outs)):
        bufs = [_arr(lib, n) for n in outs]
        bufs[j] = None
        assert call([VALID[a] for a in args], bufs) == E_NULL
        assert all(b is None or b[0] == -7777.0 for b in bufs)
    bufs = [_arr(lib, n) for n in outs]
    assert call([VALID[a] for a in args], bufs) == OK
    assert all(math.isfinite(b[j]) for b in bufs for j in range(len(b)))
    for edge in ((0.0,), (1.0,)):                    # the range's end points are valid
        vals = [VALID[a] for a in args]
        vals[0] = edge[0]
        assert call(vals, [_arr(lib, n) for n in outs]) == OK


def told(design, tau, tau_prev):
    """What ``design``'s step is told: tv this command's delay, robust the previous one's."""
    return {"tv": tau, "robust": tau_prev}.get(design)


def _ctrl(lib, design="tv"):
    c = lib.controller(design, 0.4, 0.4)
    c.step(0.4, 0.5, told(design, 0.003, 0.002))
    c.step(0.41, 0.5, told(design, 0.005, 0.003))
    return c


STEPS = {"digital": ("y", "r"), "ndc": ("y", "r"), "tv": ("y", "r", "tau"),
         "robust": ("y", "r", "tau_prev")}
#: flags each step_*_ex accepts (NO_MEASUREMENT | COMMAND_LOST, robust also NO_ACK)
ALLOWED_FLAGS = {"digital": 0x5, "ndc": 0x5, "tv": 0x5, "robust": 0x7}


@pytest.mark.parametrize("design", list(STEPS))
def test_step_functions_contract(lib, design):
    c = _ctrl(lib, design)
    fn = lib.functions[f"step_{design}"]
    fx = lib.functions[f"step_{design}_ex"]
    names = STEPS[design]
    valid = {"y": 0.42, "r": 0.5, "tau": 0.004, "tau_prev": 0.003}
    u = _real(lib)(-7777.0)
    before = c.state_bytes()
    for i, arg in enumerate(names):
        bads = [(b, E_NONFINITE) for b in BAD_REALS]
        if arg.startswith("tau"):
            bads += [(v, E_TAU) for v in OUT_OF_RANGE["tau"]]
        for bad, code in bads:
            vals = [valid[a] for a in names]
            vals[i] = bad
            assert fn(c.handle, *vals, ctypes.byref(u)) == code, (design, arg, bad)
            assert u.value == -7777.0 and c.state_bytes() == before
    vals = [valid[a] for a in names]
    assert fn(None, *vals, ctypes.byref(u)) == E_NULL
    assert fn(c.handle, *vals, None) == E_NULL
    for bad in (0x10, 0x20, 0x2 if design != "robust" else 0x40):
        assert fx(c.handle, *vals, bad, ctypes.byref(u)) == E_FLAGS
    assert c.state_bytes() == before and u.value == -7777.0
    # the next valid call behaves exactly as if the bad calls never happened
    twin = _ctrl(lib, design)
    assert twin.state_bytes() == before
    told = dict(zip(names[2:], vals[2:]))
    assert c.step(*vals[:2], **told) == twin.step(*vals[:2], **told)
    assert c.state_bytes() == twin.state_bytes()


def test_reference_out_of_range_is_clamped_and_u_stays_in_range(lib):
    for design in STEPS:
        c = lib.controller(design, 0.5, 0.5)
        for r in (-5.0, 3.0, 1.3174044156, -1e30, 1e30):
            u = c.step(0.5, r, told(design, 0.004, 0.003))
            assert c.status & CLAMPED and lib.u_range[0] <= u <= lib.u_range[1]
            assert lib.alpha_range[0] <= c.state["alpha"] <= lib.alpha_range[1]


def test_no_windup_while_saturated(lib):
    """Conditional integration: while u sits at U_MAX the integral action never grows, at
    U_MIN never shrinks (r constant, so no bumpless shift moves it)."""
    rng = np.random.default_rng(5)
    lo, hi = lib.u_range
    for design in STEPS:
        c = lib.controller(design, 0.5, 0.5)
        seen = set()
        for k in range(3000):
            w0 = c.state["w"]
            u = c.step(0.5 + 0.3 * rng.standard_normal(), 0.5, told(design, 0.004, 0.003))
            w1 = c.state["w"]
            if u == hi:
                assert w1 <= w0, (design, k)
                seen.add("hi")
            elif u == lo:
                assert w1 >= w0, (design, k)
                seen.add("lo")
        assert seen == {"hi", "lo"}
        assert abs(c.state["w"]) < 1.0


def test_no_measurement_and_command_lost(lib):
    c = _ctrl(lib, "tv")
    u = c.step(float("nan"), 0.5, 0.004, measured=False)
    assert c.status & PREDICTED and math.isfinite(u)
    w = c.state["w"]
    c.step(float("nan"), 0.5, 0.004, measured=False)
    assert c.state["w"] == w                                  # integral held without samples
    s0 = c.state
    c.command_lost()
    s1, b1 = c.state, c.state_bytes()
    # the plant kept u_held, the plan its plan_held: the deviation follows the difference
    d = (s0["u_held"] - s0["u_last"]) - (s0["plan_held"] - s0["plan_u"])
    assert d != 0.0                                           # the correction is not trivial
    np.testing.assert_allclose(s1["dev"][:2], s0["dev"][:2] + s0["g0"] * d, rtol=1e-6, atol=1e-12)
    assert s1["u_last"] == s0["u_held"] and s1["plan_u"] == s0["plan_held"]
    c.command_lost()                                          # idempotent: nothing changes
    assert c.state_bytes() == b1
    assert lib.functions["command_lost"](None) == E_NULL


def test_reference_backend_follows_fault_api():
    C, R = Library("ce152"), ReferenceLibrary("ce152")
    a, b = C.controller("ndc", 0.3, 0.3), R.controller("ndc", 0.3, 0.3)
    for k in range(60):
        measured = k % 7 != 3
        ua, ub = a.step(0.3 + 0.001 * k, 0.35, None, measured), b.step(0.3 + 0.001 * k, 0.35, None, measured)
        assert ua == pytest.approx(ub, rel=1e-10, abs=1e-12) and a.status == b.status
        if k % 11 == 5:
            a.command_lost()
            b.command_lost()


def test_faults_validation():
    for kw, msg in (({"loss": 1.5}, "loss must be a probability"), ({"burst": 0}, "burst must be"),
                    ({"late_policy": "x"}, "late_policy must be"), ({"noise": -1}, "noise must be")):
        with pytest.raises(FaultError, match=msg):
            Faults(**kw)
    f = Faults(loss=0.1, burst=3, seed=1).draw(2000, T, np.full(2000, 0.004), np.full(2000, 0.004))
    lost = ~np.isfinite(f["delay"])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert lost.mean() == pytest.approx(1 - (1 - 0.1) ** 3, abs=0.05) and runs.min() >= 3


def test_all_commands_lost_the_node_falls_back_to_the_safe_command(ce152_model):
    """Every command lost: the node holds the equilibrium input of 0.3 for SAFE_AFTER samples,
    then applies the plant's safe command (coil off), says so in every sample frame, and the
    ball rests on the bottom stop."""
    from ncsgs.codegen.generate import SAFE_AFTER
    ref = staircase(0.3, 0.4, 0.1, 0.25)
    res = simulate(ce152_model, "tv", ref, 1.5, RandomDelay(0, 0.5 * T, 1), faults=Faults(loss=1.0))
    assert np.max(np.abs(res.y[:SAFE_AFTER] - 0.3)) < 1e-6     # held input = u_ss(0.3)
    assert np.flatnonzero(res.safe)[0] == SAFE_AFTER and res.safe[SAFE_AFTER:].all()
    assert np.all(res.y[-50:] == 0.0) and res.on_stop[-50:].all()


@pytest.mark.slow
def test_notifying_lost_commands_helps(ce152_model):
    """command_lost: with 5 % lost commands, telling the controller never makes the IAE worse
    and keeps the overshoot small (measured worst 7.9 % told, 348 % not told: seed 1)."""
    ref = staircase()
    told, untold = [], []
    for seed in (1, 2, 3):
        for notify, acc in ((True, told), (False, untold)):
            r = simulate(ce152_model, "digital", ref, ref.duration, NoDelay(),
                         faults=Faults(loss=0.05, notify=notify, seed=seed))
            acc.append(summary(r))
    assert all(a["iae"] <= b["iae"] for a, b in zip(told, untold))
    assert not any(a["hit_stop"] for a in told)
    assert max(a["overshoot"] for a in told) < 10.0 < 100.0 < max(b["overshoot"] for b in untold)


@pytest.mark.slow
#: The main figures of the robustness table (README), pinned at their grid level and the next.
@pytest.mark.parametrize("design,net,sweep,ok_level,fail_level", [
    ("tv", lambda s: RandomDelay(0, 0.9 * T, s), "command loss, i.i.d. (probability)", 0.1, 0.2),
    ("tv", lambda s: RandomDelay(0, 0.9 * T, s), "tau error |tau^ - tau| (uniform; tv: predicted, robust: acknowledged)", 4, 6),
    ("tv", lambda s: RandomDelay(0, 0.9 * T, s), "command loss bursts (length, 2 % of samples start one)", 6, 8),
    ("digital", lambda s: NoDelay(), "command loss, i.i.d. (probability)", 0.3, 0.5),
    ("tv", lambda s: RandomDelay(0, 0.9 * T, s), "sensor noise (std)", 0.001, 0.002),   # current estimator
    ("ndc", lambda s: RandomDelay(0, T, s), "ball mass m_k error", 5, 10),
    ("digital", lambda s: NoDelay(), "ball mass m_k error", 20, 30),
    ("ndc", lambda s: RandomDelay(0, T, s), "sensor noise (std)", 0.0002, 0.0005),
    # the acknowledgement rides in the sample frame: a lost sample loses it too
    ("robust", lambda s: RandomDelay(0, 0.5 * T, s), "sensor sample loss, i.i.d. (probability)", 0.1, 0.2),
])
def test_robustness_figures(ce152_model, design, net, sweep, ok_level, fail_level):
    [sw] = [s for s in sweeps(T) if s.name == sweep]
    ref = staircase()

    def ok(level):
        for seed in (1, 2, 3):
            kw = sw.make(level, seed)
            plant = NonlinearPlant(ce152_model.plant, T, param_scale=kw.get("scale"))
            res = simulate(ce152_model, design, ref, ref.duration, net(seed), plant=plant,
                           faults=kw.get("faults"))
            if not tolerated(res):
                return False
        return True
    assert ok(ok_level)
    assert not ok(fail_level)


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("harness,source,runs", [
    ("fuzz_api.c", "ncsgs_ce152.c", 500_000),          # the controller's API
    ("fuzz_frame.c", "ncsgs_ce152_node.c", 1_000_000),  # both ends of the wire (issue 24: 1e6)
])
def test_libfuzzer_under_sanitizers(tmp_path, real, harness, source, runs):
    exe = tmp_path / "fuzz"
    cc("-std=c99", "-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
       f"-DNCSGS_REAL={real}", f"-I{GENERATED}", ROOT / "tests" / "c" / harness,
       GENERATED / source, "-lm", "-o", exe, compiler="clang")
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    runs = int(os.environ.get("NCSGS_FUZZ_RUNS", runs))
    r = subprocess.run([str(exe), f"-runs={runs}", "-max_len=2000", "-seed=1", "-print_final_stats=1",
                        str(corpus)], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"stat::number_of_executed_units: {runs}" in r.stderr
    assert "ERROR" not in r.stderr and "runtime error" not in r.stderr


@pytest.mark.slow
def test_cppcheck_and_clang_tidy_are_clean():
    r = subprocess.run([require("cppcheck"), "--enable=warning,style,performance,portability",
                        "--std=c99", "--error-exitcode=1", "--inline-suppr", "--quiet",
                        f"-I{GENERATED}", str(GENERATED / "ncsgs_ce152.c"),
                        str(GENERATED / "ncsgs_ce152_node.c"), str(GENERATED / "ncsgs_ce152_sim.c")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    for real in ("double", "float"):
        for source in ("ncsgs_ce152.c", "ncsgs_ce152_node.c", "ncsgs_ce152_sim.c"):
            r = subprocess.run([require("clang-tidy"), "-header-filter=.*ncsgs_.*",
                                str(GENERATED / source), "--", "-std=c99",
                                f"-DNCSGS_REAL={real}", f"-I{GENERATED}"],
                               capture_output=True, text=True, cwd=ROOT)
            assert r.returncode == 0 and "warning:" not in r.stdout, (source, r.stdout[-3000:])


def test_cli_missing_compiler(tmp_path):
    ncsgs = str(Path(sys.executable).with_name("ncsgs"))
    env = {"PATH": str(tmp_path), "NCSGS_CACHE": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    r = subprocess.run([ncsgs, "simulate", "steps", "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "no C compiler found" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# -- property-based: the status contract for any inputs (hypothesis) -------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

ANY_REAL = st.floats(allow_nan=True, allow_infinity=True, width=64)
CALL = st.tuples(st.sampled_from(list(STEPS)), ANY_REAL, ANY_REAL,
                 st.one_of(ANY_REAL, st.floats(0.0, T)), st.integers(0, 7))


@pytest.fixture(scope="module")
def dlib():
    return Library("ce152")


@settings(max_examples=300, deadline=None, derandomize=True)
@given(calls=st.lists(CALL, min_size=1, max_size=40))
def test_status_contract_for_any_inputs(dlib, calls):
    """An error leaves the struct and u byte-for-byte unchanged; a success gives a finite
    u in [U_MIN, U_MAX] and a finite state, whatever the sequence of calls."""
    c = dlib.controller("tv", 0.4, 0.4)
    lo, hi = dlib.u_range
    for design, y, r, tau, flags in calls:
        fx = dlib.functions[f"step_{design}_ex"]
        extra = (tau,) if len(STEPS[design]) == 3 else ()
        u = ctypes.c_double(-7777.0)
        before = c.state_bytes()
        st_ = fx(c.handle, y, r, *extra, flags, ctypes.byref(u))
        if st_ < 0:
            assert c.state_bytes() == before and u.value == -7777.0, (design, y, r, tau, flags)
        else:
            assert flags & ~ALLOWED_FLAGS[design] == 0 and math.isfinite(u.value) and lo <= u.value <= hi
            assert st_ & ~(CLAMPED | PREDICTED | REJECTED | Status.UNCERTIFIED) == 0
            assert not st_ & REJECTED or st_ & PREDICTED
            cert = dlib.card["designs"][design]["traits"]["certified"]
            told_delay = bool(extra) and not flags & Flag.NO_ACK
            assert bool(st_ & Status.UNCERTIFIED) == (told_delay and not cert[0] <= tau <= cert[1])
            sup, state = dlib.supervision, c.state
            if not flags & 0x1 and not sup["y_min"] <= y <= sup["y_max"]:
                assert st_ & REJECTED, (design, y)
            assert all(np.all(np.isfinite(v)) for v in state.values())
            assert abs(state["w"]) <= sup["w_max"] and 0 <= state["rejects"] <= sup["reacquire"]


# -- impossible samples: the sensor's range, the innovation gate, the bounded integral ----------

#: each design on the network it is made for
NETWORKS = {"digital": lambda s: NoDelay(), "ndc": lambda s: RandomDelay(0, T, s),
            "tv": lambda s: RandomDelay(0, 0.9 * T, s), "robust": lambda s: RandomDelay(0, 0.5 * T, s)}


def _glitch_run(model, lib, design, level, size):
    """Hold ``level``; one glitch of ``size`` at t = 1 s.  (largest |y - r| after it, a second later)."""
    res = simulate(model, design, lambda t: np.full_like(t, level), 2.2, NETWORKS[design](1),
                   library=lib, faults=Faults(glitch_at=(100,), glitch_size=size))
    err = np.abs(res.y - res.r)
    return err[100:].max(), err[200:].max(), res.status[100]


@pytest.mark.parametrize("design", list(NETWORKS))
def test_a_single_glitch_outside_the_gate_changes_nothing(ce152_model, design):
    """Beyond the gate (and outside the sensor's range) a glitch is rejected: within 0.05 MU
    of the reference after it and within 0.005 MU a second later, in every design."""
    lib = Library("ce152")
    sup = lib.supervision
    for level in (0.1, 0.5, 0.9):
        for size in (1.1 * sup["gate"], 0.1, -0.3, 2.0, -0.5, 1000.0, 1e308):
            peak, later, status = _glitch_run(ce152_model, lib, design, level, size)
            assert status & REJECTED, (design, level, size)
            assert peak < 0.05 and later < 0.005, (design, level, size, peak, later)


def test_robust_design_rides_out_any_single_glitch(ce152_model):
    """Inside the gate the glitch is believed; the robust design's loop is gentle enough that
    even then it stays within 0.05 MU (measured max 0.043 at 0.9 MU)."""
    lib = Library("ce152")
    gate = lib.supervision["gate"]
    for level in (0.1, 0.5, 0.9):
        for size in (0.2 * gate, 0.6 * gate, 0.99 * gate, -0.99 * gate):
            peak, later, status = _glitch_run(ce152_model, lib, "robust", level, size)
            assert not status & REJECTED
            assert peak < 0.05 and later < 0.005, (level, size, peak, later)


#: the designs whose loops ride out a 0.1 MU step of the measurement (the thesis's NDC and tv
#: lose the ball after a 0.01 MU glitch at some operating points: README, "Impossible samples")
GENTLE = ("digital", "robust")


def test_a_real_jump_is_reacquired(ce152_model):
    """A lasting sensor offset of 0.1 MU from t = 1 s (a re-calibration): rejected REACQUIRE
    times, then believed.  The gentle loops settle on the new reading, nothing else rejected."""
    lib = Library("ce152")
    n = lib.supervision["reacquire"]
    for design in NETWORKS:
        res = simulate(ce152_model, design, lambda t: np.full_like(t, 0.5), 4.0, NETWORKS[design](1),
                       library=lib, faults=Faults(glitch_at=tuple(range(100, 400)), glitch_size=0.1))
        rejected = np.flatnonzero(res.status & REJECTED).tolist()
        assert rejected[:n + 1] == list(range(100, 100 + n)) + rejected[n:n + 1], design
        assert len(rejected) == n or rejected[n] > 100 + n, (design, rejected)
        if design in GENTLE:
            assert len(rejected) == n, (design, rejected)
            assert abs(res.y[-1] + 0.1 - 0.5) < 0.005, design     # the reading, not the ball, at r


def test_integral_action_is_bounded(lib):
    """Conditional integration and the bumpless shifts keep w small for any samples; the bound
    W_MAX is what holds beyond them: a state at the bound (written into the struct) is not
    pushed past it, by the integral or by a move of the operating point."""
    sup = lib.supervision
    at = dict(zip([n for n, _ in lib.state_fields], np.cumsum([0] + [k for _, k in lib.state_fields])))
    for design in STEPS:
        for sign in (1.0, -1.0):
            final = []
            for r in (0.25, 0.75):          # one of the two moves pushes w outwards
                c = lib.controller(design, 0.5, 0.5, shaped=False)   # the bumpless moves of w
                mid = c.state
                view = np.frombuffer(c.handle, dtype=lib.dtype)
                for _ in range(50):
                    for name in ("alpha", "x1ss", "uss"):   # every step moves the operating point
                        view[at[name]] = mid[name]
                    view[at["w"]] = sign * (sup["w_max"] - 1e-3)
                    u = c.step(r, r, told(design, 0.004, 0.003))
                    assert abs(c.state["w"]) <= sup["w_max"] and math.isfinite(u), design
                final.append(abs(c.state["w"]))
            assert max(final) == pytest.approx(sup["w_max"], rel=1e-6), (design, sign, final)


def test_out_of_range_sample_holds_the_integral(lib):
    """y = 1000 or 1e30 (finite, impossible): rejected, the integral action held, status 6."""
    for design in STEPS:
        c = _ctrl(lib, design)
        w = c.state["w"]
        for y in (1000.0, 1e30, -0.5, 2.0):
            c.step(y, 0.5, told(design, 0.005, 0.003))   # the delays of _ctrl: La does not move
            assert c.status & (REJECTED | PREDICTED) == REJECTED | PREDICTED
            assert c.state["w"] == w


def test_study_scales_to_the_plants_range():
    """Another plant: the staircase spans 10 … 90 % of its design range, the tolerance and
    the output-sized levels (noise, glitches) scale with the range, in its output unit."""
    from ncsgs.simulation.robustness import _staircase
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import get_plant
    ref, span = _staircase(Model(get_plant("pendulum")))
    assert span == pytest.approx(0.495) and ref(0.0) == pytest.approx(0.0495)
    noise = {s.name: s for s in sweeps(T, span, "m")}["sensor noise (std)"]
    assert noise.unit == "m" and noise.levels[0] == pytest.approx(0.0001 * 0.495)
    assert {s.name: s.levels for s in sweeps(T)}["sensor noise (std)"][0] == 0.0001   # CE152


def test_an_interrupted_robustness_study_keeps_its_finished_sweeps(tmp_path, ce152_model):
    """#29: Ctrl-C (here: from the progress callback) writes the sweeps that finished into
    robustness.md, says so, and the interruption goes on to the caller (exit 130 in the CLI)."""
    from ncsgs.simulation import robustness
    calls = []

    def progress(n=1):
        calls.append(n)
        if len(calls) == 400:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        robustness.write_report(ce152_model, Library("ce152"), tmp_path, progress=progress)
    text = (tmp_path / "robustness.md").read_text()
    assert "| command loss, i.i.d. (probability) |" in text
    assert "Interrupted (Ctrl-C) after " in text and "## Delay schedules" not in text
