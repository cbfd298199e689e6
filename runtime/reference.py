"""Pure NumPy reference backend with the interface of ``capi.Library``.

It shares no formula with the generated C: Phi, Gamma, Gd0, Gd1 come from a
matrix exponential (scaled Taylor series) of the block matrix [[A, B], [0, 0]],
the gains from Ackermann's formula on the augmented models, with the
desired poles and the linearisation read from ``ncsgs_<plant>_model.json``.
The per-sample controllers follow the equations documented in the generated
header line by line, so C and NumPy can be compared step by step.
"""

from __future__ import annotations

import numpy as np

from ncsgs.linalg import acker, zoh_block

from ncsgs.codes import Flag, Status

from .capi import Backend, load_card
from .status import check


class ReferenceLibrary(Backend):
    """NumPy twin of ``Library(plant)`` (see module doc): the same methods.

    Parameters
    ----------
    plant : str
        Plant name (``ncsgs_<plant>_model.json``).
    source_dir : path, optional
        Folder of the model card (default: the installed ``ncsgs.generated``).
    """

    def __init__(self, plant="ce152", source_dir=None):
        self._read_card(load_card(source_dir, plant))
        self.prefix = self.card["prefix"] + "_ref"
        self._lin_code = {k: compile(v, f"<{k}>", "eval") for k, v in self.card["numpy"].items()}
        self._plan_code = compile(self.card["plan"]["f"], "<plan f>", "eval")

    # -- helpers ---------------------------------------------------------------
    def lin(self, a):
        """dict a1, a2, b2, c1, x1ss, uss at alpha ``a``."""
        env = {"numpy": np, "alpha": float(a)}
        out = {k: float(eval(code, env)) for k, code in self._lin_code.items()}  # noqa: S307
        out["alpha"] = float(a)
        return out

    def _check_alpha(self, what, a, **extra):
        args = {"alpha": a, **extra}
        if not all(np.isfinite(v) for v in args.values()):
            check(Status.E_NONFINITE, what, args, self.limits)
        lo, hi = self.alpha_range
        if not lo <= a <= hi:
            check(Status.E_ALPHA, what, args, self.limits)
        if "tau" in extra and not 0.0 <= extra["tau"] <= self.T:
            check(Status.E_TAU, what, args, self.limits)

    def _block(self, m, t):
        return zoh_block(m["a1"], m["a2"], m["b2"], t)

    # -- design functions --------------------------------------------------------
    def zoh(self, alpha):
        self._check_alpha(f"{self.prefix}_zoh", alpha)
        return self._block(self.lin(alpha), self.T)

    def delay_input(self, alpha, tau):
        self._check_alpha(f"{self.prefix}_delay_input", alpha, tau=tau)
        return self._delay(self.lin(alpha), tau)

    def _delay(self, m, tau):
        Pr, Gd0 = self._block(m, self.T - tau)
        return Gd0, Pr @ self._block(m, tau)[1]

    def gains(self, design, alpha, tau=None):
        info = self.design(design)
        ins = self._gain_inputs(info, alpha, tau)
        self._check_alpha(f"{self.prefix}_gains_{info.name}", alpha,
                          **{k: v for k, v in ins.items() if k != "alpha"})
        return self._gains(info, self.lin(alpha), tau)

    def _split(self, info, m, tau):
        """(Phi, g0, g1): the command's effect at once and one sample late, as the design
        models it (at the delay it is told, at once, or one sample late)."""
        Phi, Gam = self._block(m, self.T)
        if info.traits["told_tau"]:
            return (Phi, *self._delay(m, tau))
        return (Phi, Gam, np.zeros(2)) if info.traits["gamma_at_once"] else (Phi, np.zeros(2), Gam)

    def _gains(self, info, m, tau=None):
        a1, a2, b2, c1 = m["a1"], m["a2"], m["b2"], m["c1"]
        fb, ob = info.poles["feedback"], info.poles["observer"]
        if not info.step:              # the analog design
            A = np.array([[0, 1, 0], [-a2, -a1, 0], [c1, 0, 0]])
            K = acker(A, [0, b2, 0], fb)
            return K, acker(A[:2, :2].T, [c1, 0], ob)
        Phi, Gam = self._block(m, self.T)
        if info.traits["current"]:     # observer of x alone, with the output c1 x1 one step on
            H = acker(Phi.T, c1 * Phi[0], info.poles["observer"])
            return self._table_row(info, m["alpha"], tau), np.r_[H, 0.0][:info.nh]
        Phi, g0, g1 = self._split(info, m, tau)
        if info.table is not None:     # switched synthesis: the cell's row, linear in alpha
            return self._table_row(info, m["alpha"], tau), self._delay_observer(info, Phi, c1)
        if info.nk == 3:               # no delay state
            A = np.zeros((3, 3)); A[:2, :2] = Phi; A[2, 0] = c1; A[2, 2] = 1
            return acker(A, np.r_[g0, 0], fb), acker(Phi.T, [c1, 0], ob)
        A = np.zeros((4, 4)); A[:2, :2] = Phi; A[:2, 2] = g1; A[3, 0] = c1; A[3, 3] = 1
        K = acker(A, np.r_[g0, 1, 0], fb)
        return K, self._delay_observer(info, Phi, c1, A[:3, :3])

    @staticmethod
    def _delay_observer(info, Phi, c1, At=None):
        """The delay-state observer's gain; with its delay pole at 0, the 2-state one, Hd = 0."""
        ob = info.poles["observer"]
        if np.any(ob == 0):
            return np.r_[acker(Phi.T, [c1, 0], ob[ob != 0]), 0.0]
        return acker(At.T, [c1, 0, 0], ob)

    def _table_row(self, info, a, tau):
        """L of the cell of ``tau`` at alpha ``a``, as the C computes it (same formulas)."""
        tab = info.table
        nodes, cells = tab["L"].shape[:2]
        lo, hi = self.alpha_range
        s = (a - lo) * ((nodes - 1) / (hi - lo))
        i = min(max(int(s), 0), nodes - 2)
        th = s - i
        j = 0 if cells == 1 else min(int(tau * (cells / self.T)), cells - 1)
        low = tab["L"][i, j]
        return low + th * (tab["L"][i + 1, j] - low)

    # -- the backend protocol of Controller (same equations as the generated C) ----------
    def new_state(self) -> dict:
        """The struct's state fields (the card's ``state_fields``), zero."""
        return {name: (0.0 if n == 1 else np.zeros(n)) for name, n in self.state_fields}

    def init(self, s, y0, r0):
        if not (np.isfinite(y0) and np.isfinite(r0)):
            return Status.E_NONFINITE
        lo, hi = self.alpha_range
        a = min(max(r0, lo), hi)
        m = self.lin(a)
        s.update(dev=np.array([(y0 - a) / m["c1"], 0.0, 0.0]), w=0.0,
                 alpha=a, x1ss=m["x1ss"], uss=m["uss"], g0=np.zeros(2), u_last=m["uss"],
                 u_held=m["uss"], la=0.0, rejects=0.0, envelope=self.supervision["gate"],
                 plan=np.array([m["x1ss"], 0.0]), plan_u=m["uss"], plan_held=m["uss"],
                 plan_tau=0.0, plan_rest=1.0, tau_last=0.0, uncertified=0.0)
        fill = {"queue": m["uss"], "plan_queue": m["uss"], "ahead": s["dev"][0],
                "plan_ahead": m["x1ss"]}
        for name, v in fill.items():                # a buffer of d > 1 samples: d - 1 each
            if name in s:
                s[name] = np.full(np.size(s[name]), v)
        return Status.CLAMPED if a != r0 else Status.OK

    def stepper(self, info):
        def step(s, y, r, told=(), flags=0):
            return self._step(s, info, y, r, told[0] if told else 0.0, flags)
        return step

    @staticmethod
    def _held_back(s):
        """(deviation, u_last, plan_u) as if the last command had never been sent (the
        actuator kept the one before; the plan's did not land either): the C's held_back."""
        d = (s["u_held"] - s["u_last"]) - (s["plan_held"] - s["plan_u"])
        return s["dev"] + np.r_[s["g0"] * d, d], s["u_held"], s["plan_held"]

    def command_lost(self, s):
        if s.get("_held"):        # as the C: behind the tv's hold (its last step's design)
            return Status.E_FLAGS
        s["dev"], s["u_last"], s["plan_u"] = self._held_back(s)
        return Status.OK

    # -- the reference plan (symbolic/shaping.py) -------------------------------
    def _plan_advance(self, z, u, t):
        """The plan's (x1, x2) after ``t`` with ``u`` held: RK4 as the C runs it."""
        if t <= 0.0:
            return z
        plan = self.card["plan"]
        n = max(1, int(t * (plan["substeps"] / self.T) + 0.999))
        h = t / n
        x1, x2 = float(z[0]), float(z[1])
        f = self._plan_f
        for _ in range(n):
            k1 = f(x1, x2, u)
            v2 = x2 + 0.5 * h * k1
            k2 = f(x1 + 0.5 * h * x2, v2, u)
            v3 = x2 + 0.5 * h * k2
            k3 = f(x1 + 0.5 * h * v2, v3, u)
            v4 = x2 + h * k3
            k4 = f(x1 + h * v3, v4, u)
            x1 += h / 6.0 * (x2 + 2.0 * (v2 + v3) + v4)
            x2 += h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        return np.array([x1, x2])

    def _plan_f(self, x1, x2, u):
        """x2' = f(x1, x2, u) of the plan (the card's NumPy text of the plant's dynamics)."""
        try:
            return float(eval(self._plan_code, {"numpy": np, "x1": x1, "x2": x2, "u": u}))  # noqa: S307
        except (OverflowError, ZeroDivisionError):    # the C gets Inf or NaN there
            return float("nan")

    def _plan_gain(self, m, h, poles):
        """The plan's virtual gain for the hold ``h`` (Ackermann on Phi(h), Gamma(h))."""
        Phi, Gam = self._block(m, h)
        return acker(Phi, Gam, np.exp(-np.asarray(poles) * h))

    def _step(self, s, info, y, r, tau, flags=0):
        tr = info.traits                 # the C's design row
        measured = not flags & Flag.NO_MEASUREMENT
        told = not flags & Flag.NO_ACK
        shaped = not flags & Flag.UNSHAPED
        d = tr.get("buffer", 0)
        held = bool(tr["told_tau"]) and d > 1      # the tv behind a hold of d - 1 samples
        queued = d > 1 and not held                 # the NDC behind a buffer of d samples
        allowed = (Flag.NO_MEASUREMENT | Flag.UNSHAPED | (0 if held else Flag.COMMAND_LOST)
                   | (Flag.NO_ACK if tr["told_prev"] else 0))
        if flags & ~allowed:
            return Status.E_FLAGS, 0.0
        if not ((np.isfinite(y) or not measured) and np.isfinite(r) and (np.isfinite(tau) or not told)):
            return Status.E_NONFINITE, 0.0
        if told and not 0.0 <= tau <= (d if held else 1) * self.T:
            return Status.E_TAU, 0.0
        lo, hi = self.alpha_range
        a = min(max(r, lo), hi)
        status = (Status.CLAMPED if a != r else Status.OK) | (0 if measured else Status.PREDICTED)
        lo_c, hi_c = tr["certified"]
        uncertified = (tr["told_tau"] or tr["told_prev"]) and told and not lo_c <= tau <= hi_c
        if uncertified:
            status |= Status.UNCERTIFIED
        if flags & Flag.COMMAND_LOST:      # as command_lost: the actuator kept the one before
            dv, ul, zu = self._held_back(s)
        else:
            dv, ul, zu = s["dev"].copy(), s["u_last"], s["plan_u"]
        # the buffer's commands and the plan's, oldest first (d > 1)
        q = np.atleast_1d(s["queue"]).copy() if queued else None
        pq = np.atleast_1d(s["plan_queue"]).copy() if queued else None
        # behind the hold: the predicted x1 and the plan's at kT ... (k + d - 2) T, and the
        # part of the delay beyond the hold (the split, the gains and the plan follow it)
        ah = np.atleast_1d(s["ahead"]).copy() if held else None
        pa = np.atleast_1d(s["plan_ahead"]).copy() if held else None
        if held:
            tau = min(max(tau - (d - 1) * self.T, 0.0), self.T)
        # the plan at kT, advanced with the delay its last command landed with
        z, zh = s["plan"].copy(), s["plan_held"]
        tl = (tau if told else tr["assumed"]) if tr["told_prev"] else s["plan_tau"]
        resting = a == s["alpha"] and s["plan_rest"] != 0.0
        if shaped and not resting:
            z = self._plan_advance(self._plan_advance(z, zh, tl), zu, self.T - tl)
        m = self.lin(a)
        sup_range = (self.supervision["y_min"], self.supervision["y_max"])
        if tr["current"]:
            Phi, Gam = self._block(m, self.T)
            D0 = D1 = np.zeros(2)
        else:
            Phi, D0, D1 = self._split(info, m, tau)
        K, H = self._gains(info, m, None if tr["told_prev"] else tau)
        L, Hs = np.zeros(4), np.zeros(3)
        L[list(info.slots[0])] = K
        Hs[list(info.slots[1])] = H
        L1, L2, Ld, La = L
        if shaped and not resting:   # a plan out of the sensor's range is dropped (as the C)
            y_plan = a + m["c1"] * (z[0] - m["x1ss"])
            if not (np.isfinite(z[1]) and sup_range[0] <= y_plan <= sup_range[1]):
                z, shaped = s["plan"].copy(), False
        if tr["current"]:      # complete x(k) with the delay u(k-1) saw
            g0p = self._delay(m, tl if tr["told_prev"] else s["tau_last"])[0]
            dv[:2] += g0p * ((ul - zu) - (s["u_held"] - zh))
            dv[2] = ul - zu
        if not shaped:         # the plan is the equilibrium of alpha: dev absorbs its move
            dv += np.r_[z[0] - m["x1ss"], z[1], zu - m["uss"]]
            z, zu = np.array([m["x1ss"], 0.0]), m["uss"]
            if queued:
                pq[:] = m["uss"]
            if held:
                ah += pa - m["x1ss"]
                pa[:] = m["x1ss"]
        if not shaped and a != s["alpha"]:   # bumpless: the reference acts through w only
            w = s["w"] + (s["uss"] - m["uss"]) * (1 + Ld) + L1 * (s["x1ss"] - m["x1ss"])
        elif tr["told_tau"] and a == s["alpha"] and La != s["la"] and s["la"] != 0.0:
            w = s["w"] * (La / s["la"])      # a new cell's La: x_a = -w / La carries over
        else:
            w = s["w"]
        # the plan's output at kT (behind the hold: d - 1 samples behind its state z)
        yp = a if resting else a + m["c1"] * ((pa[0] if held else z[0]) - m["x1ss"])
        sup = self.supervision
        e, rejects, envelope = 0.0, s["rejects"], sup["decay"] * s["envelope"]
        if measured:           # the sensor's range, the widening gate, REACQUIRE: a real jump
            e = y - yp - m["c1"] * (ah[0] if held else dv[0])
            if not sup["y_min"] <= y <= sup["y_max"]:
                measured = False
            elif (abs(e) > sup["gate"] and abs(e) > sup["widen"] * envelope
                  and rejects < sup["reacquire"]):
                measured, rejects = False, rejects + 1.0
            else:
                rejects, envelope = 0.0, max(envelope, abs(e))
            if not measured:
                e, status = 0.0, status | Status.REJECTED | Status.PREDICTED
        elif rejects < sup["reacquire"]:   # a missing sample: the prediction drifts as well
            rejects += 1.0
        if held:               # correct every prediction with y(k): Phi^j H e at (k + j) T
            h = Hs[:2].copy()
            for j in range(d - 1):
                ah[j] += h[0] * e
                h = Phi @ h
            dv[:2] += h * e
        elif tr["current"]:    # correct with y(k)
            dv[:2] += Hs[:2] * e
        # the plan's command, for the instant it lands
        ulo, uhi = self.u_range
        u_p, tl = m["uss"], 0.0
        if shaped and not resting:
            tl = tau if tr["told_tau"] else tr["assumed"]
            if queued:        # it lands at (k + d) T; the plan's commands switch at the ends
                zl = self._plan_advance(z, zu, self.T)
                for v in pq[:d - 1]:
                    zl = self._plan_advance(zl, v, self.T)
                tl = self.T
            else:
                zl = self._plan_advance(z, zu, tl)
            hold = self.T - tl + tr["hold_mid"] if tr["told_tau"] else self.T
            F = self._plan_gain(m, hold, tr["shaping"])
            u_p = m["uss"] - F[0] * (zl[0] - m["x1ss"]) - F[1] * zl[1]
            u_p = min(max(u_p, ulo), uhi) if np.isfinite(u_p) else m["uss"]
        s0, s1, sq = dv
        if queued:   # the state at (k + d - 1) T: x^(k+1), then on with the buffer's
            # (behind the buffer the split is (Phi, 0, Gamma): D1 is Gamma)
            sx = Phi @ dv[:2] + D1 * dv[2] + Hs[:2] * e
            for j in range(d - 2):
                sx = Phi @ sx + D1 * (q[j] - pq[j])
            (s0, s1), sq = sx, q[d - 2] - pq[d - 2]
        u_raw = u_p - L1 * s0 - L2 * s1 - Ld * sq + w
        u = min(max(u_raw, ulo), uhi)
        if u != u_raw:
            status |= Status.CLAMPED
        # behind a buffer or hold: the output predicted d - 1 samples on plus the innovation
        inc = (-La * (m["c1"] * s0 + e if d > 1 else y - yp)) if measured else 0.0
        if (u_raw > uhi and inc > 0) or (u_raw < ulo and inc < 0):
            inc = 0.0
        w = min(max(w + inc, -sup["w_max"]), sup["w_max"])
        if tr["current"]:      # the prediction as far as it is known before tau_k is
            dn = np.r_[Phi @ dv[:2] + Gam * dv[2], u - u_p]
        else:
            dn = np.r_[Phi @ dv[:2] + D1 * dv[2] + D0 * (u - u_p) + Hs[:2] * e,
                       u - u_p + Hs[2] * e if not queued else q[0] - pq[0]]
        if not resting:       # arrived within PLAN_SNAP of the equilibrium: it rests
            snap = self.card["plan"]["snap"]
            g = m["c1"] * self._block(m, self.T)[1][0]     # a command's effect over a sample
            arrived = (abs(yp - a) <= snap and abs(m["c1"] * self.T * z[1]) <= snap
                       and abs(g * (u_p - m["uss"])) <= snap and abs(g * (zu - m["uss"])) <= snap
                       and (not queued or all(abs(g * (v - m["uss"])) <= snap for v in pq[:d - 1]))
                       and (not held or all(abs(m["c1"] * (v - m["x1ss"])) <= snap
                                            for v in (*pa, z[0]))))
            if arrived:
                z, u_p = np.array([m["x1ss"], 0.0]), m["uss"]
                zu = u_p
                if queued:
                    pq[:] = u_p
                if held:
                    pa[:] = m["x1ss"]
            if held:         # the plan's x1 one sample on: z is the newest
                s.update(plan_ahead=np.r_[pa[1:], z[0]])
            if queued:        # the buffer moves on a sample: the oldest is due next
                s.update(plan_u=pq[0], plan_queue=np.r_[pq[1:], u_p])
            else:
                s.update(plan_u=u_p)
            s.update(plan=z, plan_held=zu, plan_tau=tl, plan_rest=float(arrived))
        if queued:
            u_next, q = q[0], np.r_[q[1:], u]
            s.update(queue=q)
        else:
            u_next = u
        if held:             # the predictions one sample on: the newest is the corrected dv
            s.update(ahead=np.r_[ah[1:], dv[0]])
        s["_held"] = held    # the C's op_design, set by a step that succeeded: command_lost
        s.update(dev=dn, w=w, la=La, alpha=a, x1ss=m["x1ss"], uss=m["uss"],
                 g0=np.array(D0, float), u_held=ul, u_last=u_next, rejects=rejects,
                 envelope=envelope, uncertified=s["uncertified"] + float(uncertified),
                 tau_last=tau if tr["current"] and not tr["told_prev"] else s["tau_last"])
        return status, u

    def state_values(self, s) -> np.ndarray:
        return np.concatenate([np.ravel(s[name]) for name, _ in self.state_fields])

    def state_bytes(self, s) -> bytes:
        return self.state_values(s).tobytes()

    def load_state(self, s, values):
        s.update({k: (v.copy() if isinstance(v, np.ndarray) else float(v))
                  for k, v in self.state_view(np.asarray(values, float)).items()})


__all__ = ["ReferenceLibrary"]
