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


def generated_for(model, files: dict | None = None) -> Path:
    """The folder of the generated C for ``model`` (see the module docstring).

    The text does not depend on the precision (``-DNCSGS_REAL`` picks it when
    compiling), so one folder serves double and float builds.

    Parameters
    ----------
    model : Model
    files : dict, optional
        ``generate(model)``'s text when the caller has it (it is not made twice).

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
        write(files if files is not None else generate(model), tmp)
        try:
            os.replace(tmp, out)               # atomic: concurrent generators never clash
        except OSError:
            pass                               # another process won the race: same content
    return out


def library_for(model, real: str = "double", files: dict | None = None):
    """The runtime ``Library`` of the C generated for ``model`` (``generated_for``).

    Parameters
    ----------
    model : Model
    real : {'double', 'float'}
        The precision it is compiled in.
    files : dict, optional
        ``generate(model)``'s text, if the caller has it.

    Returns
    -------
    Library
    """
    return Library(model.plant.name, source_dir=generated_for(model, files), real=real)


def differences(card: dict, model) -> list:
    """What the C of ``card`` (a model card) was generated for that ``model`` is not:
    ["m_k: 0.0086 here, 0.0084 in the C", ...] (empty when they agree; the generator's
    code may differ, the plant and the design may not).

    Parameters
    ----------
    card : dict
        A model card (``Library.card``).
    model : Model

    Returns
    -------
    list of str
    """
    def close(a, b):
        return abs(float(a) - float(b)) <= 1e-12 * max(abs(float(a)), abs(float(b)), 1e-300)

    out = []
    if card.get("plant") != model.plant.name:
        return [f"plant: {model.plant.name} here, {card.get('plant')} in the C"]
    theirs = {p["name"]: p["value"] for p in card.get("parameters", [])}
    for p in model.plant.parameters:
        if p.name not in theirs:
            out.append(f"{p.name}: {p.value} here, not in the C")
        elif not close(p.value, theirs[p.name]):
            out.append(f"{p.name}: {p.value} here, {theirs[p.name]} in the C")
    for name in ("f", "h"):
        if card.get(name) != str(getattr(model.plant, name)):
            out.append(f"{name}: {getattr(model.plant, name)} here, {card.get(name)} in the C")
    for name in ("alpha_range", "u_range"):
        mine = [float(v) for v in getattr(model.plant, name)]
        if len(mine) != len(card.get(name, ())) or not all(map(close, mine, card[name])):
            out.append(f"{name}: {mine} here, {card.get(name)} in the C")
    mine, theirs = model.spec.as_dict(), card.get("design", {})
    for k in [*mine, *(k for k in theirs if k not in mine)]:
        v, c = mine.get(k), theirs.get(k)
        if (c != v) if isinstance(v, str) or v is None or c is None else not close(v, c):
            out.append(f"{k}: {v} here, {c} in the C")
    return out
