"""Tracking with and without the reference plan: Table 6.1 side by side, and its figures.

Every per-sample controller plans each change of r (``symbolic/shaping.py``); with
``shaped=False`` (NCSGS_UNSHAPED) r acts as a step, as in the thesis.  ``runs`` simulates
each design on its network both ways over the chapter-6 staircase, the top step
0.9 -> 1.0, one large step 0.1 -> 0.9 and the ramp of slope 0.1; ``table`` and the
figures turn them into the report's section.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .closed_loop import simulate
from .figures import axis_label, new_figure
from .robustness import CONTROLLERS, TRACKING_TOLERANCE, tolerated
from .scenarios import scenario, staircase, step_metrics, summary

#: the references of the tracking targets (issue: every 0.1 step, the top step, one
#: large step, the ramp)
REFERENCES = ("steps", "top-step", "large-step", "ramp")


@dataclass
class Row:
    """One design on its network, shaped or not: {reference: Result}."""

    design: object
    label: str                 # the controller and its network (robustness.CONTROLLERS)
    shaped: bool
    results: dict
    mode: str = ""             # the table's "reference" column (default: from ``shaped``)


#: the shipped controllers on their networks: those of the robustness study (not the
#: thesis's pole-placement tv, whose gains are another library)
SHIPPED = tuple(c for c in CONTROLLERS if c.shaped)


def reference(name, alpha_range=(0.0, 1.0)):
    """A reference of ``REFERENCES``, scaled to ``alpha_range``."""
    if name == "large-step":
        lo, hi = alpha_range
        span = hi - lo
        return staircase(lo + 0.1 * span, lo + 0.9 * span, 0.8 * span, 1.0)
    return scenario(name, alpha_range)


def samples(model) -> int:
    """How many samples ``runs`` simulates (for a progress bar)."""
    T = model.spec.T
    per = sum(int(round(reference(n, model.plant.alpha_range).duration / T)) for n in REFERENCES)
    return 2 * len(SHIPPED) * per


def runs(model, library, seed=1, progress=None, backend=None) -> list:
    """[Row]: each controller of ``SHIPPED`` unshaped and shaped over ``REFERENCES``."""
    out = []
    for c in SHIPPED:
        net = c.network(model.spec.T, seed)
        for shaped in (False, True):
            res = {}
            for name in REFERENCES:
                r = reference(name, model.plant.alpha_range)
                res[name] = simulate(model, c.design, r, r.duration, net, library=library,
                                     progress=progress, shaped=shaped, backend=backend)
            out.append(Row(c.design, c.name, shaped, res))
    return out


def own_staircase(model, library, seed=1, backend=None) -> list:
    """Each shipped controller the library holds, on its network, over the plant's own
    staircase (its design range, a hold of five settling times) on the nonlinear plant: what
    ``generate`` checks before it writes.

    Parameters
    ----------
    model : Model
    library : runtime Library
        The C generated for ``model``.

    Returns
    -------
    list of (str, str or None)
        (the controller and its network, None where it tracks or what went wrong).
    """
    lo, hi = model.plant.alpha_range
    span = hi - lo
    r = scenario("steps", model.plant.alpha_range, model.spec.settling_time / 0.1)
    y_unit = model.plant.units.get("y", "")
    out = []
    for c in (c.at(model.spec) for c in SHIPPED):
        if c.synthesis not in (None, model.spec.synthesis):
            continue                     # another library's gains (the robustness study's)
        res = simulate(model, c.design, r, r.duration, c.network(model.spec.T, seed),
                       library=library, backend=backend)
        if tolerated(res, span):
            out.append((c.name, None))
            continue
        s = summary(res)
        if not np.all(np.isfinite(res.y)):
            why = "the output is not finite"
        elif s["hit_stop"]:
            why = f"touches a stop for {s['contact_time']:.3g} s"
        else:
            worst = float(np.max(np.abs(res.y - res.r)[len(res.y) // 2:]))
            why = (f"misses the steps by up to {worst:.3g} {y_unit}".rstrip()
                   + f" (allowed {TRACKING_TOLERANCE * span:.3g} at the end of each hold)")
        out.append((c.name, why))
    return out


def metrics(row: Row) -> dict:
    """Worst overshoot / settling over the staircase, the top step's peak and contact, the
    large step's, the ramp's error after its first second."""
    st, top = summary(row.results["steps"]), row.results["top-step"]
    big, rmp = summary(row.results["large-step"]), summary(row.results["ramp"])
    ts = summary(top)
    return {"overshoot": st["overshoot"], "settling": st["settling"],
            "top_overshoot": ts["overshoot"], "top_settling": ts["settling"],
            "top_peak": float(np.max(top.y)), "top_contact": ts["hit_stop"],
            "large_overshoot": big["overshoot"], "large_contact": big["hit_stop"],
            "ramp_error": rmp["max_error"]}


def table(rows, fmt) -> list:
    """Markdown lines: Table 6.1's controllers, then each design before and after."""
    lines = ["| controller (network) | reference | staircase overshoot | settling (2 %) | top step "
             "0.9 → 1.0: overshoot, settling, peak | large step 0.1 → 0.9 | ramp error |",
             "|---|---|---|---|---|---|---|",
             "| thesis, Table 6.1 (delay compensated) | – | 0 % | 0.11 s | – | – | – |",
             "| fuzzy gain scheduling [25] (no delay) | – | 0 % | 0.09 s | – | – | – |"]
    for row in rows:
        m = metrics(row)
        mode = row.mode or ("planned (shipped)" if row.shaped else "r as a step (as in the thesis)")
        top = (f"{fmt(m['top_overshoot'], ' %')}, {fmt(m['top_settling'], ' s')}, "
               f"{m['top_peak']:.4f}" + (" **coil**" if m["top_contact"] else ""))
        big = fmt(m["large_overshoot"], " %") + (" **stop**" if m["large_contact"] else "")
        lines.append(f"| {'' if row.mode else 'ncsgs '}{row.label} | {mode} | {fmt(m['overshoot'], ' %')} | "
                     f"{fmt(m['settling'], ' s')} | {top} | {big} | {m['ramp_error']:.4f} |")
    return lines


def step_figure(rows, path, units, which="steps", step_index=7, stops=None, names=None):
    """One step of ``which`` zoomed for every design, planned and not: the 2 % band, the
    settling instants, the stop (if given) and, below, the delays tau_k of the delay runs."""
    units = units or {}
    fig = new_figure(figsize=(8, 6.4))
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2.4, 1]})
    first = rows[0].results[which]
    T = first.t[1] - first.t[0]
    st = step_metrics(first)[min(step_index, len(step_metrics(first)) - 1)]
    k0 = int(round(st["t"] / T))
    sl = slice(max(k0 - 3, 0), min(k0 + int(0.25 / T), len(first.t)))
    lo, hi = st["to"] - 0.02 * abs(st["to"] - st["from"]), st["to"] + 0.02 * abs(st["to"] - st["from"])
    ax1.axhspan(lo, hi, color="0.85", label="2 % band")
    ax1.step(first.t[sl], first.r[sl], where="post", color="k", ls="--", lw=1.0, label="r")
    if stops is not None:
        ax1.axhline(stops, color="r", lw=1.0, label=f"stop (y = {stops:.4f})")
    for i, row in enumerate(rows):
        res = row.results[which]
        color = f"C{i // 2}"
        ls = "-" if row.shaped else ":"
        m = [s for s in step_metrics(res) if abs(s["t"] - st["t"]) < T / 2][0]
        ax1.plot(res.t[sl], res.y[sl], color=color, ls=ls, lw=1.2,
                 label=f"{row.design.name}{'' if row.shaped else ' (r as a step)'}: "
                       f"{m['overshoot']:.2g} %, {m['settling']:.2f} s")
        if row.shaped and np.isfinite(m["settling"]):
            ax1.axvline(st["t"] + m["settling"], color=color, lw=0.8, alpha=0.6)
        if row.shaped and np.any(res.tau[sl] > 0):
            ax2.step(res.t[sl], 1e3 * res.tau[sl], where="post", color=color, lw=0.9,
                     label=f"τ_k ({row.design.name})")
    span = abs(st["to"] - st["from"])
    top = max(st["to"], st["from"]) + 0.25 * span
    if stops is not None:
        top = max(top, stops + 0.1 * span)
    ax1.set_ylim(min(st["to"], st["from"]) - 0.1 * span, top)   # runs that leave are clipped
    ax1.set_ylabel(axis_label("y", units, names))
    ax1.set_title(f"Step {st['from']:.2g} → {st['to']:.2g}: planned (solid, vertical lines: 2 % "
                  "settling) and r as a step (dotted)", fontsize=9)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7, loc="lower right", ncol=2)
    ax2.set_ylabel("delay τ_k [ms]")
    ax2.set_xlabel("time t [s]")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="upper right", ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
