"""``ncsgs generate``: the C library for a plant and design."""

from __future__ import annotations

import time

from ncsgs.cliargs import add_design_args, model_from_args, out_dir

from .generate import REALS, generate, write


def add_parser(sub, name, help_):
    p = sub.add_parser(name, help=help_)
    add_design_args(p)
    p.add_argument("--out", default="generated", help="output folder (default: ./generated)")
    p.add_argument("--real", default="double", choices=REALS,
                   help="default precision of the generated code (default: double)")
    p.set_defaults(func=run)


def run(args):
    t0 = time.perf_counter()
    files = generate(model_from_args(args), real=args.real)
    for path in write(files, out_dir(args.out)):
        print(f"wrote {path}")
    print(f"generated in {time.perf_counter() - t0:.1f} s")
    return 0
