"""The generated C's step core as CasADi expressions (``ncsgs.interop.casadi``).

One function, ``_step``, follows ``codegen/templates/source.c.j2``'s ``_step`` statement by
statement; each C ``if`` on a value is an ``if_else`` (both sides are built, the selected
one is returned exactly: a NaN on the other side does not leak), each ``if`` on the design
(its row of ``STEP_TRAITS``) is a Python ``if`` when the Function is built.  ``init`` is the
C's ``init``.  The tests hold both equal to the generated C to 1e-12 on closed-loop
trajectories.
"""

from __future__ import annotations

import math

from ncsgs.codegen.capi import state_fields
from ncsgs.codes import Flag, Status
from ncsgs.symbolic import shaping
from ncsgs.symbolic.supervision import supervision


class _Consts:
    """The header's constants of one model (the same values the templates render)."""

    def __init__(self, ex):
        plant = ex.model.plant
        self.T = ex.T
        self.alpha_min, self.alpha_max = (float(v) for v in plant.alpha_range)
        self.u_min, self.u_max = (float(v) for v in plant.u_range)
        self.sup = supervision(plant)
        self.substeps = shaping.PLAN_SUBSTEPS
        self.snap = shaping.PLAN_SNAP * (self.alpha_max - self.alpha_min)
        #: the struct's fields: with d > 1 the NDC buffer's and the tv hold's too
        self.fields = state_fields(ex.model.spec.buffer - 1)
        self.size = sum(n for _, n, _ in self.fields)


def _all(ca, *conds):
    out = conds[0]
    for c in conds[1:]:
        out = ca.logic_and(out, c)
    return out


def _any(ca, *conds):
    out = conds[0]
    for c in conds[1:]:
        out = ca.logic_or(out, c)
    return out


def _clamp(ca, v, lo, hi):
    return ca.if_else(v < lo, lo, ca.if_else(v > hi, hi, v))


def _finite(ca, v):
    return ca.fabs(v) < ca.inf


def _bit(ca, flags, bit):
    return ca.fmod(ca.floor(flags / int(bit)), 2) != 0


def _select(ca, c, a, b):
    return [ca.if_else(c, x, y) for x, y in zip(a, b)]


def _fields(state, layout):
    """{name: [SX, ...]} of the flat state vector (``layout``: ``state_fields``' order)."""
    out, k = {}, 0
    for name, n, _ in layout:
        out[name] = [state[k + i] for i in range(n)]
        k += n
    return out


def _flat(ca, fields, layout):
    return ca.vertcat(*[v for name, _, _ in layout for v in fields[name]])


class _Plan:
    """The reference plan's integration and gain (the C's plan_advance and plan_gain)."""

    def __init__(self, ex, k: _Consts):
        self.ex, self.k = ex, k

    def advance(self, z, uu, t):
        """z after ``t`` with ``uu`` held: RK4 in ceil-ish(t SUBSTEPS / T) steps (at least
        one), unrolled to SUBSTEPS steps of which the first n count."""
        ca, k = self.ex.ca, self.k
        n = ca.fmax(ca.floor(t * (k.substeps / k.T) + 0.999), 1)
        h = t / n
        x1, x2 = z
        f = self.ex.f
        for i in range(k.substeps):
            k1 = f([x1, x2], uu)
            v2 = x2 + 0.5 * h * k1
            k2 = f([x1 + 0.5 * h * x2, v2], uu)
            v3 = x2 + 0.5 * h * k2
            k3 = f([x1 + 0.5 * h * v2, v3], uu)
            v4 = x2 + h * k3
            k4 = f([x1 + h * v3, v4], uu)
            n1 = x1 + h / 6.0 * (x2 + 2.0 * (v2 + v3) + v4)
            n2 = x2 + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
            x1, x2 = ca.if_else(i < n, n1, x1), ca.if_else(i < n, n2, x2)
        return _select(ca, t <= 0.0, z, [x1, x2])

    def gain(self, m, h, poles):
        """F = [0 1] [G, Phi G]^-1 phi(Phi) for the hold ``h`` (Ackermann, 2 states)."""
        ca = self.ex.ca
        Ph, G = self.ex.phigam(m, h)
        p1, p2 = ca.exp(-poles[0] * h), ca.exp(-poles[1] * h)
        m0 = Ph[0] * G[0] + Ph[1] * G[1]
        m1 = Ph[2] * G[0] + Ph[3] * G[1]
        det = G[0] * m1 - m0 * G[1]
        c1, c0 = -(p1 + p2), p1 * p2
        r0 = [Ph[0] * Ph[0] + Ph[1] * Ph[2] + c1 * Ph[0] + c0, Ph[0] * Ph[1] + Ph[1] * Ph[3] + c1 * Ph[1]]
        r1 = [Ph[2] * Ph[0] + Ph[3] * Ph[2] + c1 * Ph[2], Ph[2] * Ph[1] + Ph[3] * Ph[3] + c1 * Ph[3] + c0]
        return [(G[0] * r1[0] - G[1] * r0[0]) / det, (G[0] * r1[1] - G[1] * r0[1]) / det]


def _init(ex, k: _Consts):
    ca = ex.ca
    y0, r0 = ca.SX.sym("y0"), ca.SX.sym("r0")
    a = _clamp(ca, r0, k.alpha_min, k.alpha_max)
    m = ex.lin(a)
    s = {"dev": [(y0 - a) / m["c1"], 0.0, 0.0], "w": [0.0], "alpha": [a], "x1ss": [m["x1ss"]],
         "uss": [m["uss"]], "g0": [0.0, 0.0], "u_last": [m["uss"]], "u_held": [m["uss"]],
         "la": [0.0], "rejects": [0.0], "envelope": [k.sup.gate], "plan": [m["x1ss"], 0.0],
         "plan_u": [m["uss"]], "plan_held": [m["uss"]], "plan_tau": [0.0], "tau_last": [0.0],
         "uncertified": [0.0],
         "plan_rest": [1.0]}
    rest = {"queue": m["uss"], "plan_queue": m["uss"], "ahead": s["dev"][0],
            "plan_ahead": m["x1ss"]}
    for name, n, _ in k.fields[len(s):]:      # d > 1: the buffer's or hold's, at rest
        s[name] = [rest[name]] * n
    ok = ca.logic_and(_finite(ca, y0), _finite(ca, r0))
    nan = ca.SX(math.nan)
    state = ca.if_else(ok, _flat(ca, s, k.fields), ca.repmat(nan, k.size, 1))
    status = ca.if_else(ok, ca.if_else(a != r0, int(Status.CLAMPED), int(Status.OK)),
                        int(Status.E_NONFINITE))
    return ca.Function("init", [y0, r0], [state, status], ["y0", "r0"], ["state", "status"])


def _step(ex, k: _Consts, design, gains, state, y, r, tau, flags):
    """(u, new state, status) of one sample of ``design`` (the C's ``_step``)."""
    ca = ex.ca
    no = ca.logic_not
    tr = design.step_traits(ex.model.spec)
    sup, T = k.sup, k.T
    s = _fields(state, k.fields)
    nb = tr["buffer"]                # d > 1: behind the NDC's buffer or the tv's hold
    held = bool(tr["told_tau"]) and nb > 1
    queued = nb > 1 and not held
    q = s["queue"] if queued else []
    pq = s["plan_queue"] if queued else []
    ah = list(s["ahead"]) if held else []       # the predictions of x1 and the plan's
    pa = list(s["plan_ahead"]) if held else []
    measured = no(_bit(ca, flags, Flag.NO_MEASUREMENT))
    shaped = no(_bit(ca, flags, Flag.UNSHAPED))
    told = no(_bit(ca, flags, Flag.NO_ACK))
    allowed = Flag.NO_MEASUREMENT | (0 if held else Flag.COMMAND_LOST) | Flag.UNSHAPED | (
        Flag.NO_ACK if tr["told_prev"] else 0)
    known = sum(ca.if_else(_bit(ca, flags, b), int(b), 0) for b in Flag if b & allowed)
    bad_flags = _any(ca, flags != known, flags < 0, flags >= 16)
    nonfinite = _any(ca, _all(ca, measured, no(_finite(ca, y))), no(_finite(ca, r)),
                     _all(ca, told, no(_finite(ca, tau))))
    bad_tau = _all(ca, told, _any(ca, tau < 0.0, tau > (nb * T if held else T)))
    lo_c, hi_c = tr["certified"]
    uncertified = (_all(ca, told, _any(ca, tau < lo_c, tau > hi_c))
                   if tr["told_tau"] or tr["told_prev"] else ca.SX(0))
    if held:               # the split, the gains and the plan follow the delay beyond the hold
        tau = _clamp(ca, tau - (nb - 1) * T, 0.0, T)

    a = _clamp(ca, r, k.alpha_min, k.alpha_max)
    clamped = a != r

    # the observer's state, corrected first if the last command never arrived
    d = (s["u_held"][0] - s["u_last"][0]) - (s["plan_held"][0] - s["plan_u"][0])
    lost = _bit(ca, flags, Flag.COMMAND_LOST)
    dv = _select(ca, lost, [s["dev"][0] + s["g0"][0] * d, s["dev"][1] + s["g0"][1] * d,
                            s["dev"][2] + d], s["dev"])
    ul = ca.if_else(lost, s["u_held"][0], s["u_last"][0])
    zu = ca.if_else(lost, s["plan_held"][0], s["plan_u"][0])

    # the plan at kT, advanced with the delay its last command landed with
    plan = _Plan(ex, k)
    z, zh = list(s["plan"]), s["plan_held"][0]
    resting = _all(ca, s["plan_rest"][0] != 0.0, a == s["alpha"][0])
    go = _all(ca, shaped, no(resting))
    tl = ca.if_else(told, tau, tr["assumed"]) if tr["told_prev"] else s["plan_tau"][0]
    z = _select(ca, go, plan.advance(plan.advance(z, zh, tl), zu, T - tl), z)

    m = ex.lin(a)
    Phi, Gam = ex.phigam(m, T)
    g = gains[design.name]
    K, Hk = g.of(m, a, None if tr["told_prev"] else tau, (Phi, Gam))
    L, H = [0.0] * 4, [0.0] * 3
    for v, slot in zip(K, design.slots()[0]):
        L[slot] = v
    for v, slot in zip(Hk, design.slots()[1]):
        H[slot] = v
    zero2 = [0.0, 0.0]
    D0, D1 = (Gam, zero2) if tr["gamma_at_once"] else (zero2, Gam)
    if tr["told_tau"] and not tr["current"]:
        D0, D1 = ex.delay(m, tau)

    # a plan that left the sensor's range is dropped for this step
    y_plan = a + m["c1"] * (z[0] - m["x1ss"])
    drop = _all(ca, go, no(_all(ca, _finite(ca, z[1]), y_plan >= sup.y_min, y_plan <= sup.y_max)))
    z = _select(ca, drop, s["plan"], z)
    shaped = _all(ca, shaped, no(drop))
    if tr["current"]:      # complete x(k) with the delay u(k-1) saw
        tp = ca.if_else(told, tau, tr["assumed"]) if tr["told_prev"] else s["tau_last"][0]
        g0p = ex.delay(m, tp)[0]
        dd = (ul - zu) - (s["u_held"][0] - zh)
        dv = [dv[0] + g0p[0] * dd, dv[1] + g0p[1] * dd, ul - zu]
    # no plan: the equilibrium of alpha, the estimate keeps its value
    dv = _select(ca, no(shaped), [dv[0] + z[0] - m["x1ss"], dv[1] + z[1], dv[2] + zu - m["uss"]], dv)
    z = _select(ca, no(shaped), [m["x1ss"], 0.0], z)
    zu = ca.if_else(no(shaped), m["uss"], zu)
    pq = [ca.if_else(no(shaped), m["uss"], v) for v in pq]
    ah = [ca.if_else(no(shaped), v + p - m["x1ss"], v) for v, p in zip(ah, pa)]
    pa = [ca.if_else(no(shaped), m["x1ss"], p) for p in pa]
    w = s["w"][0]
    bump = w + (s["uss"][0] - m["uss"]) * (1.0 + L[2]) + L[0] * (s["x1ss"][0] - m["x1ss"])
    if tr["told_tau"]:
        la = s["la"][0]
        rescale = _all(ca, a == s["alpha"][0], L[3] != la, la != 0.0)
        w_new = ca.if_else(rescale, w * (L[3] / ca.if_else(la != 0.0, la, 1.0)), w)
    else:
        w_new = w
    w = ca.if_else(_all(ca, no(shaped), a != s["alpha"][0]), bump, w_new)

    # the innovation, the sensor's range and the widening gate
    yp = ca.if_else(resting, a, a + m["c1"] * ((pa[0] if held else z[0]) - m["x1ss"]))
    rejects, envelope = s["rejects"][0], sup.decay * s["envelope"][0]
    e_m = y - yp - m["c1"] * (ah[0] if held else dv[0])
    ae = ca.fabs(e_m)
    outside = _any(ca, y < sup.y_min, y > sup.y_max)
    gated = _all(ca, no(outside), ae > sup.gate, ae > sup.widen * envelope, rejects < sup.reacquire)
    accepted = _all(ca, measured, no(outside), no(gated))
    rejected = _all(ca, measured, no(accepted))
    rejects = ca.if_else(measured, ca.if_else(outside, rejects, ca.if_else(gated, rejects + 1.0, 0.0)),
                         ca.if_else(rejects < sup.reacquire, rejects + 1.0, rejects))
    envelope = ca.if_else(_all(ca, accepted, ae > envelope), ae, envelope)
    measured = accepted
    e = ca.if_else(accepted, e_m, 0.0)
    if held:               # every prediction corrected: Phi^j H e at (k + j) T
        h0, h1 = H[0], H[1]
        for j in range(nb - 1):
            ah[j] = ah[j] + h0 * e
            h0, h1 = Phi[0] * h0 + Phi[1] * h1, Phi[2] * h0 + Phi[3] * h1
        dv = [dv[0] + h0 * e, dv[1] + h1 * e, dv[2]]
    elif tr["current"]:
        dv = [dv[0] + H[0] * e, dv[1] + H[1] * e, dv[2]]

    # the plan's command, for the instant it lands
    go = _all(ca, shaped, no(resting))
    if queued:             # it lands at (k + d) T; the plan's commands switch at the ends
        tl = ca.if_else(go, T, 0.0)
        zl = plan.advance(z, zu, T)
        for v in pq:
            zl = plan.advance(zl, v, T)
    else:
        tl = ca.if_else(go, tau if tr["told_tau"] else tr["assumed"], 0.0)
        zl = plan.advance(z, zu, tau if tr["told_tau"] else tr["assumed"])
    F = (plan.gain(m, T - tau + tr["hold_mid"], tr["shaping"]) if tr["told_tau"]
         else plan.gain(m, T, tr["shaping"]))
    u_p = m["uss"] - F[0] * (zl[0] - m["x1ss"]) - F[1] * zl[1]
    u_p = ca.if_else(go, ca.if_else(_finite(ca, u_p), _clamp(ca, u_p, k.u_min, k.u_max), m["uss"]),
                     m["uss"])
    s0, s1, sq = dv
    if queued:             # the state at (k + d - 1) T: x^(k+1), then on with the buffer's
        s0 = Phi[0] * dv[0] + Phi[1] * dv[1] + Gam[0] * dv[2] + H[0] * e
        s1 = Phi[2] * dv[0] + Phi[3] * dv[1] + Gam[1] * dv[2] + H[1] * e
        for j in range(nb - 2):
            dq = q[j] - pq[j]
            s0, s1 = (Phi[0] * s0 + Phi[1] * s1 + Gam[0] * dq,
                      Phi[2] * s0 + Phi[3] * s1 + Gam[1] * dq)
        sq = q[nb - 2] - pq[nb - 2]
    u_raw = u_p - L[0] * s0 - L[1] * s1 - L[2] * sq + w
    u_cmd = _clamp(ca, u_raw, k.u_min, k.u_max)
    clamped = ca.logic_or(clamped, u_cmd != u_raw)

    # integral action with anti-windup
    inc = ca.if_else(measured, -L[3] * (m["c1"] * s0 + e if nb > 1 else y - yp), 0.0)
    inc = ca.if_else(_any(ca, _all(ca, u_raw > k.u_max, inc > 0.0), _all(ca, u_raw < k.u_min, inc < 0.0)),
                     0.0, inc)
    w = _clamp(ca, w + inc, -sup.w_max, sup.w_max)

    if tr["current"]:
        D0 = zero2
        nxt = [Phi[0] * dv[0] + Phi[1] * dv[1] + Gam[0] * dv[2],
               Phi[2] * dv[0] + Phi[3] * dv[1] + Gam[1] * dv[2], u_cmd - u_p]
    else:
        nxt = [Phi[0] * dv[0] + Phi[1] * dv[1] + D1[0] * dv[2] + D0[0] * (u_cmd - u_p) + H[0] * e,
               Phi[2] * dv[0] + Phi[3] * dv[1] + D1[1] * dv[2] + D0[1] * (u_cmd - u_p) + H[1] * e,
               u_cmd - u_p + H[2] * e if not queued else q[0] - pq[0]]
    blown = no(_finite(ca, u_cmd + nxt[0] + nxt[1] + nxt[2] + w + z[1] + u_p))

    # the plan has arrived within PLAN_SNAP of the equilibrium: it rests
    gg = m["c1"] * Gam[0]
    arrived = _all(ca, ca.fabs(yp - a) <= k.snap, ca.fabs(m["c1"] * T * z[1]) <= k.snap,
                   ca.fabs(gg * (u_p - m["uss"])) <= k.snap, ca.fabs(gg * (zu - m["uss"])) <= k.snap,
                   *(ca.fabs(gg * (v - m["uss"])) <= k.snap for v in pq),
                   *(ca.fabs(m["c1"] * (v - m["x1ss"])) <= k.snap for v in (pa + z[:1] if held else [])))
    z = _select(ca, arrived, [m["x1ss"], 0.0], z)
    u_p = ca.if_else(arrived, m["uss"], u_p)
    zu = ca.if_else(arrived, u_p, zu)
    pq = [ca.if_else(arrived, u_p, v) for v in pq]
    pa = [ca.if_else(arrived, m["x1ss"], v) for v in pa]
    new = dict(s)
    planned = [("plan_rest", [ca.if_else(arrived, 1.0, 0.0)]), ("plan", z), ("plan_held", [zu]),
               ("plan_u", [pq[0] if queued else u_p]), ("plan_tau", [tl])]
    if queued:             # the buffer moves on a sample: the oldest is due next
        planned.append(("plan_queue", pq[1:] + [u_p]))
        new["queue"] = q[1:] + [u_cmd]
    if held:               # the predictions one sample on: the newest is dv's (and z's)
        planned.append(("plan_ahead", pa[1:] + [z[0]]))
        new["ahead"] = ah[1:] + [dv[0]]
    for name, v in planned:
        new[name] = _select(ca, resting, s[name], v)
    new.update(dev=nxt, w=[w], la=[L[3]], rejects=[rejects], envelope=[envelope], alpha=[a],
               x1ss=[m["x1ss"]], uss=[m["uss"]], g0=list(D0), u_held=[ul],
               u_last=[q[0] if queued else u_cmd],
               uncertified=[s["uncertified"][0] + ca.if_else(uncertified, 1.0, 0.0)])
    if tr["current"] and not tr["told_prev"]:
        new["tau_last"] = [tau]

    status = (ca.if_else(clamped, int(Status.CLAMPED), 0)
              + ca.if_else(no(measured), int(Status.PREDICTED), 0)
              + ca.if_else(rejected, int(Status.REJECTED), 0)
              + ca.if_else(uncertified, int(Status.UNCERTIFIED), 0))
    error = ca.if_else(bad_flags, int(Status.E_FLAGS), ca.if_else(
        nonfinite, int(Status.E_NONFINITE), ca.if_else(
            bad_tau, int(Status.E_TAU), ca.if_else(blown, int(Status.E_NONFINITE), 0))))
    failed = error != 0
    return (ca.if_else(failed, math.nan, u_cmd), ca.if_else(failed, state, _flat(ca, new, k.fields)),
            ca.if_else(failed, error, status))


def step_functions(ex, gains) -> dict:
    """{``init``, ``step_<d>``, ``step_<d>_ex``: casadi.Function} of every design with a step."""
    ca = ex.ca
    k = _Consts(ex)
    out = {"init": _init(ex, k)}
    n = k.size
    for d in gains.values():
        d = d.design
        if not d.has_step:
            continue
        state, y, r = ca.SX.sym("state", n), ca.SX.sym("y"), ca.SX.sym("r")
        told = [ca.SX.sym(t) for t in d.step_args]
        flags = ca.SX.sym("flags")
        tau = told[0] if told else ca.SX(0.0)
        ins, names = [state, y, r, *told], ["state", "y", "r", *d.step_args]
        outs = _step(ex, k, d, gains, state, y, r, tau, flags)
        onames = ["u", "state_next", "status"]
        out[f"step_{d.name}_ex"] = ca.Function(f"step_{d.name}_ex", [*ins, flags], list(outs),
                                               [*names, "flags"], onames)
        out[f"step_{d.name}"] = ca.Function(
            f"step_{d.name}", ins, list(_step(ex, k, d, gains, state, y, r, tau, ca.SX(0.0))),
            names, onames)
    return out
