"""``ncsgs certify --largest-range``: how much network a rig's controller is certified for.

At each alpha of a grid, the largest delay bound tau_max (delays in [tau_min, tau_max]) for
which ``certify`` proves a decay rate for every delay sequence, found by bisection over
[tau_min, T] (the certificate is monotone in the bound: one for [tau_min, b] holds on every
range inside it), and, at that bound, the longest run of consecutive samples with a lost
command or sample that it proves when runs are separated by ``gap`` clean ones (``drops``).  The step functions
refuse delays beyond T (NCSGS_E_TAU), so T is the end of the search: a bound of T means the
whole range the C accepts.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ncsgs.errors import CertifyError
from ncsgs.symbolic import designs as registry

from .certificate import Options, alpha_points, answers, checked_tau, write_json
from .drops import largest_burst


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
        The smallest delay of the network (seconds), 0 <= tau_min <= T.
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
    lo, _ = checked_tau(model, (tau_min, T))
    for name, v in (("gap", gap), ("steps", steps)):
        if not (isinstance(v, int) and v >= 1):
            raise CertifyError(f"{name} must be a whole number >= 1, got {v!r}")
    opts = replace(opts or Options(), drops=0)
    alphas = alpha_points(model, alpha_grid)
    span = T - lo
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
