"""``ncsgs simulate`` and ``ncsgs report``."""

from __future__ import annotations

import json
import time

from ncsgs.errors import UsageError
from ncsgs.symbolic import designs as registry

SCENARIOS = ("steps", "ramp", "square", "top-step")


def register(sub, add_design_args, make_model, out_dir):
    """``simulate``, ``udp-loop``, ``report``, ``robustness``: each takes the design options of
    ``generate`` (``--plant`` name or file, ``--param``, ``--design``, the flags) and runs the C
    generated for exactly that model (``codegen.cache``)."""
    p = sub.add_parser("simulate", help="simulate one case on the nonlinear plant over a network")
    p.add_argument("scenario", help=f"one of {', '.join(SCENARIOS)} or a chapter-6 case "
                                    "(fig6_2 ... fig6_13_tv)")
    p.add_argument("--controller", choices=registry.names(),
                   help=f"controller (default: the case's, or {registry.TV.name})")
    p.add_argument("--network", help="none | constant:TAU | random:MIN:MAX | "
                                     "cyclic:S1,S2,..[:JITTER] | ndc[:MIN:MAX] (seconds)")
    p.add_argument("--seed", type=int, default=1, help="seed of random delays and faults (default 1)")
    p.add_argument("--out", default="build/simulate", help="output folder")
    p.add_argument("--unshaped", action="store_true",
                   help="r acts as a step (the thesis's controllers, NCSGS_UNSHAPED); default: "
                        "every change of r is planned")
    faults = p.add_argument_group("faults and plant errors (as in ncsgs robustness)")
    faults.add_argument("--loss", type=float, default=0.0, help="command loss probability")
    faults.add_argument("--sensor-loss", type=float, default=0.0, help="sample loss probability")
    faults.add_argument("--noise", type=float, default=0.0, help="sensor noise std [y units]")
    faults.add_argument("--tau-error", type=float, default=0.0,
                        help="error of the delay the controller is told, uniform +- [s]")
    faults.add_argument("--glitch", type=float, default=0.0,
                        help="probability of a sensor glitch of +-0.5 (y units)")
    faults.add_argument("--scale", action="append", metavar="NAME=FACTOR",
                        help="the simulated plant's parameter NAME times FACTOR (repeatable): "
                             "the controller is designed for the nominal one")
    add_design_args(p)
    _add_generated_arg(p)

    def run(args):
        from .closed_loop import simulate
        from .faults import Faults
        from .figures import plot
        from .network import parse_network
        from .plant import NonlinearPlant
        from .scenarios import chapter6_cases, scenario, summary

        model = make_model(args)
        T = model.spec.T
        cases = {c.key: c for c in chapter6_cases(T, args.seed, model.plant.alpha_range)}
        if args.scenario in cases:
            case = cases[args.scenario]
            ref, design, net, title = case.reference, case.design, case.network, case.title
        elif args.scenario in SCENARIOS:
            ref = scenario(args.scenario, model.plant.alpha_range)
            design, net, title = registry.TV, None, args.scenario
        else:
            raise UsageError(f"unknown scenario {args.scenario!r}; choose one of "
                             f"{', '.join(SCENARIOS + tuple(cases))}")
        design = registry.get(args.controller) if args.controller else design
        if args.network:
            net = parse_network(args.network, T, args.seed)
        _warn_fit(design, net)
        fault_args = {k: getattr(args, k) for k in ("loss", "sensor_loss", "noise", "tau_error",
                                                     "glitch")}
        faults = Faults(**fault_args, seed=args.seed) if any(fault_args.values()) else None
        plant = NonlinearPlant(model.plant, T, param_scale=_scales(args.scale, model.plant))
        t0 = time.perf_counter()
        res = simulate(model, design, ref, ref.duration, net, library=_library(args, model),
                       plant=plant, faults=faults, shaped=not args.unshaped)
        wall = time.perf_counter() - t0
        out = out_dir(args.out)
        stem = f"{args.scenario}_{design.name}"
        res.to_csv(out / f"{stem}.csv")
        plot([res], f"{title} — {design.name}\n{res.network}", out / f"{stem}.png", model.plant.units)
        s = summary(res)
        (out / f"{stem}_metrics.json").write_text(json.dumps(s, indent=2) + "\n")
        print(f"{design.name} on {res.network}: {len(res.t)} samples in {wall:.2f} s")
        yu = model.plant.units.get("y", "")
        for k, v in s.items():
            print(f"  {k:13s} {_with_unit(k, v, yu)}")
        print(f"wrote {out / stem}.csv, .png, _metrics.json")
        return 1 if s["diverged"] else 0

    p.set_defaults(func=run)

    p = sub.add_parser("udp-loop", help="plant, network and controller as processes over "
                                        "UDP, in real time, with an offline replay")
    p.add_argument("--controller", choices=registry.names(step_only=True), required=True)
    p.add_argument("--network", default="none",
                   help="none | random:MIN:MAX | cyclic:S1,S2,.. | constant:TAU (seconds; "
                        "tv needs a cyclic schedule, NDC gets its buffer; default none)")
    p.add_argument("--loss", type=float, default=0.0,
                   help="probability that a sample or a command is dropped (default 0)")
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    p.add_argument("--scenario", choices=("steps", "ramp"), default="steps")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="build/udp-loop", help="output folder")
    add_design_args(p)
    _add_generated_arg(p)

    def run_udp(args):
        from .closed_loop import simulate
        from .faults import Faults
        from .network import parse_network
        from .scenarios import scenario
        from .udp_loop import replay, run_loop, write_outputs

        model = make_model(args)
        design = registry.get(args.controller)
        net = parse_network(args.network, model.spec.T, args.seed)
        ref = scenario(args.scenario, model.plant.alpha_range)
        duration = args.duration or ref.duration
        if not duration > 0:
            raise UsageError(f"duration must be > 0, got {duration!r}")
        out = out_dir(args.out)
        print(f"{design.name} over UDP on {net.describe()} (the plant node "
              f"{design.actuator.describe()}): {duration:g} s in real time ...")
        lib = _library(args, model)
        run = run_loop(model, design, ref, duration, net, args.loss, args.seed, library=lib)
        ideal = simulate(model, design, ref, duration, net, library=lib,
                         faults=Faults(loss=args.loss, seed=args.seed) if args.loss else None)
        m = write_outputs(run, replay(model, run, ref, library=lib), out, model.plant.units, ideal)
        for k in ("tracked", "end_error", "overshoot", "settling", "samples_lost", "commands_lost",
                  "tau_error_mean_s", "tau_error_max_s", "sample_jitter_std_s",
                  "sample_jitter_max_s", "replay_max_difference", "ideal_max_difference"):
            print(f"  {k:22s} {m[k]}")
        print(f"wrote {out}/udp_loop.csv, udp_loop_metrics.json, udp_loop.png, udp_loop_replay.csv")
        return 0 if m["tracked"] else 1

    p.set_defaults(func=run_udp)

    p = sub.add_parser("report", help="run all of chapter 6 and write report/index.md")
    p.add_argument("--out", default="report", help="output folder (default: report)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    add_design_args(p)

    def run_report(args):
        from .report import build
        path = build(out_dir(args.out), make_model(args), seed=args.seed,
                     show_progress=not args.no_progress)
        print(f"wrote {path}")
        return 0

    p.set_defaults(func=run_report)

    p = sub.add_parser("robustness", help="measure the tolerated faults and plant errors")
    p.add_argument("--out", default="report", help="output folder (default: report)")
    add_design_args(p)
    _add_generated_arg(p)

    def run_robustness(args):
        from ncsgs.certify.certificate import certify
        from ncsgs.progress import progress_bar

        from .closed_loop import Variants
        from .robustness import (TRACKING_TOLERANCE, format_schedules, format_table,
                                 schedule_study, study)
        t0 = time.perf_counter()
        model = make_model(args)
        lib = _library(args, model)
        bar = progress_bar(None, desc="ncsgs robustness", unit="run")
        table = format_table(study(model, lib, progress=bar))
        # the schedules include the counterexample that breaks the thesis's tv
        poles_model, poles_lib = Variants(model, lib)("poles")
        lo, hi = (float(v) for v in model.plant.alpha_range)       # 90 % of the range
        cert = certify(poles_model, registry.TV, (0.0, 0.9 * model.spec.T), [lo + 0.9 * (hi - lo)],
                       dense=False, source_dir=poles_lib.source_dir)
        cx = cert.counterexample["taus"] if cert.counterexample else None
        sched = format_schedules(schedule_study(model, lib, cx, progress=bar))
        bar.close()
        out = out_dir(args.out) / "robustness.md"
        unit = model.plant.units.get("y", "")
        out.write_text("# ncsgs robustness: what the controllers tolerate\n\n"
                       f"Staircase {lo + 0.1 * (hi - lo):g} -> {lo + 0.9 * (hi - lo):g} {unit} "
                       f"on the nonlinear {model.plant.name}, seeds 1, 2, 3. A level is "
                       "tolerated when no run touches a stop and on every step the mean |y - r| "
                       f"over the last 40 % of the hold stays below "
                       f"{TRACKING_TOLERANCE * (hi - lo):g} {unit}. "
                       "Grids are swept upwards and stop at the first failure.\n\n"
                       + table + "\n\n## Delay schedules: i.i.d. and adversarial\n\n"
                       "The same staircase with the delays of a cyclic-service network (the "
                       "time-varying controller is told each delay; the NDC buffers it to T):\n\n"
                       + sched + f"\n\n({time.perf_counter() - t0:.0f} s)\n")
        print(table)
        print()
        print(sched)
        print(f"wrote {out}")
        return 0

    p.set_defaults(func=run_robustness)


def _add_generated_arg(p):
    p.add_argument("--generated", metavar="DIR",
                   help="run the C in DIR (written by ncsgs generate) instead of building the "
                        "C of the design options")


def _library(args, model):
    """The C these options run: --generated DIR, else the C generated for ``model``."""
    from ncsgs.codegen.cache import library_for
    if getattr(args, "generated", None):
        from ncsgs.runtime import Library
        lib = Library(model.plant.name, source_dir=args.generated)
        if abs(lib.T - model.spec.T) > 1e-15 * model.spec.T:
            raise UsageError(f"--generated {args.generated} was generated for T = {lib.T:g} s; "
                             f"these options give T = {model.spec.T:g} s (pass the same design)")
        return lib
    return library_for(model)


def _with_unit(key, value, y_unit):
    """A metric as a user reads it: overshoot in %, times in s, errors in the output's unit."""
    import math
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float) and not math.isfinite(value):
        return "did not settle" if key == "settling" else "n/a"
    if key == "overshoot":
        return f"{value:.2f} %"           # summary gives it in per cent
    if key in ("settling", "contact_time"):
        return f"{value:.3f} s"
    if key == "iae":
        return f"{value:.4g} {y_unit} s"
    return f"{value:.4g} {y_unit}"


def _warn_fit(design, net):
    """One line on stderr for options that do not fit together (the run still goes)."""
    import sys

    from .network import NoDelay
    msg = None
    delayed = net is not None and not isinstance(net, NoDelay)
    if not design.has_step and delayed:
        msg = "the continuous controller is simulated without a network; --network is ignored"
    elif delayed and not design.compensates_delay:
        msg = f"{design.name} compensates no delay; expect the loss of performance of fig. 6.9"
    if msg:
        print(f"ncsgs: warning: {msg}", file=sys.stderr)


def _scales(items, plant) -> dict | None:
    """``--scale NAME=FACTOR`` items as {name: factor}; one line on a bad item."""
    from ncsgs.symbolic.plant_file import parse_overrides
    out = {}
    for name, value in parse_overrides(items).items():
        plant.parameter(name)                     # names the plant's parameters if unknown
        try:
            f = float(value)
        except ValueError:
            f = float("nan")
        if not (f > 0 and f < float("inf")):
            raise UsageError(f"--scale {name}: the factor must be a positive number, got {value!r}")
        out[name] = f
    return out or None
