"""``ncsgs simulate``, ``udp-loop``, ``report`` and ``robustness``.

Each takes the design options of ``generate`` (``--plant`` name or file, ``--param``,
``--design``, the flags) and runs the C generated for exactly that model
(``codegen.cache``), or the C in ``--generated DIR``.
"""

from __future__ import annotations

import json
import sys
import time

from ncsgs import wire
from ncsgs.cliargs import add_design_args, model_from_args, out_dir
from ncsgs.codegen.cache import differences, library_for
from ncsgs.errors import UsageError
from ncsgs.progress import progress_bar
from ncsgs.runtime import Library
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.spec import DesignSpec
from ncsgs.symbolic.plant_file import parse_overrides

from . import report, robustness, udp_loop
from .closed_loop import misfit, simulate
from .faults import Faults
from .figures import plot
from .network import parse_network, with_sensor_delay
from .plant import NonlinearPlant
from .scenarios import SCENARIOS, format_metric, resolve, scenario, summary


def add_parser(sub, name, help_):
    p = sub.add_parser(name, help=help_)
    {"simulate": _simulate_parser, "udp-loop": _udp_parser, "report": _report_parser,
     "robustness": _robustness_parser}[name](p)


def _add_backend_arg(p):
    p.add_argument("--backend", choices=("c", "python"),
                   help="where the closed loop runs: c, the compiled loop (ncsgs_<p>_sim.c; the "
                        "default where the C has it) or python, the reference loop")


def _add_generated_arg(p):
    p.add_argument("--generated", metavar="DIR",
                   help="run the C in DIR (written by ncsgs generate) instead of building the "
                        "C of the design options; refused when DIR was generated for another "
                        "plant, parameters or design than these options give")
    p.add_argument("--force", action="store_true",
                   help="run --generated DIR even when it was generated for other options "
                        "(the output says so)")


def library(args, model):
    """The C these options run: --generated DIR (checked against ``model``: its model card's
    plant, parameters and design), else the C generated for ``model``."""
    if getattr(args, "generated", None):
        lib = Library(model.plant.name, source_dir=args.generated)
        diff = differences(lib.card, model)
        if diff and not args.force:
            raise UsageError(f"--generated {args.generated} was generated for other options: "
                             f"{'; '.join(diff)} (pass the same options, or --force)")
        if diff:
            print(f"ncsgs: warning: --force: running {args.generated}, generated for other "
                  f"options: {'; '.join(diff)}", file=sys.stderr)
        return lib
    return library_for(model)


def scales(items, plant) -> dict | None:
    """``--scale NAME=FACTOR`` items as {name: factor}; one line on a bad item."""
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


# -- simulate -------------------------------------------------------------------------------

FAULT_FLAGS = ("loss", "sensor_loss", "noise", "tau_error", "glitch")


def _simulate_parser(p):
    p.add_argument("scenario", help=f"one of {', '.join(SCENARIOS)} or a chapter-6 case "
                                    "(fig6_2 ... fig6_13_tv, robust_steps, robust_ramp)")
    p.add_argument("--controller", choices=registry.names(),
                   help=f"controller (default: the case's, or {registry.TV.name})")
    p.add_argument("--network", help="none | constant:TAU | random:MIN:MAX | "
                                     "cyclic:S1,S2,..[:JITTER] | ndc[:MIN:MAX] (seconds)")
    p.add_argument("--sensor-delay", metavar="SPEC",
                   help="the samples' delay to the controller too: none | constant:TAU | "
                        "random:MIN:MAX | cyclic:S1,S2,.. (seconds; --network is then the "
                        "command's; the plant sees the total, which must stay within T)")
    p.add_argument("--seed", type=int, default=1, help="seed of random delays and faults (default 1)")
    p.add_argument("--out", default="build/simulate", help="output folder (default: build/simulate)")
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
    _add_backend_arg(p)
    p.set_defaults(func=run_simulate)


def run_simulate(args):
    model = model_from_args(args)
    T = model.spec.T
    # the named references hold five settling times (0.5 s at the default 0.1 s)
    case = resolve(args.scenario, T, args.seed, model.plant.alpha_range,
                   model.spec.settling_time / DesignSpec().settling_time)
    design = registry.get(args.controller) if args.controller else case.design
    reach = design.reach(model.spec)                # d T behind an NDC buffer
    net = parse_network(args.network, T, args.seed, reach) if args.network else case.network
    net = with_sensor_delay(net, args.sensor_delay, T, args.seed, reach)
    warning = misfit(design, net)
    if warning:
        print(f"ncsgs: warning: {warning}", file=sys.stderr)
    fault_args = {k: getattr(args, k) for k in FAULT_FLAGS}
    faults = Faults(**fault_args, seed=args.seed) if any(fault_args.values()) else None
    plant = NonlinearPlant(model.plant, T, param_scale=scales(args.scale, model.plant))
    ref = case.reference
    t0 = time.perf_counter()
    res = simulate(model, design, ref, ref.duration, net, library=library(args, model),
                   plant=plant, faults=faults, shaped=not args.unshaped, backend=args.backend)
    wall = time.perf_counter() - t0
    out = out_dir(args.out)
    stem = f"{args.scenario}_{design.name}"
    res.to_csv(out / f"{stem}.csv")
    plot([res], f"{case.title} — {design.name}\n{res.network}", out / f"{stem}.png",
         model.plant.units, names=model.plant.labels)
    s = summary(res)
    (out / f"{stem}_metrics.json").write_text(json.dumps(s, indent=2) + "\n")
    print(f"{design.name} on {res.network}: {len(res.t)} samples in {wall:.2f} s")
    for k, v in s.items():
        print(f"  {k:13s} {format_metric(k, v, model.plant.units.get('y', ''))}")
    print(f"wrote {out / stem}.csv, .png, _metrics.json")
    return 1 if s["diverged"] else 0


# -- udp-loop -------------------------------------------------------------------------------

def _udp_parser(p):
    p.add_argument("--controller", choices=registry.names(step_only=True), required=True,
                   help="the generated controller the controller process runs")
    p.add_argument("--network", default="none",
                   help="none | random:MIN:MAX | cyclic:S1,S2,.. | constant:TAU (seconds; "
                        "tv needs a cyclic schedule; default none)")
    p.add_argument("--sensor-delay", metavar="SPEC",
                   help="the relay delays each sample too: none | constant:TAU | random:MIN:MAX "
                        "| cyclic:S1,S2,.. (seconds; --network is then the command's; the "
                        "plant sees the total, which must stay within T)")
    p.add_argument("--loss", type=float, default=0.0,
                   help="probability that a sample or a command is dropped (default 0)")
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    p.add_argument("--scenario", choices=("steps", "ramp"), default="steps",
                   help="the reference: the staircase or the ramp (default steps)")
    p.add_argument("--seed", type=int, default=1,
                   help="seed of the random delays and losses (default 1)")
    p.add_argument("--out", default="build/udp-loop",
                   help="output folder (default: build/udp-loop)")
    keys = p.add_mutually_exclusive_group()
    keys.add_argument("--key-file", metavar="FILE",
                      help="the frames' pre-shared key: 16 bytes, or 32 hex digits (default: a "
                           "fresh random key for this run)")
    keys.add_argument("--unauthenticated", action="store_true",
                      help="frames without a MAC: anyone on this machine can command the plant")
    p.add_argument("--safe-after", type=int, metavar="N",
                   help="samples without a valid command before the node applies the plant's "
                        "safe command (0: never; default the generated NODE_SAFE_AFTER)")
    p.add_argument("--normal-priority", action="store_true",
                   help="run the three processes at normal priority (default: SCHED_FIFO "
                        "where the user may, as a control loop's)")
    add_design_args(p)
    _add_generated_arg(p)
    p.set_defaults(func=run_udp)


def run_udp(args):
    model = model_from_args(args)
    design = registry.get(args.controller)
    reach = design.reach(model.spec)
    net = with_sensor_delay(parse_network(args.network, model.spec.T, args.seed, reach),
                            args.sensor_delay, model.spec.T, args.seed, reach)
    ref = scenario(args.scenario, model.plant.alpha_range)
    duration = args.duration or ref.duration
    if not duration > 0:
        raise UsageError(f"duration must be > 0, got {duration!r}")
    if args.safe_after is not None and args.safe_after < 0:
        raise UsageError(f"--safe-after must be >= 0 samples, got {args.safe_after}")
    key = wire.read_key(args.key_file) if args.key_file else None
    out = out_dir(args.out)
    print(f"{design.name} over UDP on {net.describe()} (the plant node "
          f"{design.resolved(model.spec).actuator.describe()}; frames "
          f"{'UNAUTHENTICATED' if args.unauthenticated else 'authenticated'}): "
          f"{duration:g} s in real time ...")
    m = udp_loop.study(model, design, ref, duration, net, out, args.loss, args.seed,
                       library(args, model), key=key, unauthenticated=args.unauthenticated,
                       safe_after=args.safe_after, realtime=not args.normal_priority)
    for k, text in udp_loop.metric_lines(m, model.plant.units.get("y", "")):
        print(f"  {k:24s} {text}")
    refused = {role: {r: c for r, c in v.items() if c} if isinstance(v, dict) else v
               for role, v in m["rejected"].items()}
    print(f"  {'rejected':24s} {refused}")
    print(f"wrote {out}/udp_loop.csv, udp_loop_metrics.json, udp_loop.png, udp_loop_replay.csv")
    return 0 if m["tracked"] else 1


# -- report, robustness ------------------------------------------------------------------

def _report_parser(p):
    p.add_argument("--out", default="report", help="output folder (default: report)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-progress", action="store_true")
    add_design_args(p)
    _add_backend_arg(p)
    p.set_defaults(func=run_report)


def run_report(args):
    path = report.build(out_dir(args.out), model_from_args(args), seed=args.seed,
                        show_progress=not args.no_progress, backend=args.backend)
    print(f"wrote {path}")
    return 0


def _robustness_parser(p):
    p.add_argument("--out", default="report", help="output folder (default: report)")
    add_design_args(p)
    _add_generated_arg(p)
    _add_backend_arg(p)
    p.set_defaults(func=run_robustness)


def run_robustness(args):
    model = model_from_args(args)
    bar = progress_bar(None, desc="ncsgs robustness", unit="run")
    table, sched, path = robustness.write_report(model, library(args, model), out_dir(args.out),
                                                 progress=bar, backend=args.backend)
    bar.close()
    print(table)
    print()
    print(sched)
    print(f"wrote {path}")
    return 0
