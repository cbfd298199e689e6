"""ctypes runtime over the generated C API, and the controller class both backends share.

>>> lib = Library("ce152")                       # compiles generated/ncsgs_ce152.c once
>>> Phi, Gamma = lib.zoh(0.2)
>>> ctrl = lib.controller("tv", y0=0.2, r0=0.2)
>>> u = ctrl.step(y=0.2, r=0.3, tau=0.004)

Everything the runtime knows about a generated library comes from its model
card (``ncsgs_<plant>_model.json``): the constants, the designs and the API
table from which the ctypes declarations are made once at load.
``Library`` and ``reference.ReferenceLibrary`` have the same methods; every
negative status becomes a ``ValueError`` subclass naming the argument,
``NCSGS_CLAMPED`` is reported in ``Controller.status`` (and as a
``ClampedWarning`` with ``warn=True``).
"""

from __future__ import annotations

import ctypes
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ncsgs.codes import Flag, Status
from ncsgs.errors import FlagsError, MissingGeneratedError, NcsgsValueError, UnknownDesignError

from .build import build_shared
from .node import Link, Node
from .status import by_name, check, warn_clamped


def generated_dir() -> Path:
    """The folder of the generated C shipped with the package (``ncsgs.generated``).

    A data folder beside this layer, not a Python package: ``generated/`` in a source tree
    (an editable install), ``ncsgs/generated/`` in an installed one; a user's ``--out``
    folder holds C and the model card only."""
    return Path(__file__).resolve().parent.parent / "generated"


def load_card(source_dir, plant: str) -> dict:
    """The model card of ``plant`` in ``source_dir`` (default: the installed ``ncsgs.generated``)."""
    src = Path(source_dir) if source_dir is not None else generated_dir()
    path = src / f"ncsgs_{plant}_model.json"
    if not path.exists():
        raise MissingGeneratedError(f"no generated C for plant {plant!r} in {src} "
                                    f"(write it with: ncsgs generate --plant {plant} --out DIR)")
    return json.loads(path.read_text())


@dataclass(frozen=True)
class DesignInfo:
    """A design as the runtime sees it: its model card entry.

    Attributes
    ----------
    name : str
    nk, nh : int
        Sizes of the gains K/L and H.
    gain_args : tuple of str
        Arguments of ``gains_<name>``.
    step : bool
        It has a per-sample controller (``step_<name>``); without one it is the analog design.
    told : tuple of str
        What ``step_<name>`` is told about the network, after y and r (``()``, ``("tau",)``
        or ``("tau_prev",)``).
    flags : tuple of str
        Flags its ``step_<name>_ex`` accepts beyond every design's (``("NO_ACK",)``).
    slots : tuple
        Where K and H go in the step law (``Design.slots``).
    poles : dict
        'feedback' and 'observer' desired poles (complex arrays).
    synthesis : str
    table : dict or None
        A table synthesis: {'alpha', 'edges', 'L' (nodes, cells, 4)}.
    traits : dict or None
        The step core's design row (``symbolic.traits.STEP_TRAITS``), which the NumPy twin
        reads as the C reads its design table.
    """

    name: str
    nk: int
    nh: int
    gain_args: tuple
    step: bool
    told: tuple
    flags: tuple
    slots: tuple
    poles: dict
    synthesis: str = "poles"
    table: dict | None = None
    traits: dict | None = None

    @property
    def held(self) -> bool:
        """The tv behind a hold of d - 1 > 0 samples (``traits``: told tau, buffer d > 1): told
        delays up to d T, it does not correct for a lost command."""
        t = self.traits or {}
        return bool(t.get("told_tau")) and t.get("buffer", 0) > 1

    def tau_max(self, T: float) -> float:
        """The longest delay [s] its step is told: d T behind the hold, else T."""
        return self.traits["buffer"] * T if self.held else T

    @classmethod
    def from_card(cls, name, d):
        poles = {k: np.array([complex(a, b) for a, b in v]) for k, v in d["poles"].items()}
        table = d.get("table")
        if table:
            table = {"alpha": np.array(table["alpha"]), "edges": np.array(table["edges"]),
                     "L": np.array(table["L"])}
        return cls(name, d["nk"], d["nh"], tuple(d["gain_args"]), d["step"], tuple(d["told"]),
                   tuple(d["flags"]), tuple(tuple(s) for s in d["slots"]), poles,
                   d.get("synthesis", "poles"), table, d.get("traits"))


class Backend:
    """A backend of the generated C API: the compiled library (``Library``) or its NumPy twin
    (``reference.ReferenceLibrary``), both read from a model card.

    What ``Controller`` uses of it: ``new_state()`` (a zeroed struct), ``init(state, y0,
    r0)``, ``stepper(info)`` (a closure stepping one design), ``command_lost(state)``,
    ``state_values(state)``, ``state_bytes(state)`` and ``load_state(state, values)``.
    """

    def _read_card(self, card):
        self.card = card
        self.plant, self.prefix = card["plant"], card["prefix"]
        self.T = float(card["T"])
        self.alpha_range = tuple(card["alpha_range"])
        self.u_range = tuple(card["u_range"])
        self.designs = {n: DesignInfo.from_card(n, d) for n, d in card["designs"].items()}
        self.state_fields = [(n, c) for n, c in card["state_fields"]]
        #: the step functions' acceptance limits: y_min, y_max, gate, reacquire, w_max
        self.supervision = dict(card["supervision"])

    @property
    def limits(self):
        return {"alpha": self.alpha_range, "tau": (0.0, self.T)}

    def design(self, design) -> DesignInfo:
        """The ``DesignInfo`` of ``design`` (a name or an object with ``.name``)."""
        return by_name(self.designs, design)

    def controller(self, design, y0: float, r0: float, warn: bool = False, shaped: bool = True):
        """A new per-sample controller of ``design``, at the equilibrium of ``r0`` (``init``).

        Parameters
        ----------
        design : str, Design or DesignInfo
            A design with a step function.
        y0, r0 : float
            The first measurement and reference.
        warn : bool
            A ``ClampedWarning`` whenever a status has ``NCSGS_CLAMPED``.
        shaped : bool
            Plan every change of r (default); False: r acts as a step (NCSGS_UNSHAPED, the
            thesis's controllers).

        Returns
        -------
        Controller
        """
        return Controller(self, self.design(design), y0, r0, warn, shaped)

    def _gain_inputs(self, info, alpha, tau):
        """The arguments of ``gains_<name>`` (the card's ``gain_args``) by name."""
        given = {"alpha": alpha, "tau": tau}
        missing = [a for a in info.gain_args if given[a] is None]
        if missing:
            raise NcsgsValueError(f"gains({info.name!r}, {', '.join(info.gain_args)}): "
                                  f"{', '.join(missing)} is required")
        return {a: given[a] for a in info.gain_args}

    def state_view(self, values) -> dict:
        """{field: value or array} of a flat state vector, in the struct's order."""
        out, i = {}, 0
        for name, count in self.state_fields:
            out[name] = values[i] if count == 1 else values[i:i + count].copy()
            i += count
        return out


_CTYPES = {"unsigned": ctypes.c_uint, "int": ctypes.c_int, "size_t": ctypes.c_size_t,
           "ctrl*": ctypes.c_void_p, "node*": ctypes.c_void_p, "const node*": ctypes.c_void_p,
           "link*": ctypes.c_void_p, "const link*": ctypes.c_void_p, "frame*": ctypes.c_void_p,
           "const frame*": ctypes.c_void_p, "bytes": ctypes.c_char_p, "frame_out": ctypes.c_void_p,
           "uint32": ctypes.c_uint32, "uint64": ctypes.c_uint64,
           "uint64*": ctypes.POINTER(ctypes.c_uint64),
           "uint32*": ctypes.POINTER(ctypes.c_uint32), "counts": ctypes.POINTER(ctypes.c_uint32),
           "sim_run*": ctypes.c_void_p}


class Library(Backend):
    """The generated C library of ``plant``, compiled (cached) and loaded with ctypes.

    Parameters
    ----------
    plant : str
        Plant name; the files are ``ncsgs_<plant>.{c,h,_model.json}``.
    source_dir : path, optional
        Folder of the generated files (default: the installed ``ncsgs.generated``).
    real : {'double', 'float'}
        Precision to compile with (``-DNCSGS_REAL``).
    cc : str, optional
        C compiler (default: ``$CC``, then cc, gcc, clang).
    extra_flags : tuple of str
        More compiler flags (sanitizers, -O0 ...).
    """

    def __init__(self, plant="ce152", source_dir=None, real="double", cc=None, extra_flags=()):
        src = Path(source_dir) if source_dir is not None else generated_dir()
        self._read_card(load_card(src, plant))
        sources = [src / f"{self.prefix}{part}" for part in (".c", "_node.c", "_sim.c")]
        headers = [src / f"{self.prefix}{part}" for part in (".h", "_node.h", "_sim.h")]
        if not all(p.exists() for p in sources + headers):
            raise MissingGeneratedError(f"no generated C for plant {plant!r} in {src} "
                                        f"(write it with: ncsgs generate --plant {plant} --out DIR)")
        self.real, self.source_dir = real, src
        self.path = build_shared(sources, real=real, cc=cc, extra=extra_flags)
        self._lib = ctypes.CDLL(str(self.path))
        self._R = ctypes.c_float if real == "float" else ctypes.c_double
        #: the ctypes type of ``ncsgs_real`` in this build
        self.real_ctype = self._R
        #: the NumPy dtype of ``ncsgs_real`` in this build
        self.dtype = np.float32 if real == "float" else np.float64
        self.functions = {f["name"]: self._declare(f) for f in self.card["api"]}
        self.ctrl_size = int(self.functions["ctrl_size"]())

    def _declare(self, f):
        """The ctypes function of one API table row, argtypes and restype set once."""
        R = self._R

        def ctype(t):
            if t == "real":
                return R
            if t == "real*" or t.startswith("real["):
                return ctypes.POINTER(R)
            return _CTYPES[t]
        fn = getattr(self._lib, f"{self.prefix}_{f['name']}")
        fn.argtypes = [ctype(t) for t, _ in f["args"]]
        fn.restype = _CTYPES[f["ret"]]
        return fn

    def _call(self, name, ins: dict, nout):
        outs = [(self._R * n)() for n in nout]
        st = self.functions[name](*ins.values(), *outs)
        check(st, f"{self.prefix}_{name}", ins, self.limits)
        return [np.frombuffer(o, dtype=self.dtype).astype(float) for o in outs]

    # -- design functions (shapes as in the C API) --------------------------
    def zoh(self, alpha):
        """``zoh`` of the C.

        Parameters
        ----------
        alpha : float

        Returns
        -------
        Phi : ndarray, shape (2, 2)
        Gamma : ndarray, shape (2,)
        """
        Phi, Gam = self._call("zoh", {"alpha": alpha}, (4, 2))
        return Phi.reshape(2, 2), Gam

    def delay_input(self, alpha, tau):
        """``delay_input`` of the C.

        Parameters
        ----------
        alpha : float
        tau : float
            In [0, T].

        Returns
        -------
        Gd0, Gd1 : ndarray, shape (2,)
        """
        return tuple(self._call("delay_input", {"alpha": alpha, "tau": tau}, (2, 2)))

    def gains(self, design, alpha, tau=None):
        """``gains_<design>`` of the C.

        Parameters
        ----------
        design : str, Design or DesignInfo
        alpha : float
        tau : float, optional
            For a design whose gains depend on it (``DesignInfo.gain_args``).

        Returns
        -------
        K : ndarray, shape (nk,)
            State feedback (L of the sampled designs).
        H : ndarray, shape (nh,)
            Observer gain.
        """
        info = self.design(design)
        return tuple(self._call(f"gains_{info.name}", self._gain_inputs(info, alpha, tau),
                                (info.nk, info.nh)))

    # -- both ends of the wire (runtime.node) ---------------------------------------------
    def node(self, design, u0, key=None, safe_after=None, unauthenticated=False):
        """The generated node at the plant for ``design`` (``runtime.node.Node``).

        Parameters
        ----------
        design : str or Design
        u0 : float
            The command in force until the first is applied.
        key : bytes, optional
            The 16-byte pre-shared key; required unless ``unauthenticated``.
        safe_after : int, optional
            Samples without a valid command before the safe command (0: never; default the
            generated NODE_SAFE_AFTER).
        unauthenticated : bool
            Frames without a MAC: only on a link that is trusted.

        Returns
        -------
        Node
        """
        return Node(self, design, u0, key, safe_after, unauthenticated)

    def link(self, key=None, unauthenticated=False):
        """The controller's end of the wire (``runtime.node.Link``).

        Parameters
        ----------
        key : bytes, optional
            The 16-byte pre-shared key; required unless ``unauthenticated``.
        unauthenticated : bool

        Returns
        -------
        Link
        """
        return Link(self, key, unauthenticated)

    # -- the backend protocol of Controller (ReferenceLibrary implements the same) ----------
    def new_state(self):
        """A zeroed controller struct (the handle every per-sample function takes)."""
        return ctypes.create_string_buffer(self.ctrl_size)

    def init(self, state, y0, r0) -> int:
        return self.functions["init"](state, y0, r0)

    def command_lost(self, state) -> int:
        return self.functions["command_lost"](state)

    def stepper(self, info):
        """A fast closure ``(state, y, r, told, flags) -> (status, u)`` for ``info``."""
        u = self._R()
        ref = ctypes.byref(u)
        fn, fx = self.functions[f"step_{info.name}"], self.functions[f"step_{info.name}_ex"]
        if not info.told:
            def step(state, y, r, told=(), flags=0):
                if flags:
                    return fx(state, y, r, flags, ref), u.value
                return fn(state, y, r, ref), u.value
        else:
            def step(state, y, r, told, flags=0):
                if flags:
                    return fx(state, y, r, *told, flags, ref), u.value
                return fn(state, y, r, *told, ref), u.value
        return step

    def state_bytes(self, state) -> bytes:
        return bytes(state.raw)

    def state_values(self, state) -> np.ndarray:
        n = sum(c for _, c in self.state_fields)
        return np.frombuffer(state.raw, dtype=self.dtype)[:n].astype(float)

    def load_state(self, state, values):
        """Write the state fields ``values`` (flat, struct order) into ``state``."""
        n = sum(c for _, c in self.state_fields)
        view = np.frombuffer(state, dtype=self.dtype, count=n)
        view[:] = np.asarray(values, float)


class Controller:
    """A per-sample controller; all state lives in one C struct (or its NumPy twin).

    Parameters
    ----------
    backend : Library or ReferenceLibrary
    design : DesignInfo
        A design with a step function (``backend.design(name)``).
    y0, r0 : float
        Initial measurement and reference (``init``).
    warn : bool
        Issue a ``ClampedWarning`` whenever the status has ``NCSGS_CLAMPED``.
    shaped : bool
        Plan every change of r (the default); False: r acts as a step, the thesis's
        controllers (every step is called with NCSGS_UNSHAPED).
    """

    def __init__(self, backend, design: DesignInfo, y0, r0, warn=False, shaped=True):
        if not design.step:
            raise UnknownDesignError(f"design {design.name!r} has no per-sample controller; "
                                     f"choose one of {', '.join(n for n, d in backend.designs.items() if d.step)}")
        self.backend, self.design, self.warn = backend, design, warn
        self._base_flags = 0 if shaped else Flag.UNSHAPED
        #: the state the backend's functions take (the C struct's buffer, or its NumPy twin)
        self.handle = backend.new_state()
        self._step = backend.stepper(design)
        self._what = f"{backend.prefix}_step_{design.name}"
        self._limits = {**backend.limits, "tau": (0.0, design.tau_max(backend.T))}
        st = backend.init(self.handle, y0, r0)
        check(st, f"{backend.prefix}_init", {"y0": y0, "r0": r0}, backend.limits)
        self.status = st

    def step(self, y, r, told=None, measured=True, *, lost=False, **by_name):
        """One sample: the command u for measurement ``y`` and reference ``r``.

        Parameters
        ----------
        y, r : float
        told : float, optional
            What the design is told about the network (``DesignInfo.told``): tv the delay
            this command will see (``tau``, required), robust the delay the previous one
            saw, as the actuator acknowledged it (``tau_prev``; None: no acknowledgement,
            NCSGS_NO_ACK).  A design that is told nothing refuses a value.
        measured : bool
            False when no sample arrived (``y`` is ignored, the observer
            predicts; ``status`` then has the NCSGS_PREDICTED bit).
        lost : bool
            The previous command never reached the actuator (NCSGS_COMMAND_LOST).
        **by_name : float
            ``told`` by its name in the C API (``tau=...`` or ``tau_prev=...``); a name the
            design is not told is refused.

        Returns
        -------
        float
        """
        names = self.design.told
        given = {k: v for k, v in by_name.items() if v is not None}
        wrong = sorted(set(by_name) - set(names))
        if wrong or (given and told is not None):
            what = ", ".join(names) or "nothing about the network"
            raise NcsgsValueError(f"step_{self.design.name} is told {what}; got "
                                  + ", ".join(f"{k}={v!r}" for k, v in
                                              ({"told": told, **given} if told is not None
                                               else given).items()))
        if given:
            told = given[names[0]]
        flags = (self._base_flags | (0 if measured else Flag.NO_MEASUREMENT)
                 | (Flag.COMMAND_LOST if lost else 0))
        extra = ()
        if names:
            if told is None:
                if "NO_ACK" not in self.design.flags:
                    raise NcsgsValueError(f"step_{self.design.name} needs {names[0]}, the "
                                          "forward delay of this command")
                flags |= Flag.NO_ACK
                told = float("nan")
            extra = (told,)
        elif told is not None:
            raise NcsgsValueError(f"step_{self.design.name} is told nothing about the network; "
                                  f"got told={told!r}")
        st, u = self._step(self.handle, y, r, extra, int(flags))
        if st < 0:
            args = {"y": y, "r": r, **dict(zip(names, extra))}
            check(st, self._what, args, self._limits)
        self.status = st
        if self.warn:
            warn_clamped(st, self._what)
        return u

    def reset(self, y0, r0):
        """Start over at the equilibrium of ``r0``, consistent with ``y0`` (``init``): after the
        plant ran on something else than this controller's commands (the node's safe command).

        Parameters
        ----------
        y0, r0 : float
        """
        st = self.backend.init(self.handle, y0, r0)
        check(st, f"{self.backend.prefix}_init", {"y0": y0, "r0": r0}, self.backend.limits)
        self.status = st

    def raw(self):
        """The unchecked step ``(y, r, *told) -> (status, u)`` (benchmarks, tight loops)."""
        step, state, flags = self._step, self.handle, int(self._base_flags)
        return lambda y, r, *extra: step(state, y, r, extra, flags)

    def command_lost(self):
        """Tell the controller its last command never reached the actuator."""
        st = self.backend.command_lost(self.handle)
        if st == Status.E_FLAGS:
            raise FlagsError(f"{self.backend.prefix}_command_lost: behind the tv's hold a lost "
                             "command is not corrected for")
        check(st, f"{self.backend.prefix}_command_lost", {}, self.backend.limits)

    def state_bytes(self) -> bytes:
        """The raw controller state (byte-for-byte comparisons)."""
        return self.backend.state_bytes(self.handle)

    @property
    def state(self) -> dict:
        """The state fields of the struct by name (``dev``, ``w``, ``plan``, ...)."""
        return self.backend.state_view(self.backend.state_values(self.handle))

    def load_state(self, fields: dict):
        """Overwrite the state fields (``state``'s names; the alpha-only cache is kept, so only
        a state this design's own steps could reach, at the same alpha, is meaningful)."""
        now = self.state
        now.update(fields)
        self.backend.load_state(self.handle, np.concatenate(
            [np.ravel(now[name]) for name, _ in self.backend.state_fields]))
