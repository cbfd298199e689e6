"""Plant descriptions: equilibrium family and linearisation, symbolically."""

import numpy as np
import pytest
import sympy as sp

from ncsgs.errors import PlantError, UnknownPlantError
from ncsgs.symbolic.plant import Plant, alpha, u, x1, x2
from ncsgs.symbolic.plants import ce152, get_plant, pendulum


@pytest.mark.parametrize("make", [ce152, pendulum])
def test_equilibrium_solves_the_plant_exactly(make):
    P = make()
    xs, us = P.equilibrium
    assert sp.simplify(P.f.subs({x1: xs, x2: 0, u: us})) == 0
    assert sp.simplify(P.h.subs(x1, xs) - alpha) == 0


def test_ce152_linearisation_matches_thesis_6_6_exactly():
    lin = ce152().linearisation_numeric
    cc = sp.Rational("159.49206") * sp.Rational("8.26e-3")      # c1 x0 = 1.3174044156
    assert lin["a1"] == sp.Rational("0.02") / sp.Rational("0.0084")
    assert lin["c1"] == sp.Rational("159.49206")
    # (6.6): a2 = -3129.2342172 / (1.3174 - alpha), b2 = 84.86 / (1.3174 - alpha)
    assert float(sp.simplify(lin["a2"] * (cc - alpha))) == pytest.approx(-3129.2342172, rel=1e-12)
    assert float(sp.simplify(lin["b2"] * (cc - alpha))) == pytest.approx(84.8594545, rel=1e-8)
    assert float(cc) == pytest.approx(1.3174044156, rel=1e-12)


def test_ce152_feedforward_inside_actuator_range():
    P = ce152()
    us = sp.lambdify(alpha, P.equilibrium_numeric[1])
    assert us(0.0) == pytest.approx(0.304591572, rel=1e-8)
    assert 0 < us(1.0) < us(0.0) < P.u_range[1]


def test_ce152_uses_every_table_5_1_parameter():
    names = {p.name for p in ce152().parameters}
    assert names == {"D_k", "m_k", "T_d", "L", "g", "U_DAm", "R_c", "L_c", "R_s", "K_s", "K_am",
                     "I_am", "T_a", "k_i", "K_Fv", "k_DA", "u_0", "k_AD", "y_MU0", "k_x", "x_0",
                     "k_f", "k_c"}
    assert ce152().u_range[1] == float(ce152().parameter("U_DAm").exact
                                       / ce152().parameter("k_DA").exact)


def test_pendulum_crosses_all_three_psi_branches():
    P = pendulum()
    lin = P.linearisation_numeric
    q = sp.lambdify(alpha, (lin["a1"] / 2) ** 2 - lin["a2"])
    assert q(0.0) < 0 < q(P.alpha_range[1])            # psi imaginary, then real
    lo, hi = P.alpha_range
    root = sp.nsolve((lin["a1"] / 2) ** 2 - lin["a2"], alpha, (0.4, 0.495), solver="bisect")
    assert lo < float(root) < hi                         # psi = 0 inside the range


def test_unknown_plant_and_bad_plant_messages():
    with pytest.raises(UnknownPlantError, match="unknown plant 'nope'; known plants: ce152"):
        get_plant("nope")
    with pytest.raises(PlantError, match="unknown symbols"):
        Plant("bad", "", (), sp.Symbol("k") * u, x1, (0, 1), (0, 1))
    with pytest.raises(PlantError, match="alpha_range must be increasing"):
        Plant("bad", "", (), u, x1, (1, 0), (0, 1))


def test_derived_parameters_checked():
    mism = {n: rel for n, _, _, rel in ce152().derived_mismatch()}
    assert mism["L"] < 1e-12 and mism["k_c"] < 1e-5 and mism["k_i"] < 2e-4
    assert mism["T_a"] > 1.0        # ERRATA [T_a]
    assert np.isfinite(list(mism.values())).all()
