"""Certificates kept by content.

The answer at one alpha (``AlphaResult``) is a function of the generated C (the bytes of its
source, header and model card: C generated from other tables under the same content key is
another C), the model the loop is built from, the precision it runs in, the design, alpha,
the delay range, the search options, the code that certifies (every ncsgs module
``certify`` reaches, found by ``provenance``) and the versions of the numerical libraries
under it.  ``answers`` (in ``certificate``) computes each once into
``$NCSGS_CACHE/certificates/<key>.json`` and reads it back after: a report, a ``verify`` and
a ``certify`` of the same C share their solves, and a change of any input is a new key
(nothing is invalidated by hand).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from dataclasses import asdict
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from ncsgs.paths import cache_dir
from ncsgs.provenance import digest

#: the libraries a certificate's numbers come from (a new version is a new key)
NUMERICS = ("numpy", "scipy", "cvxpy", "clarabel", "scs", "mpmath")


@lru_cache(maxsize=None)
def _code() -> str:
    versions = {}
    for name in NUMERICS:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return digest(["ncsgs.certify.certificate"], data=json.dumps(versions, sort_keys=True).encode())


def c_key(source_dir, plant: str) -> str:
    """A hash of the controller's generated C in ``source_dir`` (what the certified loop runs)."""
    h = hashlib.sha256()
    for suffix in (".c", ".h", "_model.json"):
        path = Path(source_dir) / f"ncsgs_{plant}{suffix}"
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def key(model, c_key: str, real: str, design: str, a: float, tau_range, opts) -> str:
    """The content key of one alpha's certificate (``c_key``: ``c_key()`` of the C;
    ``opts``: a dataclass of the search's options)."""
    data = json.dumps({"code": _code(), "model": model.description(), "c": c_key, "real": real,
                       "design": design, "alpha": float(a),
                       "tau": [float(v) for v in tau_range], "options": asdict(opts)},
                      sort_keys=True)
    return digest([], data=data.encode())[:32]


def _path(k: str):
    return cache_dir() / "certificates" / f"{k}.json"


def load(k: str) -> dict | None:
    """The stored answer of key ``k`` (``AlphaResult.to_dict``; None if none or unreadable)."""
    try:
        return json.loads(_path(k).read_text())
    except (OSError, ValueError):
        return None


def save(k: str, answer: dict) -> None:
    """Store ``answer`` under ``k`` (atomically: concurrent writers never leave half a file)."""
    path = _path(k)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(answer, fh)
        os.replace(tmp, path)
    except OSError:
        pass                                   # a read-only cache: computed again next time
