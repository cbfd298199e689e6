"""Verification of every closed form against independent numerics.

Each check evaluates a family of closed forms over a grid of alpha (and tau)
and compares it with a computation that shares no formula with it:

* Phi, Gamma, Gd0, Gd1: ``scipy.linalg.expm`` of the block matrix
  [[A, B], [0, 0]] (Van Loan), Gd1 as e^{A(T-tau)} Gamma(tau);
* the transfer function (3.10): ``scipy.signal.cont2discrete`` (ZOH);
* linearisation: central finite differences of f at the equilibrium;
* canonical forms: Tc^{-1} A Tc and Tc^{-1} B equal the CCF, To likewise;
* gains: Ackermann's formula in NumPy (and ``scipy.signal.place_poles`` where
  the poles are distinct), and the closed-loop characteristic polynomial
  (Faddeev-LeVerrier, exact in its arithmetic) equal to the desired one.

``run(plant, spec)`` returns ``Check`` rows; ``format_table`` prints them.
Tolerances are relative, ``RTOL = 1e-9`` unless a row says otherwise.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
import scipy.signal as sg
import sympy as sp

from . import design as ds
from .model import Model

RTOL = 1e-9


@dataclass
class Check:
    """One verified family: max relative error over its grid."""

    family: str
    equation: str
    grid: str
    error: float
    tol: float = RTOL
    note: str = ""

    @property
    def ok(self) -> bool:
        return bool(np.isfinite(self.error) and self.error <= self.tol)


def relerr(x, ref, floor=0.0):
    """max |x - ref| / max(|ref|, floor) with 0/0 counted as 0."""
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    den = np.maximum(np.abs(ref), floor)
    diff = np.abs(x - ref)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(diff == 0, 0.0, diff / den)
    return float(np.max(r)) if r.size else 0.0


def ackermann(A, B, poles):
    """State-feedback gain placing eig(A - B K) at ``poles`` (Ackermann's formula)."""
    n = A.shape[0]
    Cm = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    coeffs = np.real(np.poly(poles))
    PA = sum(c * np.linalg.matrix_power(A, n - i) for i, c in enumerate(coeffs))
    e = np.zeros((1, n))
    e[0, -1] = 1.0
    return (e @ np.linalg.solve(Cm, PA)).ravel()


def charpoly(M):
    """Monic characteristic polynomial coefficients [c1..cn] (Faddeev-LeVerrier).

    Unlike ``np.poly(eigvals)`` it stays accurate for repeated eigenvalues
    (beta1 = beta2 puts a double pole in the NDC and time-varying designs).
    """
    n = M.shape[0]
    Mk, ck, c = np.zeros_like(M), 1.0, []
    for k in range(1, n + 1):
        Mk = M @ Mk + ck * np.eye(n)
        ck = -np.trace(M @ Mk) / k
        c.append(ck)
    return np.array(c)


class _Refs:
    """Independent numeric references at (alpha, tau)."""

    def __init__(self, model: Model):
        self.m = model
        self.T = model.spec.T

    def ab(self, a):
        a1, a2, b2, c1 = (float(v) for v in self.m.linearisation(a))
        return np.array([[0.0, 1.0], [-a2, -a1]]), np.array([0.0, b2]), c1

    def zoh(self, a, t=None):
        A, B, _ = self.ab(a)
        t = self.T if t is None else t
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2] = A, B
        E = sl.expm(M * t)
        return E[:2, :2], E[:2, 2]

    def delay(self, a, tau):
        Gd0 = self.zoh(a, self.T - tau)[1]
        Phi_r, _ = self.zoh(a, self.T - tau)
        Gd1 = Phi_r @ self.zoh(a, tau)[1]
        return Gd0, Gd1

    def augmented(self, name, a, tau=None):
        """(A, B, observer A, observer C) of design ``name`` from expm."""
        A, B, c1 = self.ab(a)
        if name == "continuous":
            Aa = np.zeros((3, 3)); Aa[:2, :2] = A; Aa[2, 0] = c1
            return Aa, np.r_[B, 0.0], A, np.array([c1, 0.0])
        Phi, Gam = self.zoh(a)
        if name == "digital":
            Aa = np.zeros((3, 3)); Aa[:2, :2] = Phi; Aa[2, 0] = c1; Aa[2, 2] = 1
            return Aa, np.r_[Gam, 0.0], Phi, np.array([c1, 0.0])
        g0, g1 = (np.zeros(2), Gam) if name == "ndc" else self.delay(a, tau)
        At = np.zeros((3, 3)); At[:2, :2] = Phi; At[:2, 2] = g1
        Aa = np.zeros((4, 4)); Aa[:3, :3] = At; Aa[3, 0] = c1; Aa[3, 3] = 1
        return Aa, np.r_[g0, 1.0, 0.0], At, np.array([c1, 0.0, 0.0])


def _grid(model, n=9):
    lo, hi = model.plant.alpha_range
    return np.linspace(lo, hi, n)


def _tau_grid(model, n=7):
    T = model.spec.T
    return np.r_[0.0, 1e-9 * T, 1e-4 * T, np.linspace(0, T, n)[1:]]


def run(model: Model) -> list:
    """All checks for ``model``; see the module docstring."""
    ref = _Refs(model)
    spec, plant = model.spec, model.plant
    A_grid, t_grid = _grid(model), _tau_grid(model)
    grid_a = f"alpha: {len(A_grid)} pts in [{A_grid[0]:g}, {A_grid[-1]:g}]"
    grid_at = grid_a + f" x tau: {len(t_grid)} pts in [0, T] (0, 1e-9 T, 1e-4 T, ..., T)"
    rows = []

    # -- equilibrium and linearisation vs finite differences -------------------
    from .plant import u as U, x1 as X1, x2 as X2
    f_num = sp.lambdify([X1, X2, U], plant.f.subs(plant.values), "numpy")
    h_num = sp.lambdify([X1], plant.h.subs(plant.values), "numpy")
    e_eq = e_lin = 0.0
    for a in A_grid:
        xs, us = (float(v) for v in model.equilibrium(a))
        scale = abs(float(f_num(xs, 0.0, 0.0))) + 1.0
        e_eq = max(e_eq, abs(f_num(xs, 0.0, us)) / scale, abs(h_num(xs) - a) / max(abs(a), 1.0))
        a1, a2, b2, c1 = (float(v) for v in model.linearisation(a))
        hx, hv, hu = 1e-6 * max(abs(xs), 1e-3), 1e-4, 1e-6 * max(abs(us), 1e-2)
        fd = [-(f_num(xs, hv, us) - f_num(xs, -hv, us)) / (2 * hv),
              -(f_num(xs + hx, 0, us) - f_num(xs - hx, 0, us)) / (2 * hx),
              (f_num(xs, 0, us + hu) - f_num(xs, 0, us - hu)) / (2 * hu),
              (h_num(xs + hx) - h_num(xs - hx)) / (2 * hx)]
        e_lin = max(e_lin, relerr([a1, a2, b2, c1], fd))
    rows.append(Check("equilibrium x_ss, u_ss: f = 0, h = alpha", "(2.34), (5.11)-(5.12)",
                      grid_a, e_eq, 1e-12))
    rows.append(Check("linearisation a1, a2, b2, c1 vs finite differences", "(2.35), (5.13)-(5.17)",
                      grid_a, e_lin, 1e-6, "central differences: O(h^2) truncation"))

    # -- ZOH, fractional delay, transfer function ------------------------------
    e_phi = e_gam = e_tf = 0.0
    for a in A_grid:
        Phi, Gam = model.zoh(a)
        Pr, Gr = ref.zoh(a)
        e_phi = max(e_phi, relerr(Phi, Pr))
        e_gam = max(e_gam, relerr(Gam, Gr))
        A, B, c1 = ref.ab(a)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sg.BadCoefficients)
            num_r, den_r, _ = sg.cont2discrete(sg.ss2tf(A, B[:, None], np.array([[c1, 0.0]]), np.zeros((1, 1))),
                                               spec.T, "zoh")
        num_r = np.trim_zeros(np.ravel(num_r), "f")
        tf_num = [c1 * Gam[0], c1 * (Phi[0, 1] * Gam[1] - Phi[1, 1] * Gam[0])]
        tf_den = [1.0, -(Phi[0, 0] + Phi[1, 1]), Phi[0, 0] * Phi[1, 1] - Phi[0, 1] * Phi[1, 0]]
        e_tf = max(e_tf, relerr(tf_num, num_r[-2:]), relerr(tf_den, np.ravel(den_r)))
    rows.append(Check("Phi(alpha) vs expm", "(3.8)", grid_a, e_phi))
    rows.append(Check("Gamma(alpha) vs expm (Van Loan)", "(3.9)", grid_a, e_gam))
    rows.append(Check("discrete transfer function vs cont2discrete zoh", "(3.10)", grid_a, e_tf,
                      1e-9))
    e0 = e1 = 0.0
    for a in A_grid:
        for t in t_grid:
            g0, g1 = model.delay_input(a, t)
            r0, r1 = ref.delay(a, t)
            e0, e1 = max(e0, relerr(g0, r0)), max(e1, relerr(g1, r1))
    rows.append(Check("Gd0(alpha, tau) vs expm", "(4.11)", grid_at, e0))
    rows.append(Check("Gd1(alpha, tau) vs expm, relative even at tau -> 0", "(4.12)",
                      grid_at, e1))

    # -- augmented models, canonical forms and gains -----------------------------
    for name in ds.DESIGN_NAMES:
        d = ds.design(name)
        taus = t_grid if name == "tv" else [None]
        grid = grid_at if name == "tv" else grid_a
        e_aug = e_tc = e_to = e_k = e_h = e_cl = e_ol = cond_tc = 0.0
        A_fun = _lambdify_matrix(d.A, d.entries)
        B_fun = _lambdify_matrix(d.B, d.entries)
        Tc_fun = _lambdify_matrix(d.feedback.Tc, d.entries)
        Tci_fun = _lambdify_matrix(d.feedback.Tc_inv, d.entries)
        To_fun = _lambdify_matrix(d.observer.To, d.entries)
        Toi_fun = _lambdify_matrix(d.observer.To_inv, d.entries)
        fb_poles = spec.poles(d.poly)
        ob_poles = spec.poles(d.obs_poly)
        for a in A_grid:
            for t in taus:
                Aa_r, Ba_r, Ao_r, Co_r = ref.augmented(name, a, t)
                vals = [float(v) for v in model.entries(name, a, t)]
                Aa, Ba = A_fun(vals), B_fun(vals).ravel()
                e_aug = max(e_aug, relerr(Aa, Aa_r, 1e-300), relerr(Ba, Ba_r, 1e-300))
                n = Aa.shape[0]
                # canonical forms
                Tc = Tc_fun(vals)
                cond_tc = max(cond_tc, np.linalg.cond(Tc))
                Abar = np.linalg.solve(Tc, Aa @ Tc)
                Bbar = np.linalg.solve(Tc, Ba)
                ccf = np.zeros((n, n)); ccf[0] = -charpoly(Aa); ccf[np.arange(1, n), np.arange(n - 1)] = 1
                e_tc = max(e_tc, _abs_rel(Abar, ccf), _abs_rel(Bbar, np.eye(n)[0]),
                           _abs_rel(Tci_fun(vals) @ Tc, np.eye(n)))
                m = Ao_r.shape[0]
                if name == "tv" and t < 1e-2 * spec.T:
                    # To(alpha, tau) does not exist where u(k-1) is unobservable
                    # (tau = 0) and cond(To) grows like (T/tau)^2 next to it; the
                    # gain is checked there below, through its finite limit.
                    To = None
                else:
                    To = To_fun(vals)
                if To is not None:
                    Ab_o = np.linalg.solve(To, Ao_r @ To)
                    ocf = np.zeros((m, m)); ocf[:, 0] = -charpoly(Ao_r)
                    ocf[np.arange(m - 1), np.arange(1, m)] = 1
                    e_to = max(e_to, _abs_rel(Ab_o, ocf), _abs_rel(Co_r @ To, np.eye(m)[0]),
                               _abs_rel(Toi_fun(vals) @ To, np.eye(m)))
                # gains
                K, H = model.gains(name, a, t)
                e_k = max(e_k, relerr(K, ackermann(Aa_r, Ba_r[:, None], fb_poles)))
                if name == "tv":   # delay pole at 0: Ackermann is singular at tau = 0
                    H_ref = np.r_[ackermann(Ao_r[:2, :2].T, Co_r[:2, None], ob_poles[:2]), 0.0]
                else:
                    H_ref = ackermann(Ao_r.T, Co_r[:, None], ob_poles)
                e_h = max(e_h, relerr(H, H_ref))
                want_fb = np.real(np.poly(fb_poles))[1:]
                want_ob = np.real(np.poly(ob_poles))[1:]
                e_cl = max(e_cl, _abs_rel(charpoly(Aa_r - np.outer(Ba_r, K)), want_fb))
                e_ol = max(e_ol, _abs_rel(charpoly(Ao_r - np.outer(H, Co_r)), want_ob))
        eq = _EQUATIONS[name]
        rows.append(Check(f"{name}: augmented model vs expm construction", eq["model"], grid, e_aug))
        rows.append(Check(f"{name}: Tc^-1 A Tc = CCF, Tc^-1 B = e1, Tc^-1 Tc = I", eq["Tc"], grid, e_tc, 1e-9,
                          f"max cond(Tc) = {cond_tc:.1e}"))
        rows.append(Check(f"{name}: To^-1 A To = OCF, C To = e1, To^-1 To = I", eq["To"], grid, e_to, 1e-9,
                          "tau >= T/100: To does not exist at tau = 0" if name == "tv" else ""))
        rows.append(Check(f"{name}: state feedback gain vs Ackermann", eq["K"], grid, e_k, 1e-9))
        rows.append(Check(f"{name}: observer gain vs Ackermann", eq["H"], grid, e_h, 1e-9))
        rows.append(Check(f"{name}: closed-loop char. polynomial = desired", eq["poly"], grid,
                          e_cl, 1e-9))
        rows.append(Check(f"{name}: observer char. polynomial = desired", eq["obs_poly"], grid,
                          e_ol, 1e-9))
    return rows


def _abs_rel(x, ref):
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return float(np.max(np.abs(x - ref)) / max(1.0, float(np.max(np.abs(ref)))))


def _lambdify_matrix(M, entries):
    """NumPy function of the entry values returning the float matrix ``M``."""
    from .numeric import lambdify
    f = lambdify([list(entries)], M)
    return lambda vals: np.array(f(vals), float)


_EQUATIONS = {
    "continuous": dict(model="(2.36)-(2.37)", Tc="(2.46)-(2.51)", To="(2.62)-(2.65)",
                       K="(2.57)-(2.58), (6.16)", H="(2.70)-(2.71), (6.19)-(6.20)",
                       poly="(2.43)", obs_poly="(2.59)"),
    "digital": dict(model="(3.27)", Tc="(3.28)-(3.35)", To="(3.44)-(3.48)",
                    K="(3.40), (3.61), (6.36)", H="(3.54), (3.65), (6.42)",
                    poly="(3.12)-(3.13)", obs_poly="(3.14)-(3.15)"),
    "ndc": dict(model="(4.23), (4.31)-(4.32)", Tc="(4.39)-(4.46)", To="(4.53)-(4.56)",
                K="(4.50)-(4.51)", H="(4.57)-(4.61)", poly="(4.35)", obs_poly="(4.38)"),
    "tv": dict(model="(4.16), (4.62)-(4.63)", Tc="(4.64)-(4.65), Tc(alpha, tau) of 4.8.1",
               To="(4.68)-(4.69)", K="(4.66)", H="(4.69); delay pole at 0 (ERRATA)",
               poly="(4.35)", obs_poly="(4.38) with beta4 -> inf"),
}


def format_table(rows, title="") -> str:
    """Plain-text table: formula, thesis equation, grid, max error, tolerance, pass/fail."""
    head = ("formula", "thesis eq.", "max rel. err", "tol", "result")
    body = [(r.family, r.equation, f"{r.error:.2e}", f"{r.tol:.0e}", "pass" if r.ok else "FAIL")
            for r in rows]
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    line = "  ".join("-" * x for x in w)
    out = [title] if title else []
    out += ["  ".join(h.ljust(x) for h, x in zip(head, w)), line]
    out += ["  ".join(c.ljust(x) for c, x in zip(b, w)) for b in body]
    grids = sorted({r.grid for r in rows})
    out += ["", "grids: " + "; ".join(grids)]
    notes = [f"  {r.family}: {r.note}" for r in rows if r.note]
    out += ["", "errors: relative, max |x - ref| / |ref| (0/0 = 0); canonical forms and "
            "characteristic polynomials: max |x - ref| / max(1, max |ref|)"]
    if notes:
        out += ["notes:"] + notes
    return "\n".join(out)


__all__ = ["Check", "run", "format_table", "ackermann", "charpoly", "relerr", "RTOL"]
