"""References, metrics and the chapter-6 cases.

Metrics per reference step (staircase, square wave), with Delta the step size:
overshoot = max over the hold of (y - r) sign(Delta) / |Delta| (in %, >= 0);
2 % settling time = time from the step until |y - r| stays <= 0.02 |Delta|;
steady-state error = mean |y - r| over the last 20 % of the hold;
IAE = sum |r - y| T over the whole run; contact time = time on a mechanical
stop while the reference is elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic.designs import CONTINUOUS, DIGITAL, NDC, ROBUST, TV, Design

from .network import Network, NoDelay, RandomDelay


def staircase(start=0.1, stop=0.9, step=0.1, hold=0.5):
    """Steps of ``step`` from ``start`` to ``stop``, each held ``hold`` s (fig 6.2, 6.6, 6.12).

    The default stops at 0.9: the coil stop of CE152 is at y = c1 L = 1.0048, so the
    designed 5 % overshoot of a 0.1 step to 1.0 touches the coil (see ``top_step``).
    """
    levels = np.round(np.arange(start, stop + step / 2, step), 12)

    def r(t):
        i = np.minimum((np.asarray(t) / hold).astype(int), len(levels) - 1)
        return levels[i]
    r.duration = hold * len(levels)
    r.kind = "steps"
    return r


def top_step(hold=0.5):
    """The last step of the thesis's staircase, 0.9 -> 1.0: 0.5 % headroom to the coil."""
    return staircase(0.9, 1.0, 0.1, hold)


def ramp(slope=0.1, start=0.0, stop=1.0, t0=0.5, tail=0.5):
    """Slow ramp of ``slope`` from ``start`` to ``stop`` after ``t0`` s, held ``tail`` s at the
    end (fig 6.3, 6.7, 6.13)."""
    def r(t):
        return np.clip(start + slope * (np.asarray(t) - t0), min(start, stop), max(start, stop))
    r.duration = t0 + abs(stop - start) / slope + tail
    r.kind = "ramp"
    return r


def square(low=0.3, high=0.6, period=1.0, cycles=3):
    """Square wave between ``low`` and ``high`` (fig 6.4)."""
    def r(t):
        return np.where((np.asarray(t) // (period / 2)) % 2 == 0, low, high)
    r.duration = period * cycles
    r.kind = "steps"
    return r


def scenario(name, alpha_range=(0.0, 1.0), time_scale=1.0):
    """The reference ``name`` (steps, ramp, square, top-step) of the chapter-6 shape, scaled
    from CE152's design range [0, 1] to ``alpha_range`` and in time by ``time_scale`` (the
    design's settling time over the default 0.1 s: a hold is five settling times)."""
    lo, hi = (float(v) for v in alpha_range)
    span, k = hi - lo, float(time_scale)
    if not (np.isfinite(k) and k > 0):
        raise NcsgsValueError(f"time_scale must be > 0, got {time_scale!r}")
    if name == "steps":
        return staircase(lo + 0.1 * span, lo + 0.9 * span, 0.1 * span, 0.5 * k)
    if name == "top-step":
        return staircase(lo + 0.9 * span, hi, 0.1 * span, 0.5 * k)
    if name == "ramp":
        return ramp(0.1 * span / k, lo, hi, 0.5 * k, 0.5 * k)
    if name == "square":
        return square(lo + 0.3 * span, lo + 0.6 * span, 1.0 * k)
    raise ValueError(f"unknown scenario {name!r}")


def step_metrics(res, min_step=1e-9):
    """List of per-step dicts (t, delta, overshoot %, settling s, ss error) and IAE."""
    T = res.t[1] - res.t[0]
    edges = np.nonzero(np.abs(np.diff(res.r)) > min_step)[0] + 1
    bounds = list(edges) + [len(res.r)]
    steps = []
    for i, start in enumerate(edges):
        end = bounds[i + 1]
        delta = res.r[start] - res.r[start - 1]
        target = res.r[start]
        e = res.y[start:end] - target
        os_ = max(0.0, float(np.max(e * np.sign(delta))) / abs(delta) * 100.0)
        out = np.nonzero(np.abs(e) > 0.02 * abs(delta))[0]
        settle = (out[-1] + 1) * T if out.size else 0.0
        if out.size and out[-1] == len(e) - 1:
            settle = np.inf
        tail = e[int(0.8 * len(e)):]
        steps.append({"t": float(res.t[start]), "from": float(res.r[start - 1]),
                      "to": float(target), "overshoot": os_, "settling": float(settle),
                      "ss_error": float(np.mean(np.abs(tail)))})
    return steps


def summary(res):
    """Worst overshoot and settling over the steps, steady-state error, IAE, stop hits."""
    T = res.t[1] - res.t[0]
    iae = float(np.sum(np.abs(res.r - res.y)) * T)
    # unintended contact: on a stop while the reference is not that stop's position
    contact = res.on_stop & ~np.isclose(res.r, res.y, atol=1e-6)
    hit = bool(np.any(contact))
    # the last 0.2 s (a twentieth of the run when a sample is longer), 0.05 of the range
    tail = int(0.2 / T) or max(1, len(res.y) // 20)
    diverged = bool(hit or not np.all(np.isfinite(res.y)) or
                    np.max(np.abs(res.y[-tail:] - res.r[-tail:])) > 0.05 * max(1.0, np.ptp(res.r)))
    if res.kind == "ramp":
        skip = int(1.0 / T)
        e = np.abs(res.y - res.r)[skip:]
        return {"overshoot": np.nan, "settling": np.nan, "ss_error": float(e[-int(0.2 / T):].mean()),
                "max_error": float(e.max()), "iae": iae, "hit_stop": hit,
                "contact_time": float(contact.sum() * T), "diverged": diverged}
    st = step_metrics(res)
    if not st:
        return {"overshoot": np.nan, "settling": np.nan, "ss_error": np.nan, "max_error": np.nan,
                "iae": iae, "hit_stop": hit, "contact_time": float(contact.sum() * T),
                "diverged": diverged}
    return {"overshoot": max(s["overshoot"] for s in st), "settling": max(s["settling"] for s in st),
            "ss_error": max(s["ss_error"] for s in st),
            "max_error": float(np.max(np.abs(res.y - res.r))), "iae": iae, "hit_stop": hit,
            "contact_time": float(contact.sum() * T), "diverged": diverged}


@dataclass
class Case:
    """One simulated case of chapter 6."""

    key: str
    title: str
    design: Design
    reference: object
    network: Network
    figure: str
    label: str = ""


def chapter6_cases(T, seed=1, alpha_range=(0.0, 1.0)):
    """The cases of figures 6.2-6.15; compensated runs use seeded random delays.  The
    references are scaled to ``alpha_range`` (``scenario``; CE152's is [0, 1])."""
    stair, rmp, sq = (scenario(n, alpha_range) for n in ("steps", "ramp", "square"))
    ndc_net = RandomDelay(0.0, T, seed)             # behind the NDC design's buffer
    tv_net = RandomDelay(0.0, 0.9 * T, seed)
    return [
        Case("fig6_2", "Continuous controller: sequence of steps", CONTINUOUS, stair, NoDelay(), "6.2"),
        Case("fig6_3", "Continuous controller: slow ramp, slope 0.1", CONTINUOUS, rmp, NoDelay(), "6.3"),
        Case("fig6_4", "Continuous controller: square wave", CONTINUOUS, sq, NoDelay(), "6.4"),
        Case("fig6_6", "Digital controller, no delay: sequence of steps", DIGITAL, stair, NoDelay(), "6.6"),
        Case("fig6_7", "Digital controller, no delay: slow ramp", DIGITAL, rmp, NoDelay(), "6.7"),
        Case("fig6_9", "Digital controller, uncompensated, random delay in [0.2T, T]", DIGITAL,
             stair, RandomDelay(0.2 * T, T, seed), "6.9"),
        Case("fig6_12_ndc", "NDC (time-invariant), random delay in [0, T] buffered to T: steps",
             NDC, stair, ndc_net, "6.12"),
        Case("fig6_12_tv", "Time-varying, known random delay in [0, 0.9T]: steps", TV, stair,
             tv_net, "6.12"),
        Case("fig6_13_ndc", "NDC (time-invariant): slow ramp", NDC, rmp, ndc_net, "6.13"),
        Case("fig6_13_tv", "Time-varying: slow ramp", TV, rmp, tv_net, "6.13"),
        Case("robust_steps", "Robust, random delay in [0, T/2] unknown when sent (acknowledged "
             "after): steps", ROBUST, stair, RandomDelay(0.0, 0.5 * T, seed), "—"),
        Case("robust_ramp", "Robust: slow ramp", ROBUST, rmp, RandomDelay(0.0, 0.5 * T, seed), "—"),
    ]


#: the references ``simulate`` runs by name besides the chapter-6 cases
SCENARIOS = ("steps", "ramp", "square", "top-step")


def resolve(name, T, seed=1, alpha_range=(0.0, 1.0), time_scale=1.0) -> Case:
    """The chapter-6 case ``name`` (``fig6_2`` ... ``robust_ramp``), or one of ``SCENARIOS``
    with the time-varying design and no network (the caller's options replace them), in time
    scaled by ``time_scale`` (``scenario``)."""
    cases = {c.key: c for c in chapter6_cases(T, seed, alpha_range)}
    if name in cases:
        return cases[name]
    if name in SCENARIOS:
        return Case(name, name, TV, scenario(name, alpha_range, time_scale), None, "—")
    raise NcsgsValueError(f"unknown scenario {name!r}; choose one of "
                       f"{', '.join(SCENARIOS + tuple(cases))}")


def format_metric(key, value, y_unit="") -> str:
    """A metric of ``summary`` as a user reads it: overshoot in %, times in s, errors in the
    output's unit, yes/no."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and not np.isfinite(value):
        return "did not settle" if key == "settling" else "n/a"
    if key == "overshoot":
        return f"{value:.2f} %"           # summary gives it in per cent
    if key in ("settling", "contact_time"):
        return f"{value:.3f} s"
    if key == "iae":
        return f"{value:.4g} {y_unit} s"
    return f"{value:.4g} {y_unit}"
