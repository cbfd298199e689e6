"""What a step function believes of a sample, and how far its integral action may go.

Finite values can be impossible.  A step function rejects a sample (treats it
as no measurement: the observer predicts, the integral action holds, the
status carries ``NCSGS_REJECTED``) when

* it is outside what the sensor can read: h over the plant's x1 range (its
  mechanical stops), widened by ``SENSOR_MARGIN`` of that span for noise and
  calibration; a plant without stops uses its alpha range widened the same way;
* it is in range but impossible now: the innovation |y - y^| exceeds the gate,
  ``GATE`` of the sensor span in quiet operation, ``GATE_WIDEN`` times the
  decaying envelope of recent innovations after a disturbance.  After
  ``REACQUIRE`` samples in a row without an accepted one (rejected or missing)
  the next is accepted: a real jump (the sensor re-calibrated) is re-acquired.

The integral action w (in units of u) is bounded by ``W_SPAN`` actuator spans:
no finite input winds it up beyond what any tolerated run needs.

The gate widens with the envelope of the accepted innovations: after a real
disturbance they stay large for a while, and rejecting them would starve the
observer when it needs the samples most.

The numbers were chosen on CE152 with the robustness study (``ncsgs robustness``)
and single glitches (README, "Impossible samples"): at 1.5 % of the span every
level of the study stays tolerated but the digital loop's marginal 10 % command
loss and dropped late commands (a 0.2 % gate, tight enough for the thesis's NDC,
fails reference steps and 5 % plant errors); a
glitch beyond the gate changes nothing in any design, one inside it moves the
robust design's ball by at most 0.043 MU; |w| stays below 1.9 MU in every run.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .numeric import lambdify
from .plant import x1

#: widening of the sensor's range on each side, as a fraction of its span
SENSOR_MARGIN = 0.05
#: innovation gate in quiet operation, as a fraction of the sensor span
GATE = 0.015
#: the gate widens to this multiple of the envelope of recent accepted innovations
GATE_WIDEN = 10.0
#: the envelope decays by this factor every sample
GATE_DECAY = 0.95
#: samples in a row without an accepted one (rejected or missing) after which the next is accepted
REACQUIRE = 2
#: bound of |w|, in actuator spans (U_MAX - U_MIN)
W_SPAN = 8.0


@dataclass(frozen=True)
class Supervision:
    """The generated step functions' acceptance limits (header constants, model card).

    Attributes
    ----------
    y_min, y_max : float
        Samples outside [y_min, y_max] are rejected.
    gate : float
        Samples with |y - y^| > max(gate, widen * envelope) are rejected (unless
        ``reacquire`` in a row were).
    widen, decay : float
        The gate's widening with, and the decay per sample of, the envelope of the
        accepted innovations.
    reacquire : int
        Gate rejections in a row after which the next sample is accepted.
    w_max : float
        |w| <= w_max.
    """

    y_min: float
    y_max: float
    gate: float
    widen: float
    decay: float
    reacquire: int
    w_max: float

    def as_dict(self) -> dict:
        return asdict(self)


def sensor_range(plant, n: int = 257) -> tuple:
    """(min, max) of h over the plant's x1 range (its stops; the alpha range without).

    h is sampled at ``n`` points and at the ends; a plant's h is smooth, and the
    margin covers what sampling misses between points.
    """
    if plant.x1_range is None:
        return tuple(float(v) for v in plant.alpha_range)
    h = lambdify([x1], plant.h.subs(plant.values))
    lo, hi = (float(v) for v in plant.x1_range)
    y = np.broadcast_to(np.asarray(h(np.linspace(lo, hi, n)), float), (n,))
    return float(np.min(y)), float(np.max(y))


def supervision(plant) -> Supervision:
    """The acceptance limits of ``plant`` (see the module doc), rounded outwards to a
    thousandth of the sensor's span's decade so that the header reads plainly."""
    lo, hi = sensor_range(plant)
    span = hi - lo
    step = 10.0 ** (math.floor(math.log10(span)) - 3)
    u_lo, u_hi = (float(v) for v in plant.u_range)

    def grid(v, rounding):
        return round(rounding(v / step) * step, 12)
    return Supervision(y_min=grid(lo - SENSOR_MARGIN * span, math.floor),
                       y_max=grid(hi + SENSOR_MARGIN * span, math.ceil),
                       gate=float(f"{GATE * span:.2g}"), widen=GATE_WIDEN, decay=GATE_DECAY,
                       reacquire=REACQUIRE,
                       w_max=float(f"{W_SPAN * (u_hi - u_lo):.3g}"))
