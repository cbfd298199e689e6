"""The ``ncsgs`` command line: derive, verify, generate, simulate, report, ...

Bad arguments give a one-line message on stderr and exit status 2; a failed
verification exits 1.  Every expected failure is an ``NcsgsError``, caught
once in ``main``: no traceback reaches the user.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ncsgs import __version__
from ncsgs.errors import NcsgsError, UsageError



def model_from_args(args):
    """The ``Model`` of the design options (``add_design_args``) in ``args``."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plant_file import parse_overrides
    from ncsgs.symbolic.plants import get_plant
    return Model(get_plant(args.plant, parse_overrides(getattr(args, "param", None))), _spec(args))


def _spec(args):
    from ncsgs.symbolic.spec import DesignSpec
    spec = DesignSpec.from_toml(args.design) if getattr(args, "design", None) else DesignSpec()
    changes = {k: getattr(args, k) for k in ("overshoot", "settling_time", "T", "beta0", "beta1",
                                             "beta2", "beta3", "beta4", "synthesis")
               if getattr(args, k, None) is not None}
    return spec.replace(**changes) if changes else spec


def _out_dir(path) -> Path:
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ncsgs-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"output folder {out} is not writable: {exc.strerror}") from None
    return out


def cmd_derive(args):
    from ncsgs.symbolic.derive import derivation
    t0 = time.perf_counter()
    model = model_from_args(args)
    text = derivation(model)
    out = _out_dir(args.out)
    path = out / f"derivation_{model.plant.name}.md"
    path.write_text(text)
    print(f"wrote {path} ({len(text.splitlines())} lines) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_verify(args):
    from ncsgs.symbolic import thesis, verify
    t0 = time.perf_counter()
    model = model_from_args(args)
    rows = verify.run(model)
    print(verify.format_table(rows, f"ncsgs verify: plant {model.plant.name}, "
                                    f"T = {model.spec.T:g} s"))
    failed = [r for r in rows if not r.ok]
    if args.thesis:
        if model.plant.name != "ce152":
            raise UsageError("--thesis compares with the thesis's CE152 numbers: use --plant ce152")
        nums, forms = thesis.printed_numbers(model), thesis.printed_formulas(model)
        print()
        print(thesis.format_tables(nums, forms))
        unexplained = [x for x in nums + forms if not x.agrees and not x.erratum]
        wrong_erratum = [x for x in nums + forms if x.agrees and x.erratum]
        if unexplained or wrong_erratum:
            print(f"\n{len(unexplained)} disagreement(s) without an ERRATA entry, "
                  f"{len(wrong_erratum)} ERRATA entr(ies) that now agree")
            failed += unexplained + wrong_erratum
    if not args.no_certify:
        from ncsgs.certify.certificate import format_verdicts, verify_designs
        from ncsgs.codegen.cache import generated_for
        verdicts = verify_designs(model, generated_for(model))
        print()
        print(format_verdicts(verdicts))
        failed += [v for v in verdicts if not v.ok]
        rows = rows + verdicts
    print(f"\n{len(rows)} checks, {len(failed)} failed, {time.perf_counter() - t0:.1f} s")
    return 1 if failed else 0


def add_design_args(p):
    """The plant and design options every command shares (``--plant``, ``--param``, ...)."""
    p.add_argument("--plant", default="ce152",
                   help="a built-in plant (ce152, pendulum; default ce152) or a plant file "
                        "FILE.toml (docs/plant-files.md)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a plant parameter (repeatable); the plant keeps its name")
    p.add_argument("--design", metavar="FILE.toml", help="design parameters in TOML")
    for name, help_ in (("overshoot", "max overshoot as a fraction (0.05)"),
                        ("settling_time", "2%% settling time in s (0.1)"),
                        ("T", "sampling period in s (0.01)"),
                        ("beta0", "observer speed of the continuous and digital designs (10)"),
                        ("beta1", "third pole of continuous/digital, first extra pole of "
                                  "NDC/tv (10)"),
                        ("beta2", "second extra pole of NDC/tv (10)"),
                        ("beta3", "observer pair of NDC/tv/robust (10)"),
                        ("beta4", "observer delay-state pole of NDC (40)")):
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, help=help_)
    from ncsgs.symbolic.designs import TV
    p.add_argument("--synthesis", choices=tuple(s.name for s in TV.syntheses),
                   help="how the time-varying design's gains are made: switched (default; "
                        "certified for every delay sequence) or poles (the thesis's frozen-delay "
                        "pole placement)")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(2, f"ncsgs: error: {message}\n")


def build_parser():
    from ncsgs.bench.cli import register as register_bench
    from ncsgs.certify.cli import register as register_certify
    from ncsgs.codegen.cli import register as register_codegen
    from ncsgs.simulation.cli import register as register_simulation

    parser = _Parser(prog="ncsgs", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"ncsgs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("derive", help="write the derived formulas (Markdown with LaTeX)")
    add_design_args(p)
    p.add_argument("--out", default="derivation", help="output folder (default: derivation)")
    p.set_defaults(func=cmd_derive)
    p = sub.add_parser("verify", help="check every closed form against independent numerics")
    add_design_args(p)
    p.add_argument("--thesis", action="store_true",
                   help="also compare with the thesis's printed numbers and formulas")
    p.add_argument("--no-certify", action="store_true",
                   help="skip the switching-stability certificates of the generated C")
    p.set_defaults(func=cmd_verify)
    register_codegen(sub, add_design_args, model_from_args, _out_dir)
    register_certify(sub, add_design_args, model_from_args, _out_dir)
    register_simulation(sub, add_design_args, model_from_args, _out_dir)
    register_bench(sub, add_design_args, model_from_args, _out_dir)
    return parser


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except NcsgsError as exc:
        print(f"ncsgs: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ncsgs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
