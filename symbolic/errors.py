"""Exception classes of the symbolic layer.

Small classes that subclass built-ins, as python-control does, so that callers
can catch ``ValueError`` or the specific class, and tests can match messages.
"""


class NcsgsValueError(ValueError):
    """An argument is outside its allowed range; the message names it."""


class DesignSpecError(NcsgsValueError):
    """A design specification value (overshoot, settling time, T, beta) is invalid."""


class PlantError(NcsgsValueError):
    """A plant description is malformed or outside the supported class."""


class UnknownPlantError(NcsgsValueError):
    """No plant of that name is registered."""


def check_finite_range(name, value, lo=None, hi=None, *, lo_open=False, hi_open=False,
                       error=NcsgsValueError):
    """Return ``float(value)`` or raise ``error`` naming ``name`` and the range."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a real number, got {value!r}") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise error(f"{name} must be finite, got {value!r}")
    lo_bad = lo is not None and (v <= lo if lo_open else v < lo)
    hi_bad = hi is not None and (v >= hi if hi_open else v > hi)
    if lo_bad or hi_bad:
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise error(f"{name} must be in {left}{lo_s}, {hi_s}{right}, got {v:g}")
    return v
