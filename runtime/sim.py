"""The compiled closed loop (``ncsgs_<p>_sim.c``): runs of the nonlinear plant, the generated
node and a design's controller, many per call.

``SimRun`` is one run's inputs as NumPy arrays; ``run(library, runs)`` fills their outputs.
The ctypes structure is built from the model card's ``sim.fields`` (the same table renders the
C struct), so the two cannot drift.  ``simulation.closed_loop.simulate`` is the user's entry
point; this is the layer below it.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np

from ncsgs.codes import Status
from ncsgs.errors import NcsgsValueError, TauRangeError

from .status import check

#: ctypes of the card's ``sim.fields`` types
_FIELD_TYPES = {"int": ctypes.c_int, "unsigned": ctypes.c_uint, "int32": ctypes.c_int32,
                "uint32": ctypes.c_uint32, "uint64": ctypes.c_uint64, "double": ctypes.c_double,
                "double[2]": ctypes.c_double * 2,
                "const double*": ctypes.POINTER(ctypes.c_double),
                "const uint8*": ctypes.POINTER(ctypes.c_uint8),
                "double*": ctypes.POINTER(ctypes.c_double),
                "int32*": ctypes.POINTER(ctypes.c_int32), "uint8*": ctypes.POINTER(ctypes.c_uint8)}

#: the NumPy dtype each pointer field is passed as
_DTYPES = {"const double*": np.float64, "double*": np.float64, "const uint8*": np.uint8,
           "uint8*": np.uint8, "int32*": np.int32}


def structure(card: dict):
    """The ctypes ``Structure`` of ``<p>_sim_run`` described by ``card['sim']['fields']``."""
    fields = [(name, _FIELD_TYPES[t]) for name, t in card["sim"]["fields"]]
    return type("SimRun_c", (ctypes.Structure,), {"_fields_": fields})


@dataclass
class SimRun:
    """One run's inputs (arrays of shape (n,)); ``run`` adds the outputs.

    Attributes
    ----------
    design : int
        The design's node index (``NodeCard.design(...).index``).
    flags : int
        Flags every step takes (``Flag.UNSHAPED``).
    substeps : int
        RK4 steps per sampling period.
    buffer, safe_after, deadline_us : int
        The node's (see ``runtime.node.NodeTwin``).
    x0 : (2,) array
    u0 : float
    param : (SIM_PARAMETERS,) array
        The plant's parameters, in the card's ``sim.parameters`` order.
    r, noise, glitch, delay, told, told_error : (n,) float arrays
    sensor_lost, ack_lost, lost : (n,) bool arrays
    """

    design: int
    flags: int
    substeps: int
    buffer: int
    safe_after: int
    deadline_us: int
    x0: np.ndarray
    u0: float
    param: np.ndarray
    r: np.ndarray
    noise: np.ndarray
    glitch: np.ndarray
    delay: np.ndarray
    told: np.ndarray
    told_error: np.ndarray
    sensor_lost: np.ndarray
    ack_lost: np.ndarray
    lost: np.ndarray
    outputs: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.r)


def run(library, runs, names=None) -> None:
    """Run ``runs`` (a list of ``SimRun``) in the compiled loop; each gets ``outputs``
    {y, u, applied, status, on_stop, safe} (arrays of shape (n,)).

    Parameters
    ----------
    library : Library
    runs : list of SimRun
    names : list of str, optional
        The design's name of each run (for the error message of a step that failed).

    Raises
    ------
    NcsgsValueError
        If a run's arrays are not of its length; the step's error (``runtime.status``) if
        a step failed.
    """
    card = library.card
    Struct = structure(card)
    fields = card["sim"]["fields"]
    arrays = Struct * len(runs)
    c_runs = arrays()
    keep = []                                     # the arrays the C reads and writes
    for c, r in zip(c_runs, runs):
        n = r.n
        r.outputs = {"y": np.empty(n), "u": np.full(n, np.nan), "applied": np.empty(n),
                     "status": np.zeros(n, np.int32), "on_stop": np.zeros(n, np.uint8),
                     "safe": np.zeros(n, np.uint8)}
        if len(r.param) != len(card["sim"]["parameters"]):
            raise NcsgsValueError(f"param must hold {len(card['sim']['parameters'])} values "
                                  f"({', '.join(card['sim']['parameters'])}), got {len(r.param)}")
        for name, t in fields:
            if name in ("result", "error_k"):
                continue
            if name == "n":
                c.n = n
            elif t == "double[2]":
                c.x0[0], c.x0[1] = (float(v) for v in r.x0)
            elif t in _DTYPES:
                src = r.outputs[name] if name in r.outputs else getattr(r, name)
                a = np.ascontiguousarray(src, dtype=_DTYPES[t])
                if name != "param" and len(a) != n:
                    raise NcsgsValueError(f"{name} must have {n} values, got {len(a)}")
                if name in r.outputs:
                    r.outputs[name] = a
                keep.append(a)
                setattr(c, name, a.ctypes.data_as(_FIELD_TYPES[t]))
            else:
                setattr(c, name, getattr(r, name))
    library.functions["sim"](c_runs, len(runs))
    for i, (c, r) in enumerate(zip(c_runs, runs)):
        if c.result < 0:
            _raise(library, c, r, names[i] if names else "the design's")
        out = r.outputs
        out["on_stop"] = out["on_stop"].astype(bool)
        out["safe"] = out["safe"].astype(bool)
        out["status"] = out["status"].astype(int)


def _raise(library, c, r, name):
    """The exception of a run that ended with an error (``runtime.status``)."""
    k = int(c.error_k)
    what = f"{library.prefix}_sim (step {name}, sample {k})"
    lo, hi = library.limits["tau"]
    if c.result == Status.E_TAU and 0 <= k < r.n and lo <= r.told[k] <= hi:
        raise TauRangeError(f"{what}: more than {library.card['sim']['in_flight']} commands "
                            "in flight at once (delays far beyond T)")
    args = {} if not 0 <= k < r.n else {"r": float(r.r[k]), "tau": float(r.told[k])}
    check(c.result, what, args, library.limits)

