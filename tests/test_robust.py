"""The robust design: a controller for random-access networks, told only the previous delay."""

import ctypes

import numpy as np
import pytest

from ncsgs.certify.certificate import certify
from ncsgs.runtime import ReferenceLibrary
from ncsgs.codes import Flag
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.faults import Faults
from ncsgs.simulation.network import CyclicSchedule, RandomDelay
from ncsgs.simulation.scenarios import staircase, step_metrics, summary
from ncsgs.symbolic.designs import ROBUST

T = 0.01


@pytest.fixture(scope="module")
def ref():
    return ReferenceLibrary("ce152")


def test_gains_are_the_tables_and_the_observer_is_placed(lib, ref):
    """L(alpha) interpolates the synthesis' table (exact at the nodes); H places the error
    dynamics (I - H C) Phi at the observer poles; C and NumPy agree."""
    tab = lib.card["designs"]["robust"]["table"]
    L = np.array(tab["L"])[:, 0]
    for i, a in enumerate(tab["alpha"]):
        np.testing.assert_allclose(lib.gains("robust", a)[0], L[i], rtol=1e-12)
    want = np.sort_complex(lib.designs["robust"].poles["observer"])
    for a in np.linspace(0, 1, 7):
        Lc, H = lib.gains("robust", a)
        Lr, Hr = ref.gains("robust", a)
        np.testing.assert_allclose(Lc, Lr, rtol=1e-12)
        np.testing.assert_allclose(H, Hr, rtol=1e-10)
        Phi, _ = lib.zoh(a)
        c1 = ref.lin(a)["c1"]
        E = (np.eye(2) - np.outer(H, [c1, 0.0])) @ Phi
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(E)), want, atol=1e-10)


def test_c_and_numpy_controllers_agree_with_every_flag(lib, ref):
    rng = np.random.default_rng(3)
    c, d = lib.controller("robust", 0.4, 0.4), ref.controller("robust", 0.4, 0.4)
    worst = 0.0
    for k in range(400):
        kw = dict(tau_prev=None if k % 17 == 0 else rng.uniform(0, 0.5 * T),
                  lost=k % 23 == 0, measured=k % 13 != 0)
        y, r = 0.4 + 0.01 * rng.standard_normal(), (0.5 if k > 50 else 0.4)
        worst = max(worst, abs(c.step(y, r, **kw) - d.step(y, r, **kw)))
    assert worst < 1e-12
    np.testing.assert_allclose(c.state["dev"], d.state["dev"], rtol=1e-12)


def test_flags_mean_what_the_header_says(lib):
    """NO_ACK = the design's guess of the delay (the middle of its range); COMMAND_LOST =
    command_lost() before the step: byte for byte."""
    fx = lib.functions["step_robust_ex"]
    guess = lib.designs["robust"].traits["assumed"]
    assert guess == pytest.approx(0.25 * T)
    for design in ("digital", "ndc", "tv", "robust"):
        a, b = lib.controller(design, 0.4, 0.4), lib.controller(design, 0.4, 0.4)
        told = {"tv": (0.003, 0.004, 0.002), "robust": (0.002, 0.003, 0.001)}.get(design,
                                                                                 (None,) * 3)
        for ctl in (a, b):
            ctl.step(0.4, 0.5, told[0])
            ctl.step(0.41, 0.5, told[1])
        b.command_lost()
        assert a.step(0.42, 0.5, told[2], lost=True) == b.step(0.42, 0.5, told[2])
        assert a.state_bytes() == b.state_bytes(), design
    a, b = lib.controller("robust", 0.4, 0.4), lib.controller("robust", 0.4, 0.4)
    u = ctypes.c_double()
    for ctl in (a, b):
        ctl.step(0.4, 0.5, tau_prev=0.0)
    assert fx(a.handle, 0.41, 0.5, float("nan"), Flag.NO_ACK, ctypes.byref(u)) == 0
    ua = u.value
    assert fx(b.handle, 0.41, 0.5, guess, 0, ctypes.byref(u)) == 0
    assert ua == u.value and a.state_bytes() == b.state_bytes()
    assert fx(a.handle, 0.41, 0.5, float("nan"), Flag.NO_ACK | Flag.COMMAND_LOST, ctypes.byref(u)) == 0


def test_certified_on_its_range_and_not_beyond(ce152_model):
    """[0, T/2] certified at every alpha (tight); [0, T] is refuted near the coil."""
    cert = certify(ce152_model, ROBUST, (0, 0.5 * T), [0.0, 0.5, 0.9, 1.0], dense=False, workers=1)
    assert cert.certified and cert.synthesis == "common"
    assert max(r.rho_upper for r in cert.results) < 0.94
    assert all(r.rho_upper - r.rho_lower < 0.02 for r in cert.results)
    far = certify(ce152_model, ROBUST, (0, T), [1.0], dense=False, workers=1)
    assert not far.certified and far.results[0].rho_lower >= 1.0


@pytest.mark.parametrize("net,max_ts", [
    (RandomDelay(0, 0.5 * T, 1), 0.15), (RandomDelay(0, 0.5 * T, 2), 0.15),
    (CyclicSchedule((0.1 * T, 0.3 * T, 0.5 * T)), 0.15),
    (CyclicSchedule((0.0, 0.5 * T)), 0.2)])       # measured 0.19 s
def test_tracks_delays_it_is_not_told(ce152_model, lib, net, max_ts):
    """Random, cyclic and alternating delays in [0, T/2], told only one sample late:
    measured worst overshoot 0.01 %, 0 %, 0 %; settling 0.14, 0.13, 0.14, 0.19 s (with r
    as a step: 0.3 %, 0 %, 2.9 %; 0.19, 0.22, 0.23, 0.32 s)."""
    ref = staircase()
    res = simulate(ce152_model, "robust", ref, ref.duration, net, library=lib)
    steps = step_metrics(res)
    assert len(steps) == 8 and not summary(res)["hit_stop"]
    for s in steps:
        assert s["overshoot"] <= 0.1 and s["settling"] <= max_ts and s["ss_error"] < 2e-4, s


def test_lost_acknowledgements_are_survived(ce152_model, lib):
    """Every fifth acknowledgement lost (the delay guessed as T/4): still tracks."""
    ref = staircase()
    res = simulate(ce152_model, "robust", ref, ref.duration, RandomDelay(0, 0.5 * T, 1),
                   library=lib, faults=Faults(ack_loss=0.2, seed=1))
    s = summary(res)
    assert not s["diverged"] and s["overshoot"] <= 10.0 and s["settling"] <= 0.3
