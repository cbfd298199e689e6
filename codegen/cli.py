"""``ncsgs generate``: the C library for a plant and design."""

from __future__ import annotations

import sys
import time

from ncsgs.cliargs import add_design_args, model_from_args, out_dir
from ncsgs.errors import UsageError
from ncsgs.symbolic import designs as registry
from ncsgs.simulation.tracking import own_staircase

from .cache import library_for
from .generate import REALS, generate, write


def add_parser(sub, name, help_):
    p = sub.add_parser(name, help=help_)
    add_design_args(p)
    p.add_argument("--out", default="generated", help="output folder (default: ./generated)")
    p.add_argument("--real", default="double", choices=REALS,
                   help="default precision of the generated code (default: double)")
    p.add_argument("--force", action="store_true",
                   help="write the C even when the design does not fit the plant's speed or "
                        "does not track its own staircase on the nonlinear plant (said so)")
    p.set_defaults(func=run)


def run(args):
    t0 = time.perf_counter()
    model = model_from_args(args, refuse_misfit=not args.force)
    files = generate(model, real=args.real)
    # the shipped controllers on the nonlinear plant before anything is written; the
    # double text is what the cache keeps, so it is not made twice
    lib = library_for(model, files=files if args.real == "double" else None)
    failed = [f"{name} {why}" for name, why in own_staircase(model, lib) if why]
    if failed and not args.force:
        raise UsageError("the design does not track its own staircase on the nonlinear plant: "
                         + "; ".join(failed) + "; try a longer --settling-time or a shorter --T "
                         "(docs/plant-files.md, \"Choosing T and the settling time\"), or --force "
                         "to write it anyway")
    for line in failed:
        print(f"ncsgs: warning: written with --force: {line}", file=sys.stderr)
    for path in write(files, out_dir(args.out)):
        print(f"wrote {path}")
    spec = model.spec
    if spec.delay_max is not None and spec.delay_max > spec.T:
        print(f"ncsgs: note: {reach_note(spec)}", file=sys.stderr)
    print(f"generated in {time.perf_counter() - t0:.1f} s")
    return 0


def reach_note(spec) -> str:
    """One line: which designs take delays up to the spec's d T, how their nodes get there,
    and which still take delays up to T."""
    d = spec.buffer
    how, short = [], []
    for x in registry.for_spec(spec):
        if not x.compensates_delay:
            continue
        act = x.resolved(spec).actuator
        if act.deadline(spec.T) < d * spec.T:
            short.append(x.name)
        else:
            how.append(f"{x.name} ({'buffered to' if act.buffer >= act.reach else 'held to'} "
                       f"{act.buffer}T)")
    line = f"delays up to {d}T (--delay-max {spec.delay_max:g} s) for {' and '.join(how)}"
    if short:
        line += f"; {' and '.join(short)} still take{'s' if len(short) == 1 else ''} delays up to T"
    return line
