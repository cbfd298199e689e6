"""The thesis checked: its printed numbers and printed closed forms.

``printed_numbers(model)`` recomputes every number the thesis prints for
CE152 (chapters 5-6) from the derived closed forms.  A number *agrees* when
|computed - printed| <= max(one unit of its last printed digit,
2e-4 |printed|); the 2e-4 allows for the thesis's own rounding of
intermediate values to 4-5 digits (zeta = 0.6901, 1.3174, lambda = 1.1905).

``printed_formulas(model)`` transcribes the thesis's closed forms *as
printed* and evaluates them against the derived ones at alpha = 0.2,
tau = 0.3 T.  Every row with ``erratum`` set is expected to disagree and is
explained in ERRATA.md under that key; the tests hold both directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ncsgs.linalg import charpoly, zoh_block

from .designs import CONTINUOUS, DIGITAL, NDC, TV
from .model import Model

ALPHA, TAU_FRACTION = 0.2, 0.3


@dataclass
class Printed:
    equation: str
    quantity: str
    printed: float
    computed: float
    erratum: str = ""

    @property
    def tolerance(self) -> float:
        digits = repr(abs(self.printed)).lower()
        if "e" in digits:
            mant, exp = digits.split("e")
            dec = len(mant.split(".")[1]) if "." in mant else 0
            unit = 10.0 ** (int(exp) - dec)
        else:
            unit = 10.0 ** -(len(digits.split(".")[1]) if "." in digits else 0)
        return max(unit, 2e-4 * abs(self.printed))

    @property
    def agrees(self) -> bool:
        return abs(self.computed - self.printed) <= self.tolerance


@dataclass
class Formula:
    equation: str
    quantity: str
    printed: np.ndarray
    derived: np.ndarray
    erratum: str = ""

    @property
    def error(self) -> float:
        p, d = np.atleast_1d(self.printed).astype(float), np.atleast_1d(self.derived).astype(float)
        if p.shape != d.shape:
            return math.inf
        return float(np.max(np.abs(p - d)) / max(float(np.max(np.abs(d))), 1e-300))

    @property
    def agrees(self) -> bool:
        return self.error <= 1e-9


def _coefficients(poles) -> list:
    """Monic polynomial coefficients [c1, c2, ...] with the given roots."""
    return [float(c) for c in np.real(np.poly(poles))[1:]]


def printed_polynomials(spec) -> dict:
    """The desired polynomials' coefficients from the thesis's closed forms.

    (3.13) digital, (3.15) digital observer, (4.35) NDC, (4.38) NDC observer,
    with the error of (4.38) (sign of P3) corrected; ``printed_formulas``
    compares them with the coefficients of the designs' poles.
    """
    z, wd, T = spec.zeta, spec.omega_d, spec.T
    b0, b1, b2, b3, b4 = spec.beta0, spec.beta1, spec.beta2, spec.beta3, spec.beta4
    sg = spec.sigma
    e = lambda k: math.exp(-k * sg * T)  # noqa: E731
    c = math.cos(wd * T)
    c3 = math.cos(b3 * wd * T)
    return {
        "(3.13)": [-e(1) * (e(b1 - 1) + 2 * c), e(2) * (1 + 2 * e(b1 - 1) * c), -e(b1 + 2)],
        "(3.15)": [-2 * e(b0) * math.cos(b0 * wd * T), e(2 * b0)],
        "(4.35)": [-(2 * e(1) * c + e(b1) + e(b2)),
                   e(b1 + b2) + e(2) + 2 * (e(b1 + 1) + e(b2 + 1)) * c,
                   -(e(b1 + 2) + e(b2 + 2)) - 2 * e(b1 + b2 + 1) * c,
                   e(b1 + b2 + 2)],
        "(4.38)": [-(2 * e(b3) * c3 + e(b4)), 2 * e(b3 + b4) * c3 + e(2 * b3), -e(2 * b3 + b4)],
    }


def _ce152_constants(model):
    """c1 x0 (the singular alpha) and friends, computed from Table 5.1."""
    a1, a2, b2, c1 = (float(v) for v in model.linearisation(ALPHA))
    x0 = float(model.plant.parameter("x_0").exact)
    cc = c1 * x0                         # 1.3174: alpha at the coil
    return a1, a2, b2, c1, cc


def printed_numbers(model: Model) -> list:
    """Every number the thesis prints for CE152, recomputed (see module doc)."""
    s, P = model.spec, []
    a1, a2, b2, c1, cc = _ce152_constants(model)
    a = ALPHA
    A2, B2 = -a2 * (cc - a), b2 * (cc - a)        # a2 = -A2/(cc - alpha), b2 = B2/(cc - alpha)
    add = lambda eq, q, p, c, e="": P.append(Printed(eq, q, p, c, e))  # noqa: E731

    # Table 5.1 derived parameters
    for name, printed, computed, _ in model.plant.derived_mismatch():
        add("Table 5.1", name, printed, computed, "T_a" if name == "T_a" else "")
    # (5.17) and (6.3)/(6.6)
    g = float(model.plant.parameter("g").exact)
    x0 = float(model.plant.parameter("x_0").exact)
    add("(5.17)", "2 g", 19.62, 2 * g)
    add("(5.17)", "x0", 0.00826, x0)
    add("(5.17)", "a1 = K_Fv/m_k", 2.381, a1)
    add("(5.17)", "b2 (x0 - x1ss)", 0.53206, B2 / c1)
    add("(5.17)", "c1 = k_x k_AD", 159.49206, c1)
    add("(6.3)", "-a2 (c1 x0 - alpha)", 3129.234217, A2)
    add("(6.3)", "c1 x0 (singular alpha)", 1.3174, cc)
    add("(6.3)", "b2 (c1 x0 - alpha)", 84.86, B2)
    add("(6.6)", "sign of a2 (negative: unstable)", -1.0, math.copysign(1.0, a2))
    # (6.4) feed-forward
    xs, us = (float(v) for v in model.equilibrium(a))
    add("(6.4)", "u_ss / (x1ss - x0)", 368.755, us / (xs - x0), "6.4")
    # (6.8) design
    add("(6.8)", "zeta", 0.6901, s.zeta)
    add("(6.8)", "omega_n = 4/(zeta ts)", 57.862, s.omega_n, "6.8")
    for i, (p, c) in enumerate(zip((480, 35360, 1343865.854), _coefficients(CONTINUOUS.feedback_poles(s)))):
        add("(6.11)", f"P(s) coefficient d{i + 1}", p, c)
    for i, (p, c) in enumerate(zip((800, 335970), _coefficients(CONTINUOUS.observer_poles(s)))):
        add("(6.12)", f"Po(s) coefficient {i + 1}", p, c)
    # (6.16) continuous gains: k = slope (offset - alpha)
    K, H = model.gains(CONTINUOUS, a)
    K1 = model.gains(CONTINUOUS, a + 0.1)[0]
    slope = (K - K1) / 0.1
    add("(6.16)", "kz1 slope", 416.6856, slope[0])
    add("(6.16)", "kz1 zero (1.4059)", 1.4059, a + K[0] / slope[0])
    add("(6.16)", "kz2 slope", 5.62836, slope[1])
    add("(6.16)", "ksigma slope", 99.2927, slope[2])
    add("(6.19)", "hz1", 5.0010, H[0])
    add("(6.20)", "hz2 constant part", 2094.6, H[1] - 2 * g / (cc - a))
    add("(6.20)", "hz2 pole residue 19.62", 19.62, (H[1] - model.gains(CONTINUOUS, a + 0.1)[1][1])
        / (1 / (cc - a) - 1 / (cc - a - 0.1)))
    # (6.24)-(6.25) ZOH model
    lam, psi = a1 / 2, math.sqrt(a1**2 / 4 - a2)
    E = math.exp(-lam * s.T)
    add("(6.24)", "lambda", 1.1905, lam)
    add("(6.24)", "psi(0.2) = sqrt((3131.10 - 1.41729 a)/(1.3174 - a))", 52.93275, psi)
    add("(6.25)", "e^{-lambda T}", 0.98816558, E)
    add("(6.25)", "Phi21 (c1x0 - a) psi / sinh", 3092.201558, A2 * E)
    add("(6.25)", "Gamma1 / (1 - Phi11) = b2/a2", 0.027, b2 / a2, "6.25")
    add("(6.25)", "Gamma2 (c1x0 - a) psi / sinh", 83.85573147, B2 * E)
    # (6.26)/(6.27) transfer function at alpha = 0.2
    Phi, Gam = model.zoh(a)
    tf = [c1 * Gam[0], c1 * (Phi[0, 1] * Gam[1] - Phi[1, 1] * Gam[0]),
          -(Phi[0, 0] + Phi[1, 1]), np.linalg.det(Phi)]
    for q, p, c in zip(("b1", "b0", "a1", "a0"), (0.615, 0.6102, -2.26, 0.9765), tf):
        add("(6.26)-(6.27)", f"TF at alpha=0.2, {q}", p, c)
    # (6.31)-(6.32) CCF parameters of the digital augmented model
    add("(6.31)", "Phibar1 = -(2E cosh + 1): coefficient of cosh", 1.97633, -2 * E, "6.31")
    add("(6.31)", "Phibar2 constant e^{-2 lambda T}", 0.9764712, E * E)
    k = c1 * b2 / a2
    add("(6.32)", "cbar1 / (1 - Phi11) = c1 b2/a2", 4.3063, k, "6.32")
    add("(6.32)", "cbar2: coefficient of sinh/psi", 10.1781, k * a1 * E, "6.32")
    add("(6.32)", "cbar3 constant", -4.2234, -k * E * E, "6.32")
    # (6.34)-(6.42) digital design
    for i, (p, c) in enumerate(zip((-1.2427, 0.4718, -0.0082), _coefficients(DIGITAL.feedback_poles(s)))):
        add("(6.34)", f"P(z) coefficient d{i + 1}", p, c)
    d = _coefficients(DIGITAL.feedback_poles(s))
    add("(6.36)", "Lx2 constant d2 - E^2", -0.5047, d[1] - E * E)
    add("(6.36)", "Lx3 = d3 + E^2", 0.9682, d[2] + E * E)
    for i, (p, c) in enumerate(zip((0.0181, 0.0003), _coefficients(DIGITAL.observer_poles(s)))):
        add("(6.37)", f"P(z) observer coefficient {i + 1}", p, c)
    po = _coefficients(DIGITAL.observer_poles(s))
    add("(6.40)", "hx2 = P2 - E^2", -0.9761, po[1] - E * E)
    add("(6.41)", "1/c1", 0.0063, 1 / c1)
    add("(6.42)", "Hz1: coefficient of cosh (2E/c1)", 0.0124, 2 * E / c1)
    add("(6.42)", "Hz1 constant P1/c1", 1.1363e-4, po[0] / c1)
    add("(6.42)", "second OCF component hx2/c1", -0.9761, (po[1] - E * E) / c1, "6.42")
    return P


def printed_formulas(model: Model) -> list:
    """The thesis's closed forms as printed vs the derived ones (see module doc)."""
    a, T = ALPHA, model.spec.T
    tau = TAU_FRACTION * T
    a1, a2, b2, c1, _ = _ce152_constants(model)
    s = model.spec
    lam, psi = a1 / 2, math.sqrt(a1**2 / 4 - a2)
    E = math.exp(-lam * T)
    Phi, Gam = model.zoh(a)
    (P11, P12), (P21, P22) = Phi
    G1, G2 = Gam
    tr, det = P11 + P22, P11 * P22 - P12 * P21
    F = []
    add = lambda eq, q, p, d, e="": F.append(Formula(eq, q, np.asarray(p, float),  # noqa: E731
                                                     np.asarray(d, float), e))
    z, wn, b1 = s.zeta, s.omega_n, s.beta1
    add("(2.44)", "d1, d2, d3 of P(s)", [b1 + 2, 1 + 2 * b1 * z**2, b1 * z * wn**3],
        _coefficients(CONTINUOUS.feedback_poles(s)), "2.44")
    add("(2.43)", "P(s) expanded", [(b1 + 2) * z * wn, (1 + 2 * b1 * z**2) * wn**2, b1 * z * wn**3],
        _coefficients(CONTINUOUS.feedback_poles(s)))
    printed = printed_polynomials(s)
    for eq, what, poles in (("(3.13)", DIGITAL.name, DIGITAL.feedback_poles(s)),
                            ("(4.35)", NDC.name, NDC.feedback_poles(s)),
                            ("(3.15)", f"{DIGITAL.name}_observer", DIGITAL.observer_poles(s))):
        add(eq, f"{what} polynomial coefficients", printed[eq], _coefficients(poles))
    p_ndc = printed["(4.38)"]
    add("(4.38)", "NDC observer polynomial, P3 printed as +e^{-(2b3+b4) zeta wn T}",
        p_ndc[:2] + [-p_ndc[2]], _coefficients(NDC.observer_poles(s)), "4.38")
    # (2.23)/(2.38): observer written x^' = A x^ + B u - H (y - y^)
    A = np.array([[0, 1], [-a2, -a1]])
    Kc, Hc = model.gains(CONTINUOUS, a)
    add("(2.23), (2.38)", "max Re eig of the observer error matrix (A + H C as printed, A - H C)",
        [np.max(np.linalg.eigvals(A + np.outer(Hc, [c1, 0])).real)],
        [np.max(np.linalg.eigvals(A - np.outer(Hc, [c1, 0])).real)], "2.38")
    # (3.10) numerator as printed (cosh(psi), no e^{-lambda T})
    kk = c1 * b2 / a2
    num_printed = [kk * (1 - math.cosh(psi) - lam / psi * math.sinh(psi)),
                   kk * (math.exp(-2 * lam * T) - math.cosh(psi) + lam / psi * math.sinh(psi))]
    num_true = [c1 * G1, c1 * (P12 * G2 - P22 * G1)]
    add("(3.10), (3.46)", "TF numerator coefficients", num_printed, num_true, "3.10")
    add("(3.8)", "Phi entries", [E * (math.cosh(psi * T) + lam / psi * math.sinh(psi * T)),
                                 E * math.sinh(psi * T) / psi, -a2 * E * math.sinh(psi * T) / psi,
                                 E * (math.cosh(psi * T) - lam / psi * math.sinh(psi * T))],
        Phi.ravel())
    add("(3.9)", "Gamma entries", [b2 / a2 * (1 - P11), b2 * P12], Gam)
    # (3.29)/(3.30) digital augmented TF: numerator printed as cbar2 z^2 + cbar3 z + cbar1
    cb1, cb2, cb3 = c1 * G1, kk * (a1 * P12 + det - 1), kk * (-det + P22)
    true_num = np.polymul([c1 * G1, c1 * (P12 * G2 - P22 * G1)], [1, -1])
    add("(3.30)", "cbar1, cbar2, cbar3 as z^2, z, 1 coefficients", [cb1, cb2, cb3], true_num)
    add("(3.29)", "numerator as printed: cbar2 z^2 + cbar3 z + cbar1", [cb2, cb3, cb1], true_num,
        "3.29")
    dd = DIGITAL.structure
    vals = model.entries(DIGITAL, a)
    sub = dict(zip(dd.entries, [float(v) for v in vals]))
    Tc = np.array(dd.feedback.Tc.subs(sub), float)
    Tc_printed = np.array([[G1, cb2, cb3], [G2, c1, c1], [0, cb1, -cb3]])
    add("(3.34)", "Tc of the digital design", Tc_printed, Tc, "3.34")
    den = G2 * (3 * cb1 * cb3 + cb2 * cb3 - cb1**2)
    Tci_printed = np.array([[c1 * G2 * (2 * cb3 - cb1), cb3 * (cb1 + cb2), G2 * (cb3 - cb1)],
                            [c1 * G2 * cb3, -c1 * G1 * cb3, G2 * (cb3 - cb1)],
                            [c1 * G2 * cb2, -c1 * G1 * cb1, G2 * (cb3 - cb1)]]) / den
    add("(3.35)", "Tc^-1 of the digital design", Tci_printed, np.linalg.inv(Tc), "3.35")
    # (3.48) To and (3.54)/(3.65) H of the digital observer
    To = np.array(dd.observer.To.subs(sub), float)
    add("(3.48)", "To of the digital observer", np.array([[P12, 0], [P22, 1]]) / (c1 * P12), To)
    Kd, Hd = model.gains(DIGITAL, a)
    po = _coefficients(DIGITAL.observer_poles(s))
    hx = [po[0] + tr, po[1] - det]
    add("(3.65)", "digital observer gain", [hx[0] / c1, (hx[1] + P22 * hx[0]) / (c1 * P12)], Hd)
    # (4.12) Gd1 second entry printed with + instead of -
    Gd0, Gd1 = model.delay_input(a, tau)
    PhiR = zoh_block(a1, a2, b2, T - tau)[0].ravel()
    add("(4.11)", "Gd0 = b2 [(1 - Phi11(T-tau))/a2, Phi12(T-tau)]",
        [b2 * (1 - PhiR[0]) / a2, b2 * PhiR[1]], Gd0)
    add("(4.12)", "Gd1 = b2 [(Phi11(T-tau) - Phi11(T))/a2, Phi12(T) + Phi12(T-tau)]",
        [b2 * (PhiR[0] - P11) / a2, b2 * (P12 + PhiR[1])], Gd1, "4.12")
    # (4.15)/(4.16)/(4.20)/(4.23)/(4.63): x_a row printed [C 0 0]: no integrator
    Aint = np.zeros((4, 4)); Aint[:2, :2] = Phi; Aint[:2, 2] = Gam; Aint[3, 0] = c1
    add("(4.16), (4.23)", "char. polynomial of the augmented NDC model",
        charpoly(Aint), np.r_[-(tr + 1), tr + det, -det, 0.0], "4.16")
    # (4.40): z coefficient printed with a minus sign
    add("(4.40)-(4.41)", "NDC TF numerator (z^2, z, 1)", [cb1, -cb2, cb3], true_num, "4.40")
    # (4.45) Tc of the NDC design
    dn = NDC.structure
    subn = dict(zip(dn.entries, [float(v) for v in model.entries(NDC, a)]))
    Tcn = np.array(dn.feedback.Tc.subs(subn), float)
    pb = [-(tr + 1), tr + det, -det]
    Tcn_printed = np.array([[0, G1, cb2 / c1, -cb3 / c1], [0, G2, -2 * G2, G2],
                            [1, pb[0], pb[1], pb[2]], [0, 0, cb1, cb3]])
    add("(4.45)", "Tc of the NDC design", Tcn_printed, Tcn, "4.45")
    D = 2 + pb[0] - pb[2]
    r = a2 / (c1 * b2 * D)
    q = c1 * b2**2 * D**2
    Tcni_printed = np.array([
        [a2 * ((pb[2] - pb[0]) * cb1 + (2 * pb[0] + pb[1]) * cb3) / q,
         -a2 * ((pb[1] * cb3 + pb[2] * cb1) * cb1 + pb[0] * cb3**2) / (c1 * q * G2), 1, r],
        [-a2**2 * (2 * cb3 - cb1) / q, a2**2 * cb3**2 / (c1 * q * G2), 0, r],
        [-a2**2 * cb3 / q, a2**2 * G1 * cb3 / (q * G2), 0, r],
        [-a2**2 * cb1 / q, a2**2 * G1**2 * c1 / (q * G2), 0, r]])
    add("(4.46)", "Tc^-1 of the NDC design", Tcni_printed, np.linalg.inv(Tcn), "4.46")
    # (4.56) To of the NDC observer (printed as Omx^-1 Omz, scaled)
    Ton = np.array(dn.observer.To.subs(subn), float)
    pb1o, pb2o = pb[0], pb[1]
    num = np.array([[c1**2 * P12 * (P12 * G2 - P22 * G1), 0, 0],
                    [c1**2 * (-b2 * P12**2 - b2 / a2 * (pb2o - P22) * pb1o + G1 * pb2o),
                     c1**2 * b2 / a2 * (pb2o - P22), -c1**2 * G1],
                    [0, 0, c1**2 * P12]])
    add("(4.56)", "To of the NDC observer", num / (c1**3 * P12 * (P12 * G2 - P22 * G1)), Ton, "4.56")
    # (4.64)-(4.65): constant of the TV characteristic polynomial
    add("(4.64)-(4.65)", "Phibar3 of the TV model", [-(P11 + P22 - P12 * P21)], [-det], "4.65")
    # Tc(alpha, tau) of 4.8.1
    dt = TV.structure
    subt = dict(zip(dt.entries, [float(v) for v in model.entries(TV, a, tau)]))
    Tct = np.array(dt.feedback.Tc.subs(subt), float)
    e01, e02 = Gd0
    f13, f23 = Gd1
    pbt = [-(tr + 1), tr + det, -det]
    Tct_printed = np.array([
        [e01, P12 * e02 + f13 - e01 * (P22 + 1),
         P22 * e01 - P12 * e02 - (1 + P22) * f13 + P12 * f23, P22 * f13 - P12 * f23],
        [e02, P21 * e01 + f23 - e02 * (P11 + 1),
         -P21 * e01 + P11 * e02 - (1 + P11) * f23 + P21 * f13, P11 * f23 - P21 * f13],
        [1, pbt[0], pbt[1], pbt[2]],
        [0, c1 * e01, c1 * (-P22 * e01 + P12 * e02 + f13), c1 * (P12 * f23 - P22 * f13)]])
    add("4.8.1", "Tc(alpha, tau) of the TV design", Tct_printed, Tct)
    # (4.69) To(alpha, tau): printed matrix vs derived
    Tot = np.array(dt.observer.To.subs(subt), float)
    w = P12 * f23 - P22 * f13
    Tot_printed = np.array([
        [1 / c1, 0, 0],
        [(a2 * P12 * G2 + b2 * (pbt[1] - P22) * pbt[0] + G1 * pbt[1]) / (c1 * P21 * (P12 * G2 - P22 * G1)),
         (P22 - pbt[1]) / (c1 * P21 * (P12 * G2 - P22 * G1)), -G1 / (c1 * P12 * w)],
        [0, 0, 1 / (c1 * w)]])
    add("(4.69)", "To(alpha, tau) of the TV observer", Tot_printed, Tot, "4.69")
    # 4.8.2: with the printed beta4 the TV observer gain has no limit as tau -> 0
    H3 = []
    for frac in (1e-2, 1e-4):
        Ht = np.array(dt.observer.To.subs(dict(zip(dt.entries, [float(v) for v in model.entries(
            TV, a, frac * T)]))), float) @ np.array(
            [_coefficients(NDC.observer_poles(s))[0] + tr, _coefficients(NDC.observer_poles(s))[1] - det,
             _coefficients(NDC.observer_poles(s))[2]])
        H3.append(abs(Ht[2]))
    add("4.8.2", "|H3| ratio tau=1e-4 T vs 1e-2 T with beta4 = 40 (finite limit would be ~1)",
        [H3[1] / H3[0]], [1.0], "4.8.2")
    # (5.12), (6.4) feed-forward
    xs, us = (float(v) for v in model.equilibrium(a))
    x0 = float(model.plant.parameter("x_0").exact)
    mg_kf = float(model.plant.parameter("m_k").exact * model.plant.parameter("g").exact
                  / model.plant.parameter("k_f").exact)
    add("(6.4)", "u_ss(0.2) = sqrt(m g / k_F) (x1ss - x0)", [math.sqrt(mg_kf) * (xs - x0)], [us], "6.4")
    kda = float(model.plant.parameter("k_DA").exact)
    add("(5.12)", "u_ss(0.2) = sqrt(m g /(k_f k_DA^2)) (x1ss - x0)^2",
        [math.sqrt(mg_kf) / kda * (xs - x0) ** 2], [us], "5.12")
    add("(5.12)", "u_ss(0.2) = (m g /(k_f k_DA^2)) (x0 - x1ss) (right-hand form)",
        [mg_kf / kda**2 * (x0 - xs)], [us], "5.12")
    # (6.42) second component without 1/c1
    v = [hx[0] / c1, hx[1]]                   # printed: second component lacks 1/c1
    add("(6.42)", "digital observer gain H2 = (Phi22 v1 + v2)/Phi12", [(P22 * v[0] + v[1]) / P12],
        [Hd[1]], "6.42")
    return F


def format_tables(numbers, formulas) -> str:
    out = ["Thesis printed numbers (CE152):",
           f"{'equation':<16}{'quantity':<58}{'printed':>14}{'computed':>16}  result"]
    for p in numbers:
        res = "agrees" if p.agrees else f"DISAGREES  (ERRATA {p.erratum or '?'})"
        out.append(f"{p.equation:<16}{p.quantity[:57]:<58}{p.printed:>14.8g}{p.computed:>16.8g}  {res}")
    out += ["", f"Thesis printed closed forms vs derived (alpha = {ALPHA}, tau = {TAU_FRACTION} T):",
            f"{'equation':<16}{'formula':<72}{'rel. diff':>11}  result"]
    for f in formulas:
        res = "agrees" if f.agrees else f"DISAGREES  (ERRATA {f.erratum or '?'})"
        out.append(f"{f.equation:<16}{f.quantity[:71]:<72}{f.error:>11.2e}  {res}")
    return "\n".join(out)
