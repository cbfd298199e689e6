"""The command line: exit codes, one-line errors, outputs."""

import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT, ncsgs as run

from ncsgs.cli import main


NCSGS = Path(sys.executable).with_name("ncsgs")     # the installed console script


def test_the_console_script_runs_and_fails_in_one_line():
    """The installed ``ncsgs``: its version, and a bad argument is one line, exit 2, no
    traceback (the other tests call the same ``main`` in process)."""
    r = subprocess.run([str(NCSGS), "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("ncsgs ")
    r = subprocess.run([str(NCSGS), "verify", "--plant", "nope"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "unknown plant 'nope'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_verify_thesis_without_certificates():
    """The formula checks and the thesis's numbers: every DISAGREES row has its erratum."""
    r = run("verify", "--thesis", "--no-certify")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert "0 failed" in r.stdout and "DISAGREES  (ERRATA 4.12)" in r.stdout
    assert "each explained by its ERRATA.md entry" in r.stdout


@pytest.mark.xdist_group("certificates")     # shares its certificates (certify/store.py)
@pytest.mark.slow
def test_verify_thesis_exits_zero():
    r = run("verify", "--thesis")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    assert "0 failed" in r.stdout and "Gd1(alpha, tau)" in r.stdout
    assert "DISAGREES  (ERRATA 4.12)" in r.stdout


def test_bad_arguments_one_line_nonzero():
    for args, msg in ((["verify", "--plant", "nope"], "unknown plant 'nope'"),
                      (["verify", "--overshoot", "2"], "overshoot must be in (0, 1)"),
                      (["verify", "--T", "abc"], "invalid float value"),
                      (["derive", "--design", "/nonexistent.toml"], "cannot read design file")):
        r = run(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "Traceback" not in r.stderr


def test_design_files_are_strict(tmp_path):
    """Numbers only, one place for each key, UTF-8: anything else is one line and exit 2."""
    cases = {"T = \"0.01\"\n": "T must be a real number, got '0.01'",
             "T = true\n": "T must be a real number, got True",
             "T = 0.01\n[design]\nT = 0.02\n": "T given twice",
             "[design]\nT = 0.01\n[other]\nx = 1\n": "other outside it",
             "beta9 = 3\n": "unknown design parameter(s): beta9",
             "T = { value = 1 }\n": "T must be a value"}
    for i, (text, msg) in enumerate(cases.items()):
        path = tmp_path / f"d{i}.toml"
        path.write_text(text)
        r = run("derive", "--design", str(path), "--out", str(tmp_path / "o"))
        assert r.returncode == 2 and msg in r.stderr, (text, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and str(path) in r.stderr, r.stderr
    path = tmp_path / "latin1.toml"
    path.write_bytes("T = 0.01 # \xe9t\xe9\n".encode("latin-1"))
    r = run("derive", "--design", str(path))
    assert r.returncode == 2 and "is not UTF-8 text" in r.stderr and "Traceback" not in r.stderr


def test_derive_writes_markdown(tmp_path, capsys):
    assert main(["derive", "--plant", "pendulum", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "derivation_pendulum.md").read_text()
    assert "(4.12)" in text and "$$" in text and "sinh_q" in text


def test_unwritable_output(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["derive", "--out", str(blocker / "sub")]) == 2
    assert "is not writable" in capsys.readouterr().err


def test_simulate_faults_plant_errors_and_exit_status(tmp_path):
    """Fault and mismatch options as in the robustness study; units in the metrics; exit 1
    when the run diverged (with a warning for options that do not fit), 2 on bad input."""
    out = str(tmp_path / "s")
    r = run("simulate", "steps", "--controller", "robust", "--network", "random:0:0.005",
            "--scale", "m_k=0.9", "--noise", "0.0005", "--glitch", "0.02", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "noise 0.0005, glitches 0.02" in r.stdout and "overshoot" in r.stdout and " %\n" in r.stdout
    r = run("simulate", "steps", "--controller", "digital", "--network", "random:0.005:0.01",
            "--out", out)
    assert r.returncode == 1 and "diverged      yes" in r.stdout
    assert "ncsgs: warning: digital compensates no delay" in r.stderr
    r = run("simulate", "steps", "--controller", "ndc", "--network", "random:0:0.005", "--out", out)
    assert r.returncode == 0 and "diverged      no" in r.stdout     # its node buffers to T
    for args, msg in ((["--scale", "q=2"], "has no parameter 'q'"),
                      (["--scale", "m_k=-1"], "must be a positive number"),
                      (["--loss", "2"], "loss must be a probability")):
        r = run("simulate", "steps", *args, "--out", out)
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)


@pytest.mark.slow
def test_simulate_runs_a_generated_folder(tmp_path):
    gen = tmp_path / "gen"
    assert run("generate", "--T", "0.005", "--synthesis", "poles", "--out", str(gen)).returncode == 0
    r = run("simulate", "steps", "--controller", "digital", "--T", "0.005", "--synthesis", "poles",
            "--generated", str(gen), "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    r = run("simulate", "steps", "--controller", "digital", "--generated", str(gen),
            "--out", str(tmp_path / "s"))
    assert r.returncode == 2 and "was generated for other options: T: 0.01 here, 0.005 in the C" \
        in r.stderr and len(r.stderr.strip().splitlines()) == 1
    # another parameter set than the C's: refused, or run with --force and said so
    args = ("simulate", "steps", "--controller", "digital", "--T", "0.005", "--synthesis",
            "poles", "--param", "m_k=0.0086", "--generated", str(gen), "--out", str(tmp_path / "s"))
    r = run(*args)
    assert r.returncode == 2 and "m_k: 0.0086 here, 0.0084 in the C" in r.stderr, r.stderr
    r = run(*args, "--force")
    assert r.returncode in (0, 1) and "warning: --force: running" in r.stderr, r.stderr


def test_readme_and_help_name_the_same_flags():
    """Every flag the README gives a command exists in that command's --help, and every flag
    of a --help is somewhere in the README (#29)."""
    import re
    readme = (ROOT / "README.md").read_text()
    commands = ("derive", "verify", "generate", "certify", "simulate", "udp-loop", "report",
                "robustness", "bench")
    given = {c: set() for c in commands}
    current = None
    for line in readme.splitlines():
        m = re.match(r"\s+ncsgs ([a-z-]+)\b", line)
        if m and m.group(1) in commands:
            current = m.group(1)
        elif not re.match(r"\s{10,}\[", line):      # a usage block's continuation lines
            current = None
        if current:
            given[current] |= set(re.findall(r"--[a-z][a-z-]*", line.split("#")[0]))
    everywhere = set(re.findall(r"--[a-z][a-z-]*", readme))
    for c in commands:
        r = run(c, "--help")
        flags = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", r.stdout)) - {"--help"}
        assert given[c] <= flags, (c, sorted(given[c] - flags))
        assert flags <= everywhere, (c, sorted(flags - everywhere))
    assert given["udp-loop"] and given["certify"] and given["simulate"]


def test_progress_lines_when_stderr_is_a_log():
    """Not a terminal (CI, a redirected log): a line with the count, the share and the time
    left at most every ``every`` seconds, and a last one at the end; nothing when disabled."""
    import io
    from ncsgs.progress import progress_bar
    log = io.StringIO()
    bar = progress_bar(30, desc="ncsgs verify", unit="alpha", every=0.0, stream=log)
    for _ in range(3):
        bar(4)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 4 and lines[0].startswith("ncsgs verify: 4/30 alpha (13 %), ")
    assert "about" in lines[0] and lines[-1].startswith("ncsgs verify: 12/30 alpha (40 %)")
    quiet = io.StringIO()
    bar = progress_bar(None, desc="x", every=3600.0, stream=quiet)
    bar(5)
    bar.close()
    assert quiet.getvalue() == ""            # nothing before the first interval, nor after
    off = io.StringIO()
    progress_bar(3, enabled=False, stream=off)(1)
    assert off.getvalue() == ""


def test_scipy_ill_conditioning_is_one_line(capsys):
    """#29: SciPy's LinAlgWarnings (dozens in a synthesis on a design that does not fit its
    plant, each with its own rcond) reach the user once, as one line that says what they mean."""
    import warnings

    import numpy as np
    import scipy.linalg as sl

    from ncsgs.cli import OneLineWarnings
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = hook = OneLineWarnings()
        for k in range(5):
            sl.solve(sl.hilbert(14) + k * 1e-20, np.ones(14))
        warnings.warn("something else", UserWarning)
    err = capsys.readouterr().err.splitlines()
    assert hook.linalg == 5 and len(err) == 2, err
    assert err[0].startswith("ncsgs: warning: ill-conditioned linear algebra (")
    assert "does not fit the plant" in err[0] and "rcond" not in err[0]
    assert err[1] == "ncsgs: warning: UserWarning: something else"
