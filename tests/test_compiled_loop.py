"""The compiled closed loop (ncsgs_<p>_sim.c) is the Python loop, run in C (issue 27)."""

import ctypes

import numpy as np
import pytest

from ncsgs.codes import Status
from ncsgs.errors import NcsgsValueError
from ncsgs.runtime import Library, ReferenceLibrary
from ncsgs.runtime.sim import SimRun, run, structure
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.faults import Faults
from ncsgs.simulation.network import CyclicSchedule, NoDelay, RandomDelay
from ncsgs.simulation.plant import NonlinearPlant
from ncsgs.simulation.scenarios import ramp, staircase

T = 0.01


def _same(a, b, tol=1e-9):
    """Two Results of the same run: y and u within ``tol``, the rest equal."""
    assert np.max(np.abs(a.y - b.y)) <= tol and np.max(np.abs(a.u - b.u)) <= tol
    assert np.array_equal(np.isfinite(a.tau), np.isfinite(b.tau))
    ok = np.isfinite(a.tau)
    assert np.allclose(a.tau[ok], b.tau[ok], rtol=0, atol=1e-12)
    assert np.array_equal(a.status, b.status) and np.array_equal(a.on_stop, b.on_stop)
    assert np.array_equal(a.safe, b.safe)


@pytest.mark.parametrize("design,net,faults", [
    ("tv", RandomDelay(0, 0.9 * T, 1), None),
    ("tv", CyclicSchedule((0.1 * T, 0.9 * T)), Faults(late=0.1, late_policy="apply", seed=2)),
    ("ndc", RandomDelay(0, T, 2), Faults(burst=3, loss=0.05, seed=5)),
    ("robust", RandomDelay(0, 0.5 * T, 3),
     Faults(loss=0.1, sensor_loss=0.1, noise=0.0005, ack_loss=0.2, tau_error=0.002, seed=4)),
    ("robust", RandomDelay(0, 0.5 * T, 3), Faults(loss=0.05, notify=False, glitch=0.05, seed=6)),
    ("digital", NoDelay(), Faults(loss=1.0)),                     # into the safe command
    ("digital", NoDelay(), Faults(late=0.2, seed=3)),
], ids=lambda v: getattr(v, "describe", lambda: str(v))())
def test_compiled_loop_is_the_python_loop(ce152_model, lib, design, net, faults):
    """The staircase, every fault the robustness study draws: y and u to 1e-9 (measured
    < 1e-12), the same delays applied, statuses, stops and safe samples."""
    ref = staircase()
    a = simulate(ce152_model, design, ref, ref.duration, net, library=lib, faults=faults,
                 backend="python")
    b = simulate(ce152_model, design, ref, ref.duration, net, library=lib, faults=faults,
                 backend="c")
    _same(a, b)


def test_compiled_loop_with_a_plant_error_unshaped_and_a_ramp(ce152_model, lib):
    """The plant's parameters are the run's (m_k +10 %, k_f -10 %, 20 RK4 steps a sample;
    r as a step), and the ramp."""
    scaled = NonlinearPlant(ce152_model.plant, T, substeps=20, param_scale={"m_k": 1.1, "k_f": 0.9})
    for kw in ({"reference": staircase(), "shaped": False, "plant": scaled},
               {"reference": ramp()}):
        ref = kw.pop("reference")
        a, b = (simulate(ce152_model, "tv", ref, ref.duration, RandomDelay(0, 0.9 * T, 7),
                         library=lib, backend=backend, **kw)
                for backend in ("python", "c"))
        _same(a, b)


def test_compiled_loop_on_the_pendulum(pendulum_model):
    """Another plant (sin in its dynamics, stops at +-pi/2) through its own generated loop."""
    from ncsgs.codegen.cache import library_for
    lib = library_for(pendulum_model)
    ref = staircase(*np.linspace(*pendulum_model.plant.alpha_range, 6)[1:-1])
    Tp = pendulum_model.spec.T
    a, b = (simulate(pendulum_model, "tv", ref, ref.duration, RandomDelay(0, 0.9 * Tp, 1),
                     library=lib, backend=backend) for backend in ("python", "c"))
    _same(a, b)


def test_backend_choice(ce152_model, lib):
    ref = staircase()
    with pytest.raises(NcsgsValueError, match="backend must be 'c' or 'python'"):
        simulate(ce152_model, "tv", ref, 1.0, library=lib, backend="fortran")
    with pytest.raises(NcsgsValueError, match="backend 'c' needs the compiled library"):
        simulate(ce152_model, "tv", ref, 1.0, library=ReferenceLibrary("ce152"), backend="c")
    dop = NonlinearPlant(ce152_model.plant, T, method="dop853")
    with pytest.raises(NcsgsValueError, match="backend 'c' needs"):
        simulate(ce152_model, "tv", ref, 1.0, library=lib, plant=dop, backend="c")
    # the NumPy backend runs the Python loop by default, and agrees
    a = simulate(ce152_model, "robust", ref, 1.0, RandomDelay(0, 0.5 * T, 1),
                 library=ReferenceLibrary("ce152"))
    b = simulate(ce152_model, "robust", ref, 1.0, RandomDelay(0, 0.5 * T, 1), library=lib)
    assert np.max(np.abs(a.y - b.y)) < 1e-9


def _run(lib, ce152_model, n=50, **over):
    card = lib.card
    args = dict(design=2, flags=0, substeps=40, buffer=0, safe_after=20, deadline_us=10_000,
                x0=np.array([0.0025, 0.0]), u0=0.28,
                param=NonlinearPlant(ce152_model.plant, T).parameter_values(),
                r=np.full(n, 0.4), noise=np.zeros(n), glitch=np.zeros(n),
                delay=np.full(n, 0.004), told=np.full(n, 0.004), told_error=np.zeros(n),
                sensor_lost=np.zeros(n, bool), ack_lost=np.zeros(n, bool), lost=np.zeros(n, bool))
    assert card["sim"]["parameters"] == [p.name for p in ce152_model.plant.parameters]
    return SimRun(**{**args, **over})


def test_bad_runs_get_a_status_and_spoil_no_other(lib, ce152_model):
    """A run that fails returns its status and sample; the runs beside it still run."""
    from ncsgs.errors import TauRangeError
    good, bad = _run(lib, ce152_model), _run(lib, ce152_model, told=np.full(50, 0.02))
    with pytest.raises(TauRangeError, match="sample 0"):
        run(lib, [good, bad], ["tv", "tv"])
    assert np.all(np.isfinite(good.outputs["y"])) and good.outputs["status"].min() >= 0
    with pytest.raises(NcsgsValueError, match="noise must have 50 values"):
        run(lib, [_run(lib, ce152_model, noise=np.zeros(3))])
    with pytest.raises(NcsgsValueError, match="param must hold"):
        run(lib, [_run(lib, ce152_model, param=np.zeros(2))])
    # the C refuses NULL arrays and too many commands in flight with a status
    Struct = structure(lib.card)
    runs = (Struct * 1)()
    assert lib.functions["sim"](runs, 1) == Status.E_NULL and runs[0].result == Status.E_NULL
    late = _run(lib, ce152_model, n=200, delay=np.full(200, 5.0))      # 5 s late: 64 pile up
    with pytest.raises(TauRangeError):
        run(lib, [late], ["tv"])
    assert lib.functions["sim"](ctypes.c_void_p(), 0) == Status.OK


def test_the_float_build_runs_the_compiled_loop(ce152_model):
    """In float the node and controller are the firmware's (the plant stays double): the
    staircase is tracked as in double, to the float build's rounding."""
    f32 = Library("ce152", real="float")
    ref = staircase()
    a = simulate(ce152_model, "tv", ref, ref.duration, RandomDelay(0, 0.9 * T, 1), library=f32)
    b = simulate(ce152_model, "tv", ref, ref.duration, RandomDelay(0, 0.9 * T, 1),
                 library=Library("ce152"))
    assert np.max(np.abs(a.y - b.y)) < 1e-4


def test_cli_backend_flag(tmp_path):
    """simulate --backend python runs the reference loop, --backend c the compiled one: the
    same trajectory; a backend that does not exist is refused in one line."""
    from helpers import ncsgs
    ys = {}
    for backend in ("python", "c"):
        out = tmp_path / backend
        r = ncsgs("simulate", "steps", "--controller", "robust", "--network", "random:0:0.005",
                  "--backend", backend, "--out", str(out))
        assert r.returncode == 0, r.stderr
        ys[backend] = np.loadtxt(out / "steps_robust.csv", delimiter=",", skiprows=1)
    assert np.max(np.abs(ys["python"][:, 2] - ys["c"][:, 2])) < 1e-9
    r = ncsgs("simulate", "steps", "--backend", "fortran")
    assert r.returncode == 2 and "invalid choice: 'fortran'" in r.stderr
