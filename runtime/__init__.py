"""Runtime: compile and load the generated C (ctypes), and a NumPy reference backend.

Imports NumPy only: never SymPy or CasADi.
"""

from .capi import Controller, Library, generated_dir
from .errors import (AlphaRangeError, ClampedWarning, NcsgsStatusError, NonFiniteError,
                     NullPointerError, TauRangeError)
from .reference import ReferenceLibrary

__all__ = ["Library", "ReferenceLibrary", "Controller", "generated_dir", "NcsgsStatusError",
           "NonFiniteError", "TauRangeError", "AlphaRangeError", "NullPointerError",
           "ClampedWarning"]
