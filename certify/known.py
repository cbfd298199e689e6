"""Designs that are known not to be certified on their documented delay range.

``ncsgs verify`` reports these as known failures instead of failing; the
tests hold the record both ways: a recorded design that becomes certified, or
whose counterexample no longer grows as recorded, fails them until the record
changes.  Delays are in sampling periods.
"""

#: design name -> (synthesis, documented range, the counterexample's delays, its least growth)
KNOWN_FAILURES = {
    "tv": {"synthesis": "poles", "delays": (0.0, 0.9), "counterexample": (0.0, 0.9),
           "growth_at_least": 1.34,
           "why": "pole placement for each frozen delay: alternating 0 and 0.9 T grows by "
                  "1.34 (alpha = 0) to 1.49 (alpha = 1) per sample"},
}
