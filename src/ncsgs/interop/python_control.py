"""python-control models of a plant and its designs (``pip install ncsgs[control]``).

Every function returns a ``control.StateSpace``, so that step responses, Bode plots
and margins come from python-control:

* ``plant(model, alpha)``: the continuous linearisation (2.35) at alpha, y = c1 x1;
* ``discrete(model, alpha, tau=None)``: (Phi, Gamma) with dt = T, or, with ``tau``,
  the delayed-input model of [x, u(k-1)] with Gd0(alpha, tau), Gd1(alpha, tau) (4.13);
* ``closed_loop(model, design, alpha, tau=None)``: the loop the generated C runs at a
  frozen alpha (and a frozen delay), the 7 states of ``certify.loops``
  [x1, x2, u_h, x1^, x2^, u^p, x_a], input a step of the reference about alpha (it
  enters the integral of the error), output y - alpha, dt = T.  Its poles are the
  designed ones (feedback and observer) for the pole-placement designs.

All are deviations about the operating point of alpha.
"""

from __future__ import annotations

import numpy as np

from ncsgs.certify.loops import PredictionLoop
from ncsgs.codegen.cache import library_for
from ncsgs.errors import NcsgsValueError
from ncsgs.symbolic import designs as registry


def _control():
    try:
        import control
    except ImportError:
        raise NcsgsValueError("ncsgs.interop needs python-control: pip install ncsgs[control]") \
            from None
    return control


def plant(model, alpha):
    """The continuous linearisation at ``alpha``.

    Parameters
    ----------
    model : Model
    alpha : float

    Returns
    -------
    control.StateSpace
        A (2, 2), B (2, 1), C (1, 2): the deviations about the operating point, y = c1 x1.
    """
    ct = _control()
    a1, a2, b2, c1 = (float(v) for v in model.linearisation(alpha))
    return ct.ss([[0.0, 1.0], [-a2, -a1]], [[0.0], [b2]], [[c1, 0.0]], [[0.0]])


def discrete(model, alpha, tau=None):
    """The sampled model at ``alpha``.

    Parameters
    ----------
    model : Model
    alpha : float
    tau : float, optional
        A delay in [0, T]: the delayed-input model instead.

    Returns
    -------
    control.StateSpace
        The ZOH model (2 states), or with ``tau`` the model of [x, u(k-1)] (3 states):
        x+ = Phi x + Gd1 u(k-1) + Gd0 u(k); dt = T.
    """
    ct = _control()
    T = model.spec.T
    c1 = float(model.linearisation(alpha)[3])
    Phi, Gam = model.zoh(alpha)
    if tau is None:
        return ct.ss(Phi, np.reshape(Gam, (2, 1)), [[c1, 0.0]], [[0.0]], T)
    G0, G1 = model.delay_input(alpha, tau)
    A = np.zeros((3, 3))
    A[:2, :2], A[:2, 2] = Phi, G1
    B = np.r_[G0, 1.0].reshape(3, 1)
    return ct.ss(A, B, [[c1, 0.0, 0.0]], [[0.0]], T)


def closed_loop(model, design, alpha, tau=None, library=None):
    """The closed loop of ``design`` as its generated C runs it at ``alpha`` (and ``tau``).

    Parameters
    ----------
    model : Model
    design : Design or str
    alpha : float
    tau : float, optional
        The delay of every command (required by the designs told it; NDC: any, buffered).
    library : Library, optional
        The generated C whose gains close the loop (default: the C generated for ``model``).

    Returns
    -------
    control.StateSpace
        7 states (7 + d - 1 behind an NDC buffer of d samples: ``model.spec.delay_max``),
        input the reference step about alpha, output y - alpha, dt = T.
    """
    ct = _control()
    design = registry.get(design)
    if not design.has_step:
        raise NcsgsValueError("closed_loop is the sampled loop: choose a discrete design")
    if tau is None:
        if design.depends_on_tau:
            raise NcsgsValueError(f"closed_loop({design.name!r}): tau is required")
        tau = 0.0
    if library is None:
        library = library_for(model)
    loop = PredictionLoop(model, library, design.resolved(model.spec))
    A = loop.matrix(alpha, tau)
    c1 = float(model.linearisation(alpha)[3])
    B = np.zeros((loop.n_state, 1))
    B[6, 0] = -1.0                       # x_a+ = x_a + c1 x1 - (r - alpha)
    C = np.zeros((1, loop.n_state))
    C[0, 0] = c1
    return ct.ss(A, B, C, [[0.0]], model.spec.T)
