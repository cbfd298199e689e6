"""``ncsgs bench``: run the benchmark suite and write BENCHMARKS.md."""

from __future__ import annotations


def register(sub, add_design_args, make_model, out_dir):
    p = sub.add_parser("bench", help="benchmark one control step against the alternatives")
    p.add_argument("--out", default=".", help="folder for BENCHMARKS.md (default: .)")
    p.add_argument("--batch-runs", type=int, default=1000,
                   help="random-delay runs of 10 s in the batch (default 1000)")
    add_design_args(p)

    def run(args):
        from ncsgs.codegen.cache import generated_for
        from ncsgs.runtime import generated_dir

        from .suite import HEADLINE, run_plant
        from .suite import run as run_suite
        if args.batch_runs < 1:
            from ncsgs.errors import UsageError
            raise UsageError(f"--batch-runs must be >= 1, got {args.batch_runs}")
        model = make_model(args)
        if generated_for(model) != generated_dir():
            # another plant or design: its C in the tight loop (the comparisons are CE152's)
            res = run_plant(out_dir(args.out), model, log=lambda m: print(f"  {m}"))
            tv = res["c"]["double"][HEADLINE]
            print(f"step_{HEADLINE} ({model.plant.name}): {tv['ns']:.0f} ns, "
                  f"{tv['instructions']:.0f} instructions")
            print(f"wrote {out_dir(args.out) / f'BENCHMARKS_{model.plant.name}.md'}")
            return 0
        res = run_suite(out_dir(args.out), batch_runs=args.batch_runs, log=lambda m: print(f"  {m}"))
        tv = res["c"]["double"][HEADLINE]
        print(f"step_{HEADLINE}: {tv['ns']:.0f} ns, {tv['instructions']:.0f} instructions; "
              f"batch {res['batch']['runs']} x 10 s: {res['batch']['wall_s']:.1f} s")
        print(f"wrote {out_dir(args.out) / 'BENCHMARKS.md'}")
        return 0

    p.set_defaults(func=run)
