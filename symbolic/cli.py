"""``ncsgs derive``: the derived formulas per thesis equation, as Markdown with LaTeX."""

from __future__ import annotations

import time

from ncsgs.cliargs import add_design_args, model_from_args, out_dir

from .derive import derivation


def add_parser(sub, name, help_):
    p = sub.add_parser(name, help=help_)
    add_design_args(p)
    p.add_argument("--out", default="derivation", help="output folder (default: derivation)")
    p.set_defaults(func=run)


def run(args):
    t0 = time.perf_counter()
    model = model_from_args(args)
    text = derivation(model)
    path = out_dir(args.out) / f"derivation_{model.plant.name}.md"
    path.write_text(text)
    print(f"wrote {path} ({len(text.splitlines())} lines) in {time.perf_counter() - t0:.1f} s")
    return 0
