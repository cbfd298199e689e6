"""How much the controllers tolerate: losses, bursts, late packets, tau errors, noise, glitches,
plant errors.

A run is *tolerated* when, on the staircase 0.1 -> 0.9, the ball never
touches a stop it was not sent to and, on every step, the mean |y - r| over
the last 40 % of the hold is below 10 % of the step (0.01 MU): the loop stays
stable and tracks (noise is allowed to stay in the output).  A fault level is
tolerated when all of ``seeds`` runs are.  Each sweep
reports the largest tolerated level of its grid (levels are increasing).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ncsgs.certify.certificate import certify
from ncsgs.symbolic.designs import DIGITAL, NDC, ROBUST, TV, Design

from .closed_loop import Variants, simulate
from .faults import Faults
from .network import CyclicSchedule, NoDelay, RandomDelay, SensorDelayed
from .plant import NonlinearPlant
from .scenarios import scenario, summary

#: mean |y - r| allowed over the end of every hold, MU (10 % of the 0.1 steps)
TRACKING_TOLERANCE = 0.01

@dataclass(frozen=True)
class Contender:
    """A controller of the study: a design, the network it meets, and how its gains are made."""

    name: str
    design: Design
    network: Callable            # (T, seed) -> network
    synthesis: str | None = None  # a DesignSpec.synthesis; None: the model's own
    shaped: bool = True           # False: r as a step (NCSGS_UNSHAPED), the thesis's controllers

    def at(self, spec) -> "Contender":
        """The contender as ``spec`` generates its design: the NDC behind a buffer of d > 1
        samples meets random delays up to d T (its documented range)."""
        d = self.design.resolved(spec)
        if d.delays == self.design.delays:
            return self
        lo, hi = d.delays
        return replace(self, name=f"{d.name.upper()} (random delay <= {hi:g}T)", design=d,
                       network=lambda T, s: RandomDelay(lo * T, hi * T, s))


CONTROLLERS = (
    Contender("digital (no delay)", DIGITAL, lambda T, s: NoDelay()),
    Contender("NDC (random delay <= T)", NDC, lambda T, s: RandomDelay(0.0, T, s)),
    Contender("time-varying, certified (known delay <= 0.9T)", TV,
              lambda T, s: RandomDelay(0.0, 0.9 * T, s), "switched"),
    Contender("time-varying, thesis (known delay <= 0.9T)", TV,
              lambda T, s: RandomDelay(0.0, 0.9 * T, s), "poles", shaped=False),
    Contender("robust (unknown delay <= T/2, acknowledged)", ROBUST,
              lambda T, s: RandomDelay(0.0, 0.5 * T, s)),
)


def tolerated(res, span=1.0) -> bool:
    """No stop touched, and on every step the tail error below ``TRACKING_TOLERANCE`` times
    ``span`` (the width of the plant's design range; 1 for CE152)."""
    if summary(res)["hit_stop"] or not np.all(np.isfinite(res.y)):
        return False
    edges = [0, *np.nonzero(np.abs(np.diff(res.r)) > 1e-9)[0] + 1, len(res.r)]
    for a, b in zip(edges[:-1], edges[1:]):
        tail = slice(a + int(0.6 * (b - a)), b)
        if np.mean(np.abs(res.y[tail] - res.r[tail])) >= TRACKING_TOLERANCE * span:
            return False
    return True


@dataclass
class Sweep:
    name: str
    unit: str
    levels: tuple
    make: object          # level, seed -> dict(faults=..., scale=..., sensor_share=...)
    only: tuple = ()      # the designs it applies to (default all)


def sweeps(T, span=1.0, unit="MU"):
    """The sweeps; output-sized levels (noise, glitches) are CE152's MU times ``span`` (the
    width of the plant's design range), in the plant's output ``unit``."""
    def y(*levels):
        return tuple(float(f"{v * span:.6g}") for v in levels)
    return [
        Sweep("command loss, i.i.d. (probability)", "", (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5),
              lambda v, s: {"faults": Faults(loss=v, seed=s)}),
        Sweep("command loss bursts (length, 2 % of samples start one)", "samples",
              (1, 2, 3, 4, 6, 8, 10, 15), lambda v, s: {"faults": Faults(loss=0.02, burst=int(v), seed=s)}),
        Sweep("command loss, controller not told (probability)", "", (0.01, 0.02, 0.05, 0.1, 0.2),
              lambda v, s: {"faults": Faults(loss=v, notify=False, seed=s)}),
        Sweep("late commands > T, dropped (probability)", "", (0.01, 0.02, 0.05, 0.1, 0.2, 0.3),
              lambda v, s: {"faults": Faults(late=v, seed=s)}),
        Sweep("late commands > T, applied late (probability)", "", (0.01, 0.02, 0.05, 0.1, 0.2),
              lambda v, s: {"faults": Faults(late=v, late_policy="apply", seed=s)},
              (DIGITAL, TV, ROBUST)),
        Sweep("the sensor's share s of the delay (samples delayed in [0, s D], commands in "
              "[0, (1 - s) D], D the controller's longest)", "", (0.25, 0.5, 0.75, 1.0),
              lambda v, s: {"sensor_share": v}, (NDC, TV, ROBUST)),
        Sweep("sensor sample loss, i.i.d. (probability)", "", (0.01, 0.02, 0.05, 0.1, 0.2, 0.3),
              lambda v, s: {"faults": Faults(sensor_loss=v, seed=s)}),
        Sweep("tau error |tau^ - tau| (uniform; tv: predicted, robust: acknowledged)", "ms",
              (0.25, 0.5, 1, 2, 3, 4, 6, 9),
              lambda v, s: {"faults": Faults(tau_error=v * 1e-3, seed=s)}, (TV, ROBUST)),
        Sweep("acknowledgements lost (probability)", "", (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0),
              lambda v, s: {"faults": Faults(ack_loss=v, seed=s)}, (ROBUST,)),
        Sweep("sensor noise (std)", unit, y(0.0001, 0.0002, 0.0005, 0.001, 0.002, 0.005),
              lambda v, s: {"faults": Faults(noise=v, seed=s)}),
        Sweep(f"sensor glitches of ±{0.5 * span:g} {unit} (probability)", "",
              (0.01, 0.02, 0.05, 0.1, 0.2, 0.3),
              lambda v, s: {"faults": Faults(glitch=v, glitch_size=0.5 * span, seed=s)}),
        Sweep("sensor glitch size (±, 2 % of samples)", unit, y(0.002, 0.005, 0.01, 0.02, 0.05, 0.2, 1.0),
              lambda v, s: {"faults": Faults(glitch=0.02, glitch_size=v, seed=s)}),
        Sweep("ball mass m_k error", "%", (-30, -20, -10, -5, -2, 2, 5, 10, 20, 30),
              lambda v, s: {"scale": {"m_k": 1 + v / 100}}),
        Sweep("coil constant k_f error", "%", (-30, -20, -10, -5, -2, 2, 5, 10, 20, 30),
              lambda v, s: {"scale": {"k_f": 1 + v / 100}}),
    ]


def shared_with_sensor(network, share, T, seed):
    """The delays of ``network`` (up to D, its longest) split between the sample and the
    command: i.i.d. uniform in [0, share D] and [0, (1 - share) D], so the total stays in
    [0, D]."""
    D = network.largest(T)
    return SensorDelayed(RandomDelay(0.0, (1.0 - share) * D, seed),
                         RandomDelay(0.0, share * D, seed + 101))


def run_sweep(model, lib, sweep, design, network_of, seeds=(1, 2, 3), progress=None,
              shaped=True, backend=None):
    """Largest tolerated level (in grid order, stopping at the first failure); None if none.

    For signed levels (plant errors) the grid is split at 0 and both sides are
    reported as (most negative tolerated, most positive tolerated).
    """
    T = model.spec.T
    ref, span = _staircase(model)

    def ok(level):
        for s in seeds:
            kw = sweep.make(level, s)
            plant = NonlinearPlant(model.plant, T, param_scale=kw.get("scale"))
            net = network_of(T, s)
            if "sensor_share" in kw:
                net = shared_with_sensor(net, kw["sensor_share"], T, s)
            res = simulate(model, design, ref, ref.duration, net, library=lib,
                           plant=plant, faults=kw.get("faults"), shaped=shaped, backend=backend)
            if progress:
                progress(1)
            if not tolerated(res, span):
                return False
        return True

    if any(v < 0 for v in sweep.levels):
        neg = sorted((v for v in sweep.levels if v < 0), reverse=True)
        pos = sorted(v for v in sweep.levels if v > 0)
        return (_largest(neg, ok), _largest(pos, ok))
    return _largest(list(sweep.levels), ok)


def _largest(levels, ok):
    best = None
    for v in levels:
        if not ok(v):
            break
        best = v
    return best


def _staircase(model):
    """The study's reference, 10 % … 90 % of the plant's design range in steps of 10 %
    (CE152: 0.1 … 0.9 MU), and the range's width."""
    lo, hi = (float(v) for v in model.plant.alpha_range)
    return scenario("steps", (lo, hi)), hi - lo


def study(model, lib, seeds=(1, 2, 3), progress=None, backend=None, into=None):
    """{sweep name: {controller: largest tolerated level}} (``backend``: simulate's), filled
    into ``into`` (a dict, optional) sweep by sweep: what finished before an interruption."""
    loops = Variants(model, lib)
    out = {} if into is None else into
    span = _staircase(model)[1]
    for sw in sweeps(model.spec.T, span, model.plant.units.get("y", "")):
        row = {}
        names = {p.name for p in model.plant.parameters}
        if any(k not in names for k in (sw.make(sw.levels[0], 1).get("scale") or {})):
            continue                     # a plant error of a parameter this plant does not have
        for c in CONTROLLERS:
            if sw.only and c.design not in sw.only:
                row[c.name] = "n/a"
                continue
            row[c.name] = run_sweep(*loops(c.synthesis), sw, c.design, c.network, seeds, progress,
                                    c.shaped, backend)
        out[sw.name] = (sw.unit, sw.levels, row)
    return out


def format_table(result) -> str:
    names = [c.name for c in CONTROLLERS]
    lines = ["| fault (largest tolerated level of the grid) | grid | " + " | ".join(names) + " |",
             "|---|---|" + "---|" * len(names)]
    for name, (unit, levels, row) in result.items():
        def cell(v):
            if v == "n/a":
                return "n/a"
            if isinstance(v, tuple):
                lo, hi = v
                return f"{'none' if lo is None else f'{lo:+g}'} … {'none' if hi is None else f'{hi:+g}'} {unit}"
            if v is None:
                return f"< {levels[0]:g} {unit}".strip()
            suffix = " (all of the grid)" if v == levels[-1] else ""
            return f"{v:g} {unit}{suffix}".replace("  ", " ")
        grid = ", ".join(f"{v:g}" for v in levels)
        lines.append(f"| {name} | {grid} | " + " | ".join(cell(row[c]) for c in names) + " |")
    return "\n".join(lines)


# -- adversarial delay schedules next to i.i.d. delays ---------------------------------

def schedules(T, counterexample=None):
    """[(name, network)]: i.i.d. delays and periodic schedules a cyclic-service network gives.

    ``counterexample`` (delays of one period) is the sequence ``ncsgs certify`` found.
    """
    out = [("i.i.d. uniform in [0, 0.9T]", lambda s: RandomDelay(0.0, 0.9 * T, s)),
           ("alternating 0 / 0.9T", lambda s: CyclicSchedule((0.0, 0.9 * T))),
           ("cyclic 0.1T / 0.9T", lambda s: CyclicSchedule((0.1 * T, 0.9 * T))),
           ("cyclic 0.1T / 0.5T / 0.9T", lambda s: CyclicSchedule((0.1 * T, 0.5 * T, 0.9 * T))),
           ("i.i.d. uniform in [0, T/2]", lambda s: RandomDelay(0.0, 0.5 * T, s)),
           ("alternating 0 / T/2", lambda s: CyclicSchedule((0.0, 0.5 * T))),
           ("cyclic 0.1T / 0.3T / 0.5T", lambda s: CyclicSchedule((0.1 * T, 0.3 * T, 0.5 * T)))]
    if counterexample:
        taus = tuple(counterexample)
        out.append(("the counterexample of ncsgs certify ("
                    + ", ".join(f"{t / T:.2g}T" for t in taus) + ")",
                    lambda s: CyclicSchedule(taus)))
    return out


def network_for(design, inner):
    """``inner`` if ``design`` is made for a link that delays (its node, buffer or not, is
    the design's), else None (no such link for it)."""
    return inner if design.compensates_delay else None


def schedule_study(model, lib, counterexample=None, seeds=(1, 2, 3), progress=None,
                   backend=None):
    """{schedule: {controller: (tolerated, worst overshoot %), 'n/a' or 'beyond its range'}}
    on the staircase."""
    T = model.spec.T
    ref, span = _staircase(model)
    loops = Variants(model, lib)
    out = {}
    for name, make in schedules(T, counterexample):
        row = {}
        longest = float(np.max(make(0).delays(64, T)[0]))
        for c in CONTROLLERS:
            cname, design = c.name, c.design
            if network_for(design, make(0)) is None:
                row[cname] = "n/a"
                continue
            if design.delays and longest > design.delays[1] * T * (1 + 1e-9):
                row[cname] = "beyond its range"
                continue
            ok, worst = True, 0.0
            m, library = loops(c.synthesis)
            for s in seeds:
                res = simulate(m, design, ref, ref.duration, network_for(design, make(s)),
                               library=library, shaped=c.shaped, backend=backend)
                if progress:
                    progress(1)
                ok = ok and tolerated(res, span)
                worst = max(worst, summary(res)["overshoot"])
            row[cname] = (ok, worst)
        out[name] = row
    return out


def format_schedules(result) -> str:
    names = [c.name for c in CONTROLLERS]
    lines = ["| delay schedule | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for name, row in result.items():
        def cell(v):
            if isinstance(v, str):
                return v
            ok, os_ = v
            return f"tracks (overshoot {os_:.1f} %)" if ok else "**fails**"
        lines.append(f"| {name} | " + " | ".join(cell(row[c]) for c in names) + " |")
    return "\n".join(lines)


def write_report(model, lib, out, progress=None, backend=None) -> tuple:
    """``ncsgs robustness``: the fault sweeps and the delay schedules (with the counterexample
    that breaks the thesis's tv, searched at 90 % of the design range) on ``lib``'s C, written
    to ``out``/robustness.md; (sweeps table, schedules table, path).  ``backend``: simulate's
    (None: the compiled loop where the C has it)."""
    t0 = time.perf_counter()
    lo, hi = (float(v) for v in model.plant.alpha_range)
    unit = model.plant.units.get("y", "")
    path = Path(out) / "robustness.md"
    head = ("# ncsgs robustness: what the controllers tolerate\n\n"
            f"Staircase {lo + 0.1 * (hi - lo):g} -> {lo + 0.9 * (hi - lo):g} {unit} "
            f"on the nonlinear {model.plant.name}, seeds 1, 2, 3. A level is "
            "tolerated when no run touches a stop and on every step the mean |y - r| "
            f"over the last 40 % of the hold stays below "
            f"{TRACKING_TOLERANCE * (hi - lo):g} {unit}. "
            "Grids are swept upwards and stop at the first failure.\n\n")
    done = {}
    try:
        table = format_table(study(model, lib, progress=progress, backend=backend, into=done))
    except KeyboardInterrupt:        # keep the sweeps that finished
        if done:
            path.write_text(head + format_table(done) + f"\n\nInterrupted (Ctrl-C) after "
                            f"{len(done)} sweeps, {time.perf_counter() - t0:.0f} s.\n")
            print(f"robustness: interrupted after {len(done)} sweeps; they are in {path}",
                  file=sys.stderr)
        raise
    poles_model, poles_lib = Variants(model, lib)("poles")
    cert = certify(poles_model, TV, (0.0, 0.9 * model.spec.T), [lo + 0.9 * (hi - lo)],
                   dense=False, source_dir=poles_lib.source_dir)
    cx = cert.counterexample["taus"] if cert.counterexample else None
    sched = format_schedules(schedule_study(model, lib, cx, progress=progress, backend=backend))
    path.write_text(head + table + "\n\n## Delay schedules: i.i.d. and adversarial\n\n"
                    "The same staircase with the delays of a cyclic-service network (the "
                    "time-varying controller is told each delay; the NDC buffers it to T):\n\n"
                    + sched + f"\n\n({time.perf_counter() - t0:.0f} s)\n")
    return table, sched, path
