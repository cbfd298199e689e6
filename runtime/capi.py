"""ctypes runtime over the generated C API, and the controller class both backends share.

>>> lib = Library("ce152")                       # compiles generated/ncsgs_ce152.c once
>>> Phi, Gamma = lib.zoh(0.2)
>>> ctrl = lib.controller("tv", y0=0.2, r0=0.2)
>>> u = ctrl.step(y=0.2, r=0.3, tau=0.004)

``Library`` and ``reference.ReferenceLibrary`` have the same methods; every
negative status becomes a ``ValueError`` subclass naming the argument,
``NCSGS_CLAMPED`` is reported in ``Controller.status`` (and as a
``ClampedWarning`` with ``warn=True``).
"""

from __future__ import annotations

import ctypes
import json
import re
from importlib import resources
from pathlib import Path

import numpy as np

from .build import build_shared
from .errors import check, warn_clamped

DESIGNS = ("digital", "ndc", "tv")
#: fields of the controller struct, in order (all ncsgs_real); xhat and g0 are arrays
STATE_FIELDS = ("xhat0", "xhat1", "xhat2", "w", "alpha", "x1ss", "uss", "g00", "g01", "u_last",
                "u_held")
NO_MEASUREMENT = 1
GAINS = {"continuous": (3, 2), "digital": (3, 2), "ndc": (4, 3), "tv": (4, 3)}


def generated_dir() -> Path:
    """The folder of the generated C shipped with the package (``ncsgs.generated``)."""
    return Path(str(resources.files("ncsgs.generated")))


def parse_constants(header_text: str, prefix: str) -> dict:
    """``{'TS': 0.01, 'ALPHA_MIN': ..}`` from the ``#define PREFIX_NAME NCSGS_LIT(x)`` lines."""
    P = prefix.upper()
    out = {}
    for m in re.finditer(rf"#define {P}_(\w+)\s+NCSGS_LIT\(([^)]+)\)", header_text):
        out[m.group(1)] = float(m.group(2))
    for m in re.finditer(rf"#define {P}_(N[KH]_\w+)\s+(\d+)", header_text):
        out[m.group(1)] = int(m.group(2))
    return out


class _Backend:
    """What ``Controller`` needs from a backend; see Library and ReferenceLibrary."""

    plant: str
    T: float
    alpha_range: tuple
    u_range: tuple

    @property
    def limits(self):
        return {"alpha": self.alpha_range, "tau": (0.0, self.T)}

    def controller(self, design: str, y0: float, r0: float, warn: bool = False):
        """A new per-sample controller of ``design`` in {'digital', 'ndc', 'tv'}."""
        return Controller(self, design, y0, r0, warn)


class Library(_Backend):
    """The generated C library of ``plant``, compiled (cached) and loaded with ctypes.

    Parameters
    ----------
    plant : str
        Plant name; the files are ``ncsgs_<plant>.{c,h,_model.json}``.
    source_dir : path, optional
        Folder of the generated files (default: the installed ``ncsgs.generated``).
    real : {'double', 'float'}
        Precision to compile with (``-DNCSGS_REAL``).
    """

    def __init__(self, plant="ce152", source_dir=None, real="double", cc=None, extra_flags=()):
        src = Path(source_dir) if source_dir is not None else generated_dir()
        self.prefix = f"ncsgs_{plant}"
        c_file, h_file = src / f"{self.prefix}.c", src / f"{self.prefix}.h"
        if not c_file.exists() or not h_file.exists():
            raise FileNotFoundError(f"no generated C for plant {plant!r} in {src} "
                                    f"(run: ncsgs generate --plant {plant} --out {src})")
        self.plant, self.real, self.source_dir = plant, real, src
        k = parse_constants(h_file.read_text(), self.prefix)
        self.T = k["TS"]
        self.alpha_range = (k["ALPHA_MIN"], k["ALPHA_MAX"])
        self.u_range = (k["U_MIN"], k["U_MAX"])
        card = src / f"{self.prefix}_model.json"
        self.card = json.loads(card.read_text()) if card.exists() else None
        self.path = build_shared([c_file], real=real, cc=cc, extra=extra_flags)
        self._lib = ctypes.CDLL(str(self.path))
        self._declare()

    def _declare(self):
        """argtypes/restype of every function, once."""
        R = ctypes.c_float if self.real == "float" else ctypes.c_double
        self._R = R
        Rp = ctypes.POINTER(R)
        vp = ctypes.c_void_p
        f = self._fn
        f("zoh", [R, Rp, Rp])
        f("delay_input", [R, R, Rp, Rp])
        for name in ("gains_continuous", "gains_digital", "gains_ndc"):
            f(name, [R, Rp, Rp])
        f("gains_tv", [R, R, Rp, Rp])
        f("ctrl_size", [], ctypes.c_size_t)
        f("init", [vp, R, R])
        f("step_digital", [vp, R, R, Rp])
        f("step_ndc", [vp, R, R, Rp])
        f("step_tv", [vp, R, R, R, Rp])
        u32 = ctypes.c_uint
        f("step_digital_ex", [vp, R, R, u32, Rp])
        f("step_ndc_ex", [vp, R, R, u32, Rp])
        f("step_tv_ex", [vp, R, R, R, u32, Rp])
        f("command_lost", [vp])             # self._command_lost(state): the controller hook
        self.ctrl_size = int(self._ctrl_size())

    def _fn(self, name, argtypes, restype=ctypes.c_int):
        fn = getattr(self._lib, f"{self.prefix}_{name}")
        fn.argtypes, fn.restype = argtypes, restype
        setattr(self, f"_{name}", fn)

    def _out(self, n):
        return (self._R * n)()

    def _call(self, name, ins: dict, nout):
        outs = [self._out(n) for n in nout]
        st = getattr(self, f"_{name}")(*ins.values(), *outs)
        check(st, f"{self.prefix}_{name}", ins, self.limits)
        return [np.frombuffer(o, dtype=np.float32 if self.real == "float" else np.float64)
                .astype(float) for o in outs]

    # -- design functions (shapes as in the C API) --------------------------
    def zoh(self, alpha):
        """Phi (2, 2) and Gamma (2,) at ``alpha``."""
        Phi, Gam = self._call("zoh", {"alpha": alpha}, (4, 2))
        return Phi.reshape(2, 2), Gam

    def delay_input(self, alpha, tau):
        """Gd0 (2,) and Gd1 (2,) at ``alpha``, ``tau``."""
        return tuple(self._call("delay_input", {"alpha": alpha, "tau": tau}, (2, 2)))

    def gains(self, design, alpha, tau=None):
        """(K, H) of ``design`` in {'continuous', 'digital', 'ndc', 'tv'}."""
        if design not in GAINS:
            raise ValueError(f"design must be one of {', '.join(GAINS)}, got {design!r}")
        ins = {"alpha": alpha}
        if design == "tv":
            if tau is None:
                raise ValueError("gains('tv', alpha, tau): tau is required")
            ins["tau"] = tau
        return tuple(self._call(f"gains_{design}", ins, GAINS[design]))

    # -- controller hooks ------------------------------------------------------
    def _new_state(self):
        return ctypes.create_string_buffer(self.ctrl_size)

    def _ctrl_init(self, state, y0, r0):
        return self._init(state, y0, r0)         # the ctypes function declared above

    def _stepper(self, design):
        """A fast closure ``(state, y, r, tau, flags) -> (status, u)`` for ``design``."""
        u = self._R()
        ref = ctypes.byref(u)
        if design == "tv":
            fn, fx = self._step_tv, self._step_tv_ex

            def step(state, y, r, tau, flags=0):
                if flags:
                    return fx(state, y, r, tau, flags, ref), u.value
                return fn(state, y, r, tau, ref), u.value
        else:
            fn, fx = ((self._step_digital, self._step_digital_ex) if design == "digital"
                      else (self._step_ndc, self._step_ndc_ex))

            def step(state, y, r, tau, flags=0):
                if flags:
                    return fx(state, y, r, flags, ref), u.value
                return fn(state, y, r, ref), u.value
        return step

    def _state_bytes(self, state):
        return bytes(state.raw)

    def _state_view(self, state):
        """The struct's fields in order (see ``Controller.state``)."""
        dt = np.float32 if self.real == "float" else np.float64
        return np.frombuffer(state.raw, dtype=dt)[:len(STATE_FIELDS)].astype(float)


class Controller:
    """A per-sample controller; all state lives in one C struct (or its NumPy twin)."""

    def __init__(self, backend, design, y0, r0, warn=False):
        if design not in DESIGNS:
            raise ValueError(f"design must be one of {', '.join(DESIGNS)}, got {design!r}")
        self.backend, self.design, self.warn = backend, design, warn
        self._state = backend._new_state()
        self._step = backend._stepper(design)
        self._what = f"{getattr(backend, 'prefix', 'ncsgs')}_step_{design}"
        st = backend._ctrl_init(self._state, y0, r0)
        check(st, f"{getattr(backend, 'prefix', 'ncsgs')}_init", {"y0": y0, "r0": r0},
              backend.limits)
        self.status = st

    def step(self, y, r, tau=None, measured=True):
        """One sample: the command u for measurement ``y`` and reference ``r``.

        ``tau`` (time-varying design only) is the delay this command will see;
        ``measured=False`` when no sample arrived (``y`` is ignored, the
        observer predicts; ``status`` then has the NCSGS_PREDICTED bit).
        """
        if self.design == "tv":
            if tau is None:
                raise ValueError("step_tv needs tau, the forward delay of this command")
        else:
            tau = 0.0
        st, u = self._step(self._state, y, r, tau, 0 if measured else NO_MEASUREMENT)
        if st < 0:
            args = {"y": y, "r": r} if self.design != "tv" else {"y": y, "r": r, "tau": tau}
            check(st, self._what, args, self.backend.limits)
        self.status = st
        if self.warn:
            warn_clamped(st, self._what)
        return u

    def command_lost(self):
        """Tell the controller its last command never reached the actuator."""
        st = self.backend._command_lost(self._state)
        check(st, self._what.replace("step_" + self.design, "command_lost"), {}, self.backend.limits)

    def state_bytes(self) -> bytes:
        """The raw controller state (byte-for-byte comparisons)."""
        return self.backend._state_bytes(self._state)

    @property
    def state(self) -> dict:
        v = self.backend._state_view(self._state)
        return {"xhat": v[:3].copy(), "w": v[3], "alpha": v[4], "x1ss": v[5], "uss": v[6],
                "g0": v[7:9].copy(), "u_last": v[9], "u_held": v[10]}
