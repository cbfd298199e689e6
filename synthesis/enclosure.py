"""Rigorous enclosures of the delay-dependent matrices over an interval of tau.

``delay_parallelogram`` encloses the curve Gd0(tau), tau in [ta, tb], in a
thin parallelogram (4 vertices) aligned with the curve; the loop matrices are
affine in Gd0 (Gd1 = Gamma - Gd0), so their values at the vertices span a
polytope that contains the loop over the whole interval.

With t = T - tau, Gd0 = Gamma(t) = int_0^t e^{A s} ds B.  About the centre
t_c, for |d| <= h (d = t - t_c):

    Gamma(t_c + d) = Gamma(t_c) + e^{A t_c} (d B + d^2/2 A B + R(d)),
    |R(d)| <= |A|^2 |B| |d|^3 e^{|A| |d|} / 6          (Taylor, any A)

in a scaled norm (x2 divided by sqrt|a2|, so that |A| is the plant's
frequency, not the metres-to-seconds mix of its entries).  The centre
quantities are computed in mpmath at 40 digits, the bounds rounded outward.

``delay_pair`` encloses the pair (Gd0 of a plant, Gd0 of a model) at one delay as one
curve in R^4 (a plant of a parameter box against the nominal C's own split): a rectangle
in the plane of its first two Taylor terms and a bound on what leaves it.

``centred`` encloses a smooth gain L(tau) over the interval in the centred
(mean-value) form L(tau_c) + L'([ta, tb]) [-h, h], with L' from forward-mode
differentiation in interval arithmetic (``Dual`` over mpmath.iv): the naive
interval evaluation of a gain through adj(Tc)/det(Tc) overestimates its
variation a hundredfold; the centred form only to second order in h
(measured on the thesis's time-varying gain: 4x at cells of 0.9T/64, 1.25x at
0.9T/512).
"""

from __future__ import annotations

import mpmath
import numpy as np

DIGITS = 40
#: relative widening of every enclosure, above float64 rounding of its vertices
FLOAT_MARGIN = 1e-13


def _mp(x):
    return mpmath.mpf(float(x))


def _block_expm(a1, a2, b2, t):
    """(e^{A t}, Gamma(t)) in mpmath: Van Loan's block exponential at DIGITS digits."""
    M = mpmath.matrix([[0, 1, 0], [-_mp(a2), -_mp(a1), _mp(b2)], [0, 0, 0]])
    E = mpmath.expm(M * t)
    return E[0:2, 0:2], E[0:2, 2]


def _remainder(a1, a2, A, B, E, h, order):
    """Bound on |e^{A t_c} R| with |R| <= |A|^2 |B| h^order e^{|A| h} / order! (the order-2
    remainder of e^{A t} B, the order-3 one of Gamma(t)).

    Computed in the scaled norm |(x1, x2 / w)| with w = sqrt(max(|a2|, a1^2, 1)),
    in which |A| is the plant's frequency, then brought back to the 2-norm.
    """
    bound, w = _scaled_remainder(a1, a2, A, B, E, h, order)
    return bound * mpmath.sqrt(1 + w * w)        # |x|_2 <= |Si|_F |S x|_2 (Frobenius >= 2-norm)


def _scaled_remainder(a1, a2, A, B, E, h, order, power=2):
    """(b, w): ``_remainder``'s bound b in the scaled norm |(x1, x2 / w)|, so that the
    remainder's components are at most b and w b; with |A|^power for |A|^2 (Gamma's
    remainder of order K + 1 has |A|^K)."""
    w = mpmath.sqrt(max(abs(_mp(a2)), _mp(a1) ** 2, mpmath.mpf(1)))
    S, Si = mpmath.diag([1, 1 / w]), mpmath.diag([1, w])
    nA = mpmath.mnorm(S * A * Si, 'f')
    nB = mpmath.norm(S * B)
    nE = mpmath.mnorm(S * E * Si, 'f')
    return nE * nA ** power * nB * h ** order * mpmath.exp(nA * h) / mpmath.factorial(order), w


def delay_parallelogram(a1, a2, b2, T, ta, tb):
    """Vertices (4, 2) of a parallelogram containing {Gd0(tau) : ta <= tau <= tb}.

    Parameters
    ----------
    a1, a2, b2 : float
        The linearisation at the frozen alpha.
    T : float
        Sampling period.
    ta, tb : float
        The interval of tau, 0 <= ta <= tb <= T.

    Returns
    -------
    V : ndarray, shape (4, 2)
        Float64 vertices; every Gd0(tau) of the interval is a convex combination.
    """
    with mpmath.workdps(DIGITS):
        h, (g, (v1, v2), (b, w)) = _taylor(a1, a2, b2, T, ta, tb)
        pad = b * mpmath.sqrt(1 + w * w) + FLOAT_MARGIN * mpmath.norm(g)
        return _parallelogram(g, v1, v2, h, pad, pad)


def _taylor(a1, a2, b2, T, ta, tb, terms=2):
    """(h, (g, (v1 .. vK), (b, w))): Gamma(t_c + s) = g + s v1 + ... + s^K vK + R, |s| <= h,
    K = ``terms``, with |R_1| <= b and |R_2| <= w b (``_scaled_remainder``), t = T - tau
    centred on the interval (mpmath, at the caller's precision)."""
    T_, ta_, tb_ = _mp(T), _mp(ta), _mp(tb)
    tc = T_ - (ta_ + tb_) / 2                 # centre of t = T - tau
    h = (tb_ - ta_) / 2
    E, g = _block_expm(a1, a2, b2, tc)
    A = mpmath.matrix([[0, 1], [-_mp(a2), -_mp(a1)]])
    B = mpmath.matrix([0, _mp(b2)])
    vs, AkB = [], B                            # v_k = e^{A t_c} A^(k-1) B / k!
    for k in range(1, terms + 1):
        vs.append(E * AkB / mpmath.factorial(k))
        AkB = A * AkB
    return h, (g, vs, _scaled_remainder(a1, a2, A, B, E, h, order=terms + 1, power=terms))


def _curve_frame(v1, v2, h, planar=False):
    """The curve g + s v1 + s^2 v2 (|s| <= h) in the frame (d, n) of its plane: d along the
    tangent v1, n across it (``planar``: d turned by 90 degrees, in R^2; otherwise v2's part
    across d, which spans the curve's plane in any dimension).  Returns
    (d, n, (s_lo, s_hi), (e_lo, e_hi)): the curve lies in g + [s_lo, s_hi] d + [e_lo, e_hi] n."""
    n1 = mpmath.norm(v1)
    d = v1 / n1 if n1 > 0 else mpmath.matrix([1] + [0] * (len(v1) - 1))
    v2d = (v2.T * d)[0]
    if planar:
        n = mpmath.matrix([-d[1], d[0]])
    else:
        across = v2 - v2d * d
        na = mpmath.norm(across)
        n = across / na if na > 0 else across
    v1d, v2n = n1, (v2.T * n)[0]
    s_vals = [sgn * h * v1d + h * h * v2d for sgn in (-1, 1)]
    if v2d != 0:                               # the quadratic's vertex, if inside
        dv = -v1d / (2 * v2d)
        if abs(dv) <= h:
            s_vals.append(dv * v1d + dv * dv * v2d)
    return d, n, (min(s_vals), max(s_vals)), (min(0, h * h * v2n), max(0, h * h * v2n))


def _parallelogram(g, v1, v2, h, pad_along, pad_across):
    """Vertices (4, 2) of a parallelogram containing g + s v1 + s^2 v2 (|s| <= h) widened by
    ``pad_along`` along the tangent v1 and ``pad_across`` across it."""
    d, n, (s_lo, s_hi), (e_lo, e_hi) = _curve_frame(v1, v2, h, planar=True)
    s_lo, s_hi = s_lo - pad_along, s_hi + pad_along
    e_lo, e_hi = e_lo - pad_across, e_hi + pad_across
    V = [g + s * d + e * n for s in (s_lo, s_hi) for e in (e_lo, e_hi)]
    return np.array([[float(v[0]), float(v[1])] for v in V])


#: Taylor terms of the pair's expansion (``delay_pair``): its remainder's order is one more
PAIR_TERMS = 4


def delay_pair(plant, model, T, ta, tb):
    """The pair (Gd0_p(tau), Gd0_m(tau)) of a plant's split and a model's at one delay,
    tau in [ta, tb] (the nominal C's, around a plant of a box: ``certify.box``).

    The pair is one curve in R^4 (so the two stay correlated: 4 vertex pairs, where an
    enclosure of each would pair 16).  Its Taylor expansion to ``PAIR_TERMS`` terms is
    enclosed in a rectangle of the plane of its first two (the higher terms' parts in that
    plane widen the rectangle); what leaves the plane (the higher terms' parts across it,
    small for a small box, since the plane is nearly {(x, x)}, and the remainder) is
    returned as a bound per component, for the caller to carry as a margin.

    Parameters
    ----------
    plant, model : (a1, a2, b2)
        The two linearisations.
    T, ta, tb : float
        As ``delay_parallelogram``'s.

    Returns
    -------
    V : ndarray, shape (4, 2, 2)
        V[i] = (Gd0_p, Gd0_m) at vertex i.
    r : ndarray, shape (4,)
        |(Gd0_p, Gd0_m)(tau) - (its point in the rectangle)| <= r, component by component
        (plant x1, x2, model x1, x2).
    """
    with mpmath.workdps(DIGITS):
        h, (gp, vp, (bp, wp)) = _taylor(*plant, T, ta, tb, PAIR_TERMS)
        _, (gm, vm, (bm, wm)) = _taylor(*model, T, ta, tb, PAIR_TERMS)

        def stack(x, y):
            return mpmath.matrix([x[0], x[1], y[0], y[1]])
        g = stack(gp, gm)
        vs = [stack(x, y) for x, y in zip(vp, vm)]
        d, n, (s_lo, s_hi), (e_lo, e_hi) = _curve_frame(vs[0], vs[1], h)
        out = [bp, bp * wp, bm, bm * wm]
        for k, v in enumerate(vs[2:], start=3):
            vd, vn = (v.T * d)[0], (v.T * n)[0]
            hk = h ** k
            s_lo, s_hi = s_lo - abs(vd) * hk, s_hi + abs(vd) * hk
            e_lo, e_hi = e_lo - abs(vn) * hk, e_hi + abs(vn) * hk
            across = v - vd * d - vn * n
            out = [o + abs(c) * hk for o, c in zip(out, across)]
        V = [g + s * d + e * n for s in (s_lo, s_hi) for e in (e_lo, e_hi)]
        fl = FLOAT_MARGIN * mpmath.norm(g)
        return (np.array([[[float(v[0]), float(v[1])], [float(v[2]), float(v[3])]] for v in V]),
                np.array([float(o + fl) for o in out]) * (1 + 1e-12))


# -- smooth gains: the centred form ------------------------------------------------

class Dual:
    """An interval value with an interval derivative (forward mode, mpmath.iv)."""

    __slots__ = ("v", "d")

    def __init__(self, v, d=0):
        self.v = v if isinstance(v, mpmath.iv.mpf) else mpmath.iv.mpf(v)
        self.d = d if isinstance(d, mpmath.iv.mpf) else mpmath.iv.mpf(d)

    @staticmethod
    def _lift(x):
        return x if isinstance(x, Dual) else Dual(x)

    def __add__(self, o):
        o = self._lift(o)
        return Dual(self.v + o.v, self.d + o.d)

    __radd__ = __add__

    def __neg__(self):
        return Dual(-self.v, -self.d)

    def __sub__(self, o):
        return self + (-self._lift(o))

    def __rsub__(self, o):
        return self._lift(o) - self

    def __mul__(self, o):
        o = self._lift(o)
        return Dual(self.v * o.v, self.d * o.v + self.v * o.d)

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = self._lift(o)
        return Dual(self.v / o.v, (self.d * o.v - self.v * o.d) / (o.v * o.v))

    def __rtruediv__(self, o):
        return self._lift(o) / self

    def __pow__(self, k):
        if not (isinstance(k, int) or float(k).is_integer()):
            raise TypeError("Dual ** k needs an integer k")
        k = int(k)
        if k < 0:
            return Dual(1) / (self ** -k)
        out = Dual(1)
        for _ in range(k):
            out = out * self
        return out


def centred(f, centre, ranged, h):
    """Enclosures [lo, hi] of f(tau) over |tau - tau_c| <= h in the centred form.

    ``f`` maps a list of ``Dual`` to a list of ``Dual``; ``centre`` are its
    arguments at tau_c (point values), ``ranged`` its arguments over the
    interval (value and tau-derivative enclosures, correlations kept: pass
    Gd1 as Gamma - Gd0, not as a box of its own).

    Returns
    -------
    lo, hi : ndarray
    """
    with mpmath.workdps(DIGITS):
        iv = mpmath.iv
        iv.dps = DIGITS
        point = f([Dual(iv.mpf(c), 0) for c in centre])
        spread = f(ranged)
        hh = iv.mpf([-float(h), float(h)])
        lo, hi = [], []
        for p, r in zip(point, spread):
            enc = p.v + r.d * hh
            a, b = float(mpmath.mpf(enc.a)), float(mpmath.mpf(enc.b))
            lo.append(a - FLOAT_MARGIN * abs(a))
            hi.append(b + FLOAT_MARGIN * abs(b))
        return np.array(lo), np.array(hi)


def delay_slope_box(a1, a2, b2, T, ta, tb):
    """Componentwise [lo, hi] (2, 2) of dGd0/dtau = -e^{A (T - tau)} B over [ta, tb]."""
    with mpmath.workdps(DIGITS):
        T_, ta_, tb_ = _mp(T), _mp(ta), _mp(tb)
        tc = T_ - (ta_ + tb_) / 2
        h = (tb_ - ta_) / 2
        E, _ = _block_expm(a1, a2, b2, tc)
        A = mpmath.matrix([[0, 1], [-_mp(a2), -_mp(a1)]])
        B = mpmath.matrix([0, _mp(b2)])
        v1, v2 = E * B, E * (A * B)
        r = _remainder(a1, a2, A, B, E, h, order=2) + FLOAT_MARGIN * mpmath.norm(v1)
        out = []
        for i in range(2):
            lo = -v1[i] - h * abs(v2[i]) - r
            hi = -v1[i] + h * abs(v2[i]) + r
            out.append((float(lo), float(hi)))
        return np.array(out)
