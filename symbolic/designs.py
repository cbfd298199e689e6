"""The design registry: one object per controller design, iterated by every layer.

A ``Design`` says everything the layers need to know about a controller:

* what it is (name, title, the thesis's equation numbers);
* its augmented model, canonical forms and pole-placement gains, in SymPy
  (``structure``), and where its desired poles come from (``feedback_poles``,
  ``observer_poles``);
* its traits (``traits``): how the command of one sample splits over the sample in
  its design model (``split``), what the per-sample controller is told about the
  network (``knows``), when its observer takes the measurement (``estimator``) and
  what the node at the plant must do for the model to hold (``actuator``);
* the sizes of its gains and the slots they fill in the common step law
  u = u_ss - L1 dx1 - L2 dx2 - Ld du(k-1) + w, w -= La (y - alpha).

``REGISTRY`` lists the designs; ``get`` looks one up by name (the command
line's choices).  Code generation, the runtime's model card, the simulator
and the benchmarks iterate over ``REGISTRY`` instead of naming designs, and ask a
design (never test its traits) for what they need: the C's design table and the model
card (``step_traits``), the step's arguments (``step_args``, ``told``), the node
(``actuator``), the observer's equations (``observer_forms``).
Adding a pole-placement design is one more ``Design`` here; a design with a
new kind of gain law adds its kernel template in ``codegen``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
import sympy as sp

from ncsgs.errors import NcsgsValueError, UnknownDesignError

from . import discretise as dz
from .canonical import (D01, D02, D11, D12, G1, G2, P11, P12, P21, P22, Observer,
                        StateFeedback, d1, d2, d3, d4, p1, p2, p3)
from .traits import STEP_TRAITS, Actuator, Estimator, Knows, Split


@dataclass(frozen=True)
class Synthesis:
    """How a design's gains are made.

    ``POLES``: the thesis's pole placement (closed forms, for each frozen alpha
    and tau).  ``SWITCHED``: one state-feedback gain per cell of tau from a
    switched Lyapunov function (``ncsgs.synthesis``), stable for every delay
    sequence; the gains are tables over ``alpha_nodes`` operating points,
    interpolated linearly in alpha, paired with a current estimator (``estimator``:
    it tolerates plant errors the thesis's prediction observer does not, docs/rig.md).
    ``COMMON``: the same LMIs with one gain for every cell (a controller that is not told
    the delay).  ``lyapunov_cells`` Lyapunov matrices switch over the cells in the search
    for the fastest decay (each shared by ``cells / lyapunov_cells`` neighbouring cells of
    the gains): measured on CE152, 4 of them find the tv's same fastest decay as 8 (to the
    bisection's resolution) at a quarter of the LMIs, and one common matrix the robust
    design's.  The gains themselves are solved with one matrix per cell: with 4, the tv's C
    no longer proved the ±10 % parameter box at alpha = 0.5 (docs/rig.md).
    """

    name: str
    title: str
    cells: int = 0
    alpha_nodes: int = 0
    delays: tuple = (0.0, 1.0)   # the delays it is made for, in sampling periods
    common_gain: bool = False    # one gain for every cell (the controller is not told tau)
    estimator: Estimator | None = None   # the observer it pairs with (None: the design's own)
    lyapunov_cells: int = 0      # Lyapunov matrices over the cells (a divisor of cells)

    def edges(self, T) -> np.ndarray:
        """The cells of tau (of the Lyapunov function, and of the gains unless common)."""
        return np.linspace(self.delays[0] * T, self.delays[1] * T, self.cells + 1)

    @property
    def gain_cells(self) -> int:
        """Rows of the gain table per alpha node."""
        return 1 if self.common_gain else self.cells


POLES = Synthesis("poles", "pole placement for each frozen delay (the thesis)")
SWITCHED = Synthesis("switched", "a gain per cell of tau, switched Lyapunov function, with a "
                                 "current estimator (certified)", cells=8, alpha_nodes=21,
                     estimator=Estimator.CURRENT, lyapunov_cells=4)
COMMON = Synthesis("common", "one gain for every delay of [0, T/2] (the controller is not told "
                             "tau), common Lyapunov function (certified)", cells=8,
                   alpha_nodes=21, delays=(0.0, 0.5), common_gain=True, lyapunov_cells=1)
SYNTHESES = {s.name: s for s in (SWITCHED, POLES, COMMON)}


@dataclass(frozen=True)
class Structure:
    """A design's augmented model with its pole placement, in entry symbols."""

    A: sp.Matrix
    B: sp.Matrix
    C: sp.Matrix
    feedback: StateFeedback | None      # None: no pole-placement synthesis (tables only)
    observer: Observer
    entries: tuple            # symbols the gains depend on, in the pinned order of codegen

    @property
    def K(self):
        """The pole-placement gain (an empty matrix where the gains are only tables)."""
        return self.feedback.K if self.feedback is not None else sp.zeros(0, 1)

    @property
    def H(self):
        return self.observer.H


@dataclass(frozen=True, eq=False, repr=False)
class Design:
    """One controller design (see the module docstring).

    Parameters
    ----------
    name : str
        Identifier: the C functions are ``gains_<name>`` and ``step_<name>``.
    title : str
        One line for humans.
    split : Split or None
        The command's split over a sample in the design model (None: continuous).
    knows : Knows
        What the step function is told about the network, after y and r.
    law : str
        What the gains mean (one line of the generated header).
    delays : (float, float) or None
        The documented range of network delays, in sampling periods, on which
        ``ncsgs verify`` certifies the design (None: no sampled loop).
    syntheses : tuple of Synthesis
        The ways its gains can be made; the first is the default.
    equations : dict
        Thesis equation numbers: model, Tc, To, K, H, poly, obs_poly.
    observer_delay_pole_at_zero : bool
        The delay-state observer pole sits at z = 0 (ERRATA [4.8.2]).
    estimator : Estimator
        Prediction observer (the thesis) or current estimator (the robust design: its
        observer is told the delay of the previous command, acknowledged by the actuator).
    shaping : (float, float)
        The reference plan's virtual-feedback poles as multiples beta of zeta omega_n (the
        real part of the dominant pair; s = -beta zeta omega_n, as ``real_pole``): how fast
        a change of r is planned (``symbolic.shaping``).  Chosen by measurement
        (docs/tracking.md).
    buffer : int
        d of a design that ``buffers`` (``DesignSpec.buffer``; ``resolved`` sets it): it takes
        delays up to d T.  Its gains are those of d = 1 and act on the state predicted d - 1
        samples on, which the commands sent and not yet in force determine (the NDC: the
        loop's poles are those of d = 1 and zeros; the tv: see ``held``).
    """

    name: str
    title: str
    split: Split | None
    knows: Knows = Knows.NOTHING
    law: str = ""
    delays: tuple | None = None
    syntheses: tuple = (POLES,)
    equations: dict = field(default_factory=dict)
    observer_delay_pole_at_zero: bool = False
    estimator: Estimator = Estimator.PREDICTION
    shaping: tuple = (1.75, 1.75)
    buffer: int = 1

    def __repr__(self):
        return f"Design({self.name!r}, {self.estimator.value} estimator)"

    # -- what the layers ask ----------------------------------------------
    @property
    def continuous(self) -> bool:
        return self.split is None

    @property
    def delay_state(self) -> bool:
        """Augmented with the command in force at kT, u(k-1) (NDC and time-varying)."""
        return self.split is not None and self.split.delay_state

    @property
    def needs_tau(self) -> bool:
        """The gains depend on the delay tau of this command (the controller is told it)."""
        return self.split is Split.SCHEDULED and self.knows is Knows.DELAY

    @property
    def current(self) -> bool:
        """A current estimator: the observer state is x^(k) (from y(k)) and the command
        u(k-1) is known exactly, not estimated."""
        return self.estimator.current

    @property
    def acknowledged(self) -> bool:
        """Told the delay of the previous command one sample late (``tau_prev``), which may
        be missing (``NCSGS_NO_ACK``)."""
        return self.knows.acknowledged

    @property
    def step_args(self) -> tuple:
        """Arguments of ``step_<name>`` about the network, after y and r."""
        return self.knows.args

    @property
    def step_flags(self) -> tuple:
        """Flags its ``step_<name>_ex`` accepts beyond every design's (names)."""
        return self.knows.flags

    def told(self, tau, tau_prev=None):
        """What the step is told at a sample (the argument after y and r of ``step_<name>``).

        Parameters
        ----------
        tau : float
            The delay this sample's command will see (a schedule knows it before sending).
        tau_prev : float or None
            The delay the previous command saw, as the actuator acknowledged it (None: no
            acknowledgement came).

        Returns
        -------
        float or None
            ``tau`` (tv), ``tau_prev`` (robust), or None (a design told nothing).
        """
        return self.knows.told(tau, tau_prev)

    @property
    def feedback_schedule(self) -> str:
        """What its state feedback can be scheduled on (``synthesis.long_delay.GAINS``): the
        mode of the delays (told tau_k, it knows tau_{k-1}), the acknowledged tau_{k-1}
        (``previous``), or nothing (``common``)."""
        if self.needs_tau:
            return "mode"
        return "previous" if self.acknowledged else "common"

    @property
    def needs_schedule(self) -> bool:
        """Told each command's delay before it is sent: the network must know it in advance
        (a cyclic-service schedule)."""
        return self.knows is Knows.DELAY

    @property
    def buffers(self) -> bool:
        """Takes a spec's ``delay_max`` beyond T (``DesignSpec.buffer`` = d): the NDC, whose
        node buffers every command to d T, and the tv, told delays up to d T, whose node
        holds every command to (d - 1) T at least (``actuator``; with its switched synthesis,
        ``resolved``).  Its C predicts the state d - 1 samples on."""
        return self.split is Split.BUFFERED or self.needs_tau

    @property
    def held(self) -> bool:
        """The tv behind a hold of d - 1 > 0 samples: told tau in [0, d T], its gains and its
        model's split follow sigma = max(tau - (d - 1) T, 0), the part of the delay beyond
        the hold (``sigma``)."""
        return self.needs_tau and self.buffer > 1

    def sigma(self, tau, T: float) -> float:
        """The delay within its sample of a command delayed by ``tau`` [s]: tau, or behind
        the tv's hold of d - 1 samples max(tau - (d - 1) T, 0) (``held``)."""
        if not self.held:
            return float(tau)
        return min(max(float(tau) - (self.buffer - 1) * T, 0.0), float(T))

    @property
    def actuator(self) -> Actuator:
        """What the node at the plant must do with the commands for this design's model."""
        ack = self.knows.acknowledged
        if self.split is Split.BUFFERED:
            return Actuator(self.buffer, ack, self.buffer)
        if self.held:
            return Actuator(self.buffer - 1, ack, self.buffer)
        return Actuator(0, ack)

    def beyond_T(self, spec) -> bool:
        """Its C takes delays beyond T when ``spec`` asks for them (``delay_max`` > T): the
        NDC's buffer, the tv's hold with its switched synthesis."""
        probe = spec if spec.buffer > 1 else spec.replace(delay_max=2 * spec.T)
        return self.reach(probe) > spec.T * (1 + 1e-12)

    def reach(self, spec) -> float:
        """The longest delay [s] its C takes as ``spec`` generates it: T, or d T behind the
        NDC's buffer or the tv's hold (``Actuator.deadline``)."""
        return self.resolved(spec).actuator.deadline(spec.T)

    @property
    def compensates_delay(self) -> bool:
        """Designed for a link that delays the commands (not the digital or analog design)."""
        return self.split is not None and self.split.compensates_delay

    @property
    def depends_on_tau(self) -> bool:
        """Its model's matrices depend on the delay tau (told or not)."""
        return self.split is not None and self.split.depends_on_tau

    def step_traits(self, spec) -> dict:
        """This design's row of the step core's design table (a design with a step).

        Parameters
        ----------
        spec : DesignSpec

        Returns
        -------
        dict
            {name: value} of ``traits.STEP_TRAITS``, in its order: what the generated C's
            design table, the model card and the NumPy twin read.
        """
        land = self.split.landing(spec.T, self.buffer)
        # the hold a told-tau plan expects next: the middle of its range, sigma's behind a hold
        mid = 0.5 * spec.T if self.held else self.mid_delay(spec.T)
        values = {"shaping": [float(v) for v in self.shaping_poles(spec)],
                  "assumed": self.mid_delay(spec.T) if land is None else land,
                  "hold_mid": mid if self.needs_tau else 0.0,
                  "current": int(self.current), "told_prev": int(self.acknowledged),
                  "told_tau": int(self.needs_tau),
                  "certified": list(self.certified_delays(spec.T)),
                  "gamma_at_once": int(self.split is Split.NO_DELAY),
                  "buffer": self.buffer if self.split is Split.BUFFERED or self.held else 0}
        return {name: values[name] for name, _, _ in STEP_TRAITS}

    def observer_form(self) -> str:
        """Which of ``OBSERVER_FORMS`` its step's observer runs."""
        if self.current:
            return "current"
        return "delay" if self.delay_state else "plain"

    def resolved(self, spec) -> "Design":
        """The design as ``spec`` generates it: with the estimator of its synthesis, and one
        that ``buffers`` with the d of the spec's ``delay_max`` (its documented range
        [0, d T])."""
        est = self.synthesis(spec).estimator or self.estimator
        # the tv's hold needs its current estimator (the switched synthesis'), not poles'
        takes = self.split is Split.BUFFERED or (self.buffers and est is Estimator.CURRENT)
        buffer = spec.buffer if takes else self.buffer
        if est is self.estimator and buffer == self.buffer:
            return self
        key = (self.name, est, buffer)
        if key not in _RESOLVED:
            eq = {**self.equations, **(CURRENT_EQUATIONS if est is Estimator.CURRENT else {})}
            current = est is Estimator.CURRENT
            delays = self.delays if buffer == self.buffer else (0.0, float(buffer))
            _RESOLVED[key] = replace(self, estimator=est, equations=eq, buffer=buffer,
                                     delays=delays,
                                     observer_delay_pole_at_zero=self.observer_delay_pole_at_zero
                                     and not current)
        return _RESOLVED[key]

    @property
    def has_step(self) -> bool:
        """A per-sample controller in the generated C (the continuous one runs as analog)."""
        return not self.continuous

    @property
    def nk(self) -> int:
        return 4 if self.delay_state else 3

    @property
    def nh(self) -> int:
        """Observer gains [H1, H2, Hd]; [H1, H2] for a current estimator that is not told
        tau (a told-tau design keeps the thesis's three in either form: Hd = 0 there)."""
        if not self.delay_state or (self.current and not self.needs_tau):
            return 2
        return 3

    @property
    def gain_args(self) -> tuple:
        """Arguments of ``gains_<name>``."""
        return ("alpha", "tau") if self.needs_tau else ("alpha",)

    @property
    def gains_in_tau(self) -> bool:
        """Its gains are functions of alpha and the delay tau it is told (a kernel that picks
        them every step), not of alpha alone."""
        return self.needs_tau

    def slots(self):
        """Where K and H go in the step law's L = [L1, L2, Ld, La], H = [H1, H2, Hd].

        Returns ``(k_slots, h_slots)``: ``k_slots[i]`` is the slot of K[i].
        """
        if self.delay_state:
            return (0, 1, 2, 3), (0, 1, 2)[:self.nh]
        return (0, 1, 3), (0, 1)

    def synthesis(self, spec) -> Synthesis:
        """The synthesis ``spec`` asks for, if this design offers it, else its default."""
        chosen = SYNTHESES[spec.synthesis]
        return chosen if chosen in self.syntheses else self.syntheses[0]

    def tabulated(self, spec) -> bool:
        """The gains are tables (a switched synthesis), not closed forms."""
        return self.synthesis(spec).cells > 0

    @property
    def placed(self) -> bool:
        """Its state feedback can be made by pole placement (closed forms exist)."""
        return POLES in self.syntheses

    # -- desired poles ------------------------------------------------------
    def feedback_poles(self, spec) -> np.ndarray:
        """Desired closed-loop poles of the state feedback.

        Parameters
        ----------
        spec : DesignSpec

        Returns
        -------
        ndarray, shape (nk,), complex
            s-plane poles for the continuous design, z-plane otherwise.
        """
        s = [*spec.pair, spec.real_pole(spec.beta1)]
        if self.delay_state:
            s.append(spec.real_pole(spec.beta2))
        return np.asarray(s) if self.continuous else spec.to_z(s)

    def observer_poles(self, spec) -> np.ndarray:
        """Desired observer poles.

        Parameters
        ----------
        spec : DesignSpec

        Returns
        -------
        ndarray, complex
            s-plane poles for the continuous design, z-plane otherwise (z = 0 for a delay
            pole at infinity).
        """
        if self.current:                 # the error of x alone: e+ = (I - H C) Phi e
            return spec.to_z(spec.beta3 * spec.pair)
        if not self.delay_state:
            s = spec.beta0 * spec.pair
            return s if self.continuous else spec.to_z(s)
        delay = -np.inf if self.observer_delay_pole_at_zero else spec.real_pole(spec.beta4)
        return spec.to_z([*(spec.beta3 * spec.pair), delay])

    def mid_delay(self, T: float) -> float:
        """The middle of its documented delay range [s]: what a current estimator assumes
        without an acknowledgement, and the delay a told-tau design's plan expects next."""
        lo, hi = self.delays
        return float(f"{0.5 * (lo + hi) * T:.15g}")

    def certified_delays(self, T: float) -> tuple:
        """(lo, hi) [s]: its documented delay range, on which ``ncsgs verify`` certifies the
        C generated for it (the step flags a told delay outside it, NCSGS_UNCERTIFIED).  Not
        rounded: a delay computed as 0.9 * T is inside."""
        return tuple(float(v) * float(T) for v in self.delays)

    def shaping_poles(self, spec) -> tuple:
        """The reference plan's poles -s [rad/s]: beta zeta omega_n for each beta of ``shaping``."""
        return tuple(-spec.real_pole(b) for b in self.shaping)

    def coefficient_map(self, spec) -> dict:
        """{d_i, p_i: coefficient} of the desired polynomials (monic, highest power first)."""
        ds = [float(c) for c in np.real(np.poly(self.feedback_poles(spec)))[1:]] \
            if self.placed else []
        ps = [float(c) for c in np.real(np.poly(self.observer_poles(spec)))[1:]]
        m = dict(zip((d1, d2, d3, d4), ds))
        m.update(zip((p1, p2, p3), ps))
        return m

    # -- symbolic structure -------------------------------------------------
    @cached_property
    def structure(self) -> Structure:
        """Augmented model, CCF state feedback and OCF observer, (2.36)-(4.69)."""
        if self.continuous:
            A, B, C = dz.continuous_model()
            Aa = sp.Matrix(sp.BlockMatrix([[A, sp.zeros(2, 1)], [C, sp.zeros(1, 1)]]))  # (2.37)
            fb = StateFeedback.place(Aa, B.col_join(sp.zeros(1, 1)), [d1, d2, d3])
            ob = Observer.place(A, C, [p1, p2])
            return Structure(Aa, fb.B, C.row_join(sp.zeros(1, 1)), fb, ob, (dz.a1, dz.a2, dz.b2, dz.c1))
        Phi, Cx = sp.Matrix([[P11, P12], [P21, P22]]), sp.Matrix([[dz.c1, 0]])
        g0, g1 = self.split.input_split()
        entries = (P11, P12, P21, P22) + tuple(s for s in (*g0, *g1) if s != 0) + (dz.c1,)
        if not self.delay_state:
            Aa = sp.Matrix(sp.BlockMatrix([[Phi, sp.zeros(2, 1)], [Cx, sp.ones(1, 1)]]))  # (3.27)
            fb = StateFeedback.place(Aa, g0.col_join(sp.zeros(1, 1)), [d1, d2, d3])
            ob = Observer.place(Phi, Cx, [p1, p2])
            return Structure(Aa, fb.B, Cx.row_join(sp.zeros(1, 1)), fb, ob, entries)
        Phit = Phi.row_join(g1).col_join(sp.zeros(1, 3))                          # (4.9)
        Ct = sp.Matrix([[dz.c1, 0, 0]])
        Aa = sp.Matrix(sp.BlockMatrix([[Phit, sp.zeros(3, 1)], [Ct, sp.ones(1, 1)]]))  # (4.16)/(4.23)
        Ba = g0.col_join(sp.ones(1, 1)).col_join(sp.zeros(1, 1))
        if self.current:
            # u(k-1) is known exactly: the observer estimates x alone, from y(k); its error
            # e+ = (I - H C) Phi e does not depend on the delay (told one sample late)
            ob = Observer.place(Phi, Cx * Phi, [p1, p2])
            if self.nh == 3:                       # the told-tau API's Hd slot: 0
                ob = replace(ob, H=ob.H.col_join(sp.zeros(1, 1)))
            return Structure(Aa, Ba, Ct.row_join(sp.zeros(1, 1)), None, ob, entries)
        fb = StateFeedback.place(Aa, Ba, [d1, d2, d3, d4])
        ob = Observer.place(Phit, Ct, [p1, p2, p3])
        if self.observer_delay_pole_at_zero:
            # At tau = 0 the delayed input is unobservable with eigenvalue 0 and any
            # finite gain leaves it there (ERRATA [4.8.2]).  With p3 = 0 the gain is
            # the finite limit, free of 1/(Phi12 D12 - Phi22 D11).
            H = ob.H.subs(p3, 0).applyfunc(sp.factor)
            ob = Observer(ob.A, ob.C, ob.abar, ob.To, ob.To_inv, ob.Hx.subs(p3, 0), H)
        return Structure(Aa, Ba, Ct.row_join(sp.zeros(1, 1)), fb, ob, entries)

    def entry_closed_forms(self) -> dict:
        """{entry symbol: closed form in a1, a2, b2, c1, T, tau} (discretise)."""
        if self.continuous:
            return {}
        Phi, Gam = dz.zoh()
        m = {P11: Phi[0, 0], P12: Phi[0, 1], P21: Phi[1, 0], P22: Phi[1, 1]}
        if self.split is Split.SCHEDULED:
            Gd0, Gd1 = dz.delay_input()
            m.update({D01: Gd0[0], D02: Gd0[1], D11: Gd1[0], D12: Gd1[1]})
        else:
            m.update({G1: Gam[0], G2: Gam[1]})
        return m

    def entry_values(self, model, a, t=None) -> list:
        """Values of ``structure.entries`` at alpha ``a`` (and tau ``t``) from ``model``."""
        a1v, a2v, b2v, c1v = model.linearisation(a)
        if self.continuous:
            return [a1v, a2v, b2v, c1v]
        Phi, Gam = model.zoh(a)
        base = [Phi[..., 0, 0], Phi[..., 0, 1], Phi[..., 1, 0], Phi[..., 1, 1]]
        if self.split is Split.SCHEDULED:
            if t is None:
                raise NcsgsValueError(f"design {self.name}: tau is required")
            Gd0, Gd1 = model.delay_input(a, t)
            return base + [Gd0[..., 0], Gd0[..., 1], Gd1[..., 0], Gd1[..., 1], c1v]
        return base + [Gam[..., 0], Gam[..., 1], c1v]

    # -- an independent numeric construction (verification) -------------------
    def reference_model(self, A, B, c1, zoh, delay, tau=None):
        """(augmented A, B, observer A, C) built in NumPy from the plant's ``A``, ``B``, ``c1``.

        ``zoh(t)`` returns Phi(t), Gamma(t); ``delay(tau)`` returns Gd0, Gd1.
        Shares no code with ``structure``: ``symbolic.verify`` compares the two.
        """
        if self.continuous:
            Aa = np.zeros((3, 3)); Aa[:2, :2] = A; Aa[2, 0] = c1
            return Aa, np.r_[B, 0.0], A, np.array([c1, 0.0])
        Phi, Gam = zoh()
        if self.split is Split.NO_DELAY:
            Aa = np.zeros((3, 3)); Aa[:2, :2] = Phi; Aa[2, 0] = c1; Aa[2, 2] = 1
            return Aa, np.r_[Gam, 0.0], Phi, np.array([c1, 0.0])
        g0, g1 = (np.zeros(2), Gam) if self.split is Split.BUFFERED else delay(tau)
        At = np.zeros((3, 3)); At[:2, :2] = Phi; At[:2, 2] = g1
        Aa = np.zeros((4, 4)); Aa[:3, :3] = At; Aa[3, 0] = c1; Aa[3, 3] = 1
        if self.current:             # observer of x alone with the output c1 x1 one step on
            return Aa, np.r_[g0, 1.0, 0.0], Phi, c1 * Phi[0]
        return Aa, np.r_[g0, 1.0, 0.0], At, np.array([c1, 0.0, 0.0])


CONTINUOUS = Design(
    "continuous", "Continuous design (chapter 2)", None,
    law="u = -K [x1, x2, sigma], observer x^' = A x^ + B u + H (y - C x^)",
    equations=dict(model="(2.36)-(2.37)", Tc="(2.46)-(2.51)", To="(2.62)-(2.65)",
                   K="(2.57)-(2.58), (6.16)", H="(2.70)-(2.71), (6.19)-(6.20)",
                   poly="(2.43)", obs_poly="(2.59)"))
DIGITAL = Design(
    "digital", "Digital design, no delay (chapter 3)", Split.NO_DELAY,
    law="u = -L [x1, x2, xa],  observer on (Phi, Gamma, C)", delays=(0.0, 0.0),
    equations=dict(model="(3.27)", Tc="(3.28)-(3.35)", To="(3.44)-(3.48)",
                   K="(3.40), (3.61), (6.36)", H="(3.54), (3.65), (6.42)",
                   poly="(3.12)-(3.13)", obs_poly="(3.14)-(3.15)"))
NDC = Design(
    "ndc", "Time-invariant design with the NDC buffer, tau = T (4.7)", Split.BUFFERED,
    law="u = -L [x1, x2, u(k-1), xa], observer on [x1, x2, u(k-1)], tau = T", delays=(0.0, 1.0),
    equations=dict(model="(4.23), (4.31)-(4.32)", Tc="(4.39)-(4.46)", To="(4.53)-(4.56)",
                   K="(4.50)-(4.51)", H="(4.57)-(4.61)", poly="(4.35)", obs_poly="(4.38)"))
TV = Design(
    "tv", "Time-varying design in the known delay tau (4.8)", Split.SCHEDULED, knows=Knows.DELAY,
    delays=(0.0, 0.9), syntheses=(SWITCHED, POLES),
    observer_delay_pole_at_zero=True, shaping=(1.125, 3.75),
    law="u = -L(alpha, tau) [x1^, x2^, u(k-1), xa]; switched synthesis (default): L constant "
        "on each cell of tau from tables over alpha, x^ = x(k) from y(k) (a current "
        "estimator, the prediction completed with the delay tau_{k-1} it was told), H[2] = 0; "
        "poles (the thesis): K(alpha, tau), a prediction observer whose delay pole is at z = 0, "
        "so H is finite on [0, T] and H[2] = 0 (ERRATA 4.8.2)",
    equations=dict(model="(4.16), (4.62)-(4.63)", Tc="(4.64)-(4.65), Tc(alpha, tau) of 4.8.1",
                   To="(4.68)-(4.69)", K="(4.66)", H="(4.69); delay pole at 0 (ERRATA)",
                   poly="(4.35)", obs_poly="(4.38) with beta4 -> inf"))

#: the equations of a current estimator's observer (the robust design; tv's switched synthesis)
CURRENT_EQUATIONS = dict(To="(3.44)-(3.48) on (Phi, C Phi)",
                         H="current estimator, (3.54) on (Phi, C Phi)", obs_poly="beta3 pair (4.36)")

ROBUST = Design(
    "robust", "Robust design for random-access networks: tau_k unknown, tau_{k-1} acknowledged",
    Split.SCHEDULED, knows=Knows.PREVIOUS_DELAY, delays=COMMON.delays, syntheses=(COMMON,),
    estimator=Estimator.CURRENT, shaping=(0.875, 3.75),
    law="u = -L(alpha) [x1^, x2^, u(k-1), xa], one gain for every delay in [0, T/2] (tables "
        "over alpha, certified for every delay sequence); x^ = x(k) from y(k), the prediction "
        "completed with the delay tau_prev of u(k-1), acknowledged by the actuator",
    equations=dict(model="(4.16)", Tc="—", K="robust SDP", poly="—", **CURRENT_EQUATIONS))

#: The step's observer equations of each ``Design.observer_form`` (the generated header),
#: on the deviation d from the plan, e = y - y_p - c1 d1.
OBSERVER_FORMS = {
    "plain": ("d+ = Phi d + Gamma (u - u_p) + H e",),
    "delay": ("d+ = Phi d + Gd1 d3 + Gd0 (u - u_p) + H[0..1] e,",
              "d3+ = u - u_p + H[2] e      (ndc: Gd0 = 0, Gd1 = Gamma)"),
    "current": ("before the law: d += Gd0(tau') (the change of u - u_p; tau' the delay",
                "u(k-1) saw: robust's tau_prev, tv's tau of the last step), d += H e",
                "(e from this y), d3 = u(k-1) - u_p(k-1) exactly; after the law",
                "d+ = Phi d + Gamma d3, completed at the next step"),
}


def observer_forms(designs) -> list:
    """[(names, lines)]: the designs of each observer form among ``designs`` (those with a
    step, registry order) and its equations (``OBSERVER_FORMS``)."""
    out = []
    for form, lines in OBSERVER_FORMS.items():
        names = [d.name for d in designs if d.has_step and d.observer_form() == form]
        if names:
            out.append(("/".join(names), lines))
    return out


#: designs with another synthesis' estimator (``Design.resolved``), made once
_RESOLVED: dict = {}

#: Every design, in the pinned order of the generated C.
REGISTRY = (CONTINUOUS, DIGITAL, NDC, TV, ROBUST)
_BY_NAME = {d.name: d for d in REGISTRY}


def for_spec(spec) -> tuple:
    """``REGISTRY`` as ``spec`` generates it (each design with its synthesis' estimator)."""
    return tuple(d.resolved(spec) for d in REGISTRY)


def table_syntheses(spec) -> list:
    """The syntheses whose gains are tables (``Synthesis.cells > 0``) among the designs of
    ``spec``, once each, in registry order: what ``ncsgs.synthesis.store`` solves for it."""
    out = {}
    for d in REGISTRY:
        if d.tabulated(spec):
            out.setdefault(d.synthesis(spec).name, d.synthesis(spec))
    return list(out.values())


def get(design) -> Design:
    """The registered design of a name.

    Parameters
    ----------
    design : str or Design
        A name of ``names()`` (a ``Design`` is returned as it is).

    Returns
    -------
    Design

    Raises
    ------
    UnknownDesignError
        If no design has that name.
    """
    if isinstance(design, Design):
        return design
    try:
        return _BY_NAME[design]
    except (KeyError, TypeError):
        raise UnknownDesignError(f"design must be one of {', '.join(_BY_NAME)}; "
                                 f"got {design!r}") from None


def names(step_only=False) -> tuple:
    """Names of the registered designs (only those with a per-sample controller)."""
    return tuple(d.name for d in REGISTRY if d.has_step or not step_only)
