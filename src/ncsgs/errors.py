"""Every exception ncsgs raises, in one module.

``NcsgsError`` is the root: the command line catches it once and prints its
first line.  Each class also subclasses the built-in a caller would expect
(``ValueError`` for a bad argument, ``RuntimeError`` for a failed tool), as
python-control does, so ``except ValueError`` keeps working and tests can
match the messages, which always name the offending argument.
"""

from __future__ import annotations

from .codes import Status


class NcsgsError(Exception):
    """Root of every ncsgs exception."""


class NcsgsValueError(NcsgsError, ValueError):
    """An argument is outside its allowed range; the message names it."""


class DesignSpecError(NcsgsValueError):
    """A design specification value (overshoot, settling time, T, beta) is invalid."""


class UnknownDesignError(NcsgsValueError):
    """No design of that name is registered."""


class PlantError(NcsgsValueError):
    """A plant description is malformed or outside the supported class."""


class UnknownPlantError(NcsgsValueError):
    """No plant of that name is registered."""


class ControllabilityError(NcsgsValueError):
    """Pole placement asked of a pair (A, B) that is not controllable (or (A, C) not observable)."""


class GenerateError(NcsgsValueError):
    """Invalid generation request (unknown precision, unwritable folder)."""


class NetworkError(NcsgsValueError):
    """Invalid network parameters (delays outside [0, T], bad schedule)."""


class FaultError(NcsgsValueError):
    """Invalid fault parameters."""


class CertifyError(NcsgsValueError):
    """Invalid certification request (delay range, grid, a design without a loop model)."""


class UsageError(NcsgsValueError):
    """A command-line request that cannot be carried out as given."""


class MissingGeneratedError(NcsgsError, FileNotFoundError):
    """The generated C (or its model card) of a plant is not where it was looked for."""


class CompileError(NcsgsError, RuntimeError):
    """The C compiler failed; ``stderr`` holds its diagnostics."""

    def __init__(self, message, stderr=""):
        super().__init__(f"{message}\n{stderr}".rstrip())
        self.stderr = stderr


class CompilerNotFoundError(CompileError):
    """No C compiler: set CC or install gcc/clang."""


class LoopError(NcsgsError, RuntimeError):
    """A process of ``ncsgs udp-loop`` failed, or the run did not end in time."""


class SolverError(NcsgsError, RuntimeError):
    """A semidefinite program could not be solved (no solver, or the solver failed)."""


class ToolMissingError(NcsgsError, RuntimeError):
    """An external program a command needs (valgrind, the ARM toolchain, QEMU) is not installed."""


class NcsgsStatusError(NcsgsValueError):
    """A negative status from the C API: nothing was written, no state changed."""

    status = None


class NonFiniteError(NcsgsStatusError):
    status = Status.E_NONFINITE


class TauRangeError(NcsgsStatusError):
    status = Status.E_TAU


class AlphaRangeError(NcsgsStatusError):
    status = Status.E_ALPHA


class NullPointerError(NcsgsStatusError):
    status = Status.E_NULL


class FlagsError(NcsgsStatusError):
    status = Status.E_FLAGS


class TimeError(NcsgsStatusError):
    status = Status.E_TIME


class NodeDesignError(NcsgsStatusError):
    status = Status.E_DESIGN


class FrameRejected(NcsgsStatusError):
    """A frame that is not what it claims: ``status`` is the reason (an ``E_FRAME_*``)."""

    def __init__(self, status, message):
        super().__init__(message)
        self.status = status


class ClampedWarning(UserWarning):
    """The reference was clamped into the design range or u saturated."""


def check_finite_range(name, value, lo=None, hi=None, *, lo_open=False, hi_open=False,
                       error=NcsgsValueError):
    """Return ``float(value)`` or raise ``error`` naming ``name`` and the range.

    Booleans and strings are refused: a design value must be a number.
    """
    if isinstance(value, (bool, str, bytes)) or value is None:
        raise error(f"{name} must be a real number, got {value!r}")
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
