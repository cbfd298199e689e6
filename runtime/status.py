"""Status codes of the C API as Python exceptions and warnings."""

from __future__ import annotations

import warnings

from ncsgs.codes import Status
from ncsgs.errors import (AlphaRangeError, ClampedWarning, FlagsError, FrameRejected,
                          NcsgsStatusError, NodeDesignError, NonFiniteError, NullPointerError,
                          TauRangeError, TimeError, UnknownDesignError)

_ERRORS = {c.status: c for c in (NonFiniteError, TauRangeError, AlphaRangeError, NullPointerError,
                                 FlagsError, TimeError, NodeDesignError)}


def by_name(table: dict, design, note: str = ""):
    """``table[name]`` for ``design`` (a name or an object with ``.name``), or an
    ``UnknownDesignError`` listing the table's names (and ``note``)."""
    name = getattr(design, "name", design)
    try:
        return table[name]
    except (KeyError, TypeError):
        raise UnknownDesignError(f"design must be one of {', '.join(table)}{note}, "
                                 f"got {design!r}") from None


def check(status: int, what: str, args: dict, limits: dict) -> int:
    """Raise for a negative ``status``; return it otherwise.

    ``args`` are the call's arguments (named in the message), ``limits`` the
    ranges {'alpha': (lo, hi), 'tau': (0, T)}.
    """
    if status >= 0:
        return status
    cls = _ERRORS.get(status, NcsgsStatusError)
    if status == Status.E_NONFINITE:
        bad = [k for k, v in args.items() if v != v or v in (float("inf"), float("-inf"))]
        msg = f"{what}: {', '.join(bad) or 'an argument'} must be finite (got " + \
              ", ".join(f"{k}={args[k]!r}" for k in bad or args) + ")"
    elif status == Status.E_TAU:
        lo, hi = limits["tau"]
        name = next((k for k in args if k.startswith("tau")), "tau")
        msg = f"{what}: {name} must be in [{lo:g}, {hi:g}], got {args.get(name)!r}"
    elif status == Status.E_ALPHA:
        lo, hi = limits["alpha"]
        msg = f"{what}: alpha must be in [{lo:g}, {hi:g}], got {args.get('alpha')!r}"
    elif status == Status.E_NULL:
        msg = f"{what}: NULL pointer"
    elif status == Status.E_FLAGS:
        msg = f"{what}: unknown bits in flags"
    elif status == Status.E_TIME:
        msg = f"{what}: t_us = {args.get('t_us')!r} is before the node's last time stamp " \
              f"{args.get('t_last', '')}".rstrip()
    elif status == Status.E_DESIGN:
        msg = f"{what}: not a design of this build"
    elif Status.E_FRAME_LATE <= status <= Status.E_FRAME_SIZE:
        raise FrameRejected(status, f"{what}: {Status(status).name}")
    else:
        msg = f"{what}: unknown status {status}"
    raise cls(msg)


def warn_clamped(status: int, what: str):
    if status > 0 and status & Status.CLAMPED:
        warnings.warn(f"{what}: reference clamped to the design range or command saturated",
                      ClampedWarning, stacklevel=3)
