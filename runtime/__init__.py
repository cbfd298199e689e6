"""Runtime: compile and load the generated C (ctypes), and a NumPy reference backend.

Imports NumPy only: never SymPy or CasADi.  What it knows of a generated
library comes from the library's model card.
"""

from ncsgs.errors import (AlphaRangeError, ClampedWarning, CompileError, CompilerNotFoundError,
                          NcsgsStatusError, NonFiniteError, NullPointerError, TauRangeError)

from .capi import Controller, DesignInfo, Library, generated_dir, load_card
from .reference import ReferenceLibrary

__all__ = ["Library", "ReferenceLibrary", "Controller", "DesignInfo", "generated_dir",
           "load_card", "NcsgsStatusError", "NonFiniteError", "TauRangeError", "AlphaRangeError",
           "NullPointerError", "ClampedWarning", "CompileError", "CompilerNotFoundError"]
