"""Lost commands: bursts of them that the certified loop survives, and bursts that break it.

A lost command (``loops``: the actuator holds, the next sample tells the controller) is
one more mode of the loop.  With V = z^T P_c z the switched Lyapunov function that
certifies the decay rate rho of the delivered commands (``certificate.upper_bound``),
the same a-posteriori check (``check.proved``) over the lost command's vertices bounds
its growth gamma in that norm, towards every successor cell:

    V(k+1) <= rho^2 V(k) after a delivered command,   V(k+1) <= gamma^2 V(k) after a lost one.

So every sequence whose bursts of consecutive lost commands are at most M long and are
separated by at least K delivered ones decays at least as fast as

    (gamma^M rho^K)^(1 / (M + K))   per sample,

which is below 1 from the smallest gap K with M ln gamma + K ln rho < 0 on.  A lost
command lets the unstable plant run open loop for a sample; what it costs is the price of
the certificate's norm as much as of the loop (choosing the norm for both in one SDP,
measured on the CE152's tv: gaps 14/16/26 -> 11/12/21 at alpha 0.1/0.5/1 for about 70x the
time; not done).  ``broken`` looks for the largest gap at which a periodic burst pattern
(M lost, g delivered, each at one delay of a grid) grows: the gaps between it and K are
the ones neither proved nor refuted.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from . import check, search

#: the longest gap proved (samples), and the longest searched for a pattern that grows
GAP_MAX = 1000
SEARCH_MAX = 100


@dataclass
class DropResult:
    """What the certificate at one alpha says about bursts of up to ``burst`` lost commands."""

    burst: int                   # M: the longest burst of consecutive lost commands
    gamma: float                 # proved growth of a lost command in the certificate's norm
    rho: float                   # the certificate's decay rate of a delivered command
    gap: int | None              # K: the smallest gap proved (None: none up to GAP_MAX)
    decay: float | None          # the decay per sample proved at that gap
    broken_gap: int | None       # the largest gap at which a burst pattern was found to grow
    broken_growth: float | None  # its growth per sample
    broken_taus: tuple = ()      # its delays: (tau of the lost commands, tau of the others)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["broken_taus"] = [float(t) for t in self.broken_taus]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> DropResult:
        return cls(**{**d, "broken_taus": tuple(d.get("broken_taus", ()))})


def gap_needed(burst: int, gamma: float, rho: float) -> int | None:
    """The smallest gap K >= 1 with gamma^burst rho^K < 1 (None beyond ``GAP_MAX``).

    Parameters
    ----------
    burst : int
        M >= 1.
    gamma : float
        Growth bound of a lost command (> 0).
    rho : float
        Decay rate of a delivered one, in (0, 1).

    Returns
    -------
    int or None
    """
    if gamma <= 1.0:
        return 1
    k = math.floor(burst * math.log(gamma) / -math.log(rho)) + 1
    return k if k <= GAP_MAX else None


def decay(burst: int, gap: int, gamma: float, rho: float) -> float:
    """(gamma^burst rho^gap)^(1 / (burst + gap)): the proved decay per sample of bursts of
    ``burst`` lost commands every ``gap`` delivered ones (the worst such sequence)."""
    return math.exp((burst * math.log(gamma) + gap * math.log(rho)) / (burst + gap))


def largest_burst(gap: int, gamma: float, rho: float | None) -> int:
    """The longest burst M proved with gaps of ``gap`` delivered commands (0: none)."""
    if rho is None or not rho < 1.0:
        return 0
    if gamma <= 1.0:
        return GAP_MAX
    return max(0, math.ceil(gap * -math.log(rho) / math.log(gamma)) - 1)


class Proof(NamedTuple):
    """What a certificate at one alpha was proved with (``certificate.upper_bound``)."""

    P: list              # Lyapunov matrix per cell, in the coordinates W maps to
    W: np.ndarray        # (7, 7)
    edges: np.ndarray    # the cells' edges (tau)


def broken(loop, a, tau_range, burst, gap_below, grid=9):
    """The largest gap g < ``gap_below`` at which bursts of 1..``burst`` lost commands every g
    delivered ones grow, each burst's and gap's delay one of ``grid`` delays of ``tau_range``:
    (g, growth per sample, (tau lost, tau delivered)), or None."""
    lo, hi = tau_range
    taus = np.linspace(lo, hi, grid) if hi > lo and not loop.time_invariant else np.array([lo])
    ok = [loop.matrix(a, t) for t in taus]
    lost = [loop.matrix(a, t, lost=True) for t in taus]
    for g in range(min(gap_below, SEARCH_MAX + 1) - 1, 0, -1):
        okg = [np.linalg.matrix_power(M, g) for M in ok]
        for m in range(burst, 0, -1):
            for i, Ml in enumerate(lost):
                Mlm = np.linalg.matrix_power(Ml, m)
                for j, Mo in enumerate(okg):
                    growth = search.spectral_radius(Mo @ Mlm) ** (1.0 / (m + g))
                    if growth >= 1.0:
                        return g, growth, (float(taus[i]), float(taus[j]))
    return None


def drop_result(loop, a, tau_range, burst, proof: Proof, rho, max_split=4, grid=9) -> DropResult:
    """``DropResult`` at ``a``: the lost command's growth in the norm of the certificate's
    ``proof`` (proved rate ``rho``), and the burst patterns that grow."""
    lost_cells = loop.cells(a, proof.edges, max_split, lost=True)
    gamma = float("inf")
    if len(lost_cells) == len(proof.P) and all(c.vertices for c in lost_cells):
        gamma = check.proved(proof.P, [c.vertices for c in lost_cells],
                             [c.rounding for c in lost_cells], proof.W)
    gap = gap_needed(burst, gamma, rho) if math.isfinite(gamma) else None
    found = broken(loop, a, tau_range, burst, GAP_MAX + 1 if gap is None else gap, grid)
    return DropResult(burst, gamma, rho, gap, None if gap is None else decay(burst, gap, gamma, rho),
                      *(found if found else (None, None, ())))
