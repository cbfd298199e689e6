"""Closed forms of every registered design against independent numerics."""

import numpy as np
import pytest
import scipy.linalg as sl

from ncsgs.errors import ControllabilityError, DesignSpecError, UnknownDesignError
from ncsgs.linalg import acker, charpoly
from ncsgs.symbolic import designs
from ncsgs.symbolic.designs import CONTINUOUS, DIGITAL, NDC, TV
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import pendulum
from ncsgs.symbolic.spec import DesignSpec
from ncsgs.symbolic.thesis import printed_polynomials
from ncsgs.symbolic.verify import run


@pytest.mark.parametrize("which", ["ce152_model", "pendulum_model"])
def test_verify_passes_every_family(which, request):
    rows = run(request.getfixturevalue(which))
    failed = [(r.family, r.error) for r in rows if not r.ok]
    assert not failed
    families = " ".join(r.family for r in rows)
    for name in ("Phi", "Gamma", "Gd0", "Gd1", "transfer function", "augmented", "Tc", "To",
                 "state feedback", "observer gain", "delays up to d T", "d past commands"):
        assert name in families
    for d in designs.REGISTRY:          # a table design has no pole-placement rows
        assert sum(r.family.startswith(d.name + ":") for r in rows) == (7 if d.placed else 4)


def _expm_zoh(model, a, t):
    a1, a2, b2, _ = (float(v) for v in model.linearisation(a))
    M = np.zeros((3, 3)); M[0, 1] = 1; M[1, 0] = -a2; M[1, 1] = -a1; M[1, 2] = b2
    E = sl.expm(M * t)
    return E[:2, :2], E[:2, 2]


def test_zoh_and_delay_on_random_grid(ce152_model):
    m, T = ce152_model, ce152_model.spec.T
    rng = np.random.default_rng(1)
    for a, f in zip(rng.uniform(0, 1, 40), rng.uniform(0, 1, 40)):
        Phi, Gam = m.zoh(a)
        Pr, Gr = _expm_zoh(m, a, T)
        np.testing.assert_allclose(Phi, Pr, rtol=1e-13)
        np.testing.assert_allclose(Gam, Gr, rtol=1e-13)
        Gd0, Gd1 = m.delay_input(a, f * T)
        np.testing.assert_allclose(Gd0, _expm_zoh(m, a, T - f * T)[1], rtol=1e-12)
        np.testing.assert_allclose(Gd0 + Gd1, Gam, rtol=1e-12)


def test_delay_end_points(ce152_model):
    m, T = ce152_model, ce152_model.spec.T
    for a in (0.0, 0.5, 1.0):
        Phi, Gam = m.zoh(a)
        Gd0, Gd1 = m.delay_input(a, 0.0)
        np.testing.assert_array_equal(Gd1, 0.0)
        np.testing.assert_allclose(Gd0, Gam, rtol=1e-15)
        Gd0, Gd1 = m.delay_input(a, T)            # (4.17)
        np.testing.assert_array_equal(Gd0, 0.0)
        np.testing.assert_allclose(Gd1, Gam, rtol=1e-14)


def test_gd1_keeps_relative_accuracy_as_tau_goes_to_zero(ce152_model):
    m = ce152_model
    a1, a2, b2, _ = (float(v) for v in m.linearisation(0.3))
    Phi, _ = m.zoh(0.3)
    for tau in (1e-7, 1e-10, 1e-13):
        # Gd1 = Phi(T - tau) Gamma(tau), Gamma(tau) = b2 [tau^2/2, tau - a1 tau^2/2] + O(tau^3)
        _, Gd1 = m.delay_input(0.3, tau)
        Pr = _expm_zoh(m, 0.3, m.spec.T - tau)[0]
        ref = Pr @ (b2 * np.array([tau**2 / 2, tau - a1 * tau**2 / 2]))
        np.testing.assert_allclose(Gd1, ref, rtol=5e-6 * tau / 1e-7 + 1e-14)


def test_psi_zero_gives_finite_exact_values(pendulum_model):
    """At a1^2 = 4 a2 the formulas must not divide by psi."""
    m = pendulum_model
    import sympy as sp
    from ncsgs.symbolic.plant import alpha
    lin = m.plant.linearisation_numeric
    a_star = float(sp.nsolve((lin["a1"] / 2) ** 2 - lin["a2"], alpha, (0.4, 0.495), solver="bisect"))
    for a in (a_star, np.nextafter(a_star, 0), np.nextafter(a_star, 1)):
        Phi, Gam = m.zoh(a)
        Pr, Gr = _expm_zoh(m, a, m.spec.T)
        np.testing.assert_allclose(Phi, Pr, rtol=1e-13)
        np.testing.assert_allclose(Gam, Gr, rtol=1e-13)
        K, H = m.gains("tv", a, 0.4 * m.spec.T)
        assert np.isfinite(K).all() and np.isfinite(H).all()


@pytest.mark.parametrize("d", [DIGITAL, NDC], ids=lambda d: d.name)
def test_placed_eigenvalues(ce152_model, d):
    m = ce152_model
    st = d.structure
    for a in np.linspace(0, 1, 6):
        vals = [float(v) for v in m.entries(d, a)]
        sub = dict(zip(st.entries, vals))
        A = np.array(st.A.subs(sub), float)
        B = np.array(st.B.subs(sub), float).ravel()
        K, H = m.gains(d, a)
        want = d.feedback_poles(m.spec)
        if d is DIGITAL:   # distinct poles: eigenvalues are well conditioned
            got = np.linalg.eigvals(A - np.outer(B, K))
            np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-12)
        np.testing.assert_allclose(charpoly(A - np.outer(B, K)), np.real(np.poly(want))[1:],
                                   atol=1e-12)


def test_tv_gains_finite_limit_at_tau_zero(ce152_model):
    m, T = ce152_model, ce152_model.spec.T
    for a in (0.0, 0.4, 1.0):
        K0, H0 = m.gains(TV, a, 0.0)
        Ke, He = m.gains(TV, a, 1e-12 * T)
        assert np.isfinite(K0).all() and np.isfinite(H0).all()
        np.testing.assert_allclose(K0, Ke, rtol=1e-9, atol=1e-10)   # dK/dtau ~ 200 / s
        np.testing.assert_allclose(H0, He, rtol=1e-15)
        assert H0[2] == 0.0
        # The limit is the digital observer gain with the beta3 pair.
        Phi, _ = m.zoh(a)
        c1 = float(m.linearisation(a)[3])
        Hd = acker(Phi.T, [c1, 0.0], TV.observer_poles(m.spec)[:2])
        np.testing.assert_allclose(H0[:2], Hd, rtol=1e-12)
        # and K at tau = T is the NDC gain
        np.testing.assert_allclose(m.gains(TV, a, T)[0], m.gains(NDC, a)[0], rtol=1e-10)


def test_gains_match_python_control(ce152_model):
    control = pytest.importorskip("control")
    m = ce152_model
    a1, a2, b2, c1 = (float(v) for v in m.linearisation(0.6))
    A = np.array([[0, 1, 0], [-a2, -a1, 0], [c1, 0, 0]])
    B = np.array([[0], [b2], [0]])
    K, _ = m.gains(CONTINUOUS, 0.6)
    np.testing.assert_allclose(K, np.ravel(control.acker(A, B, CONTINUOUS.feedback_poles(m.spec))),
                               rtol=1e-10)
    sysd = control.c2d(control.ss(A[:2, :2], B[:2], [[c1, 0]], 0), m.spec.T, "zoh")
    Phi, Gam = m.zoh(0.6)
    np.testing.assert_allclose(sysd.A, Phi, rtol=1e-12)
    np.testing.assert_allclose(np.ravel(sysd.B), Gam, rtol=1e-12)


def test_design_spec_defaults_and_errors(tmp_path):
    s = DesignSpec()
    assert s.zeta == pytest.approx(0.6901067, rel=1e-6)
    assert s.omega_n == pytest.approx(57.96205, rel=1e-6)
    printed = printed_polynomials(s)
    for eq, poles in (("(3.13)", DIGITAL.feedback_poles(s)), ("(3.15)", DIGITAL.observer_poles(s)),
                      ("(4.35)", NDC.feedback_poles(s)), ("(4.38)", NDC.observer_poles(s))):
        np.testing.assert_allclose(printed[eq], np.real(np.poly(poles))[1:], rtol=1e-12, atol=1e-16)
    with pytest.raises(DesignSpecError, match=r"overshoot must be in \(0, 1\), got 1.5"):
        DesignSpec(overshoot=1.5)
    with pytest.raises(DesignSpecError, match=r"T must be in \(0, inf\]"):
        DesignSpec(T=0)
    with pytest.raises(DesignSpecError, match="beta4 must be"):
        DesignSpec(beta4=float("nan"))
    with pytest.raises(DesignSpecError, match="omega_d . T = .* must be < pi"):
        DesignSpec(T=0.1)
    with pytest.raises(DesignSpecError, match="unknown design parameter"):
        DesignSpec().replace(gain=3)
    f = tmp_path / "d.toml"
    f.write_text("[design]\nT = 0.005\nbeta1 = 8\n")
    assert DesignSpec.from_toml(f) == DesignSpec(T=0.005, beta1=8)
    f.write_text("T = [")
    with pytest.raises(DesignSpecError, match="not valid TOML"):
        DesignSpec.from_toml(f)


@pytest.mark.slow          # every family of the pendulum verified again
def test_other_design_is_placed_too():
    m = Model(pendulum(), DesignSpec(T=0.005, settling_time=0.3, beta1=6, beta2=8))
    assert all(r.ok for r in run(m))


def test_registry_lookup_and_sizes():
    assert designs.get("tv") is TV and designs.get(TV) is TV
    assert designs.names(step_only=True) == ("digital", "ndc", "tv", "robust")
    assert [(d.nk, d.nh) for d in designs.REGISTRY] == [(3, 2), (3, 2), (4, 3), (4, 3), (4, 2)]
    with pytest.raises(UnknownDesignError, match="design must be one of continuous, digital"):
        designs.get("pid")


def test_acker_refuses_an_uncontrollable_pair():
    A = np.diag([0.5, 0.7])
    with pytest.raises(ControllabilityError, match="not controllable"):
        acker(A, [1.0, 0.0], [0.1, 0.2])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A - np.outer([1, 1], acker(A, [1, 1], [0.1, 0.2])))),
                               [0.1, 0.2], atol=1e-12)
