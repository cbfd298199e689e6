"""Lost packets: bursts of them that the certified loop survives, and bursts that break it.

A lost command (the actuator holds, the next step is told: NCSGS_COMMAND_LOST; behind the
tv's hold it is not, and the innovation finds it d - 1 samples later) and a lost sample (the
step predicts; robust then has no acknowledgement) are more modes of the loop (``loops``).  With V = z^T P_c z the switched Lyapunov function that certifies the decay
rate rho of the delivered samples (``certificate.upper_bound``), the same a-posteriori
check (``check.proved``) over the vertices of every lossy transition bounds their growth
gamma in that norm, towards every successor cell:

    V(k+1) <= rho^2 V(k) after a clean transition,   V(k+1) <= gamma^2 V(k) after a lossy one.

A sample index is lossy when its command or its sample (or both) is lost.  A prediction
observer's transition k reads sample k and sends command k; a current estimator's also
corrects with sample k+1, so a run of M lossy indices touches M transitions of the one and
M + 1 of the other (``recovery``).  Every sequence whose runs are at most M lossy indices
long, separated by at least K clean ones, therefore decays at least as fast as

    (gamma^(M+r) rho^(K-r))^(1 / (M + K))   per sample   (r = 0 or 1, ``recovery``),

which is below 1 from the smallest gap K it prints on.  A lost command lets the unstable
plant run open loop for a sample; what it costs is the price of the certificate's norm as
much as of the loop (choosing the norm for both in one SDP, measured on the CE152's tv with
lost commands: gaps 14/16/26 -> 11/12/21 at alpha 0.1/0.5/1 for about 70x the time; not
done).  ``broken`` looks for the largest gap at which a periodic burst pattern (M lost
commands, samples or both, then g clean indices, each phase at one delay of a grid) grows:
the gaps between it and K are the ones neither proved nor refuted.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from . import check, search

#: the longest gap proved (samples), and the longest searched for a pattern that grows
GAP_MAX = 1000
SEARCH_MAX = 100
#: what a lossy index loses: (its command, its sample)
KINDS = {"commands": (True, False), "samples": (False, True), "both": (True, True)}


@dataclass
class Losses:
    """One kind of loss at one alpha: what the certificate proves and what breaks it."""

    gamma: float                 # proved growth of a lossy transition in the norm used
    rho: float                   # the decay of a clean transition proved in that norm
    recovery: int                # 1: a run touches one more transition than it is long
    gap: int | None              # K: the smallest gap proved (None: none up to GAP_MAX)
    decay: float | None          # the decay per sample proved at that gap
    broken_gap: int | None       # the largest gap at which a burst pattern was found to grow
    broken_growth: float | None  # its growth per sample
    broken_kind: str | None      # what its lossy indices lose (``KINDS``)
    broken_taus: tuple = ()      # its delays: (tau of the lossy indices, tau of the others)


@dataclass
class DropResult:
    """What the certificate at one alpha says about runs of up to ``burst`` lossy indices:
    of lost commands only, of lost samples only, and of any mix (``LOSSES``; the verdict's)."""

    burst: int                   # M: the longest run of consecutive lossy sample indices
    rho: float                   # the certificate's decay rate of a clean transition
    kinds: dict                  # {name of LOSSES: Losses}

    @property
    def gap(self) -> int | None:
        """The gap proved for any mix of lost commands and samples."""
        return self.kinds["any"].gap

    def to_dict(self) -> dict:
        return {"burst": self.burst, "rho": float(self.rho),
                "kinds": {k: {**asdict(v), "broken_taus": [float(t) for t in v.broken_taus]}
                          for k, v in self.kinds.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> DropResult:
        return cls(d["burst"], d["rho"], {k: Losses(**{**v, "broken_taus": tuple(v["broken_taus"])})
                                          for k, v in d["kinds"].items()})


def _log_growth(burst, gap, gamma, rho, recovery):
    return (burst + recovery) * math.log(gamma) + (gap - recovery) * math.log(rho)


def gap_needed(burst: int, gamma: float, rho: float, recovery: int = 0) -> int | None:
    """The smallest gap K >= 1 + recovery with gamma^(M+r) rho^(K-r) < 1 (None beyond
    ``GAP_MAX``).

    Parameters
    ----------
    burst : int
        M >= 1.
    gamma : float
        Growth bound of a lossy transition (> 0).
    rho : float
        Decay rate of a clean one, in (0, 1).
    recovery : {0, 1}
        The transitions a run touches beyond its own (``DropResult.recovery``).

    Returns
    -------
    int or None
    """
    if gamma <= 1.0:
        return 1 + recovery
    k = math.floor((burst + recovery) * math.log(gamma) / -math.log(rho)) + 1 + recovery
    return k if k <= GAP_MAX else None


def decay(burst: int, gap: int, gamma: float, rho: float, recovery: int = 0) -> float:
    """The proved decay per sample of runs of ``burst`` lossy indices every ``gap`` clean
    ones (the worst such sequence; see the module docstring)."""
    return math.exp(_log_growth(burst, gap, gamma, rho, recovery) / (burst + gap))


def largest_burst(gap: int, gamma: float, rho: float | None, recovery: int = 0) -> int:
    """The longest run M of lossy indices proved with gaps of ``gap`` clean ones (0: none)."""
    if rho is None or not rho < 1.0 or gap <= recovery:
        return 0
    if gamma <= 1.0:
        return GAP_MAX
    return max(0, math.ceil((gap - recovery) * -math.log(rho) / math.log(gamma)) - 1 - recovery)


class Proof(NamedTuple):
    """What a certificate at one alpha was proved with (``certificate.upper_bound``)."""

    P: list              # Lyapunov matrix per cell, in the coordinates W maps to
    W: np.ndarray        # (7, 7)
    edges: np.ndarray    # the cells' edges (tau)
    cells: list          # ``loops.Cell`` per cell: the clean transitions
    blocks: tuple = None  # (P_xi per cell, P_e) where P = diag(P_xi, mu P_e) (``lmi``)


#: the kinds of loss reported: which lossy transitions each covers, which patterns it searches
LOSSES = {"commands": ("commands",), "samples": ("samples",), "any": ("commands", "samples", "both")}


def lossy_modes(loop, kind="any") -> list:
    """The lossy transitions of ``loop`` that a run of ``kind`` (``LOSSES``) passes through,
    as ``loops.PredictionLoop.matrix`` flags."""
    names = ("lost", "sample_lost", "next_lost") if loop.reads_next_sample else ("lost", "sample_lost")
    modes = [dict(zip(names, bits)) for bits in itertools.product((False, True), repeat=len(names))
             if any(bits)]
    if kind == "commands":
        return [m for m in modes if m["lost"] and not any(v for k, v in m.items() if k != "lost")]
    if kind == "samples":
        return [m for m in modes if not m["lost"]]
    return modes


def recovery(loop, kind) -> int:
    """1 where a run of lost samples touches the transition after it (a current estimator
    corrects transition k -> k+1 with sample k+1), else 0."""
    return int(loop.reads_next_sample and kind != "commands")


def _merged(per_mode, n):
    """Per cell: the vertices of every mode and the largest rounding bound."""
    vertices = [sum((cells[i].vertices for cells in per_mode), []) for i in range(n)]
    rounding = [np.max([cells[i].rounding for cells in per_mode], axis=0) for i in range(n)]
    return vertices, rounding


def growth_of_lossy(proof: Proof, per_mode, P=None) -> float:
    """gamma: the growth of the lossy transitions ``per_mode`` (their ``loops.Cell`` lists
    over the cells of ``proof``) in the norm of ``P`` (default the proof's) towards every
    successor cell, proved as ``check.proved`` proves rates (inf where a cell has no
    enclosure)."""
    if any(len(cells) != len(proof.P) or not all(c.vertices for c in cells) for cells in per_mode):
        return float("inf")
    return check.proved(proof.P if P is None else P, *_merged(per_mode, len(proof.P)), proof.W)


#: the weights of the observer error's block tried for a kind of loss (``reweighted``)
MU = np.logspace(-4, 8, 49)


def reweighted(proof: Proof, per_mode, burst, rec):
    """(gamma, rho) proved with the block-diagonal Lyapunov matrices of ``proof`` reweighted for
    this kind of loss: the error block's weight mu that gives the shortest gap in float64
    (``check.estimate``), then proved like the certificate; None without blocks or a gain.

    The certificate weighs the observer's error for clean transitions only; a lost sample
    leaves it uncorrected, and a heavier or lighter weight can cost less there than it
    gives up in rho."""
    if proof.blocks is None or not per_mode:
        return None
    xi, e = proof.blocks
    Wi = np.linalg.inv(proof.W)
    clean = [[proof.W @ V @ Wi for V in c.vertices] for c in proof.cells]
    lossy, rounding = _merged(per_mode, len(proof.P))
    lossy_w = [[proof.W @ V @ Wi for V in vs] for vs in lossy]
    zero = np.zeros((xi[0].shape[0], e.shape[0]))
    best = None
    for mu in MU:
        P = [np.block([[Pi, zero], [zero.T, mu * e]]) for Pi in xi]
        if xi[0] is xi[-1]:
            P = [P[0]] * len(P)
        rho = check.estimate(P, clean)
        gap = gap_needed(burst, check.estimate(P, lossy_w), rho, rec) if rho < 1 else None
        if gap is not None and (best is None or gap < best[0]):
            best = (gap, P)
    if best is None:
        return None
    P = best[1]
    rho = check.proved(P, [c.vertices for c in proof.cells], [c.rounding for c in proof.cells],
                       proof.W)
    gamma = check.proved(P, lossy, rounding, proof.W)
    return (gamma, rho) if rho < 1.0 and math.isfinite(gamma) else None


def broken(loop, a, tau_range, burst, gap_below, grid=9, kinds=tuple(KINDS)):
    """The largest gap g < ``gap_below`` at which runs of 1..``burst`` lossy indices of one
    of ``kinds`` (``KINDS``) every g clean ones grow, each run's and gap's delay one of
    ``grid`` delays of ``tau_range``: (g, growth per sample, kind, (tau lossy, tau clean)),
    or None."""
    lo, hi = tau_range
    taus = np.linspace(lo, hi, grid) if hi > lo and not loop.time_invariant else np.array([lo])
    made = {}

    def matrix(t, **flags):
        key = (t, tuple(sorted(flags.items())))
        if key not in made:
            made[key] = loop.matrix(a, t, **flags)
        return made[key]

    clean = [matrix(t) for t in taus]

    def burst_product(t, m, cmd, smp):
        """The m lossy transitions of a run at delay t, up to the first clean index."""
        M = np.eye(clean[0].shape[0])
        for k in range(m):
            M = matrix(t, lost=cmd, sample_lost=smp, next_lost=smp and k < m - 1) @ M
        return M

    for g in range(min(gap_below, SEARCH_MAX + 1) - 1, 0, -1):
        inner = [np.linalg.matrix_power(M, g - 1) for M in clean]
        for kind in kinds:
            cmd, smp = KINDS[kind]
            # the last clean transition reads the run's first sample
            last = [matrix(t, next_lost=smp) for t in taus]
            for m in range(burst, 0, -1):
                for i, t_l in enumerate(taus):
                    B = burst_product(t_l, m, cmd, smp)
                    for j in range(len(taus)):
                        growth = search.spectral_radius(last[j] @ inner[j] @ B) ** (1.0 / (m + g))
                        if growth >= 1.0:
                            return g, growth, kind, (float(t_l), float(taus[j]))
    return None


def drop_result(loop, a, tau_range, burst, proof: Proof, rho, max_split=4, grid=9,
                search=True) -> DropResult:
    """``DropResult`` at ``a``: for each kind of ``LOSSES``, the lossy transitions' growth in
    the norm of the certificate's ``proof`` (proved rate ``rho``), the gap it proves, and
    (``search``) the burst patterns that grow."""
    cells = {}                           # the enclosure of each lossy transition, made once
    for m in lossy_modes(loop):
        cells[tuple(m.items())] = loop.cells(a, proof.edges, max_split, **m)
    out = {}
    for kind, patterns in LOSSES.items():
        rec = recovery(loop, kind)
        per_mode = [cells[tuple(m.items())] for m in lossy_modes(loop, kind)]
        gamma, r = growth_of_lossy(proof, per_mode), rho
        gap = gap_needed(burst, gamma, r, rec) if math.isfinite(gamma) else None
        better = reweighted(proof, per_mode, burst, rec)
        if better is not None:
            g2 = gap_needed(burst, *better, rec)
            if g2 is not None and (gap is None or g2 < gap):
                (gamma, r), gap = better, g2
        found = broken(loop, a, tau_range, burst, GAP_MAX + 1 if gap is None else gap, grid,
                       patterns) if search else None
        out[kind] = Losses(gamma, r, rec, gap,
                           None if gap is None else decay(burst, gap, gamma, r, rec),
                           *(found if found else (None, None, None, ())))
    return DropResult(burst, rho, out)


def table(results, dense, burst, gap, certified) -> list:
    """The lines ``Certificate.table`` adds for runs of losses: per alpha of ``results``
    (``AlphaResult``), the gap proved / the largest gap found to grow for each kind."""
    where = "at some gap" if gap is None else f"every {gap} clean samples"
    lines = ["", f"runs of up to {burst} consecutive samples with a lost command (the actuator "
             "holds; the next step is told, but behind the tv's hold its innovation finds it) "
             "or a lost sample (the step predicts), separated by "
             "clean samples: the gap proved / the largest gap at which a periodic pattern grows",
             f"{'alpha':>7}  {'commands':>14}  {'samples':>14}  {'any mix':>14}  "
             "worst pattern found", "-" * 88]
    for r in results:
        d = r.drops
        if d is None:
            lines.append(f"{r.alpha:7.3f}  (no certificate)")
            continue
        cols = [f"{'—' if v.gap is None else v.gap} / {'—' if v.broken_gap is None else v.broken_gap}"
                for v in (d.kinds[k] for k in LOSSES)]
        w = d.kinds["any"]
        worst = "none" if w.broken_gap is None else (
            f"lost {w.broken_kind}, growth {w.broken_growth:.4f}, tau "
            + ", ".join(f"{t * 1e3:.3g}" for t in w.broken_taus) + " ms")
        lines.append(f"{r.alpha:7.3f}  {cols[0]:>14}  {cols[1]:>14}  {cols[2]:>14}  {worst}")
    gaps = [r.drops.gap for r in results + dense if r.drops is not None and r.drops.gap is not None]
    lines.append(f"runs of any mix {where}: "
                 + ("proved at every alpha" if certified else "NOT proved at every alpha")
                 + (f" (the largest gap needed: {max(gaps)})" if gaps else ""))
    return lines


def as_dict(results, burst, gap, certified) -> dict:
    """The certificate JSON's ``drops``: per kind of ``LOSSES``, a list over alpha per field."""
    def col(kind, key):
        return [None if r.drops is None else getattr(r.drops.kinds[kind], key) for r in results]
    keys = ("gamma", "rho", "gap", "decay", "broken_gap", "broken_growth", "broken_kind")
    return {"burst": burst, "gap_required": gap, "certified": certified,
            **{kind: {k: col(kind, k) for k in keys} for kind in LOSSES}}
