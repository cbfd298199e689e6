"""``ncsgs certify --largest-range``: how much network a rig's controller is certified for.

At each alpha of a grid, the largest delay bound tau_max (delays in [tau_min, tau_max]) for
which ``certify`` proves a decay rate for every delay sequence, found by bisection over
[tau_min, T] (the certificate is monotone in the bound: one for [tau_min, b] holds on every
range inside it), and, at that bound, the longest run of consecutive samples with a lost
command or sample that it proves when runs are separated by ``gap`` clean ones (``drops``).  The step functions
refuse delays beyond T (NCSGS_E_TAU), so T is the end of the search: a bound of T means the
whole range the C accepts.

``by_bound``: what the C proves at every point of a grid of (alpha, delay bound), and the
gaps of clean samples it proves between runs of M lost packets there (the report's figures
of where the network's physics ends).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ncsgs.errors import CertifyError
from ncsgs.symbolic import designs as registry

from .certificate import GRID_OPTIONS, Options, alpha_points, answers, checked_tau, write_json
from .drops import gap_needed, largest_burst


@dataclass
class Limits:
    """The answer of ``largest_range`` (``to_json``: the CLI's --json)."""

    controller: str
    synthesis: str
    T: float
    tau_min: float
    gap: int
    resolution: float               # seconds: the bisection's last step
    alpha: list
    tau_max: list                   # per alpha, seconds (None: not even [tau_min, tau_min])
    rho: list                       # the decay proved at tau_max (None where none)
    drops_max: list                 # the longest run of losses proved at tau_max every ``gap`` clean
    commands_max: list              # ... of lost commands only

    def to_dict(self) -> dict:
        return {"controller": self.controller, "synthesis": self.synthesis, "T": self.T,
                "tau_min": self.tau_min, "gap": self.gap, "resolution": self.resolution,
                "alpha": self.alpha, "tau_max": self.tau_max, "rho_upper": self.rho,
                "drops_max": self.drops_max, "commands_max": self.commands_max}

    def to_json(self, path):
        write_json(path, self.to_dict())

    def table(self) -> str:
        lines = [f"largest certified delay range of {self.controller} ({self.synthesis}): delays "
                 f"in [{self.tau_min * 1e3:g} ms, tau_max], to {self.resolution * 1e3:.2g} ms; "
                 f"runs of lost commands or samples every {self.gap} clean samples",
                 f"{'alpha':>7}  {'tau_max [ms]':>12}  {'in T':>6}  {'rho upper':>9}  "
                 "longest run: any / commands", "-" * 72]
        for a, t, r, d, c in zip(self.alpha, self.tau_max, self.rho, self.drops_max,
                                 self.commands_max):
            if t is None:
                lines.append(f"{a:7.3f}  {'none':>12}  {'—':>6}  {'—':>9}  —")
                continue
            end = " (all the C accepts)" if t >= self.T else ""
            lines.append(f"{a:7.3f}  {t * 1e3:12.3g}  {t / self.T:6.3f}  {r:9.4f}  "
                         f"{d} / {c}{end}")
        known = [t for t in self.tau_max if t is not None]
        lines.append("the network may delay every command by up to "
                     + (f"{min(known) * 1e3:.3g} ms over the whole range" if len(known) == len(self.tau_max)
                        else "— (not certified at every alpha)"))
        return "\n".join(lines)


def largest_range(model, design, alpha_grid=21, tau_min=0.0, gap=20, steps=6, *,
                  source_dir=None, opts: Options = None, workers=None, progress=None,
                  cache=True) -> Limits:
    """The largest certified delay bound and burst of lost commands at each alpha.

    Parameters
    ----------
    model : Model
    design : Design or str
    alpha_grid : int or sequence of float
        As ``certify``'s.
    tau_min : float
        The smallest delay of the network (seconds), 0 <= tau_min <= T (d T for the NDC
        behind a buffer of d samples, whose bisection runs over [tau_min, d T]).
    gap : int
        Clean samples between two runs of losses (``drops_max``).
    steps : int
        Halvings of [tau_min, T] after its ends (resolution (T - tau_min) / 2^steps).
    source_dir, opts, workers, cache
        As ``certify``'s (``opts.drops`` is ignored: the bisection solves without runs of
        losses, then each bound found once more with them).
    progress : callable, optional
        Called with 1 after each certificate solved or read.

    Returns
    -------
    Limits
    """
    design = registry.get(design)
    T = model.spec.T
    if design.resolved(model.spec).held:
        raise CertifyError("behind the tv's hold the largest range is that of each d's C "
                           "(certify.buffer.largest_buffer: --largest-range --delay-max)")
    reach = design.reach(model.spec)                # d T behind an NDC buffer
    lo, _ = checked_tau(model, (tau_min, reach), design)
    for name, v in (("gap", gap), ("steps", steps)):
        if not (isinstance(v, int) and v >= 1):
            raise CertifyError(f"{name} must be a whole number >= 1, got {v!r}")
    opts = replace(opts or Options(), drops=0)
    alphas = alpha_points(model, alpha_grid)
    span = reach - lo
    best = [None] * len(alphas)          # (fraction, AlphaResult) of the largest certified
    bad = [None] * len(alphas)           # the smallest refuted or open fraction

    def run(points):
        jobs = [(alphas[i], (lo, lo + f * span), opts) for i, f in points]
        return answers(model, design, jobs, source_dir, workers, progress, cache)

    # the ends first: the whole range the C accepts, and the smallest
    ends = [(i, f) for i in range(len(alphas)) for f in (1.0, 0.0)]
    for (i, f), r in zip(ends, run(ends)):
        if r.certified and (best[i] is None or f > best[i][0]):
            best[i] = (f, r)
        elif not r.certified and (bad[i] is None or f < bad[i]):
            bad[i] = f
    for _ in range(steps):
        points = [(i, 0.5 * (best[i][0] + bad[i])) for i in range(len(alphas))
                  if best[i] is not None and bad[i] is not None and bad[i] > best[i][0]]
        if not points:
            break
        for (i, f), r in zip(points, run(points)):
            if r.certified:
                best[i] = (f, r)
            else:
                bad[i] = f
    # the runs of losses from the certificate at each bound found (one more solve an alpha)
    final = [(i, b[0]) for i, b in enumerate(best) if b is not None]
    jobs = [(alphas[i], (lo, lo + f * span), replace(opts, drops=1)) for i, f in final]
    for (i, f), r in zip(final, answers(model, design, jobs, source_dir, workers, progress, cache)):
        if r.certified:
            best[i] = (f, r)
    tau_max, rho, runs = [], [], {"any": [], "commands": []}
    for b in best:
        f, r = b if b is not None else (None, None)
        tau_max.append(None if r is None else float(lo + f * span))
        rho.append(None if r is None else float(r.rho_upper))
        for kind, out in runs.items():
            v = None if r is None or r.drops is None else r.drops.kinds[kind]
            out.append(0 if v is None or not np.isfinite(v.gamma) else
                       int(largest_burst(gap, v.gamma, v.rho, v.recovery)))
    return Limits(design.name, design.synthesis(model.spec).name, T, lo, gap,
                  span / 2 ** steps, alphas, tau_max, rho, runs["any"], runs["commands"])


@dataclass
class ByBound:
    """``by_bound``'s answer: what the C is proved to do on [0, f T] at each (alpha, f)."""

    design: str
    alpha: list
    fractions: list
    results: list                   # [alpha][fraction]: AlphaResult
    drops_at: float | None          # the fraction whose answers bound runs of losses

    def envelope(self) -> np.ndarray:
        """(alpha, fraction) decay proved for every sequence in [0, f T] (NaN: none), the
        smallest certified at f or at any larger bound (a certificate on [0, b] holds on
        every [0, a] inside it)."""
        rho = np.array([[r.rho_upper if r.certified else np.nan for r in row]
                        for row in self.results], float)
        out = np.full_like(rho, np.nan)
        for j in range(rho.shape[1] - 1, -1, -1):
            right = out[:, j + 1] if j + 1 < rho.shape[1] else np.full(rho.shape[0], np.nan)
            out[:, j] = np.fmin(rho[:, j], right)
        return out

    def gaps(self, bursts, kind="any") -> np.ndarray:
        """(alpha, burst) the clean samples proved enough between runs of M lost commands or
        samples (``kind``: "any" or "commands"), at ``drops_at`` (NaN: none proved)."""
        out = np.full((len(self.alpha), len(bursts)), np.nan)
        if self.drops_at is None:
            return out
        j = self.fractions.index(self.drops_at)
        for i, row in enumerate(self.results):
            d = row[j].drops
            v = None if d is None else d.kinds[kind]
            if v is None or not np.isfinite(v.gamma) or v.rho is None or not v.rho < 1:
                continue
            for k, m in enumerate(bursts):
                g = gap_needed(int(m), v.gamma, v.rho, v.recovery)
                out[i, k] = np.nan if g is None else g
        return out


def by_bound(model, design, alphas, fractions, drops_at=None, *, source_dir=None,
             workers=None, progress=None, opts: Options = None, cache=True) -> ByBound:
    """Every (alpha, bound) answer of a grid: the decay proved on [0, f T], or the growth of a
    periodic sequence that breaks it, at each alpha and each fraction f.

    ``certificate.region`` finds the states alone with fewer solves (by bisection); this
    solves every point, for what each proves.

    Parameters
    ----------
    model : Model
    design : Design or str
    alphas : sequence of float
    fractions : sequence of float
        Increasing, each in [0, 1]: the bounds f T of the delays.
    drops_at : float, optional
        One of ``fractions`` whose answers also bound runs of lost commands and samples
        (``Options.drops`` = 1; the growing patterns not searched).
    source_dir, workers, progress, cache
        As ``certify``'s.
    opts : Options, optional
        The search (default ``GRID_OPTIONS``).

    Returns
    -------
    ByBound
    """
    design = registry.get(design)
    opts = opts or GRID_OPTIONS
    fractions = [float(f) for f in fractions]
    if any(b <= a for a, b in zip(fractions, fractions[1:])) or not 0 <= fractions[0] \
            or fractions[-1] > 1:
        raise CertifyError(f"fractions must increase within [0, 1], got {fractions}")
    if drops_at is not None and float(drops_at) not in fractions:
        raise CertifyError(f"drops_at must be one of the fractions, got {drops_at}")
    lossy = replace(opts, drops=1, burst_search=False)
    T = model.spec.T
    alphas = [float(a) for a in alphas]
    jobs = [(a, (0.0, f * T), lossy if f == drops_at else opts) for a in alphas
            for f in fractions]
    found = answers(model, design, jobs, source_dir, workers, progress, cache)
    n = len(fractions)
    return ByBound(design.name, alphas, fractions,
                   [found[i * n:(i + 1) * n] for i in range(len(alphas))],
                   None if drops_at is None else float(drops_at))
