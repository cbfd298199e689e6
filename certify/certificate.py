"""``certify``: is the loop the generated C runs stable for every delay sequence?

For each alpha of a grid (frozen), the loop z+ = M(alpha, tau_k) z of
``loops`` is examined over tau_k in [tau_min, tau_max]:

* ``rho_frozen``: the worst spectral radius over frozen delays (what pole
  placement controls);
* ``rho_lower``: the largest growth per sample of a periodic delay sequence
  found (``search``); above 1 it is a counterexample;
* ``rho_upper``: a decay rate proved for *every* sequence by a switched
  quadratic Lyapunov function (``lmi``) over rigorous enclosures of the cells
  of tau (``enclosure``), re-checked outside the solver (``check``); None
  where none was found.

Between the grid's alphas a dense re-check (the midpoints, each certified
with its own Lyapunov function) supports the claim for the whole range.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sl

from ncsgs.errors import CertifyError
from ncsgs.pool import WorkerPool, cores
from ncsgs.runtime import Library
from ncsgs.runtime.capi import generated_dir
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.synthesis.store import widest_run

from . import check, drops, lmi, search, store
from .drops import DropResult, Proof, drop_result
from .known import KNOWN_FAILURES
from .loops import PredictionLoop


def write_json(path, data: dict):
    """``data`` as indented JSON with a final newline (the CLI's --json files)."""
    with open(path, "w") as fh:
        json.dump(data, fh, indent=2)
        fh.write("\n")


@dataclass
class AlphaResult:
    """The certificate at one frozen alpha."""

    alpha: float
    rho_frozen: float
    rho_lower: float
    rho_upper: float | None
    worst: search.Growth
    solves: int = 0
    drops: DropResult | None = None     # runs of lost commands or samples (``Options.drops``)

    def to_dict(self) -> dict:
        return {"alpha": float(self.alpha), "rho_frozen": float(self.rho_frozen),
                "rho_lower": float(self.rho_lower),
                "rho_upper": None if self.rho_upper is None else float(self.rho_upper),
                "worst": {"taus": [float(t) for t in self.worst.taus],
                          "growth": float(self.worst.growth)},
                "solves": int(self.solves),
                "drops": None if self.drops is None else self.drops.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> AlphaResult:
        return cls(d["alpha"], d["rho_frozen"], d["rho_lower"], d["rho_upper"],
                   search.Growth(tuple(d["worst"]["taus"]), d["worst"]["growth"]), d["solves"],
                   None if d.get("drops") is None else DropResult.from_dict(d["drops"]))

    @property
    def certified(self) -> bool:
        return self.rho_upper is not None and self.rho_upper < 1.0


@dataclass
class Certificate:
    """The answer of ``certify`` (see the module docstring); ``to_json`` is the CLI's --json."""

    controller: str
    synthesis: str
    tau: tuple
    results: list
    dense: list = field(default_factory=list)
    burst: int = 0                 # runs of up to this many lossy samples (0: none asked)
    gap: int | None = None         # ... separated by at least this many clean (None: any)

    @property
    def alpha(self):
        return [r.alpha for r in self.results]

    @property
    def certified(self) -> bool:
        """Every alpha certified; with ``burst``, also its runs of lost commands or samples at
        ``gap`` (without a gap: at some gap)."""
        rows = self.results + self.dense
        return all(r.certified for r in rows) and (not self.burst or self.drops_certified)

    @property
    def by_alpha(self) -> list:
        """The answers at the grid's alphas and the midpoints, in order of alpha."""
        return sorted(self.results + self.dense, key=lambda r: r.alpha)

    @property
    def certified_alphas(self) -> tuple | None:
        """(lo, hi): the widest run of neighbouring alphas (grid and midpoints) all certified,
        the operating range to narrow a plant's design range to; None if no alpha is."""
        rows = self.by_alpha
        return widest_run([r.alpha for r in rows], [r.certified for r in rows])

    @property
    def drops_certified(self) -> bool:
        """Runs of up to ``burst`` lossy samples every ``gap`` clean ones (any gap if None)
        proved at every alpha."""
        return all(r.drops is not None and r.drops.gap is not None
                   and (self.gap is None or r.drops.gap <= self.gap)
                   for r in self.results + self.dense)

    @property
    def counterexample(self):
        """The worst periodic sequence found, if it grows (None otherwise)."""
        worst = max(self.results, key=lambda r: r.rho_lower)
        if worst.rho_lower < 1.0:
            return None
        return {"alpha": worst.alpha, "taus": list(worst.worst.taus), "growth": worst.rho_lower}

    def to_dict(self) -> dict:
        return {"controller": self.controller, "synthesis": self.synthesis,
                "tau": list(self.tau), "alpha": self.alpha,
                "rho_frozen": [r.rho_frozen for r in self.results],
                "rho_upper": [r.rho_upper for r in self.results],
                "rho_lower": [r.rho_lower for r in self.results],
                "certified": self.certified, "counterexample": self.counterexample,
                "dense_alpha": [r.alpha for r in self.dense],
                "dense_rho_upper": [r.rho_upper for r in self.dense],
                **({"drops": drops.as_dict(self.results, self.burst, self.gap,
                                           self.drops_certified)} if self.burst else {})}

    def to_json(self, path):
        write_json(path, self.to_dict())

    def table(self) -> str:
        """One line per alpha: frozen rho, certified upper bound, lower bound, verdict."""
        lines = [f"certify {self.controller} ({self.synthesis}) for tau in "
                 f"[{self.tau[0]:g}, {self.tau[1]:g}] s",
                 f"{'alpha':>7}  {'rho frozen':>10}  {'rho upper':>10}  {'rho lower':>10}  verdict",
                 "-" * 56]
        for r in self.results:
            up = "—" if r.rho_upper is None else f"{r.rho_upper:.4f}"
            if r.certified:
                verdict = "certified" + (" (tight)" if r.rho_upper - r.rho_lower < 0.02 else "")
            elif r.rho_lower >= 1:
                verdict = "NOT stable: " + ", ".join(f"{t * 1e3:.3g}" for t in r.worst.taus) + " ms"
            else:
                verdict = "not certified"
            lines.append(f"{r.alpha:7.3f}  {r.rho_frozen:10.4f}  {up:>10}  {r.rho_lower:10.4f}  {verdict}")
        if self.dense:
            ok = sum(r.certified for r in self.dense)
            worst = max((r.rho_upper for r in self.dense if r.rho_upper is not None), default=None)
            lines.append(f"dense re-check between the grid's alphas: {ok}/{len(self.dense)} certified"
                         + (f", worst rho upper {worst:.4f}" if worst is not None else ""))
        if self.burst:
            lines += drops.table(self.results, self.dense, self.burst, self.gap,
                                 self.drops_certified)
        bursts = "" if not self.burst else (
            f", with runs of up to {self.burst} lossy samples "
            + ("at the gaps above" if self.gap is None else f"every {self.gap} clean ones"))
        lines.append(f"CERTIFIED for every delay sequence in the range{bursts}" if self.certified else
                     "not certified" + (f": counterexample at alpha = {self.counterexample['alpha']:g}, "
                                        f"growth {self.counterexample['growth']:.4f} per sample"
                                        if self.counterexample else ""))
        return "\n".join(lines)


@dataclass
class Options:
    """Knobs of the search; the defaults are what ``ncsgs certify`` uses."""

    cells: int = 8                 # cells of tau for the Lyapunov function (and the gains' tables)
    lyapunov: str = "auto"         # "switched", "common", or auto: switched where the loop moves with tau
    search_grid: int = 9           # tau grid of the counterexample search
    exhaustive_period: int = 4
    bnb_depth: int = 10
    bnb_nodes: int = 5000
    frozen_grid: int = 41
    real: str = "double"
    tol: float = 2e-3
    max_split: int = 4             # halvings of a cell whose gain enclosure is unbounded
    drops: int = 0                 # runs of up to this many lost commands or samples (``drops``)
    burst_search: bool = True      # with drops: also search the burst patterns that grow


#: the search over a grid of delay bounds (``region``, ``limits.by_bound``): coarser than
#: ``certify``'s (one Lyapunov matrix, 4 cells)
GRID_OPTIONS = Options(cells=4, lyapunov="common", bnb_depth=8, max_split=1)


def _scale(loop, a, lo):
    """Diagonal scaling of ``loop``'s coordinates at ``a`` to comparable units (MU, MU per
    sample; beyond the seven the commands in an NDC buffer as u, the x1 of the tv's hold as
    x1), with the gains of a command delayed by ``lo``."""
    model = loop.model
    L = loop.controller(a, loop.plant_tau(lo))[3]
    c1 = float(model.linearisation(a)[3])
    T = model.spec.T
    la = abs(L[3]) if L[3] != 0 else 1.0
    extra = c1 if loop.held else 1.0
    return np.r_[c1, c1 * T, 1.0, c1, c1 * T, 1.0, la, np.full(loop.n_state - 7, extra)]


def error_coordinates(n=7) -> np.ndarray:
    """E: coordinates (x1, x2, u_h, x_a, the buffer's q, e1, e2, e_u) = E z with e = x - x^,
    e_u = u_h - u^p.  The loop is block triangular in them when the observer's error does not
    depend on the state (it is told the delay the plant sees, or there is none)."""
    E = np.zeros((n, n))
    E[0, 0] = E[1, 1] = E[2, 2] = E[3, 6] = 1.0
    for j in range(n - 7):
        E[4 + j, 7 + j] = 1.0
    for i in range(3):
        E[n - 3 + i, i], E[n - 3 + i, 3 + i] = 1.0, -1.0
    return E


def error_order(n=7) -> list:
    """The indices of ``_scale``'s vector in ``error_coordinates``' order."""
    return [0, 1, 2, 6, *range(7, n), 3, 4, 5]


#: relative size below which a block counts as zero (rounding of exact cancellations)
DECOUPLED = 1e-10


def normaliser(M, scale):
    """W with W M W^-1 well conditioned for Lyapunov matrices: the Cholesky factor of the
    Lyapunov matrix of M at a rate halfway between its spectral radius and 1 (in ``scale``'s
    units first), so that the SDP's matrices stay near the identity."""
    S = np.diag(scale)
    Ms = S @ M @ np.linalg.inv(S)
    rho = min(0.5 * (search.spectral_radius(Ms) + 1.0), 0.995)
    with warnings.catch_warnings():
        # a preconditioner only (``check`` proves whatever it gives): SciPy warns about its
        # Kronecker system for strongly non-normal loops (the pendulum's), P is still usable
        warnings.simplefilter("ignore", sl.LinAlgWarning)
        P = sl.solve_discrete_lyapunov((Ms / rho).T, np.eye(M.shape[0]))
    P = 0.5 * (P + P.T)
    return np.linalg.cholesky(P / np.max(np.diag(P))).T @ S


def _cascade(verts, lyapunov, rho_lower):
    """Block-diagonal Lyapunov functions diag(P_xi, mu P_e) for block-triangular vertices.

    ``verts`` are the cells' vertices in normalised error coordinates; the plant-and-
    controller block (4 states) gets a switched SDP of its own, the observer-error
    block (3 states) a common one at the same rate (its own decay is much faster;
    asking no more keeps its matrix well conditioned), and mu weighs the coupling
    (chosen in float64; ``check`` then proves what the combination gives).
    Yields candidates, tightest first.
    """
    nb = verts[0][0].shape[0] - 3            # the plant-and-controller block
    xi = [[V[:nb, :nb] for V in c] for c in verts]
    err = [[V[nb:, nb:] for c in verts for V in c]]
    rho_xi = max(search.spectral_radius(m) for c in xi for m in c)
    for a in lmi.candidates(xi, lyapunov, max(rho_lower, rho_xi)):
        b = lmi.solve(err, "common", a.rho / 1.01)
        if b is None:
            continue
        best = None
        for mu in np.logspace(-2, 6, 17):
            P = [np.block([[Pi, np.zeros((nb, 3))], [np.zeros((3, nb)), mu * b.P[0]]])
                 for Pi in a.P]
            if a.P[0] is a.P[-1]:
                P = [P[0]] * len(P)
            est = check.estimate(P, verts)
            if best is None or est < best[0]:
                best = (est, P)
        yield lmi.LyapunovSolution(best[1], a.rho, a.solves + b.solves, (a.P, b.P[0]))


def _lyapunov(cells, scale, lyapunov, rho_lower):
    """Candidates (LyapunovSolution, W): block-triangular fast path, else the full SDP.

    W maps the loop's coordinates to those the Lyapunov matrices live in.
    """
    mid = cells[len(cells) // 2]
    centre = np.mean(mid.vertices, axis=0)
    n = centre.shape[0]
    nb = n - 3                               # the plant-and-controller block
    E = error_coordinates(n)
    Ei = np.linalg.inv(E)
    err = [[E @ V @ Ei for V in c.vertices] for c in cells]
    size = max(np.max(np.abs(V)) for c in err for V in c)
    if max(np.max(np.abs(V[nb:, :nb])) for c in err for V in c) <= DECOUPLED * size:
        se = scale[error_order(n)]
        Ce = E @ centre @ Ei
        W = np.zeros((n, n))
        W[:nb, :nb] = normaliser(Ce[:nb, :nb], se[:nb])
        W[nb:, nb:] = normaliser(Ce[nb:, nb:], se[nb:])
        W = W @ E
        Wi = np.linalg.inv(W)
        for sol in _cascade([[W @ V @ Wi for V in c.vertices] for c in cells], lyapunov,
                            rho_lower):
            yield sol, W
        return
    W = normaliser(centre, scale)
    Wi = np.linalg.inv(W)
    for sol in lmi.candidates([[W @ V @ Wi for V in c.vertices] for c in cells], lyapunov,
                              rho_lower):
        yield sol, W


def lower_bound(loop, a, tau_range, opts: Options):
    """(rho_frozen, worst periodic sequence found, rho_lower) of ``loop`` at ``a``."""
    lo, hi = tau_range
    taus = np.linspace(lo, hi, opts.frozen_grid) if hi > lo else np.array([lo])
    rho_frozen = float(np.max(search.radii(np.array(loop.matrices(a, taus)))))
    grid = np.linspace(lo, hi, opts.search_grid) if hi > lo and not loop.time_invariant \
        else np.array([lo])
    mats = loop.matrices(a, grid)
    worst = search.exhaustive(mats, list(grid), min(opts.exhaustive_period, 4 if len(grid) <= 9 else 3))
    if len(grid) > 1:
        worst = search.branch_and_bound(mats, list(grid), opts.bnb_depth, worst,
                                        scale=_scale(loop, a, lo),
                                        max_nodes=opts.bnb_nodes)
    return rho_frozen, worst, max(worst.growth, rho_frozen)


def upper_bound(loop, a, tau_range, opts: Options, rho_lower):
    """(the decay rate proved for every delay sequence, or None; SDPs solved; its ``Proof``,
    or None)."""
    lo, hi = tau_range
    n_cells = 1 if loop.time_invariant or hi == lo else opts.cells
    edges = loop.cell_edges(lo, hi, n_cells)
    cells = loop.cells(a, edges, opts.max_split)
    if any(not c.vertices for c in cells):              # an unbounded enclosure: no certificate
        return None, 0, None
    vertices, rounding = [c.vertices for c in cells], [c.rounding for c in cells]
    scale = _scale(loop, a, lo)
    solves = 0
    lyapunov = opts.lyapunov
    if lyapunov == "auto":          # switched where the loop moves with the delay it is told
        lyapunov = "switched" if loop.design.depends_on_tau else "common"
    for sol, W in _lyapunov(cells, scale, lyapunov, rho_lower):
        solves = sol.solves
        rho = check.proved(sol.P, vertices, rounding, W)
        if rho < 1.0:
            return rho, solves, Proof(sol.P, W, edges, cells, sol.blocks)
    return None, solves, None


def certify_alpha(loop, a, tau_range, opts: Options) -> AlphaResult:
    """The certificate at one alpha (see the module docstring); with ``opts.drops``, what it
    proves about runs of lost commands and samples (``drops``)."""
    rho_frozen, worst, rho_lower = lower_bound(loop, a, tau_range, opts)
    if rho_lower >= 1.0:
        return AlphaResult(a, rho_frozen, rho_lower, None, worst)
    rho, solves, proof = upper_bound(loop, a, tau_range, opts, rho_lower)
    lost = None
    if opts.drops and proof is not None:
        lost = drop_result(loop, a, tau_range, opts.drops, proof, rho, opts.max_split,
                           opts.search_grid, search=opts.burst_search)
    return AlphaResult(a, rho_frozen, rho_lower, rho, worst, solves, lost)


# -- over the alpha range, in worker processes ---------------------------------------

_WORKER: dict = {}


def _init_worker(plant, spec, source_dir, real, design_name):
    model = Model(plant, spec)
    lib = Library(plant.name, source_dir=source_dir, real=real)
    _WORKER["loop"] = loop_for(model, lib, registry.get(design_name), real)


def _run_one(args):
    a, tau_range, opts = args
    return certify_alpha(_WORKER["loop"], a, tau_range, opts)


def answers(model, design, jobs, source_dir=None, workers=None, progress=None, cache=True):
    """``certify_alpha`` of ``design`` for each job (alpha, tau_range, opts; one ``opts.real``),
    in order: read from the certificate store (``store``) where this C, design, job and code
    were certified before, the rest computed in worker processes and stored.  ``progress``
    is called with 1 per job."""
    if not jobs:
        return []
    real = jobs[0][2].real
    c_key = store.c_key(source_dir or generated_dir(), model.plant.name)
    keys = [store.key(model, c_key, real, design.name, a, tau, opts) for a, tau, opts in jobs]
    out = [None] * len(jobs)
    if cache:
        for i, k in enumerate(keys):
            d = store.load(k)
            try:
                out[i] = None if d is None else AlphaResult.from_dict(d)
            except (KeyError, TypeError):
                out[i] = None                  # a file of another layout: computed again
            if out[i] is not None and progress:
                progress(1)
    todo = [i for i, r in enumerate(out) if r is None]
    if todo:
        init = (model.plant, model.spec, source_dir, real, design.name)
        with WorkerPool(min(workers or cores(), len(todo)), _init_worker, init) as pool:
            for i, r in zip(todo, pool.map(_run_one, [jobs[i] for i in todo])):
                out[i] = r
                store.save(keys[i], r.to_dict())
                if progress:
                    progress(1)
    return out


def loop_for(model, backend, design, real="double"):
    """The loop model of ``design`` (every design with a step function in the C) as the
    backend's C was generated: with the synthesis and the NDC buffer its model card records
    (the estimator, the gains' form and the loop's states follow them), whatever
    ``model.spec`` asks."""
    if not design.has_step:
        raise CertifyError(f"design {design.name} has no sampled loop to certify (it runs as "
                           "analog dynamics)")
    built = getattr(backend, "design", None)
    if built is not None:
        info = built(design.name)
        changes = {}
        if info.synthesis != design.synthesis(model.spec).name:
            changes["synthesis"] = info.synthesis
        # the C's d (its NDC buffer or tv hold; none: 1), not the spec's
        buffer = max((info.traits or {}).get("buffer", 0), 1)
        if design.buffers and buffer != model.spec.buffer:
            changes["delay_max"] = buffer * model.spec.T if buffer > 1 else None
        if changes:
            model = Model(model.plant, model.spec.replace(**changes))
    return PredictionLoop(model, backend, design.resolved(model.spec), real)


def checked_tau(model, tau_range, design=None) -> tuple:
    """(tau_min, tau_max) in seconds, or a ``CertifyError`` unless 0 <= min <= max <= T (d T
    for ``design`` behind an NDC buffer of d samples: ``model.spec.delay_max``)."""
    T = model.spec.T
    reach = T if design is None else design.reach(model.spec)
    lo, hi = (float(v) for v in tau_range)
    if not (0.0 <= lo <= hi <= reach * (1 + 1e-12)) or not np.isfinite([lo, hi]).all():
        bound = "T" if reach == T else f"{reach / T:g}T (the NDC buffer)"
        raise CertifyError(f"tau must satisfy 0 <= MIN <= MAX <= {bound} = {reach:g} s, got "
                           f"[{lo:g}, {hi:g}]")
    return lo, min(hi, reach)


def alpha_points(model, alpha_grid) -> list:
    """``alpha_grid`` equally spaced alphas over the design range (one: its middle), or the
    alphas given."""
    if not np.isscalar(alpha_grid):
        return [float(a) for a in alpha_grid]
    n = int(alpha_grid)
    if n < 1:
        raise CertifyError(f"alpha grid must have at least 1 point, got {alpha_grid}")
    a_lo, a_hi = (float(v) for v in model.plant.alpha_range)
    return [float(a) for a in np.linspace(a_lo, a_hi, n)] if n > 1 else [0.5 * (a_lo + a_hi)]


def certify(model, design, tau_range, alpha_grid=21, *, source_dir=None, opts: Options = None,
            workers=None, dense=True, progress=None, cache=True, gap=None) -> Certificate:
    """Certify ``design`` on ``model``'s plant for delays in ``tau_range`` (seconds).

    Parameters
    ----------
    model : Model
    design : Design or str
    tau_range : (float, float)
        0 <= tau_min <= tau_max <= T: the delays the network may give a command.
    alpha_grid : int or sequence of float
        Number of equally spaced alphas over the design range, or the alphas.
    source_dir : path, optional
        The generated C to certify (default: the installed ``ncsgs.generated``).
    opts : Options
    workers : int, optional
        Worker processes (default: all cores; 1 runs in this process).
    dense : bool
        Also certify the midpoints between the grid's alphas.
    progress : callable, optional
        Called with 1 after each alpha.
    cache : bool
        Read the alphas certified before for this C, design, range, options and code from
        the certificate store (``certify.store``); False computes every one again.
    gap : int, optional
        With ``opts.drops`` = M: certified only if runs of up to M samples with a lost
        command or sample, separated by ``gap`` clean ones, are proved at every alpha
        (default: at some gap).

    Returns
    -------
    Certificate
    """
    design = registry.get(design)
    opts = opts or Options()
    lo, hi = checked_tau(model, tau_range, design)
    if not (isinstance(opts.drops, int) and opts.drops >= 0):
        raise CertifyError(f"drops must be a whole number >= 0, got {opts.drops!r}")
    if gap is not None and not (isinstance(gap, int) and gap >= 1):
        raise CertifyError(f"gap must be a whole number >= 1, got {gap!r}")
    alphas = alpha_points(model, alpha_grid)
    mids = [0.5 * (x + y) for x, y in zip(alphas[:-1], alphas[1:])] if dense else []
    jobs = [(a, (lo, hi), opts) for a in alphas + mids]
    results = answers(model, design, jobs, source_dir, workers, progress, cache)
    return Certificate(design.name, design.synthesis(model.spec).name, (lo, hi),
                       results[:len(alphas)], results[len(alphas):], opts.drops, gap)


__all__ = ["certify", "certify_alpha", "Certificate", "AlphaResult", "Options", "loop_for"]


@dataclass
class DesignVerdict:
    """One row of ``verify_designs``: a design on its documented delay range."""

    design: str
    tau: tuple
    certificate: Certificate
    known_failure: dict | None

    @property
    def ok(self) -> bool:
        """Certified, or a recorded failure that still fails as recorded."""
        if self.known_failure is None:
            return self.certificate.certified
        return not self.certificate.certified and self.certificate.counterexample is not None


def verify_designs(model, source_dir=None, alpha_grid=11, workers=None, progress=None,
                   designs=None) -> list:
    """Certify every design with a sampled loop on its documented range (``Design.delays``).

    Parameters
    ----------
    model : Model
    source_dir : path, optional
        The generated C (default: the installed ``ncsgs.generated``).
    alpha_grid : int or sequence of float
        As ``certify``'s.
    workers : int, optional
    progress : callable, optional
        Called with 1 after each alpha.
    designs : sequence of Design, optional
        The designs to certify (default: the whole registry).

    Returns
    -------
    list of DesignVerdict
        One per design: certified, or a recorded failure that still fails (``known``).
    """
    rows = []
    for d in designs or registry.REGISTRY:
        d = d.resolved(model.spec)              # the NDC on [0, d T] behind its buffer
        if d.delays is None or not d.has_step:
            continue
        tau = (d.delays[0] * model.spec.T, d.delays[1] * model.spec.T)
        cert = certify(model, d, tau, alpha_grid, source_dir=source_dir, workers=workers,
                       progress=progress)
        known = KNOWN_FAILURES.get(d.name)
        rows.append(DesignVerdict(d.name, tau, cert,
                                  known if known and known["synthesis"] == cert.synthesis else None))
    return rows


def _narrower(cert) -> str:
    """Where a design is certified when it is not on the whole range: the alphas to keep."""
    bad = [f"{r.alpha:g}" for r in cert.by_alpha if not r.certified]
    span = cert.certified_alphas
    keep = "at no alpha" if span is None else f"on alpha in [{span[0]:g}, {span[1]:g}]"
    return f" at alpha = {', '.join(bad)}; certified {keep} (narrow the plant's alpha_range)"


def format_verdicts(rows) -> str:
    head = ("design", "tau range [s]", "max rho upper", "max rho lower", "result")
    body = []
    for r in rows:
        c = r.certificate
        ups = [x.rho_upper for x in c.results + c.dense]
        up = "—" if any(u is None for u in ups) else f"{max(ups):.4f}"
        low = max(x.rho_lower for x in c.results)
        if r.known_failure is not None:
            res = ("known failure (certify/known.py): " + r.known_failure["why"]) if r.ok else \
                "FAIL: the recorded failure no longer fails; update certify/known.py"
        else:
            res = "certified" if r.ok else "FAIL: not certified" + _narrower(c)
        name = r.design if len(registry.get(r.design).syntheses) < 2 else \
            f"{r.design} ({c.synthesis})"
        body.append((name, f"[{r.tau[0]:g}, {r.tau[1]:g}]", up, f"{low:.4f}", res))
    w = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
    out = ["Switching stability of the generated C on each design's documented delay range "
           "(every delay sequence; ncsgs certify):",
           "  ".join(h.ljust(x) for h, x in zip(head, w)).rstrip(), "  ".join("-" * x for x in w)]
    out += ["  ".join(c.ljust(x) for c, x in zip(b, w)).rstrip() for b in body]
    return "\n".join(out)


#: states of a point of the certified region
CERTIFIED, REFUTED, OPEN = 1, -1, 0


def region_state(r: AlphaResult) -> int:
    """The state of one point of the certified region: certified, refuted or open."""
    return CERTIFIED if r.certified else REFUTED if r.rho_lower >= 1 else OPEN


def region(model, design, alphas, fractions, source_dir=None, workers=None, progress=None,
           opts: Options = None, cache=True, known=()):
    """The certified region: state[i, j] for alpha_i and delays in [0, fractions[j] T].

    ``CERTIFIED`` (a decay rate is proved for every sequence), ``REFUTED`` (a
    periodic sequence grows) or ``OPEN`` (neither was found).  Coarser search
    settings than ``certify`` (common Lyapunov function, 4 cells) by default.

    The region is monotone in the delay bound: a certificate for [0, b] holds on every
    [0, a] inside it, a counterexample in [0, a] lies in every [0, b] around it.  So at each
    alpha the states are found by bisection over the sorted fractions, and the ones between
    are inferred from a certificate or a counterexample actually found (sound, and about
    half the solves of computing every point); only an ``OPEN`` point leaves both sides
    to compute.  ``known``: ``Certificate``s of the same C and design on ranges [0, f T]
    (``verify_designs``'), whose answers at the region's alphas settle the bounds below f
    (certified) or above it (refuted) before any solve.
    """
    design = registry.get(design)
    opts = opts or GRID_OPTIONS
    fractions = np.asarray(fractions, float)
    if np.any(np.diff(fractions) <= 0):
        raise CertifyError(f"fractions must increase, got {list(fractions)}")
    alphas = [float(a) for a in alphas]
    states = np.full((len(alphas), len(fractions)), np.nan)
    for cert in known:
        if cert.tau[0] != 0.0:
            continue
        f = cert.tau[1] / model.spec.T
        for r in cert.results + cert.dense:
            for i, a in enumerate(alphas):
                if abs(a - r.alpha) <= 1e-12 * max(1.0, abs(a)):
                    st = region_state(r)
                    if st == CERTIFIED:
                        states[i, fractions <= f * (1 + 1e-12)] = CERTIFIED
                    elif st == REFUTED:
                        states[i, fractions >= f * (1 - 1e-12)] = REFUTED
    pending = []                                       # the unknown span of each alpha
    for i in range(len(alphas)):
        unknown = np.flatnonzero(np.isnan(states[i]))
        if len(unknown):
            pending.append((i, int(unknown[0]), int(unknown[-1])))
        if progress and len(fractions) - len(unknown):
            progress(len(fractions) - len(unknown))
    while pending:
        mids = [(i, (lo + hi) // 2) for i, lo, hi in pending]
        jobs = [(alphas[i], (0.0, float(fractions[j]) * model.spec.T), opts) for i, j in mids]
        found = [region_state(r) for r in answers(model, design, jobs, source_dir, workers,
                                             cache=cache)]
        spans = []
        for (i, lo, hi), (_, j), st in zip(pending, mids, found):
            if st == CERTIFIED:
                states[i, lo:j + 1] = CERTIFIED
                spans.append((i, j + 1, hi))
            elif st == REFUTED:
                states[i, j:hi + 1] = REFUTED
                spans.append((i, lo, j - 1))
            else:
                states[i, j] = OPEN
                spans += [(i, lo, j - 1), (i, j + 1, hi)]
            if progress:              # the points this answer settled
                progress({CERTIFIED: j - lo + 1, REFUTED: hi - j + 1}.get(st, 1))
        pending = [(i, lo, hi) for i, lo, hi in spans if lo <= hi]
    return states.astype(int)
