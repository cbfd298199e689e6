"""Delays beyond one sample: the model of a sample when commands may arrive up to d T late
(symbolic/long_delay.py), against the thesis's model and the arrivals simulated."""

import numpy as np
import pytest

from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic import discretise as dz
from ncsgs.symbolic import long_delay, verify
from ncsgs.symbolic.designs import TV
from ncsgs.symbolic.numeric import lambdify

T = 0.01


def test_one_sample_is_the_thesis_model(ce152_model):
    """d = 1: Gamma_0 = Gd0(tau), Gamma_1 = Gd1(tau) (4.11)-(4.12), and the augmented model
    with one past command is the time-varying design's (4.16)."""
    m = ce152_model
    ref = verify._Refs(m)
    A_f = lambdify([dz.a1, dz.a2, dz.b2, dz.c1, dz.T, *long_delay.boundary_symbols(1)],
                   long_delay.augmented(1)[0])
    for a in (0.0, 0.4, 1.0):
        for tau in (0.0, 1e-7, 0.3 * T, T):
            G = m.long_delay_inputs(a, [tau])
            Gd0, Gd1 = m.delay_input(a, tau)
            np.testing.assert_allclose(G, [Gd0, Gd1], rtol=1e-14, atol=0)
            A_tv = ref.augmented(TV, a, tau)[0]
            A = np.array(A_f(*(float(v) for v in m.linearisation(a)), T, tau), float)
            np.testing.assert_allclose(A, A_tv, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("d", [2, 3, 5])
def test_the_parts_sum_to_gamma_and_match_the_arrivals(ce152_model, d):
    m = ce152_model
    ref = verify._Refs(m)
    rng = np.random.default_rng(d)
    for a in (0.0, 0.7):
        Gam = m.zoh(a)[1]
        for taus in rng.uniform(0, d * T, (25, d)):
            G = m.long_delay_inputs(a, taus)
            assert G.shape == (d + 1, 2)
            np.testing.assert_allclose(G.sum(axis=0), Gam, rtol=1e-12)
            np.testing.assert_allclose(G, ref.long_delay(a, taus), rtol=1e-11, atol=1e-16)
            # Gamma_i = Gd0(e_i) - Gd0(e_{i-1}): affine in Gd0 at the boundaries
            e = np.r_[T, long_delay.boundaries(taus, T), 0.0]
            Gd0 = m.delay_input(a, e)[0]
            np.testing.assert_allclose(G, Gd0[1:] - Gd0[:-1], rtol=1e-9, atol=1e-12 * Gam[1])


def test_overtaken_commands_and_the_buffered_limit(ce152_model):
    m = ce152_model
    Gam = m.zoh(0.5)[1]
    # command k at 0.2T, command k-1 at -T + 1.5T = 0.5T: k-1 is overtaken (dropped), k-2 acts
    # until k arrives
    G = m.long_delay_inputs(0.5, [0.2 * T, 1.5 * T])
    assert np.all(G[1] == 0.0)
    np.testing.assert_allclose(G[[0, 2]], m.delay_input(0.5, 0.2 * T), rtol=1e-14)
    # every command 2T late (an NDC buffered to 2T): x+ = Phi x + Gamma u(k-2)
    G = m.long_delay_inputs(0.5, [2 * T, 2 * T])
    assert np.all(G[:2] == 0.0)
    np.testing.assert_allclose(G[2], Gam, rtol=1e-14)
    # command k arrives in the next sample; k-1 at 0.3T into this one, after k-2
    G = m.long_delay_inputs(0.5, [1.4 * T, 1.3 * T])
    assert np.all(G[0] == 0.0)
    np.testing.assert_allclose(G[1:], m.delay_input(0.5, 0.3 * T), rtol=1e-12)
    # ... and k-1 before the sample began: in force throughout
    G = m.long_delay_inputs(0.5, [1.4 * T, 0.3 * T])
    assert np.all(G[[0, 2]] == 0.0)
    np.testing.assert_allclose(G[1], Gam, rtol=1e-14)


def test_boundaries_and_bad_input():
    np.testing.assert_allclose(long_delay.boundaries([0.5 * T, 0.2 * T, 2.9 * T], T),
                               [0.5 * T, 0.0, 0.0], atol=1e-18)
    np.testing.assert_allclose(long_delay.boundaries([2.5 * T, 1.7 * T, 2.2 * T], T),
                               [T, 0.7 * T, 0.2 * T], rtol=1e-12)
    for taus, msg in (([], "taus must hold the d >= 1 newest delays"),
                      ([0.5 * T, 2.1 * T], r"taus must be in \[0, d T\] = \[0, 0.02\] for d = 2"),
                      ([np.nan], "taus must be in"), ([-1e-9], "taus must be in")):
        with pytest.raises(NcsgsValueError, match=msg):
            long_delay.boundaries(taus, T)
    for d in (0, 1.5, True):
        with pytest.raises(NcsgsValueError, match="d must be a whole number of samples >= 1"):
            long_delay.inputs(d)

