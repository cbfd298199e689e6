"""Entire functions behind the closed forms: every branch, no cancellation."""

import numpy as np
import pytest
import scipy.linalg as sl

from ncsgs.symbolic.numeric import SERIES_THRESHOLD, cosh_q, sinh_q, zoh_integral


def test_cosh_sinh_q_on_all_branches():
    t = 0.37
    for q in (4.0, -4.0):
        r = np.sqrt(abs(q)) * t
        assert cosh_q(q, t) == pytest.approx(np.cosh(r) if q > 0 else np.cos(r), rel=1e-15)
        ref = (np.sinh(r) if q > 0 else np.sin(r)) / np.sqrt(abs(q))
        assert sinh_q(q, t) == pytest.approx(ref, rel=1e-15)
    assert cosh_q(0.0, t) == 1.0 and sinh_q(0.0, t) == t


def test_continuity_through_q_zero():
    t = 0.01
    for q in (1e-300, 1e-20, 1e-10, -1e-10, -1e-20):
        # Taylor: S = t (1 + q t^2/6), C = 1 + q t^2/2
        assert sinh_q(q, t) == pytest.approx(t * (1 + q * t * t / 6), rel=1e-15)
        assert cosh_q(q, t) == pytest.approx(1 + q * t * t / 2, rel=1e-15)


@pytest.mark.parametrize("lam,a2", [(1.19, -2800.0), (2.0, 19.6), (2.0, 4.0), (0.5, 1e-9),
                                    (1.0, -1e-6), (0.0, 3.0)])
def test_zoh_integral_matches_expm(lam, a2):
    """I(t) is Gamma1(t)/b2: the (0, 2) entry of expm([[A, e2], [0, 0]] t)."""
    M = np.array([[0, 1, 0], [-a2, -2 * lam, 1], [0, 0, 0]])
    for t in (0.0, 1e-9, 1e-4, 0.003, 0.01):
        ref = sl.expm(M * t)[0, 2]
        got = zoh_integral(lam, a2, t)
        assert got == pytest.approx(ref, rel=1e-13, abs=0), (lam, a2, t)


def test_zoh_integral_branches_agree_at_threshold():
    lam, t = 1.19, 0.01
    a2 = -SERIES_THRESHOLD / t**2
    below, above = zoh_integral(lam, a2 * (1 - 1e-9), t), zoh_integral(lam, a2 * (1 + 1e-9), t)
    assert below == pytest.approx(above, rel=1e-12)
