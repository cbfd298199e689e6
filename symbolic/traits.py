"""The traits a design is made of, each one object that answers what the layers ask of it.

* ``Split``: how the command of one sample acts over the sample in the design's model
  (at once, one sample late behind the NDC buffer, or split at the delay tau);
* ``Knows``: what the per-sample controller is told about the network (nothing, the delay
  of this command before it is sent, or the previous command's, acknowledged);
* ``Estimator``: when the observer takes the measurement (prediction or current form);
* ``Actuator``: what the node at the plant must do with the commands for the design's
  model to hold (apply on arrival or buffer; acknowledge the delay it saw).

A layer asks a design (``designs.Design``), and the design asks its traits; only the three
implementations of the step law (the C template, the NumPy twin ``runtime.reference``,
the certificate's loop model ``certify.loops``) read the traits themselves, through
``STEP_TRAITS``, the values the C's design table, the model card and the twin share.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import sympy as sp

from .canonical import D01, D02, D11, D12, G1, G2


class Split(enum.Enum):
    """How the command u(k) acts over [kT, (k+1)T) in a design's model."""

    NO_DELAY = "no_delay"        # all of Gamma at once: x+ = Phi x + Gamma u(k)
    BUFFERED = "buffered"        # one sample late (NDC): x+ = Phi x + Gamma u(k-1)
    SCHEDULED = "scheduled"      # after tau_k: x+ = Phi x + Gd1(tau) u(k-1) + Gd0(tau) u(k)

    @property
    def delay_state(self) -> bool:
        """The model carries the command in force at kT, u(k-1)."""
        return self is not Split.NO_DELAY

    @property
    def compensates_delay(self) -> bool:
        """The model has a network delay in it (a design for a link that delays)."""
        return self is not Split.NO_DELAY

    @property
    def depends_on_tau(self) -> bool:
        """The model's matrices depend on the delay tau (Gd0, Gd1)."""
        return self is Split.SCHEDULED

    def input_split(self):
        """(g0, g1) in entry symbols: the parts of the command acting at once and one sample
        late, (4.7); the NDC's delay buffered to tau = T: Gd0 = 0, Gd1 = Gamma (4.17)."""
        if self is Split.NO_DELAY:
            return sp.Matrix([G1, G2]), sp.zeros(2, 1)
        if self is Split.BUFFERED:
            return sp.zeros(2, 1), sp.Matrix([G1, G2])
        return sp.Matrix([D01, D02]), sp.Matrix([D11, D12])

    def landing(self, T: float, buffer: int = 1) -> float:
        """The delay a command of a design that is not told it lands with (0, or ``buffer`` T
        behind the buffer); a scheduled design's commands land with their own tau (None)."""
        return {Split.NO_DELAY: 0.0, Split.BUFFERED: float(buffer * T)}.get(self)


class Knows(enum.Enum):
    """What the per-sample controller is told about the network: the step function's
    arguments after y and r."""

    NOTHING = ()
    DELAY = ("tau",)                   # this command's delay, before it is sent (a schedule)
    PREVIOUS_DELAY = ("tau_prev",)     # the previous command's, acknowledged (may be missing)

    @property
    def args(self) -> tuple:
        return self.value

    @property
    def acknowledged(self) -> bool:
        """Told one sample late by the actuator's acknowledgement, which may not come
        (``NCSGS_NO_ACK``)."""
        return self is Knows.PREVIOUS_DELAY

    @property
    def flags(self) -> tuple:
        """The flags its ``step_*_ex`` accepts beyond every design's."""
        return ("NO_ACK",) if self.acknowledged else ()

    def told(self, tau, tau_prev):
        """What the controller is told at a sample where this command will see ``tau`` and
        the previous one saw ``tau_prev`` (None: not acknowledged); None when nothing."""
        return {Knows.NOTHING: None, Knows.DELAY: tau, Knows.PREVIOUS_DELAY: tau_prev}[self]


class Estimator(enum.Enum):
    """When the observer takes the measurement y(k)."""

    PREDICTION = "prediction"    # x^(k+1) from y(k) and u(k) (the thesis's observers)
    CURRENT = "current"          # x^(k) from y(k), completing the prediction with tau_{k-1}

    @property
    def current(self) -> bool:
        return self is Estimator.CURRENT


@dataclass(frozen=True)
class Actuator:
    """What the node at the plant does with the commands, as the design's model assumes (the
    generated node C, ``ncsgs_<p>_node_*``, and its twin ``runtime.node`` do exactly this).

    Attributes
    ----------
    buffer : int
        Samples the node holds every command: it applies command k at max(its arrival,
        t_k + buffer T), from a buffer when it came early (0: on arrival).  The NDC behind d
        samples holds d (every command lands at t_k + d T); the tv told delays up to d T holds
        d - 1 (a command lands at t_k + (d - 1) T + sigma, sigma in [0, T]).  Either way a
        command not newer than the one in force is dropped.
    reach : int
        The latest delay a command may arrive with and still be applied, in samples.
    acknowledges : bool
        The design is told the delay each applied command saw (the node acknowledges every
        command with the next sample; this design needs it).
    """

    buffer: int = 0
    acknowledges: bool = False
    reach: int = 1

    def deadline(self, T: float) -> float:
        """The latest delay a command may arrive with and still be applied [s]: ``reach`` T
        (T for a node without a buffer: the step functions' range of tau); a later one is
        dropped."""
        return max(self.reach, self.buffer, 1) * T

    def describe(self) -> str:
        if self.buffer == 0:
            what = "applies each command on arrival"
        elif self.buffer >= self.reach:
            what = f"applies each command {self.buffer} T after its sampling instant (NDC buffer)"
        else:
            what = (f"applies each command on arrival, but not before {self.buffer} T after its "
                    f"sampling instant (a hold; delays up to {self.reach} T)")
        return what + (", acknowledges its delay" if self.acknowledges else "")


#: What the common step core does differently for each design: (name, C type, meaning).  The
#: generated C's design table, the model card and the NumPy twin carry these values.
STEP_TRAITS = (
    ("shaping", "real[2]", "the reference plan's poles -s [rad/s]"),
    ("assumed", "real", "the delay a command lands with when the step is not told it: 0, T "
                        "behind the NDC buffer, the middle of the range without an "
                        "acknowledgement [s]"),
    ("hold_mid", "real", "told-tau designs: the delay expected for the next command [s]"),
    ("certified", "real[2]", "the delays [s] the design is certified on (ncsgs verify): "
                             "told one outside them, the step sets NCSGS_UNCERTIFIED"),
    ("current", "int", "a current estimator: x^(k) from y(k), u(k-1) known exactly"),
    ("told_prev", "int", "the step is told the previous command's delay (acknowledged; "
                         "NCSGS_NO_ACK allowed)"),
    ("told_tau", "int", "the step is told this command's delay: the model's split, La and the "
                        "plan's hold follow it"),
    ("gamma_at_once", "int", "not told a delay: the command acts at once (else one sample "
                             "late)"),
    ("buffer", "int", "d > 1: the law acts on the state predicted d - 1 samples on (the NDC's "
                      "buffer of d samples; the tv's hold of d - 1, told delays up to d T); 0 "
                      "or 1: none"),
)
