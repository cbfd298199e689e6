"""The model and the controllers as CasADi Functions equal the generated C (ncsgs.interop.casadi)."""

import sys

import numpy as np
import pytest

from ncsgs.codes import Flag, Status
from ncsgs.errors import NcsgsValueError

ca = pytest.importorskip("casadi")
from ncsgs.interop.casadi import functions, functions_of  # noqa: E402

DESIGNS = ("continuous", "digital", "ndc", "tv", "robust")


@pytest.fixture(scope="module")
def fns():
    return functions("ce152")


def _val(v):
    return np.asarray(ca.DM(v).full(), float)


def _int(v):
    return int(_val(v).item())


def test_names_and_shapes_a_casadi_user_expects(fns):
    want = {"f", "h", "linearisation", "equilibrium", "zoh", "delay_input", "init",
            *(f"gains_{d}" for d in DESIGNS),
            *(f"step_{d}{ex}" for d in DESIGNS[1:] for ex in ("", "_ex"))}
    assert set(fns) == want
    assert fns["zoh"].name_out() == ["Phi", "Gamma"]
    assert fns["zoh"].size_out(0) == (2, 2) and fns["zoh"].size_out(1) == (2, 1)
    assert fns["delay_input"].name_in() == ["alpha", "tau"]
    assert fns["gains_tv"].size_out(0) == (1, 4) and fns["gains_tv"].size_out(1) == (3, 1)
    assert fns["gains_digital"].size_out(0) == (1, 3)
    assert fns["step_robust"].name_in() == ["state", "y", "r", "tau_prev"]
    assert fns["step_tv_ex"].name_in()[-1] == "flags"
    assert fns["step_digital"].name_out() == ["u", "state_next", "status"]


def test_model_and_gains_equal_the_c(fns, lib):
    rng = np.random.default_rng(7)
    for a, tau in zip(rng.uniform(0, 1, 12), rng.uniform(0, lib.T, 12)):
        Phi, Gam = fns["zoh"](a)
        Pc, Gc = lib.zoh(a)
        np.testing.assert_allclose(_val(Phi), Pc, rtol=1e-12)
        np.testing.assert_allclose(_val(Gam).ravel(), Gc, rtol=1e-12)
        for v, c in zip(fns["delay_input"](a, tau), lib.delay_input(a, tau)):
            np.testing.assert_allclose(_val(v).ravel(), c, rtol=1e-12)
        for d in DESIGNS:
            told = (tau,) if d == "tv" else ()
            K, H = fns[f"gains_{d}"](a, *told)
            Kc, Hc = lib.gains(d, a, *told)
            np.testing.assert_allclose(_val(K).ravel(), Kc, rtol=1e-12, err_msg=d)
            np.testing.assert_allclose(_val(H).ravel(), Hc, rtol=1e-12, atol=1e-300, err_msg=d)


def test_ad_through_f_is_the_symbolic_linearisation(fns, ce152_model):
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    jac = ca.Function("j", [x, u], [ca.jacobian(fns["f"](x, u), ca.vertcat(x, u)),
                                    ca.jacobian(fns["h"](x), x)])
    for a in (0.05, 0.4, 0.95):
        x1ss, uss = (float(v) for v in ce152_model.equilibrium(a))
        a1, a2, b2, c1 = (float(v) for v in ce152_model.linearisation(a))
        J, C = (_val(v) for v in jac([x1ss, 0.0], uss))
        np.testing.assert_allclose(J, [[0, 1, 0], [-a2, -a1, b2]], rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(C, [[c1, 0]], rtol=1e-12)
        lin = [float(v) for v in fns["linearisation"](a)]
        np.testing.assert_allclose(lin, [a1, a2, b2, c1], rtol=1e-12)
        xdot = _val(fns["f"]([x1ss, 0.0], uss)).ravel()
        assert abs(xdot[1]) < 1e-9 and xdot[0] == 0.0     # the equilibrium of alpha


def _told(design, rng, tau, tau_prev):
    """(told, flags) for ``design`` at a sample: tv its tau, robust tau_prev or no ack."""
    if design == "tv":
        return (tau,), 0
    if design == "robust":
        if tau_prev is None or rng.random() < 0.05:
            return (float("nan"),), Flag.NO_ACK
        return (tau_prev,), 0
    return (), 0


@pytest.mark.parametrize("design", DESIGNS[1:])
def test_steps_equal_the_c_step_by_step(fns, lib, design):
    """From the C's state at every sample of a closed loop on the nonlinear plant (reference
    steps, noise, glitches in and out of the sensor's range, lost samples and commands), the
    CasADi step gives the C's u, state and status to 1e-12."""
    from ncsgs.simulation.plant import NonlinearPlant
    from ncsgs.symbolic.plants import ce152
    plant = NonlinearPlant(ce152(), lib.T)
    rng = np.random.default_rng(11)
    c = lib.new_state()
    assert lib.init(c, 0.2, 0.2) == _int(fns["init"](0.2, 0.2)[1])
    np.testing.assert_allclose(_val(fns["init"](0.2, 0.2)[0]).ravel(), lib.state_values(c),
                               rtol=1e-15)
    step = lib.stepper(lib.design(design))
    x, tau_prev, seen = np.array([0.2 / (0.2 * 797.4603), 0.0]), None, set()
    offsets = {60: 0.3, 90: 2.0, **{k: -0.4 for k in range(200, 215)}}
    for k in range(260):
        r = 0.2 + 0.3 * (k >= 20) + 0.4 * (k >= 120) - 0.8 * (k >= 180)
        tau = float(rng.uniform(0, lib.T))
        told, flags = _told(design, rng, tau, tau_prev)
        flags |= (Flag.NO_MEASUREMENT if rng.random() < 0.03 else 0) | (
            Flag.COMMAND_LOST if rng.random() < 0.03 else 0)
        y = plant.output(x) + 1e-3 * rng.standard_normal() + offsets.get(k, 0.0)
        before = lib.state_values(c)
        st, u = step(c, y, r, told, int(flags))
        uc, sc, stc = fns[f"step_{design}_ex"](before, y, r, *told, int(flags))
        assert _int(stc) == st, (design, k)
        assert float(uc) == pytest.approx(u, rel=1e-12, abs=1e-13), (design, k)
        np.testing.assert_allclose(_val(sc).ravel(), lib.state_values(c), rtol=1e-12, atol=1e-13,
                                   err_msg=f"{design} {k}")
        seen |= {b for b in (Status.CLAMPED, Status.PREDICTED, Status.REJECTED) if st & b}
        x = plant.advance(x, u, lib.T)
        tau_prev = tau
    assert seen == {Status.CLAMPED, Status.PREDICTED, Status.REJECTED}


def test_refused_steps_as_the_c(fns, lib):
    """E_TAU, E_NONFINITE, E_FLAGS: the C's code, the state unchanged, u NaN."""
    c = lib.new_state()
    lib.init(c, 0.3, 0.3)
    s = lib.state_values(c)
    cases = (("step_tv_ex", (0.3, 0.4, 0.0100001, 0), Status.E_TAU),
             ("step_tv_ex", (0.3, 0.4, -1e-9, 0), Status.E_TAU),
             ("step_tv_ex", (float("nan"), 0.4, 0.002, 0), Status.E_NONFINITE),
             ("step_digital_ex", (0.3, float("inf"), 0), Status.E_NONFINITE),
             ("step_digital_ex", (0.3, 0.4, int(Flag.NO_ACK)), Status.E_FLAGS),
             ("step_robust_ex", (0.3, 0.4, 0.002, 16), Status.E_FLAGS))
    for name, args, code in cases:
        u, s2, st = fns[name](s, *args)
        assert _int(st) == code, (name, args)
        assert np.isnan(float(u))
        np.testing.assert_array_equal(_val(s2).ravel(), s)
    # no measurement: y may be NaN, as in the C
    u, _, st = fns["step_digital_ex"](s, float("nan"), 0.4, int(Flag.NO_MEASUREMENT))
    assert _int(st) & Status.PREDICTED and np.isfinite(float(u))


def test_functions_of_a_model_and_a_subset(poles_model, poles_lib):
    """The closed-form tv gains of the thesis's pole placement (tau in the kernel) equal the C."""
    f = functions_of(poles_model, designs=("tv",))
    assert "gains_robust" not in f and "step_tv" in f
    for a, tau in ((0.1, 0.001), (0.6, 0.009)):
        L, H = (_val(v).ravel() for v in f["gains_tv"](a, tau))
        Lc, Hc = poles_lib.gains("tv", a, tau)
        np.testing.assert_allclose(L, Lc, rtol=1e-12)
        np.testing.assert_allclose(H, Hc, rtol=1e-12)


def test_casadis_own_c_equals_ours(ce152_model):
    """The verify rows of ``ncsgs verify --casadi``: CasADi's CodeGenerator, compiled, loaded
    back with casadi.external, against the generated C."""
    from ncsgs.interop.casadi_check import checks
    rows = checks(ce152_model, n_alpha=5, n_tau=3, samples=120)
    assert [r.family for r in rows] == ["CasADi's C = ours: zoh, delay_input, gains",
                                        "CasADi's C = ours: step (u, state, status)"]
    assert all(r.ok and r.error < 1e-12 for r in rows), rows


def test_bad_arguments_are_named(monkeypatch):
    with pytest.raises(ValueError, match="unknown design parameter"):
        functions("ce152", settling=0.2)
    with pytest.raises(ValueError, match="plant must be"):
        functions(42)
    monkeypatch.setitem(sys.modules, "casadi", None)
    with pytest.raises(NcsgsValueError, match=r"pip install ncsgs\[casadi\]"):
        functions("ce152")


def test_nmpc_tracks_in_the_same_closed_loop(ce152_model, lib):
    """The NMPC anchor told tau_k (tv's information) and tau_(k-1) (robust's), on their
    networks, over the staircase: it tracks (no stop, tail error < 0.01 MU, no offset)."""
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.robustness import tolerated
    from ncsgs.simulation.scenarios import scenario, summary
    from ncsgs.simulation import nmpc
    ref = scenario("steps")
    names = []
    for c in nmpc.contenders():
        nl = c.library(ce152_model, lib)
        res = simulate(ce152_model, c.design, ref, ref.duration, c.network(lib.T, 2), library=nl,
                       backend="python")
        s = summary(res)
        assert tolerated(res) and not s["diverged"] and s["ss_error"] < 1e-3, (c.name, s)
        assert s["settling"] <= 0.15, (c.name, s)
        ctrl = nl.controllers[0]
        assert ctrl.failures <= 0.02 * len(res.y) and len(ctrl.solve_seconds) == len(res.y)
        names.append(c.name)
    assert names == ["NMPC, told tau (N = 10)", "NMPC, told tau_prev (N = 10)"]


def test_nmpc_refuses_bad_options(ce152_model):
    from ncsgs.interop.nmpc import NMPC
    from ncsgs.symbolic.designs import TV
    with pytest.raises(ValueError, match="horizon must be"):
        NMPC(ce152_model, TV, horizon=0)
    with pytest.raises(ValueError, match=r"unknown weight\(s\) \['dy'\]"):
        NMPC(ce152_model, TV, weights={"dy": 1.0})


def test_the_example_of_docs_casadi_runs():
    """docs/casadi.md's example, as written."""
    import re
    from helpers import ROOT
    text = (ROOT / "docs" / "casadi.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    env = {}
    exec(compile(block, "docs/casadi.md", "exec"), env)      # noqa: S102
    assert 0.0 <= float(env["u"]) <= 0.5 and int(env["status"]) == 0
    A = env["A"]([0.005, 0.0], 0.2)
    assert A.shape == (2, 2)
