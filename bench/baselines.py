"""The same control step the way it is done without ncsgs, or through another path.

(b) the generated C through the ctypes runtime (raw, and ``Controller.step``);
(c) the NumPy reference backend;
(d) what a user writes without ncsgs: each step ``scipy.linalg.expm`` for Phi, Gd0, Gd1 and
    python-control's ``acker`` for L and H, then the update;
(e) a CasADi ``Function`` of the same closed form (gains), called from Python.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sl

from ncsgs.interop.casadi import functions_of
from ncsgs.runtime import ReferenceLibrary
from ncsgs.symbolic import designs as registry


def _per_call(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def ctypes_step_ns(lib, design, n=200_000):
    """The raw ctypes call (``Controller.raw``), ns per step."""
    c = lib.controller(design, 0.3, 0.3)
    rng = np.random.default_rng(0)
    taus = rng.uniform(0, lib.T, 1024).tolist()
    state = {"k": 0}
    step = c.raw()
    told = bool(c.design.told)

    def one():
        k = state["k"] = state["k"] + 1
        if told:
            step(0.3, 0.35, taus[k & 1023])
        else:
            step(0.3, 0.35)
    return _per_call(one, n) * 1e9


def controller_api_ns(lib, design, n=100_000):
    """``Controller.step`` (argument checks, status), ns per step."""
    c = lib.controller(design, 0.3, 0.3)
    told = 0.004 if c.design.told else None
    return _per_call(lambda: c.step(0.3, 0.35, told), n) * 1e9


def reference_step_ns(ref, design, n=2000):
    """The NumPy twin's step, ns per step."""
    c = ref.controller(design, 0.3, 0.3)
    told = 0.004 if c.design.told else None
    return _per_call(lambda: c.step(0.3, 0.35, told), n) * 1e9


def naive_tv_step_ns(n=200):
    """Without ncsgs: expm for Phi, Gd0, Gd1 and python-control acker, every step."""
    import control                     # optional (ncsgs[control]); make bench installs it
    ref = ReferenceLibrary("ce152")
    tv = ref.design(registry.TV)
    poles_k = tv.poles["feedback"]
    poles_h = tv.poles["observer"][tv.poles["observer"] != 0]
    T = ref.T
    state = {"x": np.array([ref.lin(0.3)["x1ss"], 0.0]), "up": ref.lin(0.3)["uss"], "w": 0.0}

    def step(y=0.3, r=0.35, tau=0.004):
        m = ref.lin(r)
        A = np.array([[0, 1], [-m["a2"], -m["a1"]]])
        M = np.zeros((3, 3)); M[:2, :2] = A; M[1, 2] = m["b2"]
        E = sl.expm(M * T)
        Phi = E[:2, :2]
        Gd0 = sl.expm(M * (T - tau))[:2, 2]
        Gd1 = sl.expm(A * (T - tau)) @ sl.expm(M * tau)[:2, 2]
        Aa = np.zeros((4, 4)); Aa[:2, :2] = Phi; Aa[:2, 2] = Gd1; Aa[3, 0] = m["c1"]; Aa[3, 3] = 1
        L = np.ravel(control.acker(Aa, np.r_[Gd0, 1, 0][:, None], poles_k))
        H = np.ravel(control.acker(Phi.T, np.array([[m["c1"]], [0]]), poles_h))
        dx = state["x"] - [m["x1ss"], 0]
        u = np.clip(m["uss"] - L[0] * dx[0] - L[1] * dx[1] - L[2] * (state["up"] - m["uss"])
                    + state["w"], *ref.u_range)
        state["w"] -= L[3] * (y - r)
        e = y - r - m["c1"] * dx[0]
        state["x"] = [m["x1ss"], 0] + Phi @ dx + Gd1 * (state["up"] - m["uss"]) \
            + Gd0 * (u - m["uss"]) + H * e
        state["up"] = u
    step()
    return _per_call(step, n) * 1e9


def casadi_tv_function(model):
    """The CasADi Function (alpha, tau) -> (L, H) of the tv gains of ``model``
    (``ncsgs.interop.casadi``: the kernels' expressions through the shared translation)."""
    return functions_of(model, designs=("tv",))["gains_tv"]


def casadi_step_ns(model, n=5000):
    """The CasADi Function of the gains, called from Python, ns per call (and the Function)."""
    f = casadi_tv_function(model)
    return _per_call(lambda: f(0.35, 0.004), n) * 1e9, f
