"""Benchmark regression guard: instruction counts (deterministic), never wall time."""

import numpy as np
import pytest

from ncsgs.bench import suite


@pytest.fixture(scope="module")
def loops(tmp_path_factory):
    d = tmp_path_factory.mktemp("bench")
    return {real: suite.build_loop(d, real) for real in ("double", "float")}


@pytest.mark.parametrize("design", suite.DESIGNS)
def test_instructions_per_step_within_limit(loops, design):
    n = suite.callgrind_instructions(loops["double"], design, n=3000)
    assert 50 < n <= suite.INSTRUCTION_LIMITS[design], n


def test_float_step_within_limit(loops):
    """float sums the ZOH series more often (threshold 0.25 for accuracy) but stays in budget."""
    assert suite.callgrind_instructions(loops["float"], "tv", n=2000) <= suite.INSTRUCTION_LIMIT_TV_FLOAT


def test_floor_counts_the_closed_form(ce152_model):
    fl = suite.floor_ops(ce152_model)
    assert 200 < fl["flops"] < 600 and sum(fl["transcendental"].values()) == 3


def test_casadi_function_is_the_same_closed_form(ce152_model):
    from ncsgs.runtime import Library
    lib = Library("ce152")
    f = suite.casadi_tv_function(ce152_model)
    for a, tau in ((0.1, 0.001), (0.6, 0.009)):
        L, H = (np.array(v).ravel() for v in f(a, tau))
        Lc, Hc = lib.gains("tv", a, tau)
        np.testing.assert_allclose(L, Lc, rtol=1e-9)
        np.testing.assert_allclose(H, Hc, rtol=1e-9)


def test_batch_backends_agree():
    seeds = range(4)
    serial = suite.run_batch(seeds, "serial")
    assert suite.run_batch(seeds, "process", workers=2) == serial
    pytest.importorskip("distributed", reason="dask.distributed not installed")
    assert suite.run_batch(seeds, "dask", workers=2) == serial
