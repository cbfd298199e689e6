"""ncsgs: gain-scheduled networked control, from symbolic derivation to generated C.

Layers (docs/architecture.md): ``ncsgs.symbolic`` derives and verifies,
``ncsgs.codegen`` emits C into ``ncsgs.generated``, ``ncsgs.runtime`` compiles
and loads it with ctypes, ``ncsgs.simulation`` closes the loop over a network.
"""

__version__ = "0.1.0"
