"""The anchor a CasADi user would write instead: a delay-aware nonlinear MPC of the plant.

``NMPC(model, design)`` is a per-sample controller with the interface of
``runtime.Controller`` (``step(y, r, told, measured, lost=...)``, ``status``, ``reset``), so
the closed-loop simulator runs it in place of the generated C (``NMPCLibrary`` wraps a
``runtime.Library`` for its model card and hands out NMPC controllers).  What it is told is
what ``design`` is told: the delay tau_k of the command it sends (as tv), or the delay of
the previous one, acknowledged (as robust; the middle of the robust range when it is not).

* **Estimator.** An extended Kalman filter of (x1, x2, d), d an input disturbance (the
  offset-free formulation: u + d drives the plant), on the nonlinear model integrated over
  the real hold intervals: the command in force until the new one lands after tau, the new
  one after.  The robust variant re-predicts the last interval when tau_(k-1) is
  acknowledged; a lost command (``lost``) re-predicts it with the older command held.
* **Controller.** Multiple shooting on the nonlinear model (RK4, ``substeps`` a sample):
  from x^(kT), the command in force until kT + tau, then one interval of T per decision
  u_k ... u_(k+N-1) (later delays taken equal to this one), input bounds from the plant,
  cost sum w_y (h(x_j) - r)^2 + w_du (u_j - u_(j-1))^2 + w_u (u_j + d - u_ss(r))^2 and a
  terminal weight; SQP (``sqpmethod``) with CasADi's ``qrqp``, warm-started from the last
  solution shifted by one sample.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ncsgs.codes import Status
from ncsgs.errors import NcsgsValueError

from .casadi import Expressions, _casadi

#: the defaults (docs/casadi.md, "The NMPC anchor": the horizon's choice)
HORIZON = 10
SUBSTEPS = 4


class NMPC:
    """Delay-aware NMPC of ``model``'s plant, told what ``design`` is told (module doc).

    Parameters
    ----------
    model : Model
    design : Design
        A registered design with a step: its ``told`` (tau_k, tau_(k-1) or nothing) is what
        the NMPC is told, its ``step_traits(spec)['assumed']`` the delay it assumes when not.
    horizon : int
        Decisions u_k ... u_(k+N-1), one per sample.
    substeps : int
        RK4 steps per sampling period in the prediction (and per hold segment).
    weights : dict, optional
        ``y`` (output), ``du`` (input moves), ``u`` (input from its steady state), ``terminal``
        (multiplies ``y`` at the horizon's end).
    noise : float
        The measurement noise std the filter assumes (output units).
    """

    def __init__(self, model, design, horizon: int = HORIZON, substeps: int = SUBSTEPS,
                 weights: dict | None = None, noise: float = 1e-3):
        if not (isinstance(horizon, int) and horizon >= 1):
            raise NcsgsValueError(f"horizon must be an int >= 1, got {horizon!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise NcsgsValueError(f"substeps must be an int >= 1, got {substeps!r}")
        w = {"y": 1.0, "du": 10.0, "u": 0.002, "terminal": 5.0}
        unknown = set(weights or {}) - set(w)
        if unknown:
            raise NcsgsValueError(f"unknown weight(s) {sorted(unknown)}; known: {sorted(w)}")
        w.update(weights or {})
        self.model, self.design, self.N, self.M, self.w = model, design, horizon, substeps, w
        self.T = float(model.spec.T)
        self.u_range = tuple(float(v) for v in model.plant.u_range)
        self.alpha_range = tuple(float(v) for v in model.plant.alpha_range)
        tr = design.step_traits(model.spec)
        self.assumed = float(tr["assumed"])
        self.told_prev = bool(tr["told_prev"])     # told tau_(k-1) (else tau_k, or nothing)
        self.R = float(noise) ** 2
        self._build()
        self.solve_seconds = []
        self.failures = 0
        self.status = Status.OK

    # -- the CasADi functions --------------------------------------------------
    def _build(self):
        ca = _casadi()
        ex = Expressions(self.model)
        self._ex = ex
        x, v, h = ca.SX.sym("x", 2), ca.SX.sym("v"), ca.SX.sym("h")

        def ode(xx, vv):
            return ca.vertcat(xx[1], ex.f([xx[0], xx[1]], vv))
        z = x
        dt = h / self.M
        for _ in range(self.M):
            k1 = ode(z, v)
            k2 = ode(z + 0.5 * dt * k1, v)
            k3 = ode(z + 0.5 * dt * k2, v)
            k4 = ode(z + dt * k3, v)
            z = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        F = ca.Function("F", [x, v, h], [z])          # x after h with the input v held
        self._F = F
        # the filter's model: (x1, x2, d) over [0, tau] with u0, [tau, T] with u1
        zz, u0, u1, tau = ca.SX.sym("z", 3), ca.SX.sym("u0"), ca.SX.sym("u1"), ca.SX.sym("tau")
        xm = F(F(zz[:2], u0 + zz[2], tau), u1 + zz[2], self.T - tau)
        zn = ca.vertcat(xm, zz[2])
        self._pred = ca.Function("pred", [zz, u0, u1, tau], [zn, ca.jacobian(zn, zz)])
        y = ex.h([x[0], x[1]])
        self._h = ca.Function("h", [x], [y, ca.jacobian(y, x)])
        a = ca.SX.sym("a")
        m = ex.lin(a)
        self._eq = ca.Function("eq", [a], [m["x1ss"], m["uss"]])
        # the OCP: decisions U (N), X (2, N+1); parameters x^, d, u in force, tau, r, u_ss(r)
        N, T, w = self.N, self.T, self.w
        U, X = ca.SX.sym("U", N), ca.SX.sym("X", 2, N + 1)
        p = ca.SX.sym("p", 7)
        xh, d, u_in, tau_p, r, uss = p[0:2], p[2], p[3], p[4], p[5], p[6]
        g = [X[:, 0] - F(xh, u_in + d, tau_p)]
        J = 0
        for j in range(N):
            g.append(X[:, j + 1] - F(X[:, j], U[j] + d, T))
            prev = u_in if j == 0 else U[j - 1]
            J += w["du"] * (U[j] - prev) ** 2 + w["u"] * (U[j] + d - uss) ** 2
            wy = w["y"] * (w["terminal"] if j == N - 1 else 1.0)
            J += wy * (ex.h([X[0, j + 1], X[1, j + 1]]) - r) ** 2
        self._nx = 2 * (N + 1)
        nlp = {"x": ca.vertcat(ca.vec(X), U), "p": p, "f": J, "g": ca.vertcat(*g)}
        opts = {"qpsol": "qrqp", "print_header": False, "print_iteration": False,
                "print_time": False, "print_status": False, "max_iter": 25,
                "error_on_fail": False, "tol_pr": 1e-8, "tol_du": 1e-8,
                "qpsol_options": {"print_iter": False, "print_header": False,
                                  "print_info": False, "error_on_fail": False}}
        self._solver = ca.nlpsol("nmpc", "sqpmethod", nlp, opts)
        lo, hi = self.u_range
        # the predicted positions inside the mechanical stops (x1_range), from the first node on
        x_lo, x_hi = np.full((N + 1, 2), -np.inf), np.full((N + 1, 2), np.inf)
        if self.model.plant.x1_range is not None:
            x_lo[1:, 0], x_hi[1:, 0] = (float(v) for v in self.model.plant.x1_range)
        self._lbx = np.r_[x_lo.ravel(), np.full(N, lo)]
        self._ubx = np.r_[x_hi.ravel(), np.full(N, hi)]

    # -- the Controller interface ---------------------------------------------
    def reset(self, y0, r0):
        """Start at the equilibrium of ``r0``, consistent with ``y0``."""
        lo, hi = self.alpha_range
        x1y = float(self._eq(min(max(y0, lo), hi))[0])
        _, uss = (float(v) for v in self._eq(min(max(r0, lo), hi)))
        z = np.array([x1y, 0.0, 0.0])
        P = np.diag([1e-8, 1e-4, 1e-4])           # x1 from y0; velocity and d unknown
        self._tau_last = 0.0
        self._guess = None
        # (estimate, covariance, the command in force before the last one, the last one sent)
        self._posterior = (z, P, uss, uss)
        self.status = Status.OK

    def _predict(self, z, P, u0, u1, tau):
        zn, A = self._pred(z, u0, u1, tau)
        A = np.asarray(A)
        Q = np.diag([1e-10, 1e-6, 1e-6])       # process noise: x1, x2, the disturbance's walk
        return np.asarray(zn).ravel(), A @ P @ A.T + Q

    def step(self, y, r, told=None, measured=True, *, lost=False):
        """One sample: the command for ``y`` and ``r`` (``Controller.step``'s arguments)."""
        t0 = time.perf_counter()
        T = self.T
        z, P, u_held, u_sent = self._posterior
        if lost:                  # the last command never arrived: the older one stayed
            u_sent = u_held
        if self.told_prev:
            tau_prev = self.assumed if told is None else float(told)
            tau_new = self.assumed
        else:
            tau_prev = self._tau_last
            tau_new = float(told) if told is not None else self.assumed
        # the last interval, now that its delay is known, then the sample
        z, P = self._predict(z, P, u_held, u_sent, min(max(tau_prev, 0.0), T))
        status = Status.OK
        if measured and math.isfinite(y):
            yh, H = self._h(z[:2])
            H = np.r_[np.asarray(H).ravel(), 0.0]
            S = H @ P @ H + self.R
            K = P @ H / S
            z = z + K * (y - float(yh))
            P = P - np.outer(K, H @ P)
        else:
            status |= Status.PREDICTED
        lo, hi = self.alpha_range
        a = min(max(r, lo), hi)
        if a != r:
            status |= Status.CLAMPED
        uss = float(self._eq(a)[1])
        p = np.r_[z[:2], z[2], u_sent, tau_new, a, uss]
        x0 = self._guess if self._guess is not None else np.r_[
            np.tile(z[:2], self.N + 1), np.full(self.N, u_sent)]
        sol = self._solver(x0=x0, p=p, lbx=self._lbx, ubx=self._ubx, lbg=0, ubg=0)
        xs = np.asarray(sol["x"]).ravel()
        if not self._solver.stats()["success"]:
            self.failures += 1           # the iterate is still used when finite (max_iter)
        if np.all(np.isfinite(xs)):
            nx = self._nx
            X, Us = xs[:nx].reshape(self.N + 1, 2), xs[nx:]
            u = float(Us[0])
            self._guess = np.r_[np.vstack([X[1:], X[-1:]]).ravel(), Us[1:], Us[-1:]]
        else:
            u, self._guess = u_sent, None
        ulo, uhi = self.u_range
        u = min(max(u, ulo), uhi)
        self._posterior = (z, P, u_sent, u)
        self._tau_last = tau_new
        self.status = status
        self.solve_seconds.append(time.perf_counter() - t0)
        return u


class NMPCLibrary:
    """What ``simulation.simulate`` takes as ``library`` to run the NMPC: the model card of
    ``library`` (the node's constants) and ``controller`` handing out ``NMPC`` objects.

    Parameters
    ----------
    model : Model
    library : runtime.Library
        The generated C of ``model`` (its card: the node, the wire's build).
    **options
        ``NMPC``'s keyword arguments (horizon, substeps, weights, noise).
    """

    def __init__(self, model, library, **options):
        self.model, self.card, self.options = model, library.card, options
        self.controllers = []

    def controller(self, design, y0, r0, warn=False, shaped=True):
        """A fresh ``NMPC`` told what ``design`` (a ``Design``) is told, at (y0, r0)."""
        c = NMPC(self.model, design, **self.options)
        c.reset(y0, r0)
        self.controllers.append(c)
        return c


__all__ = ["NMPC", "NMPCLibrary", "HORIZON", "SUBSTEPS"]
