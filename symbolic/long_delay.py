"""The plant over one sample when a command may be delayed by up to d samples.

In sample k, t in [kT, (k+1)T), the actuator applies the newest command (by sequence
number) that has arrived; command j, computed at jT, arrives at jT + tau_j with tau_j in
[0, d T].  So u(k-d) has arrived by kT and only u(k-d), ..., u(k) can act in sample k:

    x(k+1) = Phi x(k) + sum_{i=0..d} Gamma_i u(k-i),      sum_i Gamma_i = Gamma.

Command k-i arrives, relative to kT, at t_i = clamp(tau_{k-i} - i T, 0, T) (so t_d = 0),
and it is in force from its arrival until a newer one arrives: on [e_i, e_{i-1}) with

    e_{-1} = T,   e_i = min(e_{i-1}, t_i)       (a running minimum, newest command first),

an empty interval when a newer command arrived first (it overtook, and k-i is dropped).
A constant command over [s, e) of the sample adds Phi(T - e) Gamma(e - s) to x(k+1)
(``segment``), hence

    Gamma_i = Phi(T - e_{i-1}) Gamma(e_{i-1} - e_i) = Gd0(e_i) - Gd0(e_{i-1}),     e_d = 0,

the second form because Gd0(t) = Gamma(T - t) collects what acts after t (Gd0(T) = 0,
Gd0(0) = Gamma): the model is affine in Gd0 at the d boundaries, one boundary each, so the
enclosure of Gd0 over an interval (``synthesis.enclosure``) encloses it over a box of them.

For d = 1 this is the thesis's model: e_0 = tau_k, Gamma_0 = Gamma(T - tau) = Gd0 (4.11),
Gamma_1 = Phi(T - tau) Gamma(tau) = Gd1 (4.12).  The matrices depend on the d newest
delays tau_k, ..., tau_{k-d+1} only through the boundaries e_0 >= ... >= e_{d-1}
(``boundaries``), which is what a design scheduled on them, or a certificate over them,
ranges over.

A design's augmented model (4.16) then carries the d past commands,
xi = [x1, x2, u(k-1), ..., u(k-d), x_a] (``augmented``):

    A = [[Phi, Gamma_1 ... Gamma_d, 0], [0, S, 0], [C, 0, 1]],   B = [Gamma_0; 1; 0; ...; 0]

with S the shift u(k-i) -> u(k-i-1).  ``ncsgs verify`` checks both against a simulation of
the arrivals that shares no formula with them (piecewise ``expm``, events in time order).
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from ncsgs.errors import NcsgsValueError

from . import discretise as dz


def boundary_symbols(d: int) -> tuple:
    """(e0, ..., e_{d-1}): where each of the d newest commands' time in force begins."""
    return sp.symbols(f"e0:{_samples(d)}", real=True)


def segment(s, e):
    """Phi(T - e) Gamma(e - s): what a constant command over [s, e) of the sample adds to
    x(k+1) (0 <= s <= e <= T), as a 2x1 SymPy matrix."""
    return dz.transition(dz.T - e) * dz.input_integral(e - s)


def inputs(d: int) -> list:
    """[Gamma_0, ..., Gamma_d] (2x1 SymPy matrices) in the boundaries ``boundary_symbols(d)``.

    Parameters
    ----------
    d : int
        The longest delay in samples (>= 1).
    """
    d = _samples(d)
    e = (dz.T, *boundary_symbols(d), sp.S.Zero)          # e_{-1} = T, ..., e_d = 0
    return [segment(e[i + 1], e[i]) for i in range(d + 1)]


def augmented(d: int):
    """(A, B) of the augmented model with d past commands (module docstring), in a1, a2, b2,
    c1, T and the boundaries: A (3 + d, 3 + d), B (3 + d, 1)."""
    d = _samples(d)
    n = 3 + d
    G = inputs(d)
    A, B = sp.zeros(n, n), sp.zeros(n, 1)
    A[:2, :2] = dz.transition(dz.T)
    for i in range(1, d + 1):
        A[:2, 1 + i] = G[i]
    for i in range(1, d):                                  # u(k-i) becomes u(k-i-1)
        A[2 + i, 1 + i] = 1
    A[n - 1, 0], A[n - 1, n - 1] = dz.c1, 1
    B[:2, 0] = G[0]
    B[2, 0] = 1
    return A, B


def boundaries(taus, T: float) -> np.ndarray:
    """The boundaries e_0 >= ... >= e_{d-1} of a sample from the d newest delays.

    Parameters
    ----------
    taus : sequence of float, length d
        tau_k, tau_{k-1}, ..., tau_{k-d+1} [s], each in [0, d T] (the newest first).
    T : float
        The sampling period [s].

    Returns
    -------
    ndarray, shape (d,)
        e_i = min(e_{i-1}, clamp(tau_{k-i} - i T, 0, T)), e_{-1} = T [s].

    Raises
    ------
    NcsgsValueError
        If ``taus`` is empty or a delay lies outside [0, d T].
    """
    taus = np.asarray(taus, float).ravel()
    d = len(taus)
    if d == 0:
        raise NcsgsValueError("taus must hold the d >= 1 newest delays")
    if not np.all(np.isfinite(taus)) or np.any(taus < 0) or np.any(taus > d * T):
        raise NcsgsValueError(f"taus must be in [0, d T] = [0, {d * T:g}] for d = {d}")
    arrive = np.clip(taus - np.arange(d) * T, 0.0, T)
    return np.minimum.accumulate(arrive)


def _samples(d) -> int:
    if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1:
        raise NcsgsValueError(f"d must be a whole number of samples >= 1, got {d!r}")
    return int(d)


__all__ = ["augmented", "boundaries", "boundary_symbols", "inputs", "segment"]
