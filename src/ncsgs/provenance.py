"""Content keys: a hash of the code an output depends on, found by reading the imports.

``closure(modules)`` follows every ``import`` of the ncsgs modules given (module level or
inside a function: all of them, read from the source with ``ast``, never executed) to the
set of ncsgs modules they reach; ``digest`` hashes their source.  A key computed this way
changes with any module the output depends on, and with no other: nothing is listed by hand.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from functools import lru_cache
from pathlib import Path

ROOT_PACKAGE = "ncsgs"


@lru_cache(maxsize=None)
def _source(module: str) -> Path | None:
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def imported(module: str) -> set:
    """The ncsgs modules ``module`` imports (its own source only)."""
    path = _source(module)
    if path is None:
        return set()
    tree = ast.parse(path.read_text(), str(path))
    package = module if _is_package(path) else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] == ROOT_PACKAGE and _source(name) is not None:
                out.add(name)
    return out


def closure(modules) -> list:
    """Every ncsgs module reachable from ``modules`` through imports (sorted), packages
    included (their ``__init__`` runs on import)."""
    seen, todo = set(), list(modules)
    while todo:
        m = todo.pop()
        if m in seen or _source(m) is None:
            continue
        seen.add(m)
        parts = m.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        todo += sorted(imported(m))
    return sorted(seen)


def digest(modules, files=(), data=b"") -> str:
    """A hex digest of ``data``, the sources of ``closure(modules)`` and ``files``."""
    h = hashlib.sha256(data)
    for m in closure(modules):
        h.update(m.encode() + b"\0" + _source(m).read_bytes() + b"\0")
    for f in sorted(Path(p) for p in files):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
