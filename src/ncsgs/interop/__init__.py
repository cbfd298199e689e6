"""Models and controllers of ncsgs in the tools control engineers use.

* ``ncsgs.interop.python_control`` (also as ``ncsgs.interop.plant``, ``discrete``,
  ``closed_loop``): python-control ``StateSpace`` models (``pip install ncsgs[control]``);
* ``ncsgs.interop.casadi``: the derived model and controllers as CasADi expressions.
"""

from .python_control import closed_loop, discrete, plant

__all__ = ["plant", "discrete", "closed_loop"]
