"""Pure NumPy reference backend with the interface of ``capi.Library``.

It shares no formula with the generated C: Phi, Gamma, Gd0, Gd1 come from a
matrix exponential (scaled Taylor series) of the block matrix [[A, B], [0, 0]],
the gains from Ackermann's formula on the augmented models, with the
desired poles and the linearisation read from ``ncsgs_<plant>_model.json``.
The per-sample controllers follow the equations documented in the generated
header line by line, so C and NumPy can be compared step by step.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .capi import DESIGNS, GAINS, _Backend, generated_dir
from .errors import CLAMPED, E_ALPHA, E_FLAGS, E_NONFINITE, E_TAU, OK, PREDICTED, check


def expm(M: np.ndarray) -> np.ndarray:
    """e^M by scaling and squaring a 24-term Taylor series (small dense M)."""
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    X = M / 2.0**s
    term, out = np.eye(M.shape[0]), np.eye(M.shape[0])
    for k in range(1, 25):
        term = term @ X / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def acker(A, B, poles):
    """Ackermann: K with eig(A - B K) = poles (single input)."""
    n = A.shape[0]
    Cm = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    c = np.real(np.poly(poles))
    PA = sum(ci * np.linalg.matrix_power(A, n - i) for i, ci in enumerate(c))
    return np.linalg.solve(Cm.T, np.eye(n)[-1]) @ PA


class ReferenceLibrary(_Backend):
    """NumPy twin of ``Library(plant)`` (see module doc)."""

    def __init__(self, plant="ce152", source_dir=None):
        src = Path(source_dir) if source_dir is not None else generated_dir()
        path = src / f"ncsgs_{plant}_model.json"
        if not path.exists():
            raise FileNotFoundError(f"no model card for plant {plant!r} in {src}")
        self.card = json.loads(path.read_text())
        self.plant, self.prefix = plant, self.card["prefix"] + "_ref"
        self.T = float(self.card["T"])
        self.alpha_range = tuple(self.card["alpha_range"])
        self.u_range = tuple(self.card["u_range"])
        self._lin_code = {k: compile(v, f"<{k}>", "eval") for k, v in self.card["numpy"].items()}
        self._poles = {k: np.array([complex(re_, im) for re_, im in v])
                       for k, v in self.card["poles"].items()}

    # -- helpers ---------------------------------------------------------------
    def lin(self, a):
        """dict a1, a2, b2, c1, x1ss, uss at alpha ``a``."""
        env = {"numpy": np, "alpha": float(a)}
        return {k: float(eval(code, env)) for k, code in self._lin_code.items()}  # noqa: S307

    def _check_alpha(self, what, a, **extra):
        args = {"alpha": a, **extra}
        if not all(np.isfinite(v) for v in args.values()):
            check(E_NONFINITE, what, args, self.limits)
        lo, hi = self.alpha_range
        if not lo <= a <= hi:
            check(E_ALPHA, what, args, self.limits)
        if "tau" in extra and not 0.0 <= extra["tau"] <= self.T:
            check(E_TAU, what, args, self.limits)

    def _block(self, m, t):
        M = np.zeros((3, 3))
        M[0, 1], M[1, 0], M[1, 1], M[1, 2] = 1.0, -m["a2"], -m["a1"], m["b2"]
        E = expm(M * t)
        return E[:2, :2], E[:2, 2]

    # -- design functions --------------------------------------------------------
    def zoh(self, alpha):
        self._check_alpha(f"{self.prefix}_zoh", alpha)
        return self._block(self.lin(alpha), self.T)

    def delay_input(self, alpha, tau):
        self._check_alpha(f"{self.prefix}_delay_input", alpha, tau=tau)
        return self._delay(self.lin(alpha), tau)

    def _delay(self, m, tau):
        Pr, Gd0 = self._block(m, self.T - tau)
        return Gd0, Pr @ self._block(m, tau)[1]

    def gains(self, design, alpha, tau=None):
        if design not in GAINS:
            raise ValueError(f"design must be one of {', '.join(GAINS)}, got {design!r}")
        extra = {"tau": tau} if design == "tv" else {}
        if design == "tv" and tau is None:
            raise ValueError("gains('tv', alpha, tau): tau is required")
        self._check_alpha(f"{self.prefix}_gains_{design}", alpha, **extra)
        return self._gains(design, self.lin(alpha), tau)

    def _gains(self, design, m, tau=None):
        a1, a2, b2, c1 = m["a1"], m["a2"], m["b2"], m["c1"]
        if design == "continuous":
            A = np.array([[0, 1, 0], [-a2, -a1, 0], [c1, 0, 0]])
            B = np.array([[0], [b2], [0]])
            K = acker(A, B, self._poles["continuous"])
            H = acker(A[:2, :2].T, np.array([[c1], [0]]), self._poles["continuous_observer"])
            return K, H
        Phi, Gam = self._block(m, self.T)
        if design == "digital":
            A = np.zeros((3, 3)); A[:2, :2] = Phi; A[2, 0] = c1; A[2, 2] = 1
            K = acker(A, np.r_[Gam, 0][:, None], self._poles["digital"])
            H = acker(Phi.T, np.array([[c1], [0]]), self._poles["digital_observer"])
            return K, H
        g0, g1 = (np.zeros(2), Gam) if design == "ndc" else self._delay(m, tau)
        A = np.zeros((4, 4)); A[:2, :2] = Phi; A[:2, 2] = g1; A[3, 0] = c1; A[3, 3] = 1
        K = acker(A, np.r_[g0, 1, 0][:, None], self._poles["ndc"])
        if design == "ndc":
            H = acker(A[:3, :3].T, np.array([[c1], [0], [0]]), self._poles["ndc_observer"])
        else:   # delay pole at the origin: the 2-state observer with the beta3 pair, H3 = 0
            H = np.r_[acker(Phi.T, np.array([[c1], [0]]), self._poles["tv_observer"][:2]), 0.0]
        return K, H

    # -- controller hooks (same equations as the generated C) -----------------
    def _new_state(self):
        return {"xhat": np.zeros(3), "w": 0.0, "alpha": 0.0, "x1ss": 0.0, "uss": 0.0,
                "g0": np.zeros(2), "u_last": 0.0, "u_held": 0.0}

    def _ctrl_init(self, s, y0, r0):
        if not (np.isfinite(y0) and np.isfinite(r0)):
            return E_NONFINITE
        lo, hi = self.alpha_range
        a = min(max(r0, lo), hi)
        m = self.lin(a)
        s.update(xhat=np.array([m["x1ss"] + (y0 - a) / m["c1"], 0.0, m["uss"]]), w=0.0,
                 alpha=a, x1ss=m["x1ss"], uss=m["uss"], g0=np.zeros(2), u_last=m["uss"],
                 u_held=m["uss"])
        return CLAMPED if a != r0 else OK

    def _stepper(self, design):
        def step(s, y, r, tau, flags=0):
            return self._step(s, design, y, r, tau, flags)
        return step

    def _command_lost(self, s):
        d = s["u_held"] - s["u_last"]
        s["xhat"] = s["xhat"] + np.r_[s["g0"] * d, d]
        s["u_last"] = s["u_held"]
        return OK

    def _step(self, s, design, y, r, tau, flags=0):
        measured = not flags & 1
        if flags & ~1:
            return E_FLAGS, 0.0
        if not ((np.isfinite(y) or not measured) and np.isfinite(r) and np.isfinite(tau)):
            return E_NONFINITE, 0.0
        if not 0.0 <= tau <= self.T:
            return E_TAU, 0.0
        lo, hi = self.alpha_range
        a = min(max(r, lo), hi)
        status = (CLAMPED if a != r else OK) | (0 if measured else PREDICTED)
        m = self.lin(a)
        Phi, Gam = self._block(m, self.T)
        if design == "digital":
            K, H = self._gains("digital", m)
            L1, L2, Ld, La = K[0], K[1], 0.0, K[2]
            H = np.r_[H, 0.0]
            D0, D1 = Gam, np.zeros(2)
        elif design == "ndc":
            K, H = self._gains("ndc", m)
            L1, L2, Ld, La = K
            D0, D1 = np.zeros(2), Gam
        else:
            K, H = self._gains("tv", m, tau)
            L1, L2, Ld, La = K
            D0, D1 = self._delay(m, tau)
        w = s["w"] + (s["uss"] - m["uss"]) * (1 + Ld) + L1 * (s["x1ss"] - m["x1ss"])
        xh = s["xhat"]
        dx1, dx2, dup = xh[0] - m["x1ss"], xh[1], xh[2] - m["uss"]
        u_raw = m["uss"] - L1 * dx1 - L2 * dx2 - Ld * dup + w
        ulo, uhi = self.u_range
        u = min(max(u_raw, ulo), uhi)
        if u != u_raw:
            status |= CLAMPED
        inc = -La * (y - a) if measured else 0.0
        if (u_raw > uhi and inc > 0) or (u_raw < ulo and inc < 0):
            inc = 0.0
        w += inc
        e = y - a - m["c1"] * dx1 if measured else 0.0
        du = u - m["uss"]
        x1n = m["x1ss"] + Phi[0, 0] * dx1 + Phi[0, 1] * dx2 + D1[0] * dup + D0[0] * du + H[0] * e
        x2n = Phi[1, 0] * dx1 + Phi[1, 1] * dx2 + D1[1] * dup + D0[1] * du + H[1] * e
        s.update(xhat=np.array([x1n, x2n, u + H[2] * e]), w=w, alpha=a, x1ss=m["x1ss"],
                 uss=m["uss"], g0=np.array(D0, float), u_held=s["u_last"], u_last=u)
        return status, u

    def _state_view(self, s):
        return np.r_[s["xhat"], s["w"], s["alpha"], s["x1ss"], s["uss"], s["g0"], s["u_last"],
                     s["u_held"]]

    def _state_bytes(self, s):
        return self._state_view(s).tobytes()


__all__ = ["ReferenceLibrary", "expm", "acker", "DESIGNS"]
