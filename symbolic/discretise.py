"""ZOH and fractional-delay discretisation of the special second-order class.

For A = [[0, 1], [-a2, -a1]], B = [0, b2]^T, with lambda = a1/2 and
psi^2 = q = lambda^2 - a2, the thesis writes (3.5)-(3.9) with
cosh(psi t) and sinh(psi t)/psi.  Those are entire functions of q, so we use
them as such:

    C(q, t) = cosh(sqrt(q) t)            (= cos(sqrt(-q) t) for q < 0, 1 at q = 0)
    S(q, t) = sinh(sqrt(q) t) / sqrt(q)  (= sin(sqrt(-q) t)/sqrt(-q), t at q = 0)
    I(t)    = int_0^t e^{-lambda s} S(q, s) ds = (1 - Phi11(t)) / a2

which gives one formula valid for psi real, imaginary and zero.  I(t) is
evaluated by a series where the closed form would cancel (small a2 t^2,
in particular t -> 0 for tau -> 0 or tau -> T).

    Phi(t)   = e^{-lambda t} [[C + lambda S, S], [-a2 S, C - lambda S]]     (3.8)
    Gamma(t) = b2 [I(t), e^{-lambda t} S]                                 (3.9)
    Gd0(tau) = Gamma(T - tau)                                             (4.11)
    Gd1(tau) = Phi(T - tau) Gamma(tau)                                    (4.12)

Gd1 is written as a product, not as Gamma(T) - Gd0(tau), so that it keeps
full relative accuracy as tau -> 0.
"""

from __future__ import annotations

import sympy as sp

a1, a2, b2, c1 = sp.symbols("a1 a2 b2 c1", real=True)
T, tau, t, z, s = sp.symbols("T tau t z s", real=True)


class cosh_q(sp.Function):
    """C(q, t) = cosh(sqrt(q) t), entire in q."""

    nargs = 2

    @classmethod
    def eval(cls, q, t_):
        if q.is_zero or t_.is_zero:
            return sp.S.One

    def fdiff(self, argindex=2):
        q, t_ = self.args
        if argindex == 2:
            return q * sinh_q(q, t_)
        raise sp.ArgumentIndexError(self, argindex)

    def _eval_rewrite_as_cosh(self, q, t_, **kwargs):
        return sp.cosh(sp.sqrt(q) * t_)


class sinh_q(sp.Function):
    """S(q, t) = sinh(sqrt(q) t) / sqrt(q), entire in q."""

    nargs = 2

    @classmethod
    def eval(cls, q, t_):
        if t_.is_zero:
            return sp.S.Zero
        if q.is_zero:
            return t_

    def fdiff(self, argindex=2):
        q, t_ = self.args
        if argindex == 2:
            return cosh_q(q, t_)
        raise sp.ArgumentIndexError(self, argindex)

    def _eval_rewrite_as_cosh(self, q, t_, **kwargs):
        return sp.sinh(sp.sqrt(q) * t_) / sp.sqrt(q)


class zoh_integral(sp.Function):
    """I(lambda, a2, t) = int_0^t e^{-lambda s} S(lambda^2 - a2, s) ds."""

    nargs = 3

    @classmethod
    def eval(cls, lam, a2_, t_):
        if t_.is_zero:
            return sp.S.Zero

    def fdiff(self, argindex=3):
        lam, a2_, t_ = self.args
        if argindex == 3:
            return sp.exp(-lam * t_) * sinh_q(lam**2 - a2_, t_)
        raise sp.ArgumentIndexError(self, argindex)

    def _eval_rewrite_as_cosh(self, lam, a2_, t_, **kwargs):
        q = lam**2 - a2_
        return (1 - sp.exp(-lam * t_) * (cosh_q(q, t_) + lam * sinh_q(q, t_))
                ).rewrite(sp.cosh) / a2_


lam = a1 / 2
q = lam**2 - a2


def transition(t_=T):
    """Phi(t) = e^{A t} (3.5), as a 2x2 SymPy matrix in a1, a2."""
    E = sp.exp(-lam * t_)
    C, S = cosh_q(q, t_), sinh_q(q, t_)
    return sp.Matrix([[E * (C + lam * S), E * S], [-a2 * E * S, E * (C - lam * S)]])


def input_integral(t_=T):
    """Gamma(t) = int_0^t e^{A s} ds B (3.6), as a 2x1 SymPy matrix."""
    return sp.Matrix([b2 * zoh_integral(lam, a2, t_), b2 * sp.exp(-lam * t_) * sinh_q(q, t_)])


def zoh():
    """(Phi, Gamma) of the ZOH model (3.7)-(3.9) at the sampling period T."""
    return transition(T), input_integral(T)


def delay_input():
    """(Gd0(tau), Gd1(tau)) of the fractional-delay model (4.7), (4.11)-(4.12)."""
    return input_integral(T - tau), transition(T - tau) * input_integral(tau)


def discrete_transfer_function():
    """C (zI - Phi)^{-1} Gamma of (3.10) as (numerator, denominator) in z.

    Written in the entries of Phi and Gamma; the denominator is
    z^2 - tr(Phi) z + det(Phi) = z^2 - 2 e^{-lambda T} C z + e^{-2 lambda T}.
    """
    Phi, Gam = zoh()
    num = c1 * (Gam[0] * z + Phi[0, 1] * Gam[1] - Phi[1, 1] * Gam[0])
    den = z**2 - 2 * sp.exp(-lam * T) * cosh_q(q, T) * z + sp.exp(-2 * lam * T)
    return num, den


def continuous_model():
    """(A, B, C) of the linearisation (2.35) in a1, a2, b2, c1."""
    return (sp.Matrix([[0, 1], [-a2, -a1]]), sp.Matrix([0, b2]), sp.Matrix([[c1, 0]]))
