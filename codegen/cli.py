"""``ncsgs generate``: the C library for a plant and design."""

from __future__ import annotations

import time


def register(sub, add_design_args, make_model, out_dir):
    p = sub.add_parser("generate", help="generate the C controller library")
    add_design_args(p)
    p.add_argument("--out", default="generated", help="output folder (default: ./generated)")
    p.add_argument("--real", default="double", choices=("double", "float"),
                   help="default precision of the generated code (default: double)")

    def run(args):
        from .generate import generate, write
        t0 = time.perf_counter()
        files = generate(make_model(args), real=args.real)
        paths = write(files, out_dir(args.out))
        for path in paths:
            print(f"wrote {path}")
        print(f"generated in {time.perf_counter() - t0:.1f} s")
        return 0

    p.set_defaults(func=run)
