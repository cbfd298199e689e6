"""What every subcommand of ``ncsgs`` shares: the plant and design options, an output folder.

Each layer's ``cli`` module defines its subcommands with these and calls its library; the
logic lives in the library (and is tested there), the handlers parse and print.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ncsgs.errors import UsageError
from ncsgs.symbolic.designs import TV
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plant_file import parse_overrides
from ncsgs.symbolic.plants import get_plant
from ncsgs.symbolic.spec import DesignSpec

#: the design values that have a flag of the same name (``--settling-time`` for settling_time)
SPEC_FLAGS = (("overshoot", "max overshoot as a fraction (0.05)"),
              ("settling_time", "2%% settling time in s (0.1)"),
              ("T", "sampling period in s (0.01)"),
              ("beta0", "observer speed of the continuous and digital designs (10)"),
              ("beta1", "third pole of continuous/digital, first extra pole of NDC/tv (10)"),
              ("beta2", "second extra pole of NDC/tv (10)"),
              ("beta3", "observer pair of NDC/tv/robust (10)"),
              ("beta4", "observer delay-state pole of NDC (40)"))


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line and exit status 2."""

    def error(self, message):
        self.exit(2, f"ncsgs: error: {message}\n")


def add_design_args(p):
    """The plant and design options every command shares (``--plant``, ``--param``, ...)."""
    p.add_argument("--plant", default="ce152",
                   help="a built-in plant (ce152, pendulum; default ce152) or a plant file "
                        "FILE.toml (docs/plant-files.md)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a plant parameter (repeatable); the plant keeps its name")
    p.add_argument("--design", metavar="FILE.toml", help="design parameters in TOML")
    for name, help_ in SPEC_FLAGS:
        p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float, help=help_)
    p.add_argument("--delay-max", metavar="SECONDS",
                   help="the longest total delay of a command, seconds or in T (e.g. 2T; "
                        "default T): the NDC buffers every command to ceil(delay-max / T) T")
    p.add_argument("--synthesis", choices=tuple(s.name for s in TV.syntheses),
                   help="how the time-varying design's gains are made: switched (default; "
                        "certified for every delay sequence) or poles (the thesis's frozen-delay "
                        "pole placement)")


def parse_seconds(text: str, T: float, flag: str) -> float:
    """Seconds, or sampling periods with a T suffix ('0.9T', '2T'), or a ``UsageError``
    naming ``flag``."""
    p = text.strip()
    try:
        return (float(p[:-1] or 1) * T) if p.endswith("T") else float(p)
    except ValueError:
        raise UsageError(f"{flag} must be seconds or a multiple of T (e.g. 2T), got {text!r}") from None


def spec_from_args(args) -> DesignSpec:
    """The ``DesignSpec`` of ``--design FILE`` and the flags of ``add_design_args`` (a
    ``--delay-max`` in T is of the T they give)."""
    spec = DesignSpec.from_toml(args.design) if getattr(args, "design", None) else DesignSpec()
    changes = {k: getattr(args, k) for k, _ in SPEC_FLAGS + (("synthesis", ""),)
               if getattr(args, k, None) is not None}
    spec = spec.replace(**changes) if changes else spec
    if getattr(args, "delay_max", None) is not None:
        spec = spec.replace(delay_max=parse_seconds(args.delay_max, spec.T, "--delay-max"))
    return spec


def model_from_args(args, refuse_misfit: bool = False) -> Model:
    """The ``Model`` of the design options (``add_design_args``) in ``args``; one warning line
    on stderr when the design does not fit the plant's speed (``Model.spec_fit``), or with
    ``refuse_misfit`` a ``UsageError`` of that line."""
    model = Model(get_plant(args.plant, parse_overrides(getattr(args, "param", None))),
                  spec_from_args(args))
    misfit = model.spec_fit()
    if misfit and refuse_misfit:
        raise UsageError(f"{misfit}; or --force to generate it anyway")
    if misfit:
        print(f"ncsgs: warning: {misfit}", file=sys.stderr)
    return model


def out_dir(path) -> Path:
    """``path`` as a folder that exists and can be written, or a ``UsageError``."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".ncsgs-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"output folder {out} is not writable: {exc.strerror}") from None
    return out
