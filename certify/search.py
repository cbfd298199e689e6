"""Lower bounds on the worst growth: periodic delay sequences that break a loop.

For any finite set of loop matrices {M(tau_g)}, the growth of a periodic
sequence tau_1 .. tau_p is rho(M(tau_p) ... M(tau_1))^(1/p): a lower bound
on the worst growth over all sequences (the joint spectral radius).
``exhaustive`` tries every period up to ``p_max`` on a grid;
``branch_and_bound`` (after Gripenberg, Linear Algebra Appl. 1996) extends
products while |product|^(1/length), in a scaled norm, can still beat the best
growth found, up to a depth: it finds long periodic sequences without trying
them all.  Both are lower bounds only; upper bounds come from ``lmi`` and
``check``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np


@dataclass
class Growth:
    """A periodic delay sequence and its growth per sample."""

    taus: tuple
    growth: float


def primitive(word) -> tuple:
    """The shortest word whose repetition is ``word`` ((0, 9, 0, 9) -> (0, 9))."""
    n = len(word)
    for p in range(1, n + 1):
        if n % p == 0 and tuple(word[:p]) * (n // p) == tuple(word):
            return tuple(word[:p])
    return tuple(word)


def spectral_radius(M) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def exhaustive(mats, taus, p_max=4) -> Growth:
    """Best periodic sequence of length <= ``p_max`` over the grid (every cyclic word once)."""
    best = Growth((taus[0],), -1.0)
    n = len(mats)
    for p in range(1, p_max + 1):
        for word in itertools.product(range(n), repeat=p):
            if p > 1 and (word[0] != min(word) or len(set(word)) == 1):
                continue                              # rotations and repeats of shorter words
            M = mats[word[0]]
            for k in word[1:]:
                M = mats[k] @ M
            g = spectral_radius(M) ** (1.0 / p)
            if g > best.growth:
                best = Growth(tuple(taus[k] for k in word), g)
    return best


def branch_and_bound(mats, taus, depth=12, start: Growth | None = None, tol=1e-3,
                     max_nodes=200_000, scale=None) -> Growth:
    """The best periodic Growth of length <= ``depth`` found by pruned search.

    A product is extended only while its norm (in the coordinates ``scale``
    makes comparable) could still exceed the best growth found by ``tol``.
    """
    n = len(mats)
    s = np.ones(mats[0].shape[0]) if scale is None else np.asarray(scale, float)
    A = [m * s[:, None] / s[None, :] for m in mats]       # S M S^-1: a better norm
    best = start or Growth((taus[0],), spectral_radius(mats[0]))
    frontier = [((k,), A[k]) for k in range(n)]
    nodes = 0
    for length in range(1, depth + 1):
        nxt = []
        for word, M in frontier:
            g = spectral_radius(M) ** (1.0 / length)
            if g > best.growth:
                best = Growth(tuple(taus[k] for k in primitive(word)), g)
            if length < depth and np.linalg.norm(M, 2) ** (1.0 / length) > best.growth + tol:
                nxt.extend((word + (k,), A[k] @ M) for k in range(n))
            nodes += 1
            if nodes > max_nodes:
                return best
        frontier = nxt
        if not frontier:
            break
    return best
