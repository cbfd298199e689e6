"""A plant and a design spec put together: every closed form in alpha (and tau).

``Model(plant, spec)`` substitutes the plant's linearisation family
a1(alpha), a2(alpha), b2(alpha), c1(alpha) and the spec's polynomial
coefficients into the designs of the registry (``designs``), and evaluates
them numerically.

Shapes follow the C API: ``zoh`` gives Phi (2, 2), Gamma (2,); ``delay_input``
Gd0 (2,), Gd1 (2,); ``gains(design)`` K/L (design.nk,), H (design.nh,).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import sympy as sp

from ncsgs.errors import NcsgsValueError, PlantError

from . import designs
from . import discretise as dz
from . import long_delay
from .numeric import check_sampling, lambdify
from .plant import Plant, alpha
from .spec import DesignSpec


class Model:
    """Closed forms of every registered design for one plant and one design spec.

    Parameters
    ----------
    plant : Plant
        The plant (``plants.get_plant``: built in, a plant file, with overrides).
    spec : DesignSpec, optional
        Overshoot, settling time, T, the beta factors, the synthesis (default: the thesis's).

    Raises
    ------
    PlantError
        If the linearisation loses controllability (b2 = 0) or observability (c1 = 0) in
        the design range.
    DesignSpecError
        If T is too long for the plant's damping (the ZOH series is not guaranteed).
    """

    def __init__(self, plant: Plant, spec: DesignSpec | None = None):
        self.plant = plant
        self.spec = spec or DesignSpec()
        self._gain_fs = {}
        lin = plant.linearisation_numeric
        self.linear = {dz.a1: lin["a1"], dz.a2: lin["a2"], dz.b2: lin["b2"], dz.c1: lin["c1"]}
        self._lin_f = lambdify([alpha], [lin["a1"], lin["a2"], lin["b2"], lin["c1"]])
        lo, hi = plant.alpha_range
        for a in np.linspace(lo, hi, 11):
            a1v, a2v, b2v, c1v = self._lin_f(a)
            check_sampling(float(a1v), self.spec.T)
            if not (np.isfinite([a1v, a2v, b2v, c1v]).all() and b2v != 0 and c1v != 0):
                raise PlantError(f"plant {plant.name} is not controllable/observable "
                                      f"at alpha={a:g}: b2={b2v:g}, c1={c1v:g}")

    def open_loop_poles(self, n: int = 9) -> np.ndarray:
        """|poles| of the linearisation (s^2 + a1 s + a2) at ``n`` alphas of the design range.

        Returns
        -------
        ndarray, shape (n, 2)
            Magnitudes [rad/s].
        """
        lo, hi = self.plant.alpha_range
        out = []
        for a in np.linspace(lo, hi, n):
            a1v, a2v, _, _ = (float(v) for v in self._lin_f(a))
            out.append(np.abs(np.roots([1.0, a1v, a2v])))
        return np.array(out)

    def spec_fit(self, ratio: float = 1000.0, per_sample: float = 1e-3) -> str | None:
        """One line when the design spec does not fit the plant's own speed, else None: the
        closed loop asked for (sigma = zeta omega_n of the settling time) more than ``ratio``
        times faster than the plant's fastest open-loop pole, or a sample shorter than
        ``per_sample`` of its fastest time constant (the discrete models are then near the
        identity and every gain ill-conditioned).  The line suggests a settling time (the
        plant's fastest pole, 4 / |lambda|) and T (a tenth of it).

        Returns
        -------
        str or None
        """
        poles = self.open_loop_poles()
        fastest = float(np.max(poles))
        spec = self.spec
        if fastest <= 0.0:
            return None
        faster = spec.sigma / fastest
        if faster <= ratio and fastest * spec.T >= per_sample:
            return None
        ts = float(f"{4.0 / fastest:.2g}")
        slow = float(np.min(poles[poles > 0]))
        why = []
        if faster > ratio:
            why.append(f"the design asks {faster:.3g}x faster")
        if fastest * spec.T < per_sample:
            why.append(f"a sample is {fastest * spec.T:.2g} of its fastest time constant")
        return (f"the design (settling {spec.settling_time:g} s, T = {spec.T:g} s) does not fit "
                f"plant {self.plant.name}: its open-loop poles are {slow:.3g} .. {fastest:.3g} "
                f"rad/s (time constants {1 / fastest:.3g} .. {1 / slow:.3g} s), "
                f"{' and '.join(why)}; try --settling-time {ts:g} --T "
                f"{float(f'{ts / 10:.2g}'):g} (docs/plant-files.md, \"Choosing T and the "
                "settling time\")")

    def description(self) -> dict:
        """Everything that defines this model, as JSON-able data (for content keys): the
        plant's name, text, equations, parameters and ranges, and the design spec.

        Returns
        -------
        dict
        """
        plant = self.plant
        return {"plant": plant.name, "description": plant.description,
                "f": str(plant.f), "h": str(plant.h),
                "parameters": sorted((p.name, p.value) for p in plant.parameters),
                "alpha_range": [float(v) for v in plant.alpha_range],
                "u_range": [float(v) for v in plant.u_range],
                "x1_range": [float(v) for v in plant.x1_range] if plant.x1_range else None,
                "spec": self.spec.as_dict()}

    # -- inputs ---------------------------------------------------------------
    def check_alpha(self, a):
        lo, hi = self.plant.alpha_range
        a = np.asarray(a, float)
        if not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi):
            raise NcsgsValueError(f"alpha must be in [{lo:g}, {hi:g}]")
        return a

    def check_tau(self, t):
        t = np.asarray(t, float)
        if not np.all(np.isfinite(t)) or np.any(t < 0) or np.any(t > self.spec.T):
            raise NcsgsValueError(f"tau must be in [0, T] = [0, {self.spec.T:g}]")
        return t

    def linearisation(self, a):
        """The linearisation about the equilibrium of ``a``: A = [[0, 1], [-a2, -a1]],
        B = [0, b2]^T, C = [c1, 0].

        Parameters
        ----------
        a : float or array
            alpha, in the design range.

        Returns
        -------
        a1, a2, b2, c1 : ndarray
            Each of the shape of ``a``.
        """
        a = self.check_alpha(a)
        return tuple(np.broadcast_to(np.asarray(v, float), a.shape) for v in self._lin_f(a))

    def equilibrium(self, a):
        """The operating point of ``a``.

        Parameters
        ----------
        a : float or array
            alpha, in the design range.

        Returns
        -------
        x1_ss, u_ss : ndarray
            Each of the shape of ``a``.
        """
        a = self.check_alpha(a)
        f = self._eq_f
        return tuple(np.broadcast_to(np.asarray(v, float), a.shape) for v in f(a))

    @cached_property
    def _eq_f(self):
        return lambdify([alpha], list(self.plant.equilibrium_numeric))

    # -- closed forms in alpha, tau -------------------------------------------
    def in_alpha(self, expr):
        """Substitute T, the linearisation family: an expression in alpha (and tau)."""
        return expr.subs(dz.T, sp.Float(self.spec.T)).subs(self.linear)

    @cached_property
    def _zoh_f(self):
        Phi, Gam = dz.zoh()
        return lambdify([dz.a1, dz.a2, dz.b2, dz.T], [list(Phi), list(Gam)])

    @cached_property
    def _delay_f(self):
        Gd0, Gd1 = dz.delay_input()
        return lambdify([dz.a1, dz.a2, dz.b2, dz.T, dz.tau], [list(Gd0), list(Gd1)])

    def zoh(self, a):
        """The ZOH model at ``a``, (3.8)-(3.9).

        Parameters
        ----------
        a : float or array
            alpha, in the design range.

        Returns
        -------
        Phi : ndarray, shape (..., 2, 2)
        Gamma : ndarray, shape (..., 2)
        """
        a1v, a2v, b2v, _ = self.linearisation(a)
        return self.zoh_of(a1v, a2v, b2v)

    def zoh_of(self, a1, a2, b2):
        """The ZOH model of the linearisation (a1, a2, b2) itself (a plant near this one:
        ``certify.box``), with this model's T.

        Parameters
        ----------
        a1, a2, b2 : float or array

        Returns
        -------
        Phi : ndarray, shape (..., 2, 2)
        Gamma : ndarray, shape (..., 2)
        """
        Phi, Gam = self._zoh_f(a1, a2, b2, self.spec.T)
        Phi = np.moveaxis(np.array(np.broadcast_arrays(*Phi), float), 0, -1)
        Gam = np.moveaxis(np.array(np.broadcast_arrays(*Gam), float), 0, -1)
        return Phi.reshape(Phi.shape[:-1] + (2, 2)), Gam

    def delay_input(self, a, t):
        """The split of a command delayed by ``t`` over the sample, (4.11)-(4.12).

        Parameters
        ----------
        a : float or array
            alpha, in the design range.
        t : float or array
            The delay tau, in [0, T].

        Returns
        -------
        Gd0 : ndarray, shape (..., 2)
            int_0^(T-t) e^(A s) ds B: the part after the command arrives.
        Gd1 : ndarray, shape (..., 2)
            int_(T-t)^T e^(A s) ds B: the part of the command before it.
        """
        a1v, a2v, b2v, _ = self.linearisation(a)
        t = self.check_tau(t)
        Gd0, Gd1 = self._delay_f(a1v, a2v, b2v, self.spec.T, t)
        Gd0 = np.moveaxis(np.array(np.broadcast_arrays(*Gd0), float), 0, -1)
        Gd1 = np.moveaxis(np.array(np.broadcast_arrays(*Gd1), float), 0, -1)
        return Gd0, Gd1

    @cached_property
    def _segment_f(self):
        s_, e_ = sp.symbols("s e", real=True)
        return lambdify([dz.a1, dz.a2, dz.b2, dz.T, s_, e_], list(long_delay.segment(s_, e_)))

    def long_delay_inputs(self, a, taus):
        """The split of the sample among the d + 1 newest commands when commands may be
        delayed by up to d samples (``long_delay``: the newest command that arrived acts).

        Parameters
        ----------
        a : float
            alpha, in the design range.
        taus : sequence of float, length d
            tau_k, ..., tau_{k-d+1} [s], each in [0, d T] (the newest first).

        Returns
        -------
        ndarray, shape (d + 1, 2)
            Gamma_0, ..., Gamma_d: what u(k), ..., u(k-d) add to x(k+1); they sum to Gamma.
        """
        a1v, a2v, b2v, _ = (float(v) for v in self.linearisation(a))
        T = self.spec.T
        e = np.r_[T, long_delay.boundaries(taus, T), 0.0]
        G = self._segment_f(a1v, a2v, b2v, T, e[1:], e[:-1])
        return np.array(np.broadcast_arrays(*G), float).T

    def coefficients(self, design) -> dict:
        """{d_i, p_i: coefficient} of the desired polynomials of ``design`` (a ``Design``: its
        estimator is part of it, ``Design.resolved``)."""
        return designs.get(design).coefficient_map(self.spec)

    def gain_expressions(self, design):
        """(K, H) of ``design`` in its entry symbols, coefficients substituted."""
        d = designs.get(design)
        cm = {k: sp.Float(v) for k, v in self.coefficients(d).items()}
        # symbols for numbers: xreplace does what subs does here without its pattern matching
        return d.structure.K.xreplace(cm), d.structure.H.xreplace(cm)

    def _gain_f(self, d):
        if d not in self._gain_fs:          # a Design is one object per variant (resolved)
            K, H = self.gain_expressions(d)
            self._gain_fs[d] = lambdify(list(d.structure.entries), [list(K), list(H)])
        return self._gain_fs[d]

    def entries(self, design, a, t=None):
        """Values of the entry symbols of ``design`` (in ``structure.entries`` order)."""
        return designs.get(design).entry_values(self, a, t)

    def gains(self, design, a, t=None):
        """The pole-placement gains of ``design`` in closed form (the C's ``gains_<name>``).

        Parameters
        ----------
        design : Design or str
        a : float or array
            alpha, in the design range.
        t : float or array, optional
            tau, for a design whose gains depend on it (``Design.gain_args``).

        Returns
        -------
        K : ndarray, shape (..., design.nk)
            The state feedback (an empty row for a design whose gains are tables).
        H : ndarray, shape (..., design.nh)
            The observer gain.
        """
        d = designs.get(design)
        vals = d.entry_values(self, a, t)
        K, H = self._gain_f(d)(*vals)
        shape = np.broadcast(*vals).shape
        K = np.moveaxis(np.array([np.broadcast_to(k, shape) for k in K], float), 0, -1)
        H = np.moveaxis(np.array([np.broadcast_to(h, shape) for h in H], float), 0, -1)
        return K, H
