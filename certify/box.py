"""The certificate over a box of plant parameters: the nominal C on a plant that differs.

A rig is never the model: its ball mass or coil constant is known to a few per
cent.  ``certify_box`` proves a decay rate for every delay sequence of the loop
of the *nominal* generated C closed around *every* plant of a box of parameters
(each parameter in [1 - REL, 1 + REL] times its value), at each alpha:

* the box is mapped to an enclosure of the linearisation: intervals of a1, a2,
  b2, c1 at alpha, by interval arithmetic (mpmath.iv) on the plant's closed
  forms over a grid of sub-boxes (``linearisation_box``);
* the loop matrix is affine in the plant's (Phi, Gamma, Gd0), multi-affine with
  c1, and Gamma, Gd0 are proportional to b2, so the loop over the b2 and c1
  intervals is the convex hull of its values at their ends (a quantity that does
  not depend on the boxed parameters is one exact value); in a1, a2 it is smooth: the
  vertices are the corners of the (a1, a2) box, and the distance of the true
  (Phi, Gamma, Gd0) from their multilinear interpolation is bounded by
  sum_i h_i^2 / 8 max |d^2/da_i^2 e^{M t}| <= h_i^2 / 8 t^2 |E_i|^2 e^{|M| t}
  (the Dyson expansion of the exponential, in a scaled norm), an entrywise
  margin that the a-posteriori check carries like rounding (``BoxLoop``);
* the box is tiled into sub-boxes (``splits`` per parameter), each proved with a
  switched Lyapunov function of its own: the parameters are constant, so a plant
  needs only the function of its sub-box (one function for a large box is
  conservative: ±10 % of m_k and k_f at once is not proved with one, half of it is);
  every function is checked outside the solver as ``certify`` does;
* the lower bound: periodic delay sequences at each corner plant of the
  parameter box (a counterexample is a real plant of the box);
* a design told the delay computes its split from its own, nominal model: each corner
  plant's split and the C's are one curve in tau (``enclosure.delay_pair``: 4 vertex pairs
  and a small margin), behind the tv's hold as well (the held loop of ``loops``).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass

import mpmath
import numpy as np
import sympy as sp

from ncsgs.errors import CertifyError
from ncsgs.pool import WorkerPool
from ncsgs.runtime import Library
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plant import alpha
from ncsgs.symbolic.plant_file import with_parameters
from ncsgs.symbolic.walk import Target, evaluate
from ncsgs.synthesis.enclosure import delay_pair, delay_parallelogram

from .certificate import (Options, alpha_points, checked_tau, loop_for, lower_bound,
                          upper_bound)
from .loops import N_STATE, PredictionLoop

#: most relative change of one parameter a box may ask for
MAX_REL = 0.5


def parse_box(text: str) -> dict:
    """``'m_k=0.1,k_f=0.1'`` (relative half-widths) as ``{name: 0.1, ...}``."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            rel = float(value)
        except ValueError:
            rel = float("nan")
        if not sep or not name.strip() or not np.isfinite(rel) or not 0 < rel <= MAX_REL:
            raise CertifyError(f"--param-box must be NAME=REL[,NAME=REL...] with 0 < REL <= "
                               f"{MAX_REL:g} (a relative half-width, 0.1 for ±10 %), got {text!r}")
        if name.strip() in out:
            raise CertifyError(f"--param-box names {name.strip()} twice")
        out[name.strip()] = rel
    return out


def box_points(box: dict) -> list:
    """[(label, {name: factor})]: the centre, then every corner of the box."""
    names = sorted(box)
    pts = [("nominal", {})]
    for signs in itertools.product((-1, 1), repeat=len(names)):
        f = {n: 1.0 + s * box[n] for n, s in zip(names, signs)}
        pts.append((", ".join(f"{n} {s * box[n] * 100:+g} %" for n, s in zip(names, signs)), f))
    return pts


def scaled_plant(plant, factors: dict):
    """``plant`` with each parameter of ``factors`` multiplied by its factor (derived
    parameters recomputed)."""
    names = {p.name for p in plant.parameters}
    bad = sorted(set(factors) - names)
    if bad:
        raise CertifyError(f"plant {plant.name} has no parameter {', '.join(bad)}; its "
                           f"parameters: {', '.join(sorted(names))}")
    return with_parameters(plant, {n: repr(float(plant.parameter(n).exact) * f)
                                   for n, f in factors.items()})


@dataclass
class BoxCertificate:
    """``certify_box``'s answer, per alpha: the rate proved for every plant of the box and every
    delay sequence, and the growth of the worst periodic sequence at each corner plant."""

    controller: str
    tau: tuple
    box: dict
    points: list              # labels of the corner plants (and the centre), as ``box_points``
    alpha: list
    rho_upper: np.ndarray     # (alphas,), nan where none was proved
    rho_lower: np.ndarray     # (points, alphas)
    splits: int = 1           # sub-boxes per parameter, each with its own Lyapunov function

    def certified_at(self) -> np.ndarray:
        """(alphas,) bool: a decay rate < 1 proved for the whole box."""
        return np.where(np.isnan(self.rho_upper), np.inf, self.rho_upper) < 1.0

    @property
    def certified(self) -> bool:
        return bool(np.all(self.certified_at()))

    def to_dict(self) -> dict:
        def num(v):
            return None if np.isnan(v) else float(v)
        return {"controller": self.controller, "tau": list(self.tau),
                "box": {k: [1 - v, 1 + v] for k, v in sorted(self.box.items())},
                "alpha": self.alpha, "rho_upper": [num(v) for v in self.rho_upper],
                "points": self.points,
                "rho_lower": [[float(v) for v in r] for r in self.rho_lower],
                "certified_alpha": [bool(v) for v in self.certified_at()],
                "certified": self.certified,
                "splits": self.splits,
                "covers": "every plant of the box (an enclosure of its linearisation, in "
                          f"{self.splits ** len(self.box)} sub-boxes with a Lyapunov function "
                          "each) and every delay sequence; rho_lower at the listed plants"}

    def to_json(self, path):
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")

    def table(self) -> str:
        box = ", ".join(f"{k} ±{v * 100:g} %" for k, v in sorted(self.box.items()))
        lines = [f"certify {self.controller} for tau in [{self.tau[0]:g}, {self.tau[1]:g}] s "
                 f"and every plant with {box} (the nominal C; {self.splits ** len(self.box)} "
                 "sub-boxes)",
                 f"{'alpha':>7}  {'rho upper':>10}  {'rho lower':>10}  verdict (worst corner)",
                 "-" * 72]
        open_ = []                   # neither proved nor broken
        for j, a in enumerate(self.alpha):
            u = self.rho_upper[j]
            i = int(np.argmax(self.rho_lower[:, j]))
            low = float(self.rho_lower[i, j])
            verdict = ("certified for the whole box" if u < 1 else
                       "NOT stable" if low >= 1 else "not certified")
            if verdict == "not certified":
                open_.append(f"{a:g}")
            lines.append(f"{a:7.3f}  {('—' if np.isnan(u) else f'{u:.4f}'):>10}  {low:10.4f}  "
                         f"{verdict} ({self.points[i]})")
        ok = self.certified_at()
        lines.append("CERTIFIED for every plant of the box and every delay sequence" if ok.all()
                     else "certified for alpha in " + (", ".join(
                         f"{a:g}" for a, v in zip(self.alpha, ok) if v) or "none")
                     + "; not elsewhere")
        if open_:
            # neither proved nor broken: a finer tiling often proves it (docs/rig.md: ±5 % at
            # alpha = 1 needs 3 sub-boxes per parameter)
            lines.append(f"open at alpha = {', '.join(open_)} (no growing sequence found "
                         f"either): --box-splits {self.splits + 1} or a smaller box may prove it")
        return "\n".join(lines)


# -- the linearisation over the box: interval arithmetic on the closed forms ----------

def _interval_number(e):
    """A SymPy number as the narrowest interval that contains it."""
    iv = mpmath.iv
    if e is sp.pi:
        return iv.pi
    if e is sp.E:
        return iv.e
    if e.is_Rational:
        return iv.mpf(int(e.p)) / iv.mpf(int(e.q))
    return iv.mpf(mpmath.mpf(e))             # a Float: its binary value exactly


def _monotone(f):
    """An increasing function ``f`` (mpmath, point arguments) on intervals."""
    return lambda x: mpmath.iv.mpf([f(x.a), f(x.b)])


#: mpmath's interval arithmetic as a target of ``symbolic.walk`` (sinh, tanh and atan are
#: increasing; cosh through e^x, which encloses it)
INTERVAL = Target("--param-box interval arithmetic", _interval_number, {
    "exp": mpmath.iv.exp, "log": mpmath.iv.log, "sin": mpmath.iv.sin, "cos": mpmath.iv.cos,
    "tan": mpmath.iv.tan, "Abs": abs, "sqrt": mpmath.iv.sqrt, "atan": _monotone(mpmath.atan),
    "sinh": _monotone(mpmath.sinh), "tanh": _monotone(mpmath.tanh),
    "cosh": lambda x: (mpmath.iv.exp(x) + mpmath.iv.exp(-x)) / 2,
    "pow": lambda b, x: mpmath.iv.exp(x * mpmath.iv.log(b))})


#: sub-boxes per parameter for the interval hull of the linearisation
SPLITS = 4


def linearisation_box(plant, a, box: dict) -> dict:
    """{'a1', 'a2', 'b2', 'c1': (lo, hi)} at alpha ``a`` for every plant of ``box``
    ({name: (lowest factor, highest factor)} of the parameter's value; derived parameters
    follow their formula), rounded outwards."""

    # as with_parameters: a derived parameter follows its formula where that depends,
    # transitively, on a boxed one; the others keep their values
    moved = {plant.symbol(n) for n in box}
    while True:
        more = {p.symbol for p in plant.parameters if p.formula is not None
                and p.symbol not in moved and p.formula.free_symbols & moved}
        if not more:
            break
        moved |= more
    values = {p.symbol: (p.formula if p.symbol in moved else p.exact)
              for p in plant.parameters if p.name not in box}
    exprs = {}
    for k, e in plant.linearisation.items():
        e = e.subs(alpha, sp.Rational(a))
        for _ in range(len(plant.parameters) + 1):
            nxt = e.xreplace(values)
            if nxt == e:
                break
            e = nxt
        exprs[k] = e
    names = sorted(box)
    boxed = {plant.symbol(n) for n in names}
    # what does not depend on the box is one exact value (one vertex, no margin)
    fixed = {k: float(e) for k, e in exprs.items() if not e.free_symbols & boxed}
    exprs = {k: e for k, e in exprs.items() if k not in fixed}
    out = {k: [np.inf, -np.inf] for k in exprs}
    with mpmath.workdps(30):
        iv = mpmath.iv
        iv.dps = 30
        for idx in itertools.product(range(SPLITS), repeat=len(names)):
            env = {}
            for n, i in zip(names, idx):
                v = float(plant.parameter(n).exact)
                lo, hi = v * box[n][0], v * box[n][1]
                w = (hi - lo) / SPLITS
                env[plant.symbol(n)] = iv.mpf([lo + i * w, lo + (i + 1) * w if i < SPLITS - 1 else hi])
            for k, e in exprs.items():
                r = evaluate(e, env, INTERVAL)
                out[k][0] = min(out[k][0], float(mpmath.mpf(r.a)))
                out[k][1] = max(out[k][1], float(mpmath.mpf(r.b)))
    return {**{k: (v, v) for k, v in fixed.items()},
            **{k: (lo - 1e-14 * abs(lo), hi + 1e-14 * abs(hi)) for k, (lo, hi) in out.items()}}


class BoxLoop(PredictionLoop):
    """The loop of the nominal C around every plant of a parameter box (see the module
    docstring): ``PredictionLoop`` with the plant side replaced by the box's enclosure."""

    def __init__(self, model, backend, design, box: dict, real="double"):
        super().__init__(model, backend, design, real)
        self.box, self._q = dict(box), {}

    def q_box(self, a):
        """The linearisation's intervals at ``a`` (cached)."""
        if a not in self._q:
            self._q[a] = linearisation_box(self.model.plant, a, self.box)
        return self._q[a]

    def controller_c1(self, a):
        return float(self.model.linearisation(a)[3])

    def plant_vertices(self, a, lo, hi):
        q = self.q_box(a)
        out = []
        ends = (sorted(set(q[k])) for k in ("a1", "a2", "b2", "c1"))
        for a1, a2, b2, c1 in itertools.product(*ends):
            Phi, Gam = self.model.zoh_of(a1, a2, b2)
            G0s = [np.zeros(2)] if self.time_invariant else \
                list(delay_parallelogram(a1, a2, b2, self.T, lo, hi))
            out.append((Phi, Gam, c1, G0s))
        return out

    def plant_margin(self, a, L, H):
        q = self.q_box(a)
        return self.carried(_interpolation_margin(q, self.T, L), H, max(abs(v) for v in q["c1"]))

    def plant_moves(self, a):
        """The plant's (Phi, Gd0, Gamma) at most ``_interpolation_bound`` from the multilinear
        interpolation of the corners' (for a loop whose margin ``plant_margin`` does not
        spell out: behind the tv's hold)."""
        rPhi, rGam = _interpolation_bound(self.q_box(a), self.T)
        e = np.eye(2)
        return ([(rPhi[i, j], {0: np.outer(e[i], e[j])}) for i in range(2) for j in range(2)]
                + [(rGam[i], {1: e[i]}) for i in range(2)]         # Gd0
                + [(rGam[i], {8: e[i]}) for i in range(2)])        # Gamma

    def split_vertices(self, a, lo, hi):
        """Each corner plant's Gd0 paired with the nominal C's model of the same delay (not
        the corner's: the C computes its own), the two as one curve in tau
        (``delay_pair``: 4 vertex pairs and the remainder it leaves out)."""
        q = self.q_box(a)
        nominal = tuple(float(v) for v in self.model.linearisation(a)[:3])
        Gam_c = self.backend.zoh(a)[1]                # the C's Gamma
        out = []
        ends = (sorted(set(q[k])) for k in ("a1", "a2", "b2", "c1"))
        for a1, a2, b2, c1 in itertools.product(*ends):
            Phi, Gam = self.model.zoh_of(a1, a2, b2)
            V, r = delay_pair((a1, a2, b2), nominal, self.T, lo, hi)
            out.append((Phi, Gam, c1, [(Gp, (Gm, Gam_c - Gm)) for Gp, Gm in V], r))
        return out

    def matrix(self, a, tau):
        raise CertifyError("a box has no single loop matrix: its corner plants have")


def _interpolation_bound(q, T):
    """Entrywise bounds (rPhi (2, 2), rGam (2,)) on the distance of the plant's Phi and of its
    Gamma(t), t <= T (Gd0 among them), from the multilinear interpolation of their values at
    the corners of the (a1, a2) box (see the module docstring)."""
    a1m = max(abs(v) for v in q["a1"])
    a2m = max(abs(v) for v in q["a2"])
    b2m = max(abs(v) for v in q["b2"])
    w = np.sqrt(max(a2m, a1m ** 2, 1.0))
    s = np.array([1.0, 1.0 / w, max(b2m, 1e-300) / (w * w)])      # S M S^-1 balanced
    Ms = np.array([[0.0, w, 0.0], [a2m / w, a1m, w], [0.0, 0.0, 0.0]])   # |entries| bound
    growth = T * T * np.exp(np.linalg.norm(Ms, "fro") * T)
    # |d2/da_i^2 X_jk| <= (s_k / s_j) |S E_i S^-1|^2 growth; E_a1 = -e_11 (norm 1), E_a2 = -e_10 (1/w)
    hs = {"a1": (q["a1"][1] - q["a1"][0], 1.0), "a2": (q["a2"][1] - q["a2"][0], 1.0 / w)}
    bound = sum(h * h / 8.0 * e * e * growth for h, e in hs.values())
    scale = np.outer(1.0 / s, s)                                  # (s_k / s_j)
    R = bound * scale * (1 + 1e-12)
    return R[:2, :2], R[:2, 2]


def _interpolation_margin(q, T, L):
    """Entrywise bound (7, 7) on the loop's distance from the multilinear interpolation of its
    values at the corners of the (a1, a2) box (see the module docstring)."""
    rPhi, rGam = _interpolation_bound(q, T)
    k = np.abs(np.r_[0.0, 0.0, 0.0, -L[0], -L[1], -L[2], -L[3]])
    E = np.zeros((N_STATE, N_STATE))
    E[0:2, 0:2] += rPhi
    E[0:2, 2] += 2.0 * rGam                                       # Gamma - Gd0
    E[0:2] += np.outer(rGam, k)                                   # Gd0 u
    return E


_LOOPS: dict = {}


def _init(plant, spec, source_dir, real, design_name):
    _LOOPS.clear()
    _LOOPS["args"] = (plant, spec, source_dir, real, design_name)


def _loop(key, factors=None):
    """The loop of corner plant ``key`` (``factors``), or of the nominal C ("nominal")."""
    if key not in _LOOPS:
        plant, spec, source_dir, real, name = _LOOPS["args"]
        lib = Library(plant.name, source_dir=source_dir, real=real)
        model = Model(plant if factors is None else scaled_plant(plant, factors), spec)
        _LOOPS[key] = loop_for(model, lib, registry.get(name), real)
    return _LOOPS[key]


def _corner_job(args):
    i, factors, a, tau_range, opts = args
    return i, a, lower_bound(_loop(i, factors), a, tau_range, opts)[2]


def _box_job(args):
    a, sub, tau_range, opts, rho_lower = args
    nominal = _loop("nominal")
    loop = BoxLoop(nominal.model, nominal.backend, nominal.design, sub, opts.real)
    return a, upper_bound(loop, a, tau_range, opts, rho_lower)[0]


def sub_boxes(box: dict, splits: int) -> list:
    """The ``splits``^n sub-boxes {name: (lowest factor, highest factor)} that tile ``box``."""
    names = sorted(box)
    edges = {n: np.linspace(1 - box[n], 1 + box[n], splits + 1) for n in names}
    return [{n: (float(edges[n][i]), float(edges[n][i + 1])) for n, i in zip(names, idx)}
            for idx in itertools.product(range(splits), repeat=len(names))]


def certify_box(model, design, tau_range, box: dict, alpha_grid=11, *, splits=2,
                source_dir=None, opts: Options = None, workers=None,
                progress=None) -> BoxCertificate:
    """A decay rate for the nominal C around every plant of ``box`` and every delay sequence.

    The box is tiled into ``splits``^n sub-boxes, each proved with a Lyapunov function of its
    own (the parameters are constant, so a plant needs only the one of its sub-box); the
    lower bound searches periodic delay sequences at every corner plant and the centre.

    Parameters
    ----------
    model : Model
        The nominal plant and design (its C is what runs).
    design : Design or str
    tau_range : (float, float)
        Delays in seconds, 0 <= min <= max <= T.
    box : dict
        {parameter name: relative half-width}, e.g. {'m_k': 0.1, 'k_f': 0.1}.
    alpha_grid : int or sequence of float
        Equally spaced alphas over the design range (1: its middle), or the alphas.
    splits : int
        Sub-boxes per parameter.
    source_dir : path, optional
        The generated C (default: the installed ``ncsgs.generated``).
    opts : Options, optional
        The search's knobs (``certificate.Options``).
    workers : int, optional
        Processes (default: every core; 1 runs in this process).
    progress : callable, optional
        Called with 1 after each corner plant's search and each sub-box's proof.

    Returns
    -------
    BoxCertificate
    """
    design = registry.get(design)
    opts = opts or Options()
    lo, hi = checked_tau(model, tau_range, design)
    if int(splits) < 1:
        raise CertifyError(f"--box-splits must be >= 1, got {splits}")
    points = box_points(box)
    for _, f in points[1:]:
        scaled_plant(model.plant, f)                  # a bad name or value: one line, now
    alphas = alpha_points(model, alpha_grid)
    low = np.zeros((len(points), len(alphas)))
    up = np.full(len(alphas), np.nan)
    subs = sub_boxes(box, int(splits))
    init = (model.plant, model.spec, source_dir, opts.real, design.name)
    # spawned: a forked worker can inherit a lock some thread of the caller held
    with WorkerPool(workers, _init, init, start="spawn") as ex:
        jobs = [(i, f, a, (lo, hi), opts) for i, (_, f) in enumerate(points) for a in alphas]
        for i, a, r in ex.map(_corner_job, jobs, chunksize=len(alphas)):
            low[i, alphas.index(a)] = r
            if progress:
                progress(1)
        worst = low.max(axis=0)
        # the hardest alphas first (closest to instability: the most SDPs), so that the
        # last jobs are short and no worker waits on the others at the end
        jobs = [(a, sub, (lo, hi), opts, w)
                for w, a in sorted(zip(worst, alphas), reverse=True) if w < 1.0
                for sub in subs]
        proved = {a: [] for a in alphas}
        for a, rho in ex.map(_box_job, jobs):
            proved[a].append(np.inf if rho is None else rho)
            if progress:
                progress(1)
    for j, a in enumerate(alphas):
        if proved[a] and max(proved[a]) < 1.0:
            up[j] = max(proved[a])
    return BoxCertificate(design.name, (lo, hi), dict(box), [p for p, _ in points], alphas,
                          up, low, int(splits))
