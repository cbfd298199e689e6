"""What ``generate`` checks before it writes anything: C that would fail its own verification
is never produced.

* the design passes ``ncsgs verify``'s formula checks (``symbolic.verify.run``): every
  family within its tolerance on the alpha/tau grid, so every gain and model there is
  finite and what the equations say;
* every constant the C carries is finite;
* every numeric literal is representable in float, the precision the header's
  ``-DNCSGS_REAL=float`` build gives it (nonzero and not below the smallest normal
  float, not above the largest): a literal that underflows breaks the strict float build.

A refusal is a ``GenerateError`` with one line: what failed and, where it can tell, why.
"""

from __future__ import annotations

import math
import re

import numpy as np

from ncsgs.errors import GenerateError
from ncsgs.symbolic import verify

#: smallest normal and largest finite float32
FLT_MIN, FLT_MAX = 2.0 ** -126, (2.0 - 2.0 ** -23) * 2.0 ** 127
#: T |lambda|max below which Phi - I cancels enough digits to matter in the gains
TOO_FAST = 1e-2
#: T |lambda|max above which one sample spans several time constants of the plant
TOO_SLOW = 5.0

_LITERAL = re.compile(r"NCSGS_LIT\(([^()]+)\)")


def why(model) -> str:
    """A hint at the cause of a failed check from T and the plant's fastest mode."""
    lo, hi = model.plant.alpha_range
    lam = 0.0
    for a in np.linspace(lo, hi, 9):
        a1, a2 = (float(v) for v in model.linearisation(a)[:2])
        lam = max(lam, float(np.max(np.abs(np.roots([1.0, a1, a2])))))
    x = model.spec.T * lam
    if x < TOO_FAST:
        # Phi - I = O(T lambda); pole placement for the 4-state models divides by its cube
        digits = min(3 * -math.log10(x), 16) if x > 0 else 16
        return (f" (T |lambda|max = {x:.1e}: sampling this fast cancels about {digits:.0f} of "
                f"16 digits in the gains; choose T >= {TOO_FAST / lam:.2g} s)")
    if x > TOO_SLOW:
        return (f" (T |lambda|max = {x:.1f}: T is too long for this plant; choose "
                f"T < {TOO_SLOW / lam:.2g} s)")
    return ""


def check_model(model):
    """Raise ``GenerateError`` unless every family of ``model`` passes verification."""
    try:
        with np.errstate(all="ignore"):
            rows = verify.run(model)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise GenerateError(f"refusing to generate: the design cannot be verified "
                            f"({first}){why(model)}") from None
    bad = [r for r in rows if not r.ok]
    if bad:
        worst = bad[0]
        more = f" and {len(bad) - 1} more" if len(bad) > 1 else ""
        raise GenerateError(f"refusing to generate: {worst.family} misses its tolerance "
                            f"({worst.error:.2g} > {worst.tol:.0e}){more}{why(model)}")


def check_constants(values: dict):
    """Raise ``GenerateError`` if a named constant is not finite."""
    for name, v in values.items():
        if not math.isfinite(float(v)):
            raise GenerateError(f"refusing to generate: {name} = {v!r} is not finite")


def check_literals(files: dict):
    """Raise ``GenerateError`` if a literal of the C in ``files`` is not a normal float."""
    for name in sorted(f for f in files if f.endswith((".c", ".h"))):
        for m in _LITERAL.finditer(files[name]):
            text = m.group(1).strip()
            try:
                v = float(text)
            except ValueError:
                continue            # a macro argument that is not a number (a name)
            if v != 0.0 and not FLT_MIN <= abs(v) <= FLT_MAX:
                line = files[name].count("\n", 0, m.start()) + 1
                raise GenerateError(f"refusing to generate: the literal {text} ({name}:{line}) "
                                    "is not a normal float (the -DNCSGS_REAL=float build); "
                                    "the design is too extreme for single precision")
