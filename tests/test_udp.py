"""ncsgs udp-loop: three processes over localhost UDP in real time (short runs)."""

import multiprocessing as mp

import numpy as np
import pytest

from helpers import ncsgs

from ncsgs.errors import NetworkError
from ncsgs.runtime import Library
from ncsgs.simulation.network import CyclicSchedule, RandomDelay
from ncsgs.simulation.scenarios import staircase
from ncsgs.simulation.udp_loop import metrics, replay, run_loop

#: every test here runs against the wall clock: make test runs them on their own
pytestmark = pytest.mark.realtime

T = 0.01


@pytest.mark.parametrize("design,network", [
    ("robust", RandomDelay(0.0, 0.5 * T, 1)),
    ("tv", CyclicSchedule((0.1 * T, 0.9 * T))),
    ("ndc", RandomDelay(0.0, 0.9 * T, 1)),
])
def test_real_time_loop_tracks_and_its_replay_agrees(ce152_model, design, network):
    """2.5 s of the staircase: tracked (end error < 0.01 MU), the measured delays within 1 ms
    of the configured ones on average, the offline replay of the trace within 0.005 MU, and
    no process left behind."""
    ref = staircase()
    lib = Library("ce152")
    run = run_loop(ce152_model, design, ref, 2.5, network, library=lib)
    m = metrics(run, replay(ce152_model, run, ref, library=lib))
    assert m["tracked"] and m["end_error"] < 0.01, m
    assert abs(m["tau_error_mean_s"]) < 1e-3, m
    assert m["replay_max_difference"] < 0.005, m
    assert 0 <= m["sample_jitter_mean_s"] < T and np.isfinite(m["sample_jitter_std_s"])
    assert np.all(np.isfinite(run.result.y)) and len(run.result.t) == 250
    assert mp.active_children() == []


def test_lost_datagrams_go_through_the_fault_api(ce152_model):
    """10 % of samples and commands dropped by the relay: the controller steps without the
    samples (NO_MEASUREMENT) and is told of missing acknowledgements; the replay agrees."""
    ref = staircase()
    lib = Library("ce152")
    run = run_loop(ce152_model, "robust", ref, 2.0, RandomDelay(0.0, 0.5 * T, 2), loss=0.1,
                   seed=3, library=lib)
    assert 5 < run.sensor_lost.sum() < 45 and 5 < run.command_lost.sum() < 45
    assert np.all(run.flags[run.sensor_lost] & 0x1)
    m = metrics(run, replay(ce152_model, run, ref, library=lib))
    assert m["replay_max_difference"] < 0.005, m


def test_cli_exit_codes_and_files(tmp_path):
    out = tmp_path / "o"
    r = ncsgs("udp-loop", "--controller", "robust", "--network", "random:0:0.004",
                        "--duration", "0.9", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    header = (out / "udp_loop.csv").read_text().splitlines()[0]
    assert header == "t_s,r,y,u,tau_measured_s,flags,status"
    assert (out / "udp_loop.png").stat().st_size > 10_000 and (out / "udp_loop_metrics.json").exists()
    for args, msg in ((["--controller", "tv", "--network", "random:0:0.005"], "cyclic schedule"),
                      (["--controller", "robust", "--loss", "1.5"], "loss must be a probability"),
                      (["--controller", "robust", "--duration", "0.01"], "duration must be")):
        r = ncsgs("udp-loop", *args, "--out", str(out))
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1


def test_bad_arguments_raise_before_any_process_starts(ce152_model):
    with pytest.raises(NetworkError, match="cyclic schedule"):
        run_loop(ce152_model, "tv", staircase(), 1.0, RandomDelay(0.0, 0.005, 1))
    with pytest.raises(NetworkError, match="discrete designs"):
        run_loop(ce152_model, "continuous", staircase(), 1.0)
    assert mp.active_children() == []
