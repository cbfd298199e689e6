"""Compile generated C into a shared library, cached by the sources' hash.

The cache lives outside the source tree: ``$NCSGS_CACHE`` if set, else
``$XDG_CACHE_HOME/ncsgs`` or ``~/.cache/ncsgs``.  The key covers the source
texts, the compiler, its flags and the precision, so a regenerated file or
another compiler never reuses a stale library.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ncsgs.errors import CompileError, CompilerNotFoundError, NcsgsValueError
from ncsgs.paths import cache_dir

DEFAULT_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared")


def find_compiler(cc=None) -> str:
    """The C compiler to use: ``cc``, ``$CC``, or the first of cc, gcc, clang on PATH."""
    for cand in (cc, os.environ.get("CC"), "cc", "gcc", "clang"):
        if cand and shutil.which(cand):
            return shutil.which(cand)
    raise CompilerNotFoundError("no C compiler found: set CC or install gcc or clang "
                                "(Debian: apt-get install gcc)")


def build_shared(sources, real="double", flags=DEFAULT_FLAGS, extra=(), cc=None) -> Path:
    """Compile ``sources`` (paths) into a cached shared library; return its path.

    Raises
    ------
    CompilerNotFoundError
        If no compiler can be found.
    CompileError
        If compilation fails; the compiler's stderr is kept in the message.
    """
    if real not in ("double", "float"):
        raise NcsgsValueError(f"real must be 'double' or 'float', got {real!r}")
    compiler = find_compiler(cc)
    sources = [Path(s) for s in sources]
    cmd_flags = [*flags, f"-DNCSGS_REAL={real}", *extra]
    h = hashlib.sha256()
    h.update(compiler.encode())
    h.update(_compiler_version(compiler).encode())
    h.update("\0".join(cmd_flags).encode())
    for s in sources:
        h.update(s.name.encode())
        h.update(s.read_bytes())
    for hdr in sorted({p for s in sources for p in s.parent.glob("*.h")}):
        h.update(hdr.name.encode())
        h.update(hdr.read_bytes())
    key = h.hexdigest()[:20]
    out_dir = cache_dir()
    out = out_dir / f"{sources[0].stem}-{real}-{key}.so"
    if out.exists():
        return out
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out_dir)
    os.close(fd)
    includes = sorted({f"-I{s.parent}" for s in sources})
    cmd = [compiler, *cmd_flags, *includes, *map(str, sources), "-o", tmp, "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise CompileError(f"compilation failed: {' '.join(cmd)}", proc.stderr)
    os.replace(tmp, out)     # atomic: concurrent builders never see a partial file
    return out


def _compiler_version(compiler) -> str:
    try:
        return subprocess.run([compiler, "--version"], capture_output=True, text=True,
                              timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""
