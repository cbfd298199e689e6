"""Closed loop on the nonlinear CE152 over the network: chapter 6 reproduced."""

import numpy as np
import pytest

from helpers import ncsgs

from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.network import (ConstantDelay, CyclicSchedule, NetworkError,
                                      NoDelay, RandomDelay, SensorDelayed, parse_network,
                                      with_sensor_delay)
from ncsgs.simulation.plant import NonlinearPlant
from ncsgs.simulation.scenarios import ramp, staircase, step_metrics, summary, top_step
from ncsgs.simulation.tracking import reference

T = 0.01


def run(model, lib, design, ref, net=None, **kw):
    return simulate(model, design, ref, ref.duration, net, library=lib, **kw)


@pytest.mark.slow
def test_integration_converges_to_dop853(ce152_model, lib):
    """RK4 error against DOP853 (rtol 1e-12) falls as h^4: the 40-step default is ~1e-10."""
    ref = staircase(0.2, 0.5, 0.1, 0.5)
    net = RandomDelay(0.0, 0.9 * T, 3)
    y = {}
    for name, pl in (("10", NonlinearPlant(ce152_model.plant, T, 10)),
                     ("40", NonlinearPlant(ce152_model.plant, T, 40)),
                     ("dop", NonlinearPlant(ce152_model.plant, T, method="dop853"))):
        y[name] = run(ce152_model, lib, "tv", ref, net, plant=pl).y
    e10, e40 = np.max(np.abs(y["10"] - y["dop"])), np.max(np.abs(y["40"] - y["dop"]))
    assert e40 < 1e-9                       # the simulator's stated bound, in MU
    assert e10 / e40 > 50                   # fourth order: (40/10)^4 = 256


def test_stops_are_not_crossed(ce152_model):
    pl = NonlinearPlant(ce152_model.plant, T)
    x = pl.advance(np.array([0.003, 0.0]), 0.0, 0.2)      # no current: the ball falls
    assert x[0] == 0.0 and x[1] == 0.0
    x = pl.advance(x, 0.0, 0.1)                           # and rests on the bottom
    assert x[0] == 0.0 and x[1] == 0.0
    x = pl.advance(np.array([0.006, 0.0]), 0.5, 0.2)      # full current: stuck at the coil
    assert x[0] == pytest.approx(0.0063) and x[1] == 0.0
    xd = NonlinearPlant(ce152_model.plant, T, method="dop853").advance(np.array([0.003, 0.0]), 0.0, 0.2)
    assert xd[0] == 0.0 and xd[1] == 0.0


def test_network_models():
    a, k = RandomDelay(0.002, 0.008, seed=5).delays(1000, T)
    assert np.all((a >= 0.002) & (a <= 0.008)) and np.array_equal(a, k)
    assert np.array_equal(a, RandomDelay(0.002, 0.008, seed=5).delays(1000, T)[0])
    beta = RandomDelay(0, T, 1, distribution=lambda rng, n: rng.beta(2, 5, n))
    assert np.mean(beta.delays(5000, T)[0]) == pytest.approx(T * 2 / 7, rel=0.05)
    a, k = CyclicSchedule((0.001, 0.004, 0.009), jitter=0.0005, seed=2).delays(9, T)
    assert np.array_equal(k, [0.001, 0.004, 0.009] * 3)
    assert np.all(np.abs(a - k) <= 0.0005) and not np.array_equal(a, k)
    assert np.all(ConstantDelay(0.003).delays(4, T)[0] == 0.003)
    assert np.all(NoDelay().delays(4, T)[0] == 0)
    with pytest.raises(NetworkError, match=r"tau_max must be in \[0, T\]"):
        RandomDelay(0, 0.02).delays(3, T)
    with pytest.raises(NetworkError, match="must return n values in"):
        RandomDelay(0, T, distribution=lambda rng, n: np.full(n, 2.0)).delays(3, T)
    with pytest.raises(NetworkError, match="network must be"):
        parse_network("random:1", T)
    assert isinstance(parse_network("cyclic:0.001,0.002:0.0001", T), CyclicSchedule)


def test_a_sensor_delay_adds_to_the_commands_and_is_known():
    """#25: the sample's delay to the controller (known there from its time stamp) plus the
    command's: the total, which the plant sees and a told design is told, stays within T."""
    net = SensorDelayed(CyclicSchedule((0.001, 0.004)), RandomDelay(0.0, 0.003, seed=4))
    total, known = net.delays(100, T)
    sc = net.sensor_delays(100, T)
    assert np.all((sc >= 0) & (sc <= 0.003)) and np.ptp(sc) > 0.002
    np.testing.assert_array_equal(total, sc + np.resize([0.001, 0.004], 100))
    np.testing.assert_array_equal(known, total)               # the schedule and the time stamp
    assert np.array_equal(RandomDelay(0, T).sensor_delays(5, T), np.zeros(5))
    assert net.commands is net.command and RandomDelay().commands == RandomDelay()
    assert net.largest(T) == pytest.approx(0.007) and "sensor: random delay in [0, 3] ms" in net.describe()
    jittered = SensorDelayed(CyclicSchedule((0.004,), jitter=0.001, seed=1), ConstantDelay(0.002))
    a, k = jittered.delays(50, T)
    assert np.all(k == 0.006) and not np.array_equal(a, k)    # the schedule's jitter stays unknown
    with pytest.raises(NetworkError, match=r"total delay \(sensor \+ command\) must be in \[0, T\]"
                                           r".*0.004 \+ 0.008 = 0.012"):
        with_sensor_delay(RandomDelay(0, 0.008), "constant:0.004", T)
    with pytest.raises(NetworkError, match="sensor delay must be none"):
        with_sensor_delay(NoDelay(), "ndc", T)
    assert with_sensor_delay(NoDelay(), "none", T) == NoDelay()
    seeded = with_sensor_delay(RandomDelay(0, 0.005, 3), "random:0:0.005", T, seed=3)
    assert seeded.sensor.seed == 4                             # not the commands' draws again


@pytest.mark.parametrize("design,command,sensor", [
    ("ndc", RandomDelay(0.0, 0.7 * T, 1), RandomDelay(0.0, 0.3 * T, 2)),
    ("tv", RandomDelay(0.0, 0.6 * T, 1), RandomDelay(0.0, 0.3 * T, 2)),
    ("tv", CyclicSchedule((0.0, 0.6 * T)), ConstantDelay(0.3 * T)),      # alternating 0.3T / 0.9T
    ("robust", RandomDelay(0.0, 0.3 * T, 1), RandomDelay(0.0, 0.2 * T, 2)),
    ("robust", CyclicSchedule((0.0, 0.3 * T)), ConstantDelay(0.2 * T)),  # alternating 0.2T / T/2
])
def test_staircase_tracked_with_a_sensor_delay(ce152_model, lib, design, command, sensor):
    """#25: every compensating design tracks the staircase on the nonlinear plant when the
    sample is delayed too, the total within its certified range (robustness.tolerated: no stop
    touched, every step's tail within 1 % of the range)."""
    from ncsgs.simulation.robustness import tolerated
    ref = staircase()
    res = simulate(ce152_model, design, ref, ref.duration, SensorDelayed(command, sensor),
                   library=lib)
    assert tolerated(res), summary(res)
    hi = {"ndc": 1.0, "tv": 0.9, "robust": 0.5}[design] * T
    assert np.nanmax(res.tau) <= hi + 1e-12 or design == "ndc"    # the NDC applies at T


#: Measured with r as a step (the thesis's controllers, NCSGS_UNSHAPED; seed 1, staircase
#: 0.1 -> 0.9 in steps of 0.1), see report/index.md: digital no delay 12.7 % / 0.12 s, NDC
#: 21.2 % / 0.19 s, the certified time-varying 1.6 % / 0.14 s (the thesis's pole-placement
#: one: 15.8 % / 0.20 s).
@pytest.mark.parametrize("design,net,os_range,max_ts", [
    ("digital", NoDelay(), (5.0, 14.0), 0.13),
    ("ndc", RandomDelay(0.0, T, 1), (5.0, 23.0), 0.21),
    ("tv", RandomDelay(0.0, 0.9 * T, 1), (0.0, 2.0), 0.17),
])
def test_staircase_unshaped_as_the_thesis(ce152_model, lib, design, net, os_range, max_ts):
    res = run(ce152_model, lib, design, staircase(), net, shaped=False)
    steps = step_metrics(res)
    assert len(steps) == 8
    for s in steps:
        assert os_range[0] <= s["overshoot"] <= os_range[1], s
        assert s["settling"] <= max_ts, s
        assert s["ss_error"] < 1e-6, s
    assert not summary(res)["hit_stop"]


#: The shipped controllers plan every change of r (symbolic/shaping.py).  Measured (seed 1):
#: digital 0.002 % / 0.09 s, NDC 0.004 % / 0.10 s, tv 0.01 % / 0.11 s, robust 0 % / 0.14 s
#: (it does not know tau_k when it sends); the continuous controller has no plan (analog).
@pytest.mark.parametrize("design,net,max_os,max_ts", [
    ("digital", NoDelay(), 0.05, 0.10),
    ("ndc", RandomDelay(0.0, T, 1), 0.05, 0.11),
    ("tv", RandomDelay(0.0, 0.9 * T, 1), 0.05, 0.11),
    ("robust", RandomDelay(0.0, 0.5 * T, 1), 0.05, 0.15),
    ("continuous", NoDelay(), 5.5, 0.12),
])
def test_staircase_tracked_at_every_step(ce152_model, lib, design, net, max_os, max_ts):
    res = run(ce152_model, lib, design, staircase(), net)
    steps = step_metrics(res)
    assert len(steps) == 8
    for s in steps:
        assert s["overshoot"] <= max_os and s["settling"] <= max_ts, s
        assert s["ss_error"] < 1e-6, s
    assert not summary(res)["hit_stop"]


#: The targets of the tracking issue beyond the staircase, with the plan: the top step
#: 0.9 -> 1.0 without touching the coil (measured peaks 1.00000, 1.00000, 1.00001, 1.00001),
#: one step 0.1 -> 0.9 without a stop (1.4 %, 1.4 %, 2.2 %, 1.5 %), the ramp of slope 0.1
#: within 0.005 after its first second (0.0035, 0.0045, 0.0042, 0.0043).
@pytest.mark.parametrize("design,net", [
    ("digital", NoDelay()), ("ndc", RandomDelay(0.0, T, 1)),
    ("tv", RandomDelay(0.0, 0.9 * T, 1)), ("robust", RandomDelay(0.0, 0.5 * T, 1))])
def test_top_step_large_step_and_ramp(ce152_model, lib, design, net):
    top = summary(run(ce152_model, lib, design, top_step(), net))
    assert not top["hit_stop"] and top["overshoot"] <= 1.0 and top["settling"] <= 0.11, top
    big = summary(run(ce152_model, lib, design, reference("large-step"), net))
    assert not big["hit_stop"] and not big["diverged"] and big["overshoot"] < 3.0, big
    rmp = summary(run(ce152_model, lib, design, ramp(), net))
    # robust: its plan is the slowest (it does not know tau_k when it sends): 0.0051
    assert rmp["max_error"] < (0.0055 if design == "robust" else 0.005), rmp


def test_plant_equal_to_the_model_follows_the_plan(ce152_model, lib):
    """Sampled-exact: with no delay the plant is on the plan at every sample (the plan's RK4
    against the simulator's 40-step RK4); the feedback has almost nothing to do."""
    c = lib.controller("digital", 0.4, 0.4)
    plant = NonlinearPlant(ce152_model.plant, T)
    x = np.array([float(ce152_model.equilibrium(0.4)[0]), 0.0])
    worst = 0.0
    for k in range(60):
        u = c.step(plant.output(x), 0.5)
        s = c.state                       # the plan at this sample, kT
        worst = max(worst, abs(x[0] - s["plan"][0]) / x[0])
        x = plant.advance(x, u, T)
    assert worst < 1e-5                   # measured 3.4e-6 (4 RK4 steps a sample against 40)
    assert s["plan"][0] == pytest.approx(float(ce152_model.equilibrium(0.5)[0]), abs=1e-15)
    assert s["plan"][1] == 0.0 and s["plan_u"] == s["uss"]          # at rest, snapped


@pytest.mark.parametrize("design", ["digital", "ndc", "tv", "robust"])
def test_plan_does_not_touch_the_loop_at_a_constant_reference(lib, design):
    """With r constant the plan rests: the shaped and the unshaped step are the same
    function of the measurements, to the last bit (the loop the certificate is about)."""
    rng = np.random.default_rng(3)
    a = lib.controller(design, 0.42, 0.5)
    b = lib.controller(design, 0.42, 0.5, shaped=False)
    for _ in range(40):
        y, tau = 0.5 + 0.003 * rng.standard_normal(), float(rng.uniform(0, 0.5 * T))
        told = tau if a.design.told else None
        assert a.step(y, 0.5, told) == b.step(y, 0.5, told)
    assert a.state_bytes() == b.state_bytes()


#: The schedules that break the thesis's tv (``ncsgs certify`` finds alternating 0 / 0.9T).
#: Measured worst step: 0 % / 0.15 s, 1.4 % / 0.20 s, 2.3 % / 0.15 s.
@pytest.mark.parametrize("slots", [(0.0, 0.9 * T), (0.1 * T, 0.9 * T), (0.1 * T, 0.5 * T, 0.9 * T)])
def test_certified_tv_tracks_the_schedules_that_break_the_thesis_design(ce152_model, lib, slots):
    """No worse than the thesis's design under i.i.d. delays (15.8 %, 0.20 s)."""
    res = run(ce152_model, lib, "tv", staircase(), CyclicSchedule(slots))
    for s in step_metrics(res):
        assert s["overshoot"] <= 3.0 and s["settling"] <= 0.205 and s["ss_error"] < 1e-5, s
    assert not summary(res)["hit_stop"]


def test_compensated_close_to_no_delay_digital(ce152_model, lib):
    """The delay costs at most 10 points of overshoot and 0.09 s of settling per step."""
    ref = staircase()
    base = step_metrics(run(ce152_model, lib, "digital", ref))
    for design, net in (("ndc", RandomDelay(0.0, T, 2)), ("tv", RandomDelay(0.0, 0.9 * T, 2))):
        comp = step_metrics(run(ce152_model, lib, design, ref, net))
        for b, c in zip(base, comp):
            assert c["overshoot"] - b["overshoot"] < 10.0
            assert c["settling"] - b["settling"] <= 0.09


@pytest.mark.parametrize("net", [ConstantDelay(0.2 * T), RandomDelay(0.2 * T, T, 1),
                                 RandomDelay(0.5 * T, T, 4)])
def test_uncompensated_digital_with_delay_fails(ce152_model, lib, net):
    s = summary(run(ce152_model, lib, "digital", staircase(), net))
    assert s["diverged"] and s["hit_stop"]


#: Measured lag: 0.0049 (digital, NDC); 0.0099 for the certified tv, whose integral gain is
#: smaller (La 0.04-0.09 against the pole placement's 0.13).
@pytest.mark.parametrize("design,net,max_lag", [
    ("digital", NoDelay(), 0.006), ("continuous", NoDelay(), 0.006),
    ("ndc", RandomDelay(0, T, 1), 0.006),
    ("tv", RandomDelay(0, 0.9 * T, 1), 0.011),
    ("tv", CyclicSchedule((0.002, 0.006, 0.009), 0.0002, 3), 0.011)])
def test_ramp_tracked_with_bounded_error(ce152_model, lib, design, net, max_lag):
    res = run(ce152_model, lib, design, ramp(), net)
    T_ = res.t[1] - res.t[0]
    moving = (res.t > 1.0) & (res.t < 10.4)
    assert np.max(np.abs(res.y - res.r)[moving]) < max_lag
    assert np.max(np.abs(res.y - res.r)[-20:]) < 1e-4
    assert summary(res)["contact_time"] <= 0.03 + T_     # a brief touch of the coil at 1.0 at most


@pytest.mark.xdist_group("certificates")     # shares its certificates (certify/store.py)
@pytest.mark.slow
def test_cli_simulate_and_report(tmp_path):
    r = ncsgs("simulate", "steps", "--controller", "ndc", "--network", "ndc",
              "--out", str(tmp_path / "s"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "s" / "steps_ndc.png").stat().st_size > 10000
    assert "t_s,r,y,u,tau_s,on_stop" in (tmp_path / "s" / "steps_ndc.csv").read_text()
    r = ncsgs("report", "--no-progress", "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    index = (tmp_path / "rep" / "index.md").read_text()
    for fig in ("6.2", "6.3", "6.4", "6.6", "6.7", "6.9", "6.12", "6.13", "6.14", "6.15"):
        assert f"### Fig. {fig}" in index
    assert "Table 6.1" in index and "0.11 s" in index and "0.09 s" in index
    pngs = {p.name for p in (tmp_path / "rep").glob("*.png")}
    # 12 chapter-6 cases (the robust design's two among them), 6.14, 6.15, the top step, the
    # thesis vs certified tv twice, the certified region, the counterexample, latency, the two
    # tracking figures (one step zoomed, the top step with the coil), the limits of the three
    # designs that compensate the delay
    assert len(pngs) == 25 and {"certified_region.png", "counterexample_tv.png", "latency.png",
                                "robust_steps.png", "fig6_12_tv_thesis_vs_certified.png",
                                "tracking_step.png", "tracking_top.png", "limits_ndc.png",
                                "limits_tv.png", "limits_robust.png"} <= pngs
    assert "Where the network's physics ends" in index
    assert "planned (shipped)" in index and "r as a step (as in the thesis)" in index
    assert "| NMPC, told tau (N = 10) | its own optimisation (CasADi) |" in index
    assert "| NMPC, told tau_prev (N = 10) | its own optimisation (CasADi) |" in index
    assert "Switching stability" in index and "known failure" in index
    r = ncsgs("simulate", "steps", "--network", "random:0:0.5")
    assert r.returncode == 2 and "tau_max must be in" in r.stderr


def test_cli_simulate_unshaped_is_the_thesis():
    """--unshaped: r as a step (12.7 % on the staircase); by default every change is planned."""
    out = {}
    for flag in ([], ["--unshaped"]):
        r = ncsgs("simulate", "steps", "--controller", "digital", *flag, "--out",
                  "build/test-simulate")
        assert r.returncode == 0, r.stderr
        line = next(ln for ln in r.stdout.splitlines() if ln.strip().startswith("overshoot"))
        out[bool(flag)] = float(line.split()[1])
    assert out[True] == pytest.approx(12.66, abs=0.01) and out[False] < 0.05


@pytest.mark.parametrize("design,net", [
    ("digital", NoDelay()), ("ndc", RandomDelay(0.0, T, 1)),
    ("tv", RandomDelay(0.0, 0.9 * T, 1)), ("robust", RandomDelay(0.0, 0.5 * T, 1))])
def test_random_reference_every_fifth_of_a_second(ce152_model, lib, design, net):
    """A new random level in [0.1, 0.9] every 0.2 s for 3 s: the planned controllers never
    touch a stop; with r as a step digital and NDC do (measured; the tv's current estimator
    and the robust design do not)."""
    levels = np.random.default_rng(5).uniform(0.1, 0.9, 20)

    def r(t):
        return levels[np.minimum((np.asarray(t) / 0.2 + 1e-9).astype(int), len(levels) - 1)]
    planned = summary(simulate(ce152_model, design, r, 3.0, net, library=lib))
    assert not planned["hit_stop"] and planned["iae"] < 0.16, planned
    if design in ("digital", "ndc"):
        assert summary(simulate(ce152_model, design, r, 3.0, net, library=lib,
                                shaped=False))["hit_stop"]


def test_an_interrupted_report_keeps_the_cases_that_finished(tmp_path, monkeypatch):
    """#29: Ctrl-C (here: during the tracking runs, after the chapter-6 cases) leaves index.md
    with every finished case's metrics, figure and CSV, says so, and the interrupt goes on."""
    from ncsgs.simulation import report, tracking

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(tracking, "runs", interrupted)
    with pytest.raises(KeyboardInterrupt):
        report.build(tmp_path, show_progress=False)
    index = (tmp_path / "index.md").read_text()
    assert "Interrupted (Ctrl-C) after 12 of 12 chapter-6 cases" in index
    rows = [ln for ln in index.splitlines() if ln.startswith("| ") and not ln.startswith("| fig.")]
    assert len(rows) == 12 and index.count("### Fig.") == 12
    assert len(list(tmp_path.glob("*.png"))) == 12 and len(list(tmp_path.glob("*.csv"))) == 12


def test_own_staircase_names_each_controller_that_does_not_track(ce152_model, lib):
    """What generate checks before it writes (#29): the shipped controllers on their networks
    over the plant's staircase; C made for another coil constant (k_f 2x) touches the stops."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import get_plant
    from ncsgs.simulation.tracking import own_staircase
    ok = own_staircase(ce152_model, lib)
    assert [name.split(" (")[0] for name, _ in ok] == ["digital", "NDC", "time-varying, certified",
                                                       "robust"]
    assert all(why is None for _, why in ok), ok
    wrong = own_staircase(Model(get_plant("ce152", {"k_f": 1.212e-6})), lib)
    assert all(why is not None for _, why in wrong), wrong
    assert any(why.startswith("touches a stop for") for _, why in wrong), wrong


def test_cli_sensor_delay(tmp_path):
    """--sensor-delay: the run prints both delays; a total beyond T or an NDC-style sensor is
    one line, exit 2."""
    r = ncsgs("simulate", "steps", "--controller", "robust", "--network", "random:0:0.003",
              "--sensor-delay", "random:0:0.002", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "random delay in [0, 3] ms (uniform, seed 1); sensor: random delay in [0, 2] ms " \
           "(uniform, seed 2)" in r.stdout
    for sensor, msg in (("constant:0.008", "the total delay (sensor + command) must be in [0, T]"),
                        ("ndc", "sensor delay must be none")):
        for cmd in (["simulate", "steps", "--out", str(tmp_path)], ["udp-loop", "--controller", "tv",
                                                                  "--out", str(tmp_path)]):
            r = ncsgs(*cmd, "--network", "constant:0.005", "--sensor-delay", sensor)
            assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1
