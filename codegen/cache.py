"""Generated C for any plant and design, in a content-keyed cache.

Commands that run generated C (simulate, certify, report, ...) take the same
design options as ``generate``; ``generated_for(model)`` returns the folder of
the matching C: the installed ``ncsgs.generated`` when the model is the one
shipped, otherwise a folder under ``$NCSGS_CACHE/generated`` keyed by a hash
of everything the text depends on (plant, design, generator version and
templates), generated once.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ncsgs.paths import cache_dir
from ncsgs.errors import MissingGeneratedError
from ncsgs.runtime import Library
from ncsgs.runtime.capi import generated_dir, load_card

from .generate import generate, source_key, write


def generated_for(model) -> Path:
    """The folder of the generated C for ``model`` (see the module docstring).

    The text does not depend on the precision (``-DNCSGS_REAL`` picks it when
    compiling), so one folder serves double and float builds.

    Parameters
    ----------
    model : Model

    Returns
    -------
    Path
        The installed ``ncsgs.generated`` if its content key is ``model``'s, else a folder of
        the cache (generated there once).
    """
    key = source_key(model)
    shipped = generated_dir()
    try:
        if load_card(shipped, model.plant.name).get("source_key") == key:
            return shipped
    except MissingGeneratedError:
        pass
    out = cache_dir() / "generated" / key
    if not (out / f"ncsgs_{model.plant.name}_model.json").exists():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent))
        write(generate(model), tmp)
        try:
            os.replace(tmp, out)               # atomic: concurrent generators never clash
        except OSError:
            pass                               # another process won the race: same content
    return out


def library_for(model, real: str = "double"):
    """The runtime ``Library`` of the C generated for ``model`` (``generated_for``).

    Parameters
    ----------
    model : Model
    real : {'double', 'float'}
        The precision it is compiled in.

    Returns
    -------
    Library
    """
    return Library(model.plant.name, source_dir=generated_for(model), real=real)
