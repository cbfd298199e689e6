"""Models and controllers of ncsgs in the tools control engineers use.

* ``ncsgs.interop.python_control`` (also as ``ncsgs.interop.plant``, ``discrete``,
  ``closed_loop``): python-control ``StateSpace`` models (``pip install ncsgs[control]``);
* ``ncsgs.interop.casadi``: the derived model and every controller as ``casadi.Function``
  (``functions``; their C through CasADi's own generator: ``generate_c``, ``casadi_check``).
"""

from .python_control import closed_loop, discrete, plant

__all__ = ["plant", "discrete", "closed_loop"]
