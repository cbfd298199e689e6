"""Lost commands: the loop the certificate models is the one the generated C runs, and what
the certificate proves about bursts of them."""

import numpy as np
import pytest

from ncsgs.certify.certificate import loop_for
from ncsgs.codes import Status
from ncsgs.symbolic.designs import DIGITAL, NDC, ROBUST, TV

T = 0.01


@pytest.mark.parametrize("design,tau_range", [(DIGITAL, (0.0, 0.0)), (NDC, (0.0, T)),
                                              (TV, (0.0, 0.9 * T)), (ROBUST, (0.0, 0.5 * T))],
                         ids=lambda v: getattr(v, "name", ""))
def test_the_loop_with_lost_commands_and_samples_is_what_the_C_does(ce152_model, lib, design,
                                                                   tau_range):
    """The C in the loop of the exact linear plant at alpha (r at alpha, unshaped, a small
    perturbation: nothing clamps, the gate accepts every sample), random delays, a quarter of
    the commands lost (the actuator holds; the next step is told, NCSGS_COMMAND_LOST) and a
    quarter of the samples (the step predicts; robust then has no acknowledgement): the
    plant's trajectory is the product of the loop matrices' to 1e-9."""
    m, a = ce152_model, 0.6
    loop = loop_for(m, lib, design)
    c1 = float(m.linearisation(a)[3])
    Phi, Gam = m.zoh(a)
    rng = np.random.default_rng(7)
    n = 40
    taus = rng.uniform(*tau_range, n)
    lost = rng.random(n) < 0.25
    missing = rng.random(n + 1) < 0.25
    lost[0] = missing[0] = missing[n] = False
    ctrl = lib.controller(design.name, a, a, shaped=False)
    uss = ctrl.state["uss"]
    x0 = np.array([2e-7, -1e-6])      # the losses make the loop grow: it must not saturate
    # C: the plant in deviations from the equilibrium of alpha, y = alpha + c1 x1
    x, uh, xs_c = x0.copy(), 0.0, []
    for k in range(n):
        acked = k == 0 or not (lost[k - 1] or missing[k])     # tau_(k-1) rides on sample k
        told = design.told(taus[k], 0.0 if k == 0 else (taus[k - 1] if acked else None))
        u = ctrl.step(np.nan if missing[k] else a + c1 * x[0], a, told,
                      measured=not missing[k], lost=bool(k and lost[k - 1])) - uss
        assert ctrl.status & ~int(Status.PREDICTED) == 0, (k, ctrl.status)
        if lost[k]:
            x = Phi @ x + Gam * uh
        else:
            G0, G1 = m.delay_input(a, loop.plant_tau(taus[k]))
            x, uh = Phi @ x + G0 * u + G1 * uh, u
        xs_c.append(x)
    # the loop matrices from the same start: a current estimator has corrected x^(0|0) with y0
    z = np.zeros(7)
    z[:2] = x0
    if loop.design.current:
        z[3:5] = loop.controller(a, taus[0])[4][:2] * c1 * x0[0]
    xs_m = []
    for k in range(n):
        # robust is told tau_k one sample late: the loop of sample k carries tau_k
        z = loop.matrix(a, taus[k], lost=bool(lost[k]), sample_lost=bool(missing[k]),
                        next_lost=bool(missing[k + 1])) @ z
        xs_m.append(z[:2].copy())
    xs_c, xs_m = np.array(xs_c), np.array(xs_m)
    scale = np.max(np.abs(xs_c), axis=0)
    assert np.max(np.abs(xs_c - xs_m) / scale) < 1e-9
    assert lost.sum() >= 8 and missing.sum() >= 8


@pytest.fixture(scope="module")
def tv_bursts(ce152_model, lib):
    """The certificate of tv on [0, 0.9T] at alpha = 0.5 with runs of up to 2 losses."""
    from ncsgs.certify.certificate import Options, certify_alpha
    loop = loop_for(ce152_model, lib, TV)
    return loop, certify_alpha(loop, 0.5, (0.0, 0.9 * T), Options(drops=2))


def _pattern(loop, a, kind, m, g, t_lossy, t_clean):
    """The loop over one period of a burst pattern: m lossy indices of ``kind``, g clean."""
    from ncsgs.certify.drops import KINDS
    cmd, smp = KINDS[kind]
    M = np.eye(7)
    for k in range(m + g):
        lossy, nxt = k < m, (k + 1) % (m + g) < m
        M = loop.matrix(a, t_lossy if lossy else t_clean, lost=cmd and lossy,
                        sample_lost=smp and lossy, next_lost=smp and nxt) @ M
    return M


def test_runs_proved_hold_and_the_pattern_found_grows(tv_bursts):
    """Every periodic burst pattern (1 or 2 lost commands, samples or both, then at least the
    gap proved for that kind clean, each phase at one delay of a grid) decays; the pattern
    reported at a shorter gap grows."""
    from ncsgs.certify.drops import decay
    from ncsgs.certify.search import spectral_radius
    loop, r = tv_bursts
    d = r.drops
    assert r.certified and d.burst == 2 and d.rho == r.rho_upper
    c, s_, anymix = d.kinds["commands"], d.kinds["samples"], d.kinds["any"]
    assert c.recovery == 0 and s_.recovery == anymix.recovery == 1       # tv: a current estimator
    assert c.broken_gap is not None and c.broken_gap < c.gap <= 30, c
    assert anymix.gap >= max(c.gap, s_.gap) and d.gap == anymix.gap
    assert c.decay == pytest.approx(decay(2, c.gap, c.gamma, c.rho)) and c.decay < 1 and c.rho < 1
    grid = np.linspace(0.0, 0.9 * T, 4)
    for kind, gap in (("commands", c.gap), ("samples", s_.gap), ("both", anymix.gap)):
        for m in (1, 2):
            for tl in grid:
                for to in grid:
                    M = _pattern(loop, 0.5, kind, m, gap, tl, to)
                    assert spectral_radius(M) ** (1 / (m + gap)) < 1, (kind, m, tl, to)
    M = _pattern(loop, 0.5, c.broken_kind, 2, c.broken_gap, *c.broken_taus)
    assert spectral_radius(M) ** (1 / (2 + c.broken_gap)) == pytest.approx(c.broken_growth)
    assert c.broken_growth >= 1


def test_the_nonlinear_plant_agrees_with_the_bursts(ce152_model, lib, tv_bursts):
    """tv on the staircase, every command delayed by 9 ms: bursts of 2 lost commands every
    proved gap are tolerated; every gap at which the certificate's pattern grows diverges."""
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.faults import Faults
    from ncsgs.simulation.network import ConstantDelay
    from ncsgs.simulation.robustness import tolerated
    from ncsgs.simulation.scenarios import scenario
    d = tv_bursts[1].drops.kinds["commands"]
    r = scenario("steps")
    n = int(round(r.duration / T))
    for gap, ok in ((d.gap, True), (d.broken_gap, False)):
        lost = tuple(k for k in range(20, n) if (k - 20) % (2 + gap) < 2)
        res = simulate(ce152_model, TV, r, r.duration, ConstantDelay(0.9 * T), library=lib,
                       faults=Faults(lost_at=lost))
        assert tolerated(res) is ok, gap


def test_cli_drops_gap_and_bad_arguments(tmp_path):
    import json

    from helpers import ncsgs
    out = tmp_path / "c.json"
    r = ncsgs("certify", "--controller", "tv", "--tau", "0:0.9T", "--alpha-grid", "2",
              "--drops", "2", "--gap", "5", "--json", str(out))
    assert r.returncode == 1, r.stderr          # the decay is proved, runs every 5 are not
    assert "runs of up to 2 consecutive samples with a lost command" in r.stdout
    assert "runs of any mix every 5 clean samples: NOT proved at every alpha" in r.stdout
    d = json.loads(out.read_text())["drops"]
    assert d["burst"] == 2 and d["gap_required"] == 5 and not d["certified"]
    for kind in ("commands", "samples", "any"):
        assert all(g > 5 for g in d[kind]["gap"])
        assert all(b is None or b < g for b, g in zip(d[kind]["broken_gap"], d[kind]["gap"]))
    for args, msg in ((["--gap", "5"], "--gap needs --drops M"),
                      (["--drops", "-1"], "--drops must be >= 0, got -1"),
                      (["--drops", "1", "--gap", "0"], "--gap must be >= 1, got 0"),
                      (["--drops", "1", "--param-box", "m_k=0.1"], "--drops with --param-box")):
        r = ncsgs("certify", "--controller", "tv", "--tau", "0:0.9T", *args)
        assert r.returncode == 2 and msg in r.stderr and r.stderr.count("\n") == 1, r.stderr


@pytest.mark.slow
def test_largest_range_falls_towards_the_coil(ce152_model, lib, tmp_path):
    """The limit mode: robust (told only the previous delay) is certified on a longer delay
    range far from the coil than near it; each bound is certified and the next step is not."""
    import json

    from ncsgs.certify.certificate import certify
    from ncsgs.certify.limits import largest_range
    lim = largest_range(ce152_model, ROBUST, [0.0, 1.0], steps=4, workers=1)
    lo, hi = lim.tau_max
    assert 0.6 * T < lo <= 0.75 * T and 0.45 * T < hi <= 0.6 * T and hi < lo, lim.tau_max
    assert lim.resolution == pytest.approx(T / 16)
    assert all(isinstance(m, int) and 0 <= m <= c for m, c in zip(lim.drops_max, lim.commands_max))
    for a, t in zip(lim.alpha, lim.tau_max):
        assert certify(ce152_model, ROBUST, (0.0, t), [a], dense=False, workers=1).certified
        beyond = certify(ce152_model, ROBUST, (0.0, min(t + lim.resolution, T)), [a],
                         dense=False, workers=1)
        assert not beyond.certified
    lim.to_json(tmp_path / "l.json")
    d = json.loads((tmp_path / "l.json").read_text())
    assert {"alpha", "tau_max", "drops_max", "commands_max"} <= set(d) and d["gap"] == 20
