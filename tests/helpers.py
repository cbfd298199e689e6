"""Shared test helpers: paths and C compilation."""

import functools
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


def casadi_twin(lib, fns, y0, r0):
    """A C state initialised at (y0, r0), checked equal to CasADi's ``init`` (1e-15)."""
    import casadi as ca
    import numpy as np
    c = lib.new_state()
    lib.init(c, y0, r0)
    np.testing.assert_allclose(np.asarray(ca.DM(fns["init"](y0, r0)[0]).full()).ravel(),
                               lib.state_values(c), rtol=1e-15)
    return c


def casadi_step_matches(lib, fns, design, c, y, r, told, flags):
    """One step of ``design`` in the C (``c`` in place) and in CasADi's ``step_<d>_ex`` from the
    same state: the same status, u and state to 1e-12.  Returns the C's u."""
    import casadi as ca
    import numpy as np
    before = lib.state_values(c)
    st, u = lib.stepper(lib.design(design))(c, y, r, tuple(told), int(flags))
    uc, sc, stc = fns[f"step_{design}_ex"](before, y, r, *told, int(flags))
    assert int(ca.DM(stc)) == st
    assert abs(float(uc) - u) <= 1e-12 * abs(u) + 1e-13
    np.testing.assert_allclose(np.asarray(ca.DM(sc).full()).ravel(), lib.state_values(c),
                               rtol=1e-12, atol=1e-13)
    return u


@functools.lru_cache(maxsize=None)
def delayed_c(d):
    """(d, model, the CE152's C generated for delay_max = d T) from the content-keyed cache."""
    from ncsgs.codegen.cache import generated_for
    from ncsgs.runtime import Library
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    from ncsgs.symbolic.spec import DesignSpec
    model = Model(ce152(), DesignSpec(delay_max=d * 0.01))
    return d, model, Library("ce152", source_dir=generated_for(model))
