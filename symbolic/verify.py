"""Verification of every closed form against independent numerics.

Each check evaluates a family of closed forms over a grid of alpha (and tau)
and compares it with a computation that shares no formula with it:

* Phi, Gamma, Gd0, Gd1: ``scipy.linalg.expm`` of the block matrix
  [[A, B], [0, 0]] (Van Loan), Gd1 as e^{A(T-tau)} Gamma(tau);
* the transfer function (3.10): ``scipy.signal.cont2discrete`` (ZOH);
* linearisation: central finite differences of f at the equilibrium;
* canonical forms: Tc^{-1} A Tc and Tc^{-1} B equal the CCF, To likewise;
* gains: Ackermann's formula in NumPy (``ncsgs.linalg.acker``), and the
  closed-loop characteristic polynomial (Faddeev-LeVerrier) equal to the
  desired one.

``run(plant, spec)`` returns ``Check`` rows; ``format_table`` prints them.
Tolerances are relative, ``RTOL = 1e-9`` unless a row says otherwise.
"""

from __future__ import annotations

import warnings
import weakref
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sl
import sympy as sp

from ncsgs.linalg import acker, charpoly

from . import designs, long_delay
from . import discretise as dz
from .canonical import D01, D02, D11, D12
from .model import Model
from .numeric import lambdify
from .plant import u as U, x1 as X1, x2 as X2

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

    def long_delay(self, a, taus):
        """[Gamma_0, ..., Gamma_d] (d + 1, 2) by simulating the arrivals: the sample cut at
        every arrival inside it, on each piece the newest command that has arrived, the
        state carried across the pieces by expm of [[A, B], [0, 0]], one command at a time."""
        A, B, _ = self.ab(a)
        T, d = self.T, len(taus)
        arrive = [taus[i] - i * T for i in range(d)] + [-np.inf]      # u(k-d): before kT
        cuts = sorted({0.0, T, *(r for r in arrive if 0.0 < r < T)})
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2] = A, B
        G = np.zeros((d + 1, 2))
        for p, q in zip(cuts[:-1], cuts[1:]):
            E = sl.expm(M * (q - p))
            now = min(i for i, r in enumerate(arrive) if r <= 0.5 * (p + q))
            G = G @ E[:2, :2].T
            G[now] += E[:2, 2]
        return G

    def augmented(self, design, a, tau=None):
        """(A, B, observer A, observer C) of ``design`` from expm."""
        A, B, c1 = self.ab(a)
        return design.reference_model(A, B, c1, lambda: self.zoh(a), lambda t: self.delay(a, t), tau)


def _grid(model, n=9):
    lo, hi = model.plant.alpha_range
    return np.linspace(lo, hi, n)


def _tau_grid(model, n=7):
    T = model.spec.T
    return np.r_[0.0, 1e-9 * T, 1e-4 * T, np.linspace(0, T, n)[1:]]


#: the checks of every model still alive: ``ncsgs verify`` checks the formulas, then generates
#: the C it certifies, and ``generate`` checks them first (the same model: not twice)
_DONE = weakref.WeakKeyDictionary()


def run(model: Model) -> list:
    """All checks for ``model`` (see the module docstring), made once per model object.

    Returns
    -------
    list of Check
    """
    if model not in _DONE:
        _DONE[model] = _run(model)
    return list(_DONE[model])


def _run(model: Model) -> list:
    ref = _Refs(model)
    spec, plant = model.spec, model.plant
    A_grid, t_grid = _grid(model), _tau_grid(model)
    grid_a = f"alpha: {len(A_grid)} pts in [{A_grid[0]:g}, {A_grid[-1]:g}]"
    grid_at = grid_a + f" x tau: {len(t_grid)} pts in [0, T] (0, 1e-9 T, 1e-4 T, ..., T)"
    rows = []

    # -- equilibrium and linearisation vs finite differences -------------------
    f_num = lambdify([X1, X2, U], plant.f.subs(plant.values))
    h_num = lambdify([X1], plant.h.subs(plant.values))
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
    import scipy.signal as sg        # a second to import: only here (every command's start-up)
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

    rows += _long_delay_rows(model, ref, A_grid, grid_a)

    # -- augmented models, canonical forms and gains -----------------------------
    # the thesis's designs, and those a synthesis pairs with another estimator (tv switched)
    variants = [d for d in designs.for_spec(spec) if d not in designs.REGISTRY]
    for d in (*designs.REGISTRY, *variants):
        st = d.structure
        scheduled = d.depends_on_tau                  # the model depends on tau
        taus = t_grid if scheduled else [None]
        grid = grid_at if scheduled else grid_a
        # the observer's model in tau (a prediction observer of a told delay: To(alpha, tau))
        observer_in_tau = bool(st.observer.A.free_symbols & {D01, D02, D11, D12})
        e_aug = e_tc = e_to = e_k = e_h = e_cl = e_ol = cond_tc = 0.0
        A_fun = _lambdify_matrix(st.A, st.entries)
        B_fun = _lambdify_matrix(st.B, st.entries)
        placed = st.feedback is not None          # else the gains are a synthesis' tables
        if placed:
            Tc_fun = _lambdify_matrix(st.feedback.Tc, st.entries)
            Tci_fun = _lambdify_matrix(st.feedback.Tc_inv, st.entries)
        To_fun = _lambdify_matrix(st.observer.To, st.entries)
        Toi_fun = _lambdify_matrix(st.observer.To_inv, st.entries)
        fb_poles = d.feedback_poles(spec) if placed else None
        ob_poles = d.observer_poles(spec)
        for a in A_grid:
            for t in taus:
                Aa_r, Ba_r, Ao_r, Co_r = ref.augmented(d, a, t)
                vals = [float(v) for v in model.entries(d, a, t)]
                Aa, Ba = A_fun(vals), B_fun(vals).ravel()
                e_aug = max(e_aug, relerr(Aa, Aa_r, 1e-300), relerr(Ba, Ba_r, 1e-300))
                n = Aa.shape[0]
                # canonical forms
                if placed:
                    Tc = Tc_fun(vals)
                    cond_tc = max(cond_tc, np.linalg.cond(Tc))
                    Abar = np.linalg.solve(Tc, Aa @ Tc)
                    Bbar = np.linalg.solve(Tc, Ba)
                    ccf = np.zeros((n, n)); ccf[0] = -charpoly(Aa)
                    ccf[np.arange(1, n), np.arange(n - 1)] = 1
                    e_tc = max(e_tc, _abs_rel(Abar, ccf), _abs_rel(Bbar, np.eye(n)[0]),
                               _abs_rel(Tci_fun(vals) @ Tc, np.eye(n)))
                m = Ao_r.shape[0]
                if observer_in_tau and t < 1e-2 * spec.T:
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
                K, H = model.gains(d, a, t)
                if len(H) > m:               # a told-tau current estimator's Hd slot: 0
                    e_h = max(e_h, float(np.max(np.abs(H[m:]))))
                    H = H[:m]
                if placed:
                    e_k = max(e_k, relerr(K, acker(Aa_r, Ba_r, fb_poles)))
                    want_fb = np.real(np.poly(fb_poles))[1:]
                    e_cl = max(e_cl, _abs_rel(charpoly(Aa_r - np.outer(Ba_r, K)), want_fb))
                if d.observer_delay_pole_at_zero:   # Ackermann is singular at tau = 0
                    H_ref = np.r_[acker(Ao_r[:2, :2].T, Co_r[:2], ob_poles[:2]), 0.0]
                else:
                    H_ref = acker(Ao_r.T, Co_r, ob_poles)
                e_h = max(e_h, relerr(H, H_ref))
                want_ob = np.real(np.poly(ob_poles))[1:]
                e_ol = max(e_ol, _abs_rel(charpoly(Ao_r - np.outer(H, Co_r)), want_ob))
        eq, name = d.equations, d.name + (f" ({d.observer_form()} estimator)" if d in variants else "")
        rows.append(Check(f"{name}: augmented model vs expm construction", eq["model"], grid, e_aug))
        if placed:
            rows.append(Check(f"{name}: Tc^-1 A Tc = CCF, Tc^-1 B = e1, Tc^-1 Tc = I", eq["Tc"], grid,
                              e_tc, 1e-9, f"max cond(Tc) = {cond_tc:.1e}"))
        rows.append(Check(f"{name}: To^-1 A To = OCF, C To = e1, To^-1 To = I", eq["To"], grid, e_to, 1e-9,
                          "tau >= T/100: To does not exist at tau = 0" if observer_in_tau else ""))
        if placed:
            rows.append(Check(f"{name}: state feedback gain vs Ackermann", eq["K"], grid, e_k, 1e-9))
        rows.append(Check(f"{name}: observer gain vs Ackermann", eq["H"], grid, e_h, 1e-9))
        if placed:
            rows.append(Check(f"{name}: closed-loop char. polynomial = desired", eq["poly"], grid,
                              e_cl, 1e-9))
        rows.append(Check(f"{name}: observer char. polynomial = desired", eq["obs_poly"], grid,
                          e_ol, 1e-9))
    return rows


#: the longest delays, in samples, whose models ``run`` verifies
LONG_DELAY_SAMPLES = (1, 2, 3)


def _long_delay_rows(model, ref, A_grid, grid_a) -> list:
    """The two checks of the model with delays beyond one sample (``long_delay``): its
    Gamma_i against the arrivals simulated, its augmented model against their construction."""
    T = model.spec.T
    e_g = e_aug = 0.0
    sizes = []
    for d in LONG_DELAY_SAMPLES:
        taus_grid = _long_delay_grid(T, d)
        sizes.append(str(len(taus_grid)))
        A_d, B_d = long_delay.augmented(d)
        args = [dz.a1, dz.a2, dz.b2, dz.c1, dz.T, *long_delay.boundary_symbols(d)]
        A_f, B_f = lambdify(args, A_d.tolist()), lambdify(args, B_d.tolist())
        E = np.array([long_delay.boundaries(taus, T) for taus in taus_grid])
        for a in A_grid:
            a1, a2, b2, c1 = (float(v) for v in model.linearisation(a))
            vals = (a1, a2, b2, c1, T, *E.T)                # every sequence at once
            A_all, B_all = _batch(A_f(*vals), len(E)), _batch(B_f(*vals), len(E))
            Phi_r = ref.zoh(a)[0]
            for taus, A_s, B_s in zip(taus_grid, A_all, B_all):
                G, G_r = model.long_delay_inputs(a, taus), ref.long_delay(a, taus)
                e_g = max(e_g, relerr(G, G_r))
                A_r = np.zeros((3 + d, 3 + d))
                A_r[:2, :2], A_r[:2, 2:2 + d] = Phi_r, G_r[1:].T
                A_r[3:2 + d, 2:1 + d] = np.eye(d - 1)
                A_r[-1, 0], A_r[-1, -1] = c1, 1.0
                B_r = np.r_[G_r[0], 1.0, np.zeros(d)]
                e_aug = max(e_aug, _abs_rel(A_s, A_r), _abs_rel(B_s.ravel(), B_r))
    grid = (grid_a + f" x delays up to d T, d = {', '.join(map(str, LONG_DELAY_SAMPLES))}: "
            f"{', '.join(sizes)} sequences (overtaking, ties, 0, d T)")
    return [Check("Gamma_0..Gamma_d, delays up to d T vs the arrivals simulated (expm)",
                  "beyond the thesis (long_delay)", grid, e_g,
                  note="the newest command that arrived acts: exactly 0 for one overtaken"),
            Check("augmented model with d past commands vs expm construction",
                  "(4.16) with d past commands", grid, e_aug)]


def _long_delay_grid(T, d, n=16):
    """Sequences (tau_k, ..., tau_{k-d+1}) in [0, d T]: uniform ones (seeded), all at 0 or
    d T, every whole sample, and orders in which a command overtakes the one before it."""
    rng = np.random.default_rng(d)
    out = [tuple(v) for v in rng.uniform(0.0, d * T, (n, d))]
    out += [(0.0,) * d, (d * T,) * d, tuple(float(i) * T for i in range(d, 0, -1)),
            tuple(float(i) * T for i in range(1, d + 1))]
    if d > 1:
        out += [(0.1 * T, (d - 0.1) * T) + (0.5 * T,) * (d - 2),       # k overtakes k-1
                ((d - 0.5) * T,) + (0.3 * T,) * (d - 1),
                (1.5 * T, 1.5 * T) + (T,) * (d - 2)]                    # a tie
    return out


def _batch(rows, n):
    """A lambdified matrix evaluated on n points (constant entries broadcast): (n, r, c)."""
    return np.moveaxis(np.array([[np.broadcast_to(np.asarray(v, float), (n,)) for v in row]
                                 for row in rows]), -1, 0)


def _abs_rel(x, ref):
    x, ref = np.asarray(x, float), np.asarray(ref, float)
    return float(np.max(np.abs(x - ref)) / max(1.0, float(np.max(np.abs(ref)))))


def _lambdify_matrix(M, entries):
    """NumPy function of the entry values returning the float matrix ``M``."""
    f = lambdify([list(entries)], M)
    return lambda vals: np.array(f(vals), float)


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


__all__ = ["Check", "run", "format_table", "relerr", "RTOL"]
