"""Where ncsgs keeps what it builds: the cache outside the source tree."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """``$NCSGS_CACHE`` if set, else ``$XDG_CACHE_HOME/ncsgs`` or ``~/.cache/ncsgs``.

    Compiled libraries, generated C of other designs and synthesis tables live under it,
    each keyed by the content it was made from.
    """
    root = os.environ.get("NCSGS_CACHE")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) / "ncsgs" if xdg else Path.home() / ".cache" / "ncsgs"
