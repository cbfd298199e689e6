"""Beyond one sample: the state feedback for commands up to d T late (synthesis/long_delay.py)
and what it is proved to do (certify/long_delay.py), against the model of symbolic/long_delay.py
and the loop simulated with the delays."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import nnls

from ncsgs.errors import CertifyError, NcsgsValueError
from ncsgs.symbolic import discretise as dz
from ncsgs.symbolic import long_delay as model_2T
from ncsgs.symbolic.numeric import lambdify
from ncsgs.synthesis import long_delay as ld
from ncsgs.synthesis.problem import node
from ncsgs.certify import check, long_delay as cl

T = 0.01


def mode_of(modes, edges, tau, tau_prev):
    """The index of the mode a pair of delays is in (the first cell that holds each; beyond
    2T a mode is the cell of tau alone)."""
    cell = lambda t: min(int(np.searchsorted(edges, t, side="right")) - 1, len(edges) - 2)
    before = -1 if tau_prev < T or edges[-1] > 2 * T else cell(tau_prev)
    return next(n for n, m in enumerate(modes) if m.cell == cell(tau) and m.before == before)


@pytest.mark.parametrize("d, cells", [(2, 6), (3, 3)])
def test_the_modes_hold_the_model_and_its_successors(ce152_model, d, cells):
    """For delays in [0, d T], the augmented model at the exact Gd0 of its boundaries equals
    symbolic/long_delay.py's (A, B) and lies in its mode's vertex hull (barycentric weights
    by non-negative least squares), and the next sample's mode is among the mode's
    successors (d = 2: the modes of the two newest delays; d = 3: of tau_k alone)."""
    m = ce152_model
    A_f = lambdify([dz.a1, dz.a2, dz.b2, dz.c1, dz.T, *model_2T.boundary_symbols(d)],
                   list(model_2T.augmented(d)))
    rng = np.random.default_rng(5)
    for a in (0.0, 0.6):
        nd = node(m, a)
        edges = np.linspace(0, d * T, cells + 1)
        modes = ld.modes(nd, T, edges)
        assert len(modes) == (cells * (1 + cells // 2) if d == 2 else cells)
        taus = rng.uniform(0, d * T, 60)
        taus[::7] = d * T                         # the ends and the pattern (dT, 0)
        taus[1::7] = 0.0
        for k in range(d - 1, len(taus) - 1):
            e = model_2T.boundaries(taus[k - d + 1:k + 1][::-1], T)
            A, B = ld.plant_matrices(nd, [m.delay_input(a, t)[0] for t in e])
            A_s, B_s = (np.array(M, float) for M in
                        A_f(*(float(v) for v in m.linearisation(a)), T, *e))
            np.testing.assert_allclose(A, A_s, rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(B, B_s.ravel(), rtol=1e-9, atol=1e-10)
            i = mode_of(modes, edges, taus[k], taus[k - 1])
            assert mode_of(modes, edges, taus[k + 1], taus[k]) in modes[i].successors
            V = np.array([np.r_[Av.ravel(), Bv] for Av, Bv in modes[i].vertices])
            target = np.r_[A.ravel(), B]
            if len(V) == 1:
                np.testing.assert_allclose(V[0], target, atol=1e-10)
                continue
            w, res = nnls(np.vstack([V.T, np.ones(len(V))]), np.r_[target, 1.0])
            assert res < 1e-9, (k, res)


def test_bad_edges_and_gains_are_refused(ce152_model):
    nd = node(ce152_model, 0.5)
    with pytest.raises(NcsgsValueError, match="edges must lie in"):
        ld.modes(nd, T, [0.0, 6 * T])
    with pytest.raises(NcsgsValueError, match="increasing"):
        ld.modes(nd, T, [0.0, 0.0])
    with pytest.raises(NcsgsValueError, match="gains must be one of"):
        ld.gain_groups(ld.modes(nd, T, [0.0, T, 2 * T]), "told")
    with pytest.raises(CertifyError, match=r"delay_max must be in \(T, 5T\]"):
        cl.beyond_T(ce152_model, "tv", [0.5], delay_max=T)
    with pytest.raises(CertifyError, match="does not schedule on the delay"):
        cl.beyond_T(ce152_model, "digital", [0.5])
    with pytest.raises(CertifyError, match="generated with --delay-max 2T"):
        cl.beyond_T(ce152_model, "ndc", [0.5])


def test_constrained_successors_prove_no_less():
    """check.proved with the successors listed bounds a subset of the products it bounds
    with every successor: never a larger rate."""
    rng = np.random.default_rng(1)
    P = [np.eye(3) * s for s in (1.0, 2.0)]
    cells = [[0.3 * rng.standard_normal((3, 3))] for _ in range(2)]
    E = [np.zeros((3, 3))] * 2
    assert check.proved(P, cells, E, successors=[[0], [1]]) <= check.proved(P, cells, E)


def simulate(m, a, gains, taus, x0):
    """|xi_k| of the exact linear loop (symbolic/long_delay.py's split of the d newest
    delays, the mode's gain) from sample d - 1 on."""
    nd = node(m, a)
    d = len(x0) - 3
    xi = np.asarray(x0, float)
    out = [np.linalg.norm(xi)]
    for k in range(d - 1, len(taus)):
        i = mode_of(gains.modes, gains.edges, taus[k], taus[k - 1])
        u = -gains.L[i] @ xi
        G = m.long_delay_inputs(a, taus[k - d + 1:k + 1][::-1])
        x = nd.Phi @ xi[:2] + G[0] * u + sum(G[j] * xi[1 + j] for j in range(1, d + 1))
        xi = np.r_[x, u, xi[2:2 + d - 1], xi[-1] + nd.c1 * xi[0]]
        out.append(np.linalg.norm(xi))
    return np.array(out)


@pytest.mark.slow
def test_tv_feedback_on_two_samples_is_proved_and_decays(ce152_model):
    """At alpha = 0 the tv's feedback on [0, 2T] (4 cells) is proved outside the solver at a
    rate within 0.02 of the one it was solved for, and the exact loop decays under a random
    sequence and the adversary's (2T, 0) pattern (every other command overtaken and dropped)
    at about that rate."""
    m = ce152_model
    a = 0.0
    nd = node(m, a)
    g = ld.synthesise(nd, T, np.linspace(0, 2 * T, 5), "mode",
                      floor=float(np.exp(-m.spec.sigma * T)))
    assert g is not None and g.rho < 1
    rho = cl.proved_decay(nd, T, g)
    assert rho < 1 and rho <= g.rho + 0.02, (rho, g.rho)
    n = 300
    rng = np.random.default_rng(0)
    for taus in (rng.uniform(0, 2 * T, n), np.tile([2 * T, 0.0], n // 2),
                 np.tile([2 * T, 1.5 * T, 0.2 * T], n // 3)):
        norms = simulate(m, a, g, taus, [1e-3, 0.0, 0.1, -0.1, 0.0])
        assert norms[-1] < norms[0] * 1e-3, norms[-1] / norms[0]
        # no faster than proved would allow would be wrong; no slower than rho with the
        # Lyapunov function's condition (<= KAPPA) as the constant
        k = np.arange(len(norms))
        assert np.all(norms <= norms[0] * np.sqrt(ld.KAPPA) * rho ** k * 1.0001)


@pytest.mark.slow
def test_certify_beyond_T_says_the_C_is_not_certified_and_what_the_physics_is(tmp_path):
    """``ncsgs certify --tau 0:1.1T`` for robust exits 1 (its generated C refuses delays beyond
    T) and prints what the state feedback is proved to do there; a bad --delay-max exits 2.
    (tv's and the NDC's own C take them: ``generated with --delay-max``.)"""
    r = subprocess.run([sys.executable, "-m", "ncsgs.cli", "certify", "--controller", "robust",
                        "--tau", "0:1.1T", "--alpha-grid", "1", "--cells", "3",
                        "--json", str(tmp_path / "b.json")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stderr
    assert "takes delays up to T" in r.stdout and "rho" in r.stdout
    import json
    data = json.loads((tmp_path / "b.json").read_text())
    assert data["generated_c"] is False and data["alpha"] == [0.5]
    assert data["tau_max"][0] in (None, pytest.approx(0.011))
    r = subprocess.run([sys.executable, "-m", "ncsgs.cli", "certify", "--controller", "tv",
                        "--largest-range", "--delay-max", "6T"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "delay_max must be in (0, 0.05]" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "ncsgs.cli", "certify", "--controller", "tv",
                        "--tau", "0:1.1T"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "generated with --delay-max 2T" in r.stderr, r.stderr


@pytest.mark.slow
def test_a_slow_plant_is_proved_three_samples_late():
    """The DC-motor arm (examples/plants) on [0, 3T] with one mode and one Lyapunov matrix:
    proved below 1, and the exact loop with three past commands decays under random delays
    and under (3T, 0, 1.5T) (commands overtaken)."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import get_plant
    from helpers import ROOT
    m = Model(get_plant(str(ROOT / "examples" / "plants" / "dc_motor_arm.toml")))
    T_ = m.spec.T
    nd = node(m, 0.5)
    g = ld.synthesise(nd, T_, [0.0, 3 * T_], "mode", floor=float(np.exp(-m.spec.sigma * T_)))
    assert g is not None and g.L.shape == (1, 6)
    rho = cl.proved_decay(nd, T_, g)
    assert rho < 1, rho
    rng = np.random.default_rng(3)
    for taus in (rng.uniform(0, 3 * T_, 1500), np.tile([3 * T_, 0.0, 1.5 * T_], 500)):
        norms = simulate(m, 0.5, g, taus, [0.05, 0.0, 0.5, -0.5, 0.2, 0.0])
        assert norms[-1] < norms[0] * 1e-2, norms[-1] / norms[0]


def test_behind_a_hold_the_robust_kind_is_limited_near_the_coil(ce152_model):
    """What a robust C beyond T could at best be: the node holds every command one sample
    (command j lands at (j + 1) T + sigma_j) and one gain acts on x(kT) and both commands in
    flight.  The plant's matrices (u(k - 1) lands at sigma after u(k - 2)) lie in their held
    mode's vertex hull, any mode may follow any, and the common gain is proved at alpha = 0.5
    on sigma in [0, T/2] but at alpha = 1 only on [0, T/4]: on [0, T/2] no gain of its kind
    exists there (README, "Not done yet")."""
    m = ce152_model
    edges = lambda hi: np.linspace(0.0, hi, 5)
    nd = node(m, 1.0)
    Phi, Gam = m.zoh(1.0)
    modes = ld.held_modes(nd, T, 1, edges(T / 2))
    for s in np.random.default_rng(3).uniform(0, T / 2, 12):
        G0 = m.delay_input(1.0, s)[0]
        A, B = ld.plant_matrices(nd, [np.zeros(2), G0])
        np.testing.assert_allclose(A[:2, :2], Phi, rtol=1e-11)
        np.testing.assert_allclose(A[:2, 2], G0, rtol=1e-11)             # u(k - 1) from sigma
        np.testing.assert_allclose(A[:2, 3], Gam - G0, rtol=1e-9, atol=1e-12)  # u(k - 2) before
        assert B[2] == 1.0 and not np.any(B[:2])
        V = np.array([np.r_[Av.ravel(), Bv] for Av, Bv in modes[int(s // (T / 8))].vertices])
        _, res = nnls(np.vstack([V.T, np.ones(len(V))]), np.r_[A.ravel(), B, 1.0])
        assert res < 1e-9
    assert all(set(mo.successors) == set(range(4)) for mo in modes)
    with pytest.raises(NcsgsValueError, match="hold must be"):
        ld.held_modes(nd, T, 0, edges(T / 2))
    with pytest.raises(NcsgsValueError, match="beyond the hold lies in"):
        ld.held_modes(nd, T, 1, edges(1.5 * T))
    proved, floor = {}, float(np.exp(-m.spec.sigma * T))
    for a, hi in ((0.5, T / 2), (1.0, T / 4)):
        g = ld.synthesise(node(m, a), T, edges(hi), "common", floor=floor, hold=1)
        assert g is not None and g.L.shape == (4, 5) and np.all(g.L == g.L[0])
        proved[a] = cl.proved_decay(node(m, a), T, g)
    assert proved[0.5] < 0.95 and proved[1.0] < 1.0, proved
    assert ld.synthesise(nd, T, edges(T / 2), "common", floor=floor, hold=1) is None
    with pytest.raises(NcsgsValueError, match="floor must be in"):
        ld.synthesise(nd, T, edges(T / 4), "common", floor=0.0, hold=1)


def test_behind_a_hold_the_robust_gain_is_a_held_step_with_a_guess(ce152_model):
    """The common gain of the held modes (on x(kT), u(k-1), u(k-2), x_a) is exactly the tv's
    held step (predict x((k+1)T), a gain of d = 1 on it) with the command of the sample ahead
    assumed to land at a guess near the middle of its cells (0.117 T ... 0.121 T over the
    range).  One guess T/8 for every alpha: still proved at alpha = 0.5, not near the coil.
    So a robust C beyond T needs the guess in its gain table, not a new law."""
    import dataclasses
    m = ce152_model
    floor = float(np.exp(-m.spec.sigma * T))
    proved = {}
    for a in (0.5, 1.0):
        nd = node(m, a)
        g = ld.synthesise(nd, T, np.linspace(0.0, T / 4, 5), "common", floor=floor, hold=1)
        guess, K = ld.guess_form(nd, T, g.L[0])
        assert 0.115 * T < guess < 0.122 * T, guess / T
        Phi, Gam = m.zoh(a)
        G0 = m.delay_input(a, guess)[0]
        Kx, Kd, Ka = K[:2], K[2], K[3]
        rebuilt = np.r_[Kx @ Phi + Ka * nd.c1 * np.r_[1.0, 0.0], Kx @ G0 + Kd, Kx @ (Gam - G0), Ka]
        np.testing.assert_allclose(rebuilt, g.L[0], rtol=1e-9)
        # one guess T/8 with the same Kx and Ka (Kd refitted to keep u(k-1)'s entry): only
        # the entry of u(k-2) moves
        fixed = np.r_[g.L[0][:3], Kx @ (Gam - m.delay_input(a, T / 8)[0]), Ka]
        proved[a] = cl.proved_decay(nd, T, dataclasses.replace(g, L=np.tile(fixed, (4, 1))))
    assert proved[0.5] < 0.85 and proved[1.0] == np.inf, proved
    with pytest.raises(NcsgsValueError, match="5 entries"):
        ld.guess_form(node(m, 0.5), T, np.ones(4))
    with pytest.raises(NcsgsValueError, match="out of reach"):
        ld.guess_form(node(m, 0.5), T, np.r_[g.L[0][:3], 50.0, g.L[0][4]])
