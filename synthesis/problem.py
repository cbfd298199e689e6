"""What a switched synthesis solves: the plant at each alpha node, as plain rounded numbers.

``problem(model, synthesis)`` evaluates, at the ``synthesis.alpha_nodes`` operating points of
the design range, the linearisation (a1, a2, b2, c1), Phi, Gamma and the NDC design's
pole-placement gain (the synthesis' coordinates start from its loop), every number rounded
to ``INPUT_DIGITS`` significant digits.  The solver (``switched``) sees nothing else, so

* its answer depends on the plant, the spec and the code only through these numbers;
* ``Problem.key`` hashes them with the solver's code (``provenance.digest``): the key of a
  table changes exactly when what the solver computes could, and two machines whose
  upstream numerics agree to 12 digits pose bit-identical problems.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ncsgs import __version__
from ncsgs.provenance import digest
from ncsgs.symbolic.designs import NDC

from .switched import rounded

#: significant digits of every number the solver is given
INPUT_DIGITS = 12
#: the module whose code (and everything it imports) solves the problem
SOLVER = "ncsgs.synthesis.switched"


@dataclass(frozen=True)
class Node:
    """The plant at one operating point (see the module docstring)."""

    alpha: float
    a1: float
    a2: float
    b2: float
    c1: float
    Phi: np.ndarray          # (2, 2)
    Gam: np.ndarray          # (2,)
    K_ndc: np.ndarray        # (4,) the NDC design's gain at this alpha

    def as_list(self) -> list:
        return [self.alpha, self.a1, self.a2, self.b2, self.c1, *self.Phi.ravel(), *self.Gam,
                *self.K_ndc]


@dataclass(frozen=True)
class Problem:
    """A switched synthesis over the alpha nodes of a design range.

    Attributes
    ----------
    name : str
        The plant's name (file names only).
    T : float
        Sampling period [s].
    floor : float
        The fastest decay the spec asks for, e^(-zeta omega_n T) (the bisection starts there).
    edges : tuple of float
        The cells of tau [s] (of the Lyapunov function; of the gains unless ``common``).
    common : bool
        One gain for every cell (a controller that is not told tau).
    lyapunov_cells : int
        Lyapunov matrices over the cells in the search for the fastest decay, each shared
        by ``cells / lyapunov_cells`` of them (the gains: one per cell unless ``common``).
    nodes : tuple of Node
    digits : int
        Significant digits of the solver's inputs (``INPUT_DIGITS``).
    """

    name: str
    T: float
    floor: float
    edges: tuple
    common: bool
    lyapunov_cells: int
    nodes: tuple
    digits: int = INPUT_DIGITS

    def data(self) -> dict:
        """Everything the solver is given, as JSON-able numbers."""
        return {"T": self.T, "floor": self.floor, "edges": list(self.edges),
                "common": self.common, "lyapunov_cells": self.lyapunov_cells,
                "digits": self.digits,
                "nodes": [n.as_list() for n in self.nodes]}

    @property
    def key(self) -> str:
        """A hash of the solver's inputs and its code (20 hex digits)."""
        text = json.dumps({"version": __version__, **self.data()}, sort_keys=True)
        return digest([SOLVER], data=text.encode())[:20]


def node(model, a, digits=INPUT_DIGITS) -> Node:
    """The ``Node`` of ``model`` at alpha ``a``, every number rounded to ``digits``."""
    a1, a2, b2, c1 = (float(v) for v in model.linearisation(a))
    Phi, Gam = model.zoh(a)
    K = model.gains(NDC, a)[0]
    r = rounded([a1, a2, b2, c1], digits)
    return Node(float(a), *map(float, r), rounded(Phi, digits), rounded(Gam, digits),
                rounded(K, digits))


def problem(model, synthesis) -> Problem:
    """The ``Problem`` of ``synthesis`` (a ``designs.Synthesis`` with cells > 0) for ``model``."""
    d = INPUT_DIGITS
    lo, hi = (float(v) for v in model.plant.alpha_range)
    nodes = [node(model, a, d) for a in np.linspace(lo, hi, synthesis.alpha_nodes)]
    return Problem(model.plant.name, float(model.spec.T),
                   float(rounded(np.exp(-model.spec.sigma * model.spec.T), d)),
                   tuple(float(v) for v in rounded(synthesis.edges(model.spec.T), d)),
                   bool(synthesis.common_gain), int(synthesis.lyapunov_cells), tuple(nodes), d)


__all__ = ["Node", "Problem", "node", "problem", "INPUT_DIGITS"]
