"""Closed loop: nonlinear plant, network, and a controller in the loop.

Discrete controllers are the generated C (``step_digital``, ``step_ndc``,
``step_tv``) through ``ncsgs.runtime``: at t = kT the node at the plant takes the
sample y(kT) and its frame goes to the controller, whose command frame u(k) reaches
the node after tau_k.  The node is the twin of the generated node C
(``runtime.node.NodeTwin``), doing what the design needs (``Design.actuator``): it
applies the command on arrival (or, behind the NDC buffer, at kT + T), the newest by
sequence number winning, so it holds u(k-1) on [kT, kT + tau_k) and u(k) after; it
acknowledges the delay each saw with the next sample, and applies the plant's safe
command when the commands stop.  Time on the node is whole microseconds.
The continuous controller of chapter 2 is simulated as analog dynamics
integrated together with the plant.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np

from ncsgs import wire
from ncsgs.codegen.cache import library_for
from ncsgs.errors import FaultError, NcsgsValueError
from ncsgs.codes import Flag
from ncsgs.runtime.node import NodeCard, NodeTwin
from ncsgs.runtime.sim import SimRun, run as run_compiled
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.traits import Actuator

from .network import Network, NoDelay
from .plant import NonlinearPlant, rk4_step


@dataclass
class Result:
    """Sampled trajectory of one run (arrays of shape (n,))."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    u: np.ndarray
    tau: np.ndarray              # the delay with which each command was applied (NaN: never)
    design: str                  # the design's name
    network: str
    status: np.ndarray = field(default=None)
    on_stop: np.ndarray = field(default=None)
    kind: str = "steps"          # the reference's kind: "steps" or "ramp" (selects the metrics)
    safe: np.ndarray = field(default=None)   # samples the node held the plant's safe command

    def to_csv(self, path):
        data = np.column_stack([self.t, self.r, self.y, self.u, self.tau,
                                self.on_stop.astype(float)])
        np.savetxt(path, data, delimiter=",", fmt="%.10g",
                   header="t_s,r,y,u,tau_s,on_stop", comments="")


class Variants:
    """The (model, library) of ``model``'s plant and spec with another synthesis of the gains.

    ``variants("poles")`` is the thesis's pole-placement time-varying design next to the
    shipped one; its generated C comes from the content-keyed cache (built once).
    ``variants(None)`` is ``(model, lib)`` itself.
    """

    def __init__(self, model, lib):
        self._made = {model.spec.synthesis: (model, lib)}
        self._model = model

    def __call__(self, synthesis=None):
        key = synthesis or self._model.spec.synthesis
        if key not in self._made:
            other = Model(self._model.plant, self._model.spec.replace(synthesis=key))
            self._made[key] = (other, library_for(other))
        return self._made[key]


def misfit(design, network) -> str | None:
    """One line when ``design`` and ``network`` do not fit together (the run still makes
    sense: the analog design has no network; an uncompensated design meets a delay)."""
    delayed = network is not None and not isinstance(network, NoDelay)
    if not design.has_step and delayed:
        return "the continuous controller is simulated without a network; --network is ignored"
    if delayed and not design.compensates_delay:
        return f"{design.name} compensates no delay; expect the loss of performance of fig. 6.9"
    return None


class LinearisationCache:
    """(a1, a2, b2, c1, x1ss, uss) at alpha, memoised (the simulator asks often)."""

    def __init__(self, model: Model):
        self.model = model
        self._c = {}

    def __call__(self, a):
        a = float(a)
        v = self._c.get(a)
        if v is None:
            lin = [float(x) for x in self.model.linearisation(a)]
            eq = [float(x) for x in self.model.equilibrium(a)]
            v = self._c[a] = (*lin, *eq)
        return v


def simulate(model: Model, design, reference, duration: float, network: Network = None,
             library=None, plant: NonlinearPlant = None, x0=None, progress=None,
             faults=None, shaped: bool = True, node=None, safe_after=None,
             backend: str | None = None) -> Result:
    """Run ``design`` on the nonlinear plant of ``model`` over ``network``.

    Parameters
    ----------
    model : Model
        Plant and design spec (sets T; the plant's parameters).
    design : Design or str
        A design of ``ncsgs.symbolic.designs.REGISTRY`` (or its name).
    reference : callable
        r(t) for an array of times.
    duration : float
        Simulated time in seconds (rounded to whole samples).
    network : Network
        Forward channel (default: no delay); the actuator node applies what arrives as the
        design needs (``Design.actuator``: on arrival, or buffered to d T for the NDC, d of
        ``model.spec.delay_max``).
    library : runtime backend, optional
        ``ncsgs.runtime.Library`` (default: the C generated for ``model``, from the
        content-keyed cache unless it is the shipped one).
    plant : NonlinearPlant, optional
        Plant simulator (default: RK4, 40 steps per sample).
    x0 : (2,), optional
        Initial plant state (default: the equilibrium of r(0)).
    progress : callable, optional
        Called with 1 after each sample.
    faults : simulation.faults.Faults, optional
        Losses, late commands, lost samples, noise, tau errors, glitches (discrete designs).
    shaped : bool
        The controllers plan every change of r (default); False: r acts as a step
        (the thesis's controllers, NCSGS_UNSHAPED).
    node : symbolic.traits.Actuator, optional
        What the actuator does with a command that arrived (default: what the design needs,
        ``Design.actuator``; a replay of a recorded run applies each when it was applied).
        The node is the twin of the generated node C (``runtime.node.NodeTwin``).
    safe_after : int, optional
        Samples without an accepted command before the node applies the plant's safe command
        (0: never; default the generated NODE_SAFE_AFTER).
    backend : {'c', 'python'}, optional
        'c': the compiled loop (``ncsgs_<p>_sim.c``: plant, node and controller in C, the
        same operations as the Python loop, equal to it to rounding); 'python': the
        reference loop here.  Default: 'c' for the C library and the RK4 plant, else
        'python' (the NumPy backend, DOP853, the continuous design).

    Returns
    -------
    Result
        Arrays of shape (n,) with n = round(duration / T).
    """
    design = registry.get(design)
    if backend not in (None, "c", "python"):
        raise NcsgsValueError(f"backend must be 'c' or 'python', got {backend!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise NcsgsValueError(f"duration must be > 0, got {duration!r}")
    T = model.spec.T
    network = network or NoDelay()
    plant = plant or NonlinearPlant(model.plant, T)
    n = int(round(duration / T))
    if n < 2:
        raise NcsgsValueError(f"duration {duration:g} s is not two samples of T = {T:g} s: "
                              "a longer run, or a shorter T")
    t = np.arange(n) * T
    r = np.asarray(reference(t), float)
    kind = getattr(reference, "kind", "steps")
    lin = LinearisationCache(model)
    lo, hi = model.plant.alpha_range
    a0 = min(max(r[0], lo), hi)
    x = np.array([lin(a0)[4], 0.0]) if x0 is None else np.asarray(x0, float)
    if library is None:                      # the C generated for exactly this model
        library = library_for(model)
    if design.continuous:
        if faults is not None:
            raise FaultError("faults apply to the discrete designs: "
                             f"{', '.join(registry.names(step_only=True))}")
        return _simulate_continuous(model, library, plant, lin, t, r, x, progress, kind)
    card = NodeCard(library.card)
    # the node the library's C was generated for (its buffer or hold), unless told another
    actuator = node or Actuator(card.design(design).buffer, design.actuator.acknowledges,
                                card.reach(design))
    actual, known = network.delays(n, T, actuator.deadline(T))
    deadline = None
    if faults is not None:
        f = faults.draw(n, T, actual, known, actuator)
        delay, told, sensor_lost, noise, failed, ack_lost, glitch = (
            f["delay"], f["told"], f["sensor_lost"], f["noise"], f["failed"], f["ack_lost"],
            f["glitch"])
        deadline = f.get("deadline")
    else:
        delay, told = actual, known
        sensor_lost = np.zeros(n, bool)
        noise = np.zeros(n)
        failed = np.zeros(n, bool)
        ack_lost = np.zeros(n, bool)
        glitch = np.zeros(n)
    # the error of what a design is told beyond what the node measured (Faults' tau_error)
    told_error = told - known
    # the controller is told at step k that the command due at kT was lost (Faults' notify):
    # command k - 1, or k - d behind a buffer of d samples; the tv behind a hold is not told
    # (its step does not correct for it: its innovation does)
    notified = np.zeros(n, bool)
    lag = max(actuator.buffer, 1)
    if faults is not None and faults.notify and n > lag and not library.design(design.name).held:
        notified[lag:] = np.asarray(failed[:-lag], bool)
    net = network.describe() + ("" if faults is None else f"; {faults.describe()}")
    if _compiled(backend, library, plant):
        node_design = card.design(design)
        run = SimRun(design=node_design.index, flags=0 if shaped else int(Flag.UNSHAPED),
                     substeps=plant.substeps, buffer=actuator.buffer,
                     safe_after=card.safe_after if safe_after is None else int(safe_after),
                     deadline_us=node_design.deadline_us if deadline is None
                     else round(deadline * 1e6),
                     x0=x, u0=lin(a0)[5], param=plant.parameter_values(), r=r, noise=noise,
                     glitch=glitch, delay=delay, told=told, told_error=told_error,
                     sensor_lost=sensor_lost, ack_lost=ack_lost, lost=notified)
        run_compiled(library, [run], [design.name])
        o = run.outputs
        if progress is not None:
            progress(n)
        return Result(t, r, o["y"], o["u"], o["applied"], design.name, net, o["status"],
                      o["on_stop"], kind, o["safe"])
    y = np.empty(n)
    u = np.empty(n)
    status = np.empty(n, int)
    on_stop = np.zeros(n, bool)
    safe = np.zeros(n, bool)
    ctrl = library.controller(design, plant.output(x), r[0], shaped=shaped)
    # the node at the plant: the generated node's twin, on a link the simulation trusts
    period = card.period_us
    twin = NodeTwin(card, design, lin(a0)[5], safe_after=safe_after, unauthenticated=True,
                    buffer=actuator.buffer,
                    deadline_us=None if deadline is None else round(deadline * 1e6))
    held = twin.u                 # the command in force
    applied = np.full(n, np.nan)  # the delay with which each command was applied
    in_flight = []                # (arrival [us], seq, frame)
    stops = plant.stops
    for k in range(n):
        t_k = k * period
        y[k] = plant.output(x) + noise[k]
        _, frame = twin.sample(t_k, y[k])
        held = twin.u
        measured = not sensor_lost[k]
        sample = wire.decode(None, frame, card.build, wire.SAMPLE)   # what the controller gets
        safe[k] = bool(sample.flags & wire.SAFE)
        if measured and sample.flags & wire.SAFE:
            ctrl.reset(sample.value, r[k])     # the plant ran on the safe command: start over
        acked = (measured and k > 0 and bool(sample.flags & wire.ACK)
                 and sample.ack_seq == k - 1 and not ack_lost[k - 1])
        tau_prev = 0.0 if k == 0 else (
            min(max(sample.ack_delay_us * 1e-6 + told_error[k - 1], 0.0), T) if acked else None)
        yk = sample.value + glitch[k] if measured else float("nan")
        u[k] = ctrl.step(yk, r[k], design.told(told[k], tau_prev), measured,
                         lost=bool(notified[k]))
        status[k] = ctrl.status
        if np.isfinite(delay[k]):
            heapq.heappush(in_flight, (t_k + round(delay[k] * 1e6), k, wire.encode(
                None, wire.COMMAND, card.build, k, t_k, u[k])))
        # the sample interval, switching at each arrival or due command up to t_(k+1)
        now, end = t_k, t_k + period
        while True:
            due = twin.due()
            t_ev = min(in_flight[0][0] if in_flight else end + 1, end + 1 if due is None else due)
            if t_ev > end:
                break
            x = plant.advance(x, held, (t_ev - now) * 1e-6)
            now = t_ev
            if in_flight and in_flight[0][0] == t_ev:
                twin.receive(heapq.heappop(in_flight)[2], t_ev)
            _, held = twin.command(t_ev)
            now_applied = twin.applied()
            if now_applied is not None and np.isnan(applied[now_applied[0]]):
                applied[now_applied[0]] = now_applied[1] * 1e-6
        x = plant.advance(x, held, (end - now) * 1e-6)
        on_stop[k] = stops is not None and x[1] == 0.0 and (x[0] in stops)
        if progress is not None:
            progress(1)
    return Result(t, r, y, u, applied, design.name, net, status, on_stop, kind, safe)


def _compiled(backend, library, plant) -> bool:
    """Whether to run the compiled loop (``simulate``'s ``backend``)."""
    able = "sim" in getattr(library, "functions", {}) and plant.method == "rk4"
    if backend == "c" and not able:
        raise NcsgsValueError("backend 'c' needs the compiled library (runtime.Library with "
                              "ncsgs_<p>_sim.c) and the RK4 plant")
    return able and backend != "python"


def _simulate_continuous(model, library, plant, lin, t, r, x, progress, kind):
    """Analog observer-based integral controller (2.38), bumpless in alpha, in the ODE.

    The plant and the controller's state z = (x1^, x2^, w) are integrated
    together by the plant's RK4 step on s = (x1, x2, x1^, x2^, w).
    """
    T = model.spec.T
    n = len(t)
    h = T / plant.substeps
    lo, hi = model.plant.alpha_range
    ulo, uhi = plant.u_range
    f, hy = plant.f, plant.h
    y_out = np.empty(n)
    u_out = np.empty(n)
    on_stop = np.zeros(n, bool)
    a = min(max(r[0], lo), hi)
    a1, a2, b2, c1, x1s, us = lin(a)
    K, H = library.gains(registry.CONTINUOUS, a)
    s = np.array([float(x[0]), float(x[1]), x1s + (plant.output(x) - a) / c1, 0.0, 0.0])

    def command(s_, pars):
        a_, a1_, a2_, b2_, c1_, x1s_, us_, k1, k2, ks, h1, h2 = pars
        u_raw = us_ - k1 * (s_[2] - x1s_) - k2 * s_[3] + s_[4]
        return u_raw, min(max(u_raw, ulo), uhi)

    def deriv(s_, pars):
        a_, a1_, a2_, b2_, c1_, x1s_, us_, k1, k2, ks, h1, h2 = pars
        x1_, x2_, z0, z1, _ = s_
        y_ = hy(x1_)
        u_raw, u_ = command(s_, pars)
        e = y_ - a_ - c1_ * (z0 - x1s_)
        dw = -ks * (y_ - a_)
        if (u_raw > uhi and dw > 0) or (u_raw < ulo and dw < 0):
            dw = 0.0
        return np.array([x2_, f(x1_, x2_, u_), z1 + h1 * e,
                         -a2_ * (z0 - x1s_) - a1_ * z1 + b2_ * (u_ - us_) + h2 * e, dw])

    for k in range(n):
        a_new = min(max(r[k], lo), hi)
        if a_new != a:
            K, H = library.gains(registry.CONTINUOUS, a_new)
            a1n, a2n, b2n, c1n, x1sn, usn = lin(a_new)
            s[4] += (us - usn) + K[0] * (x1s - x1sn)       # bumpless: no kick from the reference
            a, a1, a2, b2, c1, x1s, us = a_new, a1n, a2n, b2n, c1n, x1sn, usn
        pars = (a, a1, a2, b2, c1, x1s, us, K[0], K[1], K[2], H[0], H[1])
        y_out[k] = hy(s[0])
        u_out[k] = command(s, pars)[1]
        for _ in range(plant.substeps):
            if plant.resting(s[0], s[1], command(s, pars)[1]):   # only the controller moves
                s = s + h * deriv(s, pars) * np.array([0, 0, 1, 1, 1])
                continue
            s = rk4_step(lambda v: deriv(v, pars), s, h)
            if plant.stops is not None:
                s[0], s[1] = plant.apply_stops(s[0], s[1], command(s, pars)[1])
        on_stop[k] = plant.stops is not None and s[1] == 0.0 and s[0] in plant.stops
        if progress is not None:
            progress(1)
    return Result(t, r, y_out, u_out, np.zeros(n), registry.CONTINUOUS.name, "analog, no network",
                  np.zeros(n, int), on_stop, kind)
