"""Shared test helpers: paths and C compilation."""

import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "generated"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Wdouble-promotion",
          "-Wshadow", "-Werror"]


def require(tool):
    """The path of ``tool``; fail (not skip) when it is missing: make test installs it."""
    path = shutil.which(tool)
    assert path, f"{tool} not found: run 'make test' (it installs the Debian packages)"
    return path


def cc(*args, compiler="gcc", cwd=None):
    r = subprocess.run([require(compiler), *map(str, args)], capture_output=True, text=True,
                       cwd=cwd)
    assert r.returncode == 0, r.stderr
    return r
