"""Benchmark regression guard: instruction counts (deterministic), never wall time."""

import json

import numpy as np
import pytest

from helpers import ROOT

from ncsgs.bench import baselines, measure, suite, timing

RECORDED = json.loads((ROOT / "benchmarks.json").read_text())
MEASURED = RECORDED["c"]


def margin() -> float:
    """How far above the recorded count a step may go.

    callgrind counts instructions exactly for one binary and one libm: with the toolchain
    that recorded benchmarks.json (gcc and the C library, ``measure.toolchain``) the count may
    grow by 5 % (a change of the generated C that costs more has to re-record it).  Another
    compiler or libm is another binary, whose count nobody recorded: there only a gross
    regression (50 %) fails, and the test says which bound it used.
    """
    tc = measure.toolchain()
    rec = RECORDED["machine"]
    libc = rec.get("libc") or " ".join(rec["platform"].rpartition("-with-")[2].partition("glibc")[1:])
    same = rec["gcc"] == tc["gcc"] and libc.replace(" ", "") == tc["libc"].replace(" ", "")
    return 1.05 if same else 1.5


MARGIN = margin()


@pytest.fixture(scope="module")
def loops(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    return {real: measure.build_loop(d, real) for real in ("double", "float")}


@pytest.mark.slow
@pytest.mark.parametrize("real", ["double", "float"])
@pytest.mark.parametrize("design", measure.DESIGNS)
@pytest.mark.parametrize("period,key", [(measure.MOVING, "instructions"),
                                        (measure.FIXED, "instructions_fixed")])
def test_instructions_per_step_not_above_the_recorded_benchmark(loops, design, real, period, key):
    """Instructions per step no more than benchmarks.json records (make bench), + MARGIN, with
    r moving (the plan at work) and r constant (the plan at rest: cheaper)."""
    n = measure.callgrind_instructions(loops[real], design, n=3000, period=period)
    assert 50 < n <= MARGIN * MEASURED[real][design][key], (n, f"bound {MARGIN}x the recorded")
    if period == measure.FIXED:
        assert n < MEASURED[real][design]["instructions"]


def test_floor_counts_the_closed_form(ce152_model, poles_model):
    fl = measure.floor_ops(poles_model)             # Gd0, Gd1, the gain kernel, the update
    assert 200 < fl["flops"] < 600 and sum(fl["transcendental"].values()) == 3
    tab = measure.floor_ops(ce152_model)            # tabulated gains: Gd0, Gd1 and the update
    assert 50 < tab["flops"] < fl["flops"] - 150


def test_casadi_function_is_the_same_closed_form(poles_model, poles_lib):
    lib = poles_lib
    f = baselines.casadi_tv_function(poles_model)
    for a, tau in ((0.1, 0.001), (0.6, 0.009)):
        L, H = (np.array(v).ravel() for v in f(a, tau))
        Lc, Hc = lib.gains(measure.HEADLINE, a, tau)
        np.testing.assert_allclose(L, Lc, rtol=1e-9)
        np.testing.assert_allclose(H, Hc, rtol=1e-9)


@pytest.mark.slow
def test_casadis_own_c_runs_the_same_workload_at_a_higher_cost(tmp_path, ce152_model, loops):
    """casadi_loop.c on CasADi's C of the steps: it runs, and costs more instructions than
    ours (branch-free: both sides of every test, the plan's RK4 at its most sub-steps)."""
    exe = measure.build_casadi_loop(tmp_path, ce152_model)
    for design in ("tv", "digital"):
        theirs = measure.callgrind_instructions(exe, design, 2000)
        ours = measure.callgrind_instructions(loops["double"], design, 2000)
        assert theirs > 2 * ours, (design, theirs, ours)


@pytest.mark.slow
def test_batch_backends_agree():
    seeds = range(4)
    serial = timing.run_batch(seeds, "serial")
    assert timing.run_batch(seeds, "process", workers=2) == serial
    pytest.importorskip("distributed", reason="dask.distributed not installed")
    assert timing.run_batch(seeds, "dask", workers=2) == serial


@pytest.mark.slow
def test_bench_runs_the_c_of_another_plant(tmp_path):
    """ncsgs bench --plant pendulum: the same tight loop on the pendulum's C (its names, T and
    design range from the model card), every design in double and float."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import get_plant
    res = suite.run_plant(tmp_path, Model(get_plant("pendulum")), quick=True, log=lambda m: None)
    for real in ("double", "float"):
        for d in measure.DESIGNS:
            c = res["c"][real][d]
            assert 50 < c["instructions_fixed"] <= c["instructions"] and c["ns"] > 0, (real, d)
    text = (tmp_path / "BENCHMARKS_pendulum.md").read_text()
    assert "ncsgs generate --plant pendulum" in text and "| step_tv |" in text
