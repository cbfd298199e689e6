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


class Ran:
    """What a command printed and returned (``returncode``, ``stdout``, ``stderr``), as
    ``subprocess.CompletedProcess`` has them."""

    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def ncsgs(*args, cwd=None):
    """``ncsgs ARGS`` in this process (the same ``main`` the console script calls, without a
    second of interpreter start-up each time); argparse's exits become return codes."""
    import contextlib
    import io
    import os

    from ncsgs.cli import main
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    finally:
        os.chdir(here)
    return Ran(code, out.getvalue(), err.getvalue())
