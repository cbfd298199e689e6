"""``ncsgs report``: every case of chapter 6, figures, CSV, and a metrics table.

Writes ``<out>/index.md`` with the figures and a table of overshoot, 2 %
settling time, steady-state error and IAE per case, side by side with the
thesis's Table 6.1.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from ncsgs.symbolic.designs import CONTINUOUS, DIGITAL, NDC, ROBUST, TV
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152
from ncsgs.codegen.cache import library_for

from ncsgs.progress import progress_bar

from .closed_loop import Variants, simulate
from .figures import plot
from . import nmpc, tracking
from .network import NoDelay, RandomDelay
from .plant import NonlinearPlant
from .scenarios import Case, chapter6_cases, scenario, summary
from .stability import section


def _fmt(v, unit="", digits=3):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float) and math.isinf(v):
        return "not settled"
    return f"{v:.{digits}g}{unit}"


def run_case(model, case, library=None, progress=None, backend=None):
    return simulate(model, case.design, case.reference, case.reference.duration, case.network,
                    library=library, progress=progress, backend=backend)


def build(out_dir, model: Model | None = None, seed: int = 1, show_progress=True,
          backend=None) -> Path:
    """Run all cases and write the report; return the path of index.md (``backend``:
    simulate's; None runs the compiled loop where the C has it)."""

    model = model or Model(ce152())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lib = library_for(model)
    T = model.spec.T
    rng = model.plant.alpha_range
    cases = chapter6_cases(T, seed, rng)
    total = sum(int(round(c.reference.duration / T)) for c in cases)
    total += int(round(scenario("steps", rng).duration / T))
    total += int(round(scenario("ramp", rng).duration / T))
    total += int(round(scenario("top-step", rng).duration / T)) * 2
    # the thesis's pole-placement tv next to the shipped (certified) one
    variants = Variants(model, lib)
    thesis_model, thesis_lib = variants("poles")
    thesis_cases = [c for c in cases if c.design is TV] if thesis_model is not model else []
    total += sum(int(round(c.reference.duration / T)) for c in thesis_cases)
    total += 3 * int(round(scenario("steps", rng).duration / T))
    total += tracking.samples(model) + nmpc.samples(model)
    bar = progress_bar(total, show_progress, desc="ncsgs report", unit="sample")
    t0 = time.perf_counter()
    results = {}
    try:
        for c in cases:
            results[c.key] = run_case(model, c, lib, bar, backend)
        thesis = {c.key: run_case(thesis_model, c, thesis_lib, bar, backend) for c in thesis_cases}
        latency = latency_runs(model, lib, T, seed, bar, backend)
        # comparisons with the no-delay digital system (fig 6.14, 6.15)
        ref_steps = run_case(model, Case("d", "", DIGITAL, scenario("steps", rng), NoDelay(), ""), lib, bar, backend)
        ref_ramp = run_case(model, Case("d", "", DIGITAL, scenario("ramp", rng), NoDelay(), ""), lib, bar, backend)
        tops = [run_case(model, Case("t", "", d, scenario("top-step", rng), NoDelay(), ""), lib, bar,
                        backend) for d in (CONTINUOUS, DIGITAL)]
        tracked = tracking.runs(model, lib, seed, bar, backend)
        anchors = nmpc.tracking_rows(model, lib, seed, progress=bar)
        bar.close()
        simulated = time.perf_counter() - t0
        stab_lines, stab_figs = section(model, lib, out, source_dir=lib.source_dir, backend=backend)
    except KeyboardInterrupt:            # keep the chapter-6 cases that finished
        bar.close()
        _write_partial(out, model, cases, results, time.perf_counter() - t0)
        raise
    certified = time.perf_counter() - t0 - simulated

    figs = _case_figures(out, model, cases, results)
    units, names = model.plant.units, model.plant.labels
    plot([ref_steps, results["fig6_12_ndc"], results["fig6_12_tv"]],
         "Fig. 6.14 — steps: no-delay digital vs compensated (NDC, time-varying)",
         out / "fig6_14.png", units, names=names,
         labels=["digital, no delay", "NDC, random delay buffered to T",
                 "time-varying, known random delay"])
    plot([ref_ramp, results["fig6_13_ndc"], results["fig6_13_tv"]],
         "Fig. 6.15 — ramp: no-delay digital vs compensated (NDC, time-varying)",
         out / "fig6_15.png", units, names=names,
         labels=["digital, no delay", "NDC", "time-varying"])
    plot(tops, "Beyond the thesis — the top step 0.9 -> 1.0: the coil stop is at y = c1 L = 1.0048",
         out / "top_step.png", units, names=names, labels=[res.design for res in tops])
    plant = NonlinearPlant(model.plant, T)
    stop = plant.output([plant.stops[1], 0.0]) if plant.stops else None
    tracking.step_figure(tracked, out / "tracking_step.png", units, names=names)
    tracking.step_figure(tracked, out / "tracking_top.png", units, names=names, which="top-step", step_index=0,
                         stops=stop)
    for key, res in thesis.items():
        png = f"{key}_thesis_vs_certified.png"
        plot([res, results[key]], f"{key}: the thesis's time-varying design (pole placement per "
             "frozen delay)\nand the certified one, same delays", out / png, units, names=names,
             labels=["tv, thesis (--synthesis poles)", "tv, certified (--synthesis switched)"])
        figs.append(("6.12" if "12" in key else "6.13",
                     "Time-varying: the thesis's design and the certified one", png))
    plot([r for r, _ in latency.values()],
         "One random delay trace in [0, T/2]: what each design must be told, and the latency "
         "it pays", out / "latency.png", units, names=names,
         labels=[f"{name}: latency {lat}" for name, (_, lat) in latency.items()])
    figs.append(("—", "The same delay trace for the NDC, the time-varying and the robust design",
                 "latency.png"))
    figs += [("6.14", "Comparison of steps with the no-delay digital system", "fig6_14.png"),
             ("6.15", "Comparison of ramps with the no-delay digital system", "fig6_15.png"),
             ("—", "The top step 0.9 → 1.0 touches the coil", "top_step.png")]

    rows = []
    for c in cases:
        s = summary(results[c.key])
        rows.append((f"{c.figure}", c.title, results[c.key].network, s))
        if c.key in thesis:
            rows.append((f"{c.figure}", c.title + " — the thesis's pole placement",
                         thesis[c.key].network, summary(thesis[c.key])))
    s_ref = summary(ref_steps)
    rows.insert(0, ("6.14", "Digital, no delay: steps (reference for 6.14)", ref_steps.network, s_ref))
    lines = [f"# ncsgs report: chapter 6 reproduced on the nonlinear {model.plant.name.upper()}", "",
             f"Generated by `ncsgs report` ({len(cases) + len(thesis) + 4} runs, {total} samples, "
             f"simulated in {simulated:.1f} s; the certificates of the switching-stability "
             f"section in {certified:.1f} s). Controllers: the generated C (`generated/`) through "
             "`ncsgs.runtime`, the continuous one as analog dynamics in the ODE. Plant: "
             "(5.2) with Table 5.1, actuator range [0, 0.5], stops at x = 0 and x = L. "
             f"Random delays: seed {seed}.", "",
             "## Metrics", "",
             "Per case: worst overshoot and 2 % settling time over the steps of 0.1 "
             "(staircase 0.1 → 0.9, square wave 0.3 ↔ 0.6), worst steady-state error, "
             "IAE = Σ|r − y| T, and the time the ball spent on a stop it was not sent to.", "",
             *_metrics_table(rows)]
    lines += ["", "## Tracking: Table 6.1 side by side, before and after the reference plan", "",
              "Every step function plans each change of r on the plant's own nonlinear model "
              "(docs/tracking.md); `r as a step` is the same C called with NCSGS_UNSHAPED, the "
              "thesis's controllers. Staircase 0.1 → 0.9 in steps of 0.1 (worst step), the "
              "top step 0.9 → 1.0 (the coil stop is at y = 1.0048), one step 0.1 → 0.9, and the "
              "ramp of slope 0.1 (largest |r − y| after its first second). Random delays: seed "
              f"{seed}.", ""]
    lines += tracking.table(tracked + anchors, _fmt)
    lines += ["", "The NMPC rows need CasADi (`pip install ncsgs[casadi]`)." if not anchors else
              f"The last {len(anchors)} rows: the delay-aware nonlinear MPC a CasADi user would "
              "write instead (`ncsgs.interop.nmpc`, docs/casadi.md): the exact model over the real "
              "hold intervals, an extended Kalman filter with an input disturbance, SQP with "
              "CasADi's qrqp, told what tv and robust are told, on their networks. It is not "
              "certified for any delay sequence and costs about a millisecond a step in Python "
              "(BENCHMARKS.md)."]
    lines += ["", "![One step of 0.1 zoomed](tracking_step.png)", "",
              "![The top step and the coil stop](tracking_top.png)", ""]
    figs += [("—", title, png) for title, png in stab_figs]
    lines += ["With r as a step, the design's 5 % overshoot (ζ = 0.690) and 0.1 s hold on small "
              "steps (4.9 %, 0.12 s, `tests/test_runtime.py`); on steps of 0.1 the nonlinearity "
              "adds overshoot that grows towards the coil (the unstable pole grows from 53 rad/s "
              "at α = 0.2 to 86 rad/s at α = 0.9), more with the delay compensation, and the top "
              "step touches the coil: the thesis's 0 % is not reproduced by the method it "
              "describes. The plan removes it: the feedback then corrects only what the model "
              "does not know. The chapter-6 figures above run the shipped (planned) controllers.",
              ""]
    lines += stab_lines + ["## Figures", ""]
    lines += _figure_sections(figs)
    index = out / "index.md"
    index.write_text("\n".join(lines) + "\n")
    return index


def _case_figures(out, model, cases, results) -> list:
    """The figure and CSV of every chapter-6 case in ``results``: [(fig., title, png)]."""
    figs = []
    for c in cases:
        if c.key not in results:
            continue
        res = results[c.key]
        png = out / f"{c.key}.png"
        plot([res], f"Fig. {c.figure} — {c.title}\n{res.network}", png, model.plant.units,
             names=model.plant.labels)
        res.to_csv(out / f"{c.key}.csv")
        figs.append((c.figure, c.title, png.name))
    return figs


def _figure_sections(figs) -> list:
    """A section per figure of [(fig., title, png)]."""
    return [line for fig, title, png in figs
            for line in (f"### Fig. {fig}: {title}", "", f"![{title}]({png})", "")]


def _metrics_table(rows) -> list:
    """The metrics table (head and a line each) for [(fig., title, network, summary)]."""
    return ["| fig. | case | network | overshoot | settling (2 %) | ss error | max error | IAE | "
            "stop contact |", "|---|---|---|---|---|---|---|---|---|"] + [
            f"| {fig} | {title} | {net} | {_fmt(s['overshoot'], ' %')} | "
            f"{_fmt(s['settling'], ' s')} | {_fmt(s['ss_error'], '', 2)} | "
            f"{_fmt(s['max_error'], '', 3)} | {_fmt(s['iae'], '', 3)} | {_contact(s)} |"
            for fig, title, net, s in rows]


def _write_partial(out, model, cases, results, elapsed):
    """index.md of an interrupted report: the chapter-6 cases that finished, their metrics,
    figures and CSV (nothing when none did)."""
    if not results:
        return
    figs = _case_figures(out, model, cases, results)
    rows = [(c.figure, c.title, results[c.key].network, summary(results[c.key]))
            for c in cases if c.key in results]
    lines = [f"# ncsgs report (interrupted): chapter 6 on the nonlinear {model.plant.name.upper()}",
             "", f"Interrupted (Ctrl-C) after {len(results)} of {len(cases)} chapter-6 cases, "
             f"{elapsed:.0f} s: their metrics and figures; the tracking, stability and "
             "comparison sections did not run.", "",
             *_metrics_table(rows), "", *_figure_sections(figs)]
    index = out / "index.md"
    index.write_text("\n".join(lines) + "\n")
    print(f"report: interrupted after {len(results)} of {len(cases)} cases; they are in {index}",
          file=sys.stderr)


def latency_runs(model, lib, T, seed, progress=None, backend=None):
    """{label: (Result, latency text)}: the staircase over one random delay trace in [0, T/2]
    for the NDC (buffered to T), the time-varying (told tau_k before sending) and the robust
    design (told tau_{k-1} by the acknowledgement)."""
    ref = scenario("steps", model.plant.alpha_range)
    trace = RandomDelay(0.0, 0.5 * T, seed)
    mean = float(np.mean(trace.delays(int(round(ref.duration / T)), T)[0]))
    out = {}
    for label, design, net, lat in (
            ("NDC (buffered)", NDC, trace, f"T = {T * 1e3:g} ms"),
            ("tv (told tau_k)", TV, trace, f"tau_k, mean {mean * 1e3:.2g} ms"),
            ("robust (told tau_k-1)", ROBUST, trace, f"tau_k, mean {mean * 1e3:.2g} ms")):
        out[label] = (simulate(model, design, ref, ref.duration, net, library=lib,
                               progress=progress, backend=backend), lat)
    return out


def _contact(s):
    return f"{s['contact_time']:.2f} s" if s["hit_stop"] else "none"
