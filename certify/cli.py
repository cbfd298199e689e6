"""``ncsgs verify`` and ``ncsgs certify``: the formula checks and the switching-stability
certificate of a design over a delay range."""

from __future__ import annotations

import sys
import time

from ncsgs.cliargs import add_design_args, model_from_args, parse_seconds
from ncsgs.codegen.cache import generated_for
from ncsgs.errors import UsageError
from ncsgs.interop import casadi_check
from ncsgs.progress import progress_bar
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.spec import MAX_BUFFER

from .box import box_points, certify_box, parse_box
from .buffer import largest_buffer
from .certificate import Options, alpha_points, certify
from .limits import largest_range
from .long_delay import MAX_SAMPLES, beyond_T, checked
from .verification import verification


def parse_tau(text: str, T: float) -> tuple:
    """'MIN:MAX' in seconds, or in sampling periods with a T suffix ('0:0.9T')."""
    parts = text.split(":")
    if len(parts) != 2:
        raise UsageError(f"--tau must be MIN:MAX (seconds, or e.g. 0:0.9T), got {text!r}")
    try:
        return tuple(parse_seconds(p, T, "--tau") for p in parts)
    except UsageError:
        raise UsageError(f"--tau must be MIN:MAX (seconds, or e.g. 0:0.9T), got {text!r}") from None


def add_parser(sub, name, help_):
    {"verify": _verify_parser, "certify": _certify_parser}[name](sub.add_parser(name, help=help_))


def _verify_parser(p):
    add_design_args(p)
    p.add_argument("--thesis", action="store_true",
                   help="also compare with the thesis's printed numbers and formulas")
    p.add_argument("--no-certify", action="store_true",
                   help="skip the switching-stability certificates of the generated C")
    p.add_argument("--casadi", action="store_true",
                   help="also hold CasADi's own C of the model's Functions (ncsgs.interop.casadi: "
                        "zoh, delay_input, the gains, the steps) equal to the generated C; needs "
                        "ncsgs[casadi], about 15 s the first time (compiling)")
    p.set_defaults(func=run_verify)


def run_verify(args):
    t0 = time.perf_counter()
    model = model_from_args(args)
    bar = progress_bar(None, desc="ncsgs verify", unit="alpha")
    v = verification(model, args.thesis, not args.no_certify, progress=bar)
    bar.close()
    if args.casadi:
        v.rows += casadi_check.checks(model)
    print(v.text())
    print(f"\n{len(v.checks)} checks, {len(v.failed)} failed, {time.perf_counter() - t0:.1f} s")
    return 1 if v.failed else 0


def _certify_parser(p):
    p.add_argument("--controller", required=True, choices=registry.names(step_only=True),
                   help="the design whose generated C is certified")
    p.add_argument("--tau", metavar="MIN:MAX",
                   help="delay range of the network, seconds or in T (e.g. 0:0.9T); required "
                        "unless --largest-range (which takes its MIN, default 0)")
    p.add_argument("--largest-range", action="store_true",
                   help="report per alpha the largest delay bound the C is certified for (by "
                        "bisection over [MIN, T] to T/64) and the longest run of lost commands or "
                        "samples proved there every --gap clean samples (default 20); for ndc "
                        "with --param-box: the largest buffer d (delays up to d T) proved over "
                        "the box")
    add_design_args(p)
    p.add_argument("--alpha-grid", type=int, default=21, metavar="N",
                   help="alphas over the design range (default 21; the midpoints are re-checked too)")
    p.add_argument("--real", default="double", choices=("double", "float"),
                   help="precision the C is built in (default double)")
    p.add_argument("--lyapunov", default="auto", choices=("auto", "switched", "common"),
                   help="one Lyapunov matrix per cell of tau, or one for all (default auto: "
                        "switched where the gains change with tau)")
    p.add_argument("--cells", type=int, default=8, help="cells of tau (default 8)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--param-box", metavar="NAME=REL[,...]",
                   help="certify the C of the nominal plant for every plant with each named "
                        "parameter in (1 ± REL) times its value (e.g. m_k=0.1,k_f=0.1 for ±10 %%)")
    p.add_argument("--box-splits", type=int, default=2, metavar="N",
                   help="with --param-box: sub-boxes per parameter, each proved with its own "
                        "Lyapunov function (default 2)")
    p.add_argument("--drops", type=int, default=0, metavar="M",
                   help="also prove runs of up to M consecutive samples whose command or sample "
                        "is lost (the actuator holds, the step predicts; the next step is told): "
                        "the gap of clean samples between runs that the certificate proves at "
                        "each alpha, and the largest gap at which a burst pattern grows")
    p.add_argument("--gap", type=int, default=None, metavar="K",
                   help="with --drops: certified only if runs every K clean samples are proved "
                        "at every alpha (default: at some gap)")
    p.add_argument("--json", metavar="FILE", help="write the certificate as JSON")
    p.add_argument("--recompute", action="store_true",
                   help="solve every alpha again (default: read the ones certified before for "
                        "this C, range, options and code from $NCSGS_CACHE/certificates)")
    p.set_defaults(func=run_certify)


def run_certify(args):
    model = model_from_args(args)
    for flag, value, least in (("--cells", args.cells, 1), ("--alpha-grid", args.alpha_grid, 1),
                               ("--box-splits", args.box_splits, 1), ("--gap", args.gap, 1),
                               ("--drops", args.drops, 0)):
        if value is not None and value < least:
            raise UsageError(f"{flag} must be >= {least}, got {value}")
    if args.largest_range:
        return _run_largest_range(args, model)
    if args.tau is None:
        raise UsageError("--tau MIN:MAX is required (or --largest-range)")
    tau = parse_tau(args.tau, model.spec.T)
    reach = registry.get(args.controller).reach(model.spec)
    if tau[1] > reach * (1 + 1e-12) and 0 <= tau[0] <= model.spec.T:
        return _run_beyond(args, model, tau)
    if args.gap is not None and not args.drops:
        raise UsageError("--gap needs --drops M (the bursts it separates)")
    if args.drops and args.param_box:
        raise UsageError("--drops with --param-box is not supported: certify the nominal "
                         "plant's bursts, or the box without them")
    t0 = time.perf_counter()
    opts = Options(cells=args.cells, lyapunov=args.lyapunov, real=args.real, drops=args.drops)
    common = dict(source_dir=generated_for(model), workers=args.workers, opts=opts)
    if args.param_box:
        box = parse_box(args.param_box)
        n = (len(box_points(box)) + args.box_splits ** len(box)) * args.alpha_grid
        bar = progress_bar(n, desc="ncsgs certify", unit="job")
        cert = certify_box(model, args.controller, tau, box, args.alpha_grid,
                           splits=args.box_splits, progress=bar, **common)
    else:
        bar = progress_bar(2 * args.alpha_grid - 1, desc="ncsgs certify", unit="alpha")
        cert = certify(model, args.controller, tau, args.alpha_grid, progress=bar,
                       cache=not args.recompute, gap=args.gap, **common)
    bar.close()
    return _answer(cert, cert.certified, t0, args.json)


def _answer(answer, ok, t0, json_path) -> int:
    """Print ``answer``'s table and the time since ``t0``, write its JSON if asked; the exit
    status (0 when ``ok``)."""
    print(answer.table())
    print(f"({time.perf_counter() - t0:.1f} s)")
    if json_path:
        answer.to_json(json_path)
        print(f"wrote {json_path}")
    return 0 if ok else 1


def _run_largest_range(args, model):
    design = registry.get(args.controller)
    beyond = model.spec.delay_max is not None and model.spec.delay_max > model.spec.T
    # the NDC over a box, or a design whose own C takes delays beyond T: the C of each d
    if (args.param_box and design.actuator.buffer) or (
            beyond and design.beyond_T(model.spec)):
        return _run_largest_buffer(args, model)
    for flag in ("drops", "param_box"):
        if getattr(args, flag):
            raise UsageError(f"--largest-range reports the bursts itself; drop --{flag.replace('_', '-')}")
    if beyond:
        raise UsageError(f"{design.name}'s C takes delays up to T only: --largest-range answers "
                         "within [0, T]; what a state feedback of its kind is proved for beyond "
                         "T: --tau 0:2T")
    tau_min = parse_tau(args.tau, model.spec.T)[0] if args.tau else 0.0
    gap = 20 if args.gap is None else args.gap
    t0 = time.perf_counter()
    opts = Options(cells=args.cells, lyapunov=args.lyapunov, real=args.real)
    bar = progress_bar(None, desc="ncsgs certify --largest-range", unit="certificates")
    lim = largest_range(model, args.controller, args.alpha_grid, tau_min, gap,
                        source_dir=generated_for(model), opts=opts, workers=args.workers,
                        progress=bar, cache=not args.recompute)
    bar.close()
    return _answer(lim, all(t is not None for t in lim.tau_max), t0, args.json)


def _run_largest_buffer(args, model):
    """``--largest-range`` of the NDC over a box, or with ``--delay-max`` of a design whose C
    takes delays beyond T: the largest d (delays up to d T, at most the spec's when it asks
    for more than T) whose C is proved, per alpha."""
    if args.drops:
        raise UsageError("--largest-range of the C of each d reports the delay; drop --drops")
    t0 = time.perf_counter()
    box = parse_box(args.param_box) if args.param_box else None
    top = model.spec.buffer if model.spec.buffer > 1 else MAX_BUFFER
    opts = None if args.lyapunov == "auto" else Options(lyapunov=args.lyapunov, cells=args.cells,
                                                       real=args.real)
    bar = progress_bar(None, desc="ncsgs certify --largest-range", unit="job")
    lim = largest_buffer(model, args.controller, box, args.alpha_grid, splits=args.box_splits,
                         top=top, opts=opts, workers=args.workers, progress=bar)
    bar.close()
    return _answer(lim, all(d >= 1 for d in lim.buffer_max), t0, args.json)


def _run_beyond(args, model, tau):
    """``--tau MIN:MAX`` with MAX beyond T: the generated C refuses such delays, so exit 1,
    with what a state feedback of the design's kind is proved to do there, per alpha."""
    for flag in ("drops", "param_box", "gap"):
        if getattr(args, flag):
            raise UsageError(f"--{flag.replace('_', '-')} is not supported beyond T")
    top = MAX_SAMPLES * model.spec.T
    if tau[1] > top * (1 + 1e-12):
        raise UsageError(f"--tau beyond T is answered up to {MAX_SAMPLES}T = {top:g} s (commands "
                         f"at most {MAX_SAMPLES} samples late), got MAX = {tau[1]:g} s")
    t0 = time.perf_counter()
    alphas = alpha_points(model, args.alpha_grid)
    checked(model, args.controller, tau[0], tau[1], args.cells)
    print(f"ncsgs: beyond T: {len(alphas)} alphas, each minutes with --cells {args.cells} (the "
          "LMIs grow with the cube of the cells; --alpha-grid 5 for a first look)",
          file=sys.stderr)
    bar = progress_bar(len(alphas), desc="ncsgs certify beyond T", unit="alpha")
    b = beyond_T(model, args.controller, alphas, tau[0], tau[1], steps=0, cells=args.cells,
                 workers=args.workers, progress=bar)
    bar.close()
    return _answer(b, False, t0, args.json)
