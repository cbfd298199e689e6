"""Small dense linear algebra shared by the layers (NumPy only).

The symbolic layer's verification and the runtime's NumPy reference backend
both need Ackermann's formula and a characteristic polynomial; they share
these, so neither imports the other.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ControllabilityError

#: reciprocal condition number of the controllability matrix below which
#: Ackermann's formula is refused (the gain would be dominated by rounding)
MIN_RCOND = 1e-13


def acker(A, B, poles):
    """State-feedback gain K placing eig(A - B K) at ``poles`` (single input).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n,) or (n, 1)
    poles : array_like, shape (n,)
        Desired closed-loop eigenvalues (complex ones in conjugate pairs).

    Returns
    -------
    K : ndarray, shape (n,)

    Raises
    ------
    ControllabilityError
        If (A, B) is not controllable (numerically: the controllability
        matrix has a reciprocal condition number below ``MIN_RCOND``).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(-1, 1)
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or len(poles) != n:
        raise ControllabilityError(f"acker: A must be (n, n), B (n,), poles (n,); got "
                                   f"{A.shape}, {B.shape}, {len(poles)}")
    Cm = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(n)])
    rcond = 1.0 / np.linalg.cond(Cm) if np.all(np.isfinite(Cm)) else 0.0
    if not rcond > MIN_RCOND:
        raise ControllabilityError(f"acker: (A, B) is not controllable (rcond of the "
                                   f"controllability matrix {rcond:.1e})")
    coeffs = np.real(np.poly(poles))
    PA = sum(c * np.linalg.matrix_power(A, n - i) for i, c in enumerate(coeffs))
    return np.linalg.solve(Cm.T, np.eye(n)[-1]) @ PA


def charpoly(M):
    """Monic characteristic polynomial coefficients [c1 .. cn] (Faddeev-LeVerrier).

    Unlike ``np.poly(eigvals)`` it stays accurate for repeated eigenvalues
    (beta1 = beta2 puts a double pole in the NDC and time-varying designs).

    Parameters
    ----------
    M : ndarray, shape (n, n)

    Returns
    -------
    c : ndarray, shape (n,)
        det(z I - M) = z^n + c[0] z^(n-1) + ... + c[n-1].
    """
    M = np.asarray(M, float)
    n = M.shape[0]
    Mk, ck, c = np.zeros_like(M), 1.0, []
    for k in range(1, n + 1):
        Mk = M @ Mk + ck * np.eye(n)
        ck = -np.trace(M @ Mk) / k
        c.append(ck)
    return np.array(c)


def expm(M):
    """e^M by scaling and squaring a 24-term Taylor series (small dense M).

    Shares no code with SciPy's Pade approximant, so it can serve as an
    independent reference.

    Parameters
    ----------
    M : ndarray, shape (n, n)

    Returns
    -------
    E : ndarray, shape (n, n)
    """
    M = np.asarray(M, float)
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    s = max(0, int(math.ceil(math.log2(norm))) + 1) if norm > 0.5 else 0
    X = M / 2.0**s
    term, out = np.eye(M.shape[0]), np.eye(M.shape[0])
    for k in range(1, 25):
        term = term @ X / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


def zoh_block(a1, a2, b2, t):
    """Phi(t) (2, 2) and Gamma(t) (2,) of A = [[0, 1], [-a2, -a1]], B = [0, b2]^T by ``expm``.

    The Van Loan block exponential of [[A, B], [0, 0]] t.
    """
    M = np.zeros((3, 3))
    M[0, 1], M[1, 0], M[1, 1], M[1, 2] = 1.0, -a2, -a1, b2
    E = expm(M * t)
    return E[:2, :2], E[:2, 2]
