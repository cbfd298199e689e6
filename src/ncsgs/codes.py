"""The status codes and flags of the generated C API, as one table.

The header renders its ``#define NCSGS_<NAME>`` lines from ``STATUS`` and ``FLAGS``
(``codegen/templates/header.h.j2``); the runtime, its NumPy twin and the exception module
take their values from ``Status`` and ``Flag``: a code is written once.

Statuses: 0 ok; > 0 ok with warnings (bits, OR-ed); < 0 an error after which nothing was
written and no state changed (a refused frame: but its reason's counter).  Flags: the ``flags`` argument of the ``step_*_ex`` functions.
"""

from __future__ import annotations

import enum

#: (name, value, what it means): the header's comment and the documentation's.
STATUS = (
    ("OK", 0, "ok"),
    ("CLAMPED", 1, "warning bit: r clamped into the design range or u saturated"),
    ("PREDICTED", 2, "warning bit: no measurement, the observer predicted"),
    ("REJECTED", 4, "warning bit: y outside the sensor's range or failed the innovation gate; "
                    "treated as no measurement (always with NCSGS_PREDICTED)"),
    ("SAFE", 8, "warning bit, node: no valid command for the node's safe_after samples, it "
                "applies the plant's safe command"),
    ("UNCERTIFIED", 16, "warning bit: the step was told a delay outside the range its design is "
                        "certified on (the design table's certified: what ncsgs verify proves); "
                        "it runs, but no certificate covers the loop (counted in uncertified)"),
    ("E_NONFINITE", -1, "an argument is NaN or infinite"),
    ("E_TAU", -2, "tau outside [0, T]"),
    ("E_ALPHA", -3, "alpha outside the design range"),
    ("E_NULL", -4, "a NULL pointer"),
    ("E_FLAGS", -5, "unknown bits in flags"),
    ("E_TIME", -6, "node: a time stamp before the node's last one"),
    ("E_DESIGN", -7, "node: not a design of this build"),
    # why a node refuses a frame (counted by reason in the node's struct, ``REASONS``)
    ("E_FRAME_SIZE", -10, "frame: not FRAME_SIZE bytes"),
    ("E_FRAME_VERSION", -11, "frame: another version of the layout"),
    ("E_FRAME_MAC", -12, "frame: the MAC does not verify (forged, altered, another key)"),
    ("E_FRAME_KIND", -13, "frame: not the kind expected here"),
    ("E_FRAME_BUILD", -14, "frame: of another build (plant, design, generator)"),
    ("E_FRAME_VALUE", -15, "frame: a value not finite or outside its range"),
    ("E_FRAME_STALE", -16, "frame: its sequence number is not newer than the newest accepted "
                           "(a replay, a duplicate or overtaken)"),
    ("E_FRAME_FUTURE", -17, "frame: it answers a sample not taken yet"),
    ("E_FRAME_TIME", -18, "frame: its time stamp is not that of the sample it answers"),
    ("E_FRAME_LATE", -19, "frame: it arrived after the design's deadline (dropped as the design "
                          "assumes)"),
)

#: (name, value, what it means)
FLAGS = (
    ("NO_MEASUREMENT", 0x1, "no sample this period (lost, or sensor fault): y is ignored"),
    ("NO_ACK", 0x2, "step_robust: no acknowledgement of the last command, its delay is "
                    "unknown (tau_prev is ignored, may be NaN)"),
    ("COMMAND_LOST", 0x4, "the command due now (the last one sent; u(k - d) behind an NDC "
                          "buffer of d samples) never reached the actuator (as command_lost)"),
    ("UNSHAPED", 0x8, "no reference plan: r acts as a step (the thesis's controllers)"),
)

Status = enum.IntEnum("Status", [(n, v) for n, v, _ in STATUS])
Status.__doc__ = "The return values of the C API (``STATUS``)."
Flag = enum.IntFlag("Flag", [(n, v) for n, v, _ in FLAGS])
Flag.__doc__ = "The flags of the ``step_*_ex`` functions (``FLAGS``)."

#: what each code and flag means, by name
MEANING = {n: doc for n, _, doc in STATUS + FLAGS}
#: the reasons a frame is refused, in the order of the node's ``rejected`` counters
REASONS = tuple(Status[n] for n, _, _ in STATUS if n.startswith("E_FRAME_"))
