"""The nonlinear plant, integrated segment by segment, with its mechanical stops.

The right-hand side comes from the symbolic plant description (never
re-typed).  Between two instants where the held input changes (kT and
kT + tau_k) the input is constant, so each such segment is integrated on its
own: by a fixed-step classical Runge-Kutta method with ``substeps`` steps per
sample, scaled to the segment (default, fast), or by SciPy's DOP853 with
tight tolerances (``method='dop853'``).  ``tests/test_simulation.py`` shows
both converge to the same trajectory.

Mechanical stops (CE152: ball on the bottom at x1 = 0, at the coil at
x1 = L): a step that would cross a stop ends on it with zero velocity, and the
state stays there while the net force pushes into the stop.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
import sympy as sp

from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic.plant import Plant, u as U, x1 as X1, x2 as X2


def rk4_step(deriv, state, h):
    """One classical Runge-Kutta step of state' = deriv(state).

    ``state`` is anything with + and scalar *: a NumPy array (the continuous
    controller integrated with the plant) or a complex number x1 + i x2 (the
    plant alone: Python's native complex arithmetic runs the four stages of a
    second-order system without array overhead).
    """
    k1 = deriv(state)
    k2 = deriv(state + 0.5 * h * k1)
    k3 = deriv(state + 0.5 * h * k2)
    k4 = deriv(state + h * k3)
    return state + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class NonlinearPlant:
    """x1' = x2, x2' = f(x1, x2, u), y = h(x1) with input range and stops.

    Parameters
    ----------
    plant : Plant
        The symbolic description; parameters are substituted exactly.
    T : float
        Sampling period (sets the RK4 step: ``T / substeps``).
    substeps : int
        RK4 steps per sampling period (default 40: 0.25 ms at T = 10 ms).
    method : {'rk4', 'dop853'}
    param_scale : dict, optional
        Multiply named parameters (robustness studies: {'m_k': 1.2}).
    """

    def __init__(self, plant: Plant, T: float, substeps: int = 40, method: str = "rk4",
                 param_scale: dict | None = None):
        if method not in ("rk4", "dop853"):
            raise NcsgsValueError(f"method must be 'rk4' or 'dop853', got {method!r}")
        if substeps < 1:
            raise NcsgsValueError(f"substeps must be >= 1, got {substeps}")
        values = dict(plant.values)
        for name, k in (param_scale or {}).items():
            values[plant.symbol(name)] = values[plant.symbol(name)] * sp.Rational(str(k))
        self.plant, self.T, self.substeps, self.method = plant, T, substeps, method
        self._values = values
        self.u_range = tuple(float(v) for v in plant.u_range)
        self.stops = tuple(float(v) for v in plant.x1_range) if plant.x1_range else None

    @cached_property
    def f(self):
        """x2' = f(x1, x2, u) with the parameters substituted exactly (a Python function;
        made on first use: the compiled loop takes the parameters instead)."""
        return sp.lambdify((X1, X2, U), self.plant.f.subs(self._values), "math")

    @cached_property
    def h(self):
        """y = h(x1), as ``f``."""
        return sp.lambdify((X1,), self.plant.h.subs(self._values), "math")

    def parameter_values(self) -> np.ndarray:
        """The parameters in the plant's order, scaled (the compiled loop's ``param``).

        Returns
        -------
        ndarray, shape (len(plant.parameters),)
        """
        return self._parameter_values.copy()

    @cached_property
    def _parameter_values(self):
        # made once: the SymPy lookups cost about 1 ms, a compiled 10 s run about 2 ms
        return np.array([float(self._values[p.symbol]) for p in self.plant.parameters])

    def output(self, x) -> float:
        """y = h(x1)."""
        return float(self.h(x[0]))

    def apply_stops(self, x1, x2, u):
        """(x1, x2) after a step that may have crossed a stop: on it with zero velocity."""
        if self.stops is None:
            return x1, x2
        lo, hi = self.stops
        if x1 <= lo and (x2 < 0 or (x2 == 0 and self.f(lo, 0.0, u) <= 0)):
            return lo, 0.0
        if x1 >= hi and (x2 > 0 or (x2 == 0 and self.f(hi, 0.0, u) >= 0)):
            return hi, 0.0
        return min(max(x1, lo), hi), x2

    def resting(self, x1, x2, u) -> bool:
        """The state rests on a stop and the net force with input ``u`` pushes into it."""
        if self.stops is None or x2 != 0.0 or x1 not in self.stops:
            return False
        lo, hi = self.stops
        a = self.f(x1, 0.0, u)
        return (x1 == lo and a <= 0) or (x1 == hi and a >= 0)

    def advance(self, x, u: float, duration: float):
        """State after ``duration`` with the input held at ``u`` (saturated)."""
        if duration <= 0:
            return x
        lo, hi = self.u_range
        u = min(max(float(u), lo), hi)
        x1, x2 = float(x[0]), float(x[1])
        if self.method == "dop853":
            return self._advance_dop853(x1, x2, u, duration)
        n = max(1, math.ceil(duration / self.T * self.substeps - 1e-9))
        h = float(duration) / n             # Python floats: NumPy scalars would slow every stage
        f, stops = self.f, self.stops
        z = complex(x1, x2)

        def deriv(s):
            return complex(s.imag, f(s.real, s.imag, u))
        for _ in range(n):
            if z.imag == 0.0 and stops is not None and self.resting(z.real, 0.0, u):
                continue
            z = rk4_step(deriv, z, h)
            if stops is not None and not stops[0] < z.real < stops[1]:
                z = complex(*self.apply_stops(z.real, z.imag, u))
        return np.array([z.real, z.imag])

    def _advance_dop853(self, x1, x2, u, duration):
        from scipy.integrate import solve_ivp     # the reference integrator only (start-up)
        f = self.f
        events = []
        if self.stops is not None:
            lo, hi = self.stops
            if self.resting(x1, x2, u):
                return np.array([x1, x2])

            def hit_lo(t, x):
                return x[0] - lo
            hit_lo.terminal, hit_lo.direction = True, -1

            def hit_hi(t, x):
                return x[0] - hi
            hit_hi.terminal, hit_hi.direction = True, 1
            events = [hit_lo, hit_hi]
        t0, state = 0.0, [x1, x2]
        while t0 < duration:
            sol = solve_ivp(lambda t, x: [x[1], f(x[0], x[1], u)], (t0, duration), state,
                            method="DOP853", rtol=1e-12, atol=1e-14, events=events or None)
            state = list(sol.y[:, -1])
            if sol.status == 1:      # a stop was hit: land on it, then rest or rebound
                stop = lo if sol.t_events[0].size else hi
                state = [stop, 0.0]
                t0 = float(sol.t[-1])
                if self.resting(stop, 0.0, u):
                    return np.array(state)
                continue
            break
        return np.array(state)
