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


def radii(Ms) -> np.ndarray:
    """The spectral radius of each matrix of a stack (k, n, n)."""
    return np.max(np.abs(np.linalg.eigvals(Ms)), axis=-1)


def exhaustive(mats, taus, p_max=4) -> Growth:
    """Best periodic sequence of length <= ``p_max`` over the grid (every cyclic word once)."""
    best = Growth((taus[0],), -1.0)
    n = len(mats)
    for p in range(1, p_max + 1):
        words = [w for w in itertools.product(range(n), repeat=p)
                 if p == 1 or (w[0] == min(w) and len(set(w)) > 1)]   # no rotations, repeats
        if not words:
            continue
        W = np.array(words)
        M = np.asarray(mats)[W[:, 0]]
        for k in range(1, p):
            M = np.asarray(mats)[W[:, k]] @ M
        g = radii(M) ** (1.0 / p)
        i = int(np.argmax(g))                        # the first of the largest, as in order
        if g[i] > best.growth:
            best = Growth(tuple(taus[k] for k in words[i]), float(g[i]))
    return best


def branch_and_bound(mats, taus, depth=12, start: Growth | None = None, tol=1e-3,
                     max_nodes=200_000, scale=None) -> Growth:
    """The best periodic Growth of length <= ``depth`` found by pruned search.

    A product is extended only while its norm (in the coordinates ``scale``
    makes comparable) could still exceed the best growth found by ``tol``.
    Each length is one stack of products: the words are taken in the order of a
    depth-by-depth scan, each compared with the best found before it (a running
    maximum), so the result is that of the scan one word at a time.
    """
    n = len(mats)
    s = np.ones(mats[0].shape[0]) if scale is None else np.asarray(scale, float)
    A = np.array([m * s[:, None] / s[None, :] for m in mats])     # S M S^-1: a better norm
    best = start or Growth((taus[0],), spectral_radius(mats[0]))
    words, M = [(k,) for k in range(n)], A.copy()
    nodes = 0
    for length in range(1, depth + 1):
        stop = nodes + len(words) > max_nodes
        if stop:                                      # the scan ends after this word
            words, M = words[:max_nodes - nodes + 1], M[:max_nodes - nodes + 1]
        g = radii(M) ** (1.0 / length)
        running = np.maximum.accumulate(np.maximum(g, best.growth))
        i = int(np.argmax(g))
        if g[i] > best.growth:
            best = Growth(tuple(taus[k] for k in primitive(words[i])), float(g[i]))
        if stop:
            return best
        nodes += len(words)
        if length == depth:
            break
        keep = np.linalg.norm(M, 2, axis=(-2, -1)) ** (1.0 / length) > running + tol
        if not keep.any():
            break
        idx = np.flatnonzero(keep)
        M = (A[None, :, :, :] @ M[idx][:, None, :, :]).reshape(-1, *A.shape[1:])
        words = [words[j] + (k,) for j in idx for k in range(n)]
    return best
