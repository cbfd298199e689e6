"""The ``ncsgs`` command line: derive, verify, generate, certify, simulate, report, ...

Each subcommand lives with its layer (``COMMANDS``: the module whose ``add_parser(sub, name)``
defines it); only the one that runs is imported, so ``ncsgs --help`` and a quick command
start without the layers they do not use.  Bad arguments give a one-line message on
stderr and exit status 2; a failed verification exits 1.  Every expected failure is an
``NcsgsError``, caught once in ``main``: no traceback reaches the user.
"""

from __future__ import annotations

import importlib
import sys
import warnings

from ncsgs import __version__
from ncsgs.cliargs import Parser
from ncsgs.errors import NcsgsError

#: (subcommand, the module that defines it, one line of help)
COMMANDS = (
    ("derive", "ncsgs.symbolic.cli", "write the derived formulas (Markdown with LaTeX)"),
    ("verify", "ncsgs.certify.cli", "check every closed form against independent numerics "
                                    "and certify the generated C"),
    ("generate", "ncsgs.codegen.cli", "generate the C controller library"),
    ("certify", "ncsgs.certify.cli", "prove a decay rate for every delay sequence, or find "
                                     "one that breaks the loop"),
    ("simulate", "ncsgs.simulation.cli", "simulate one case on the nonlinear plant over a "
                                         "network"),
    ("udp-loop", "ncsgs.simulation.cli", "plant, network and controller as processes over UDP, "
                                         "in real time, with an offline replay"),
    ("report", "ncsgs.simulation.cli", "run all of chapter 6 and write report/index.md"),
    ("robustness", "ncsgs.simulation.cli", "measure the tolerated faults and plant errors"),
    ("bench", "ncsgs.bench.cli", "benchmark one control step against the alternatives"),
)


def build_parser(argv=None, full=False):
    """The parser of ``argv``'s subcommand (every subcommand with ``full``; the others are
    named with their help line only)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = Parser(prog="ncsgs", description="ncsgs: gain-scheduled control over a network "
                                              "that delays the commands; derive, verify, "
                                              "generate C, certify, simulate.")
    parser.add_argument("--version", action="version", version=f"ncsgs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, module, help_ in COMMANDS:
        if full or name == chosen:
            importlib.import_module(module).add_parser(sub, name, help_)
        else:
            sub.add_parser(name, help=help_)
    return parser


class OneLineWarnings:
    """``warnings.showwarning`` for a command: every warning as one ``ncsgs: warning:`` line;
    SciPy's ill-conditioning warnings (a synthesis on a design that does not fit its plant
    raises dozens, each with its own rcond) once, with what they mean."""

    def __init__(self):
        self.linalg = 0

    def __call__(self, message, category, filename, lineno, file=None, line=None):
        if category.__name__ == "LinAlgWarning":
            self.linalg += 1
            if self.linalg > 1:
                return
            text = (f"ill-conditioned linear algebra ({str(message).split(':')[0].strip()}): "
                    "the numbers of this run may be inaccurate; the design probably does not "
                    "fit the plant (docs/plant-files.md, \"Choosing T and the settling time\")")
        else:
            text = f"{category.__name__}: {message}"
        print(f"ncsgs: warning: {text}", file=sys.stderr if file is None else file)


def main(argv=None):
    args = build_parser(argv).parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = OneLineWarnings()     # forked pool workers inherit it
            return args.func(args)
    except NcsgsError as exc:
        print(f"ncsgs: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("ncsgs: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
