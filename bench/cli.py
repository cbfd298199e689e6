"""``ncsgs bench``: run the benchmark suite and write BENCHMARKS.md."""

from __future__ import annotations

from ncsgs.cliargs import add_design_args, model_from_args, out_dir
from ncsgs.codegen.cache import generated_for
from ncsgs.errors import UsageError
from ncsgs.runtime import generated_dir

from .suite import HEADLINE, run, run_plant


def add_parser(sub, name, help_):
    p = sub.add_parser(name, help=help_)
    p.add_argument("--out", default=".", help="folder for BENCHMARKS.md (default: .)")
    p.add_argument("--batch-runs", type=int, default=1000,
                   help="random-delay runs of 10 s in the batch (default 1000)")
    add_design_args(p)
    p.set_defaults(func=run_bench)


def run_bench(args):
    if args.batch_runs < 1:
        raise UsageError(f"--batch-runs must be >= 1, got {args.batch_runs}")
    model = model_from_args(args)
    out = out_dir(args.out)
    if generated_for(model) != generated_dir():
        # another plant or design: its C in the tight loop (the comparisons are CE152's)
        res = run_plant(out, model, log=lambda m: print(f"  {m}"))
        tv = res["c"]["double"][HEADLINE]
        print(f"step_{HEADLINE} ({model.plant.name}): {tv['ns']:.0f} ns, "
              f"{tv['instructions']:.0f} instructions")
        print(f"wrote {out / f'BENCHMARKS_{model.plant.name}.md'}")
        return 0
    res = run(out, batch_runs=args.batch_runs, log=lambda m: print(f"  {m}"))
    tv = res["c"]["double"][HEADLINE]
    print(f"step_{HEADLINE}: {tv['ns']:.0f} ns, {tv['instructions']:.0f} instructions; "
          f"batch {res['batch']['runs']} x 10 s: {res['batch']['wall_s']:.1f} s")
    print(f"wrote {out / 'BENCHMARKS.md'}")
    return 0
