"""The NDC behind a buffer of d > 1 samples (``--delay-max``): the C, its twins, the loop the
certificate proves, the node that buffers, and the nonlinear plant with delays up to d T."""


import numpy as np
import pytest

from helpers import delayed_c, ncsgs
from ncsgs.certify.certificate import certify, loop_for
from ncsgs.codes import Status
from ncsgs.errors import CertifyError, DesignSpecError, NetworkError
from ncsgs.runtime import Library
from ncsgs.runtime.node import NodeCard
from ncsgs.runtime.reference import ReferenceLibrary
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.network import CyclicSchedule, RandomDelay, SensorDelayed, parse_network
from ncsgs.simulation.robustness import tolerated
from ncsgs.simulation.scenarios import scenario, summary
from ncsgs.symbolic.designs import NDC
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152
from ncsgs.symbolic.spec import DesignSpec

T = 0.01


@pytest.fixture(scope="module", params=[2, 3], ids=lambda d: f"d{d}")
def buffered(request):
    return delayed_c(request.param)


@pytest.fixture(scope="module")
def buffered3():
    """d = 3 alone, for the slow checks (its queue's loops are those of every d > 2)."""
    return delayed_c(3)


def test_the_spec_says_the_buffer_and_refuses_what_it_cannot_buffer():
    assert [DesignSpec(delay_max=v).buffer for v in (0.003, 0.01, 0.0100000001, 0.02, 0.05)] \
        == [1, 1, 2, 2, 5]
    assert DesignSpec().buffer == 1 and "delay_max" not in DesignSpec().as_dict()
    assert NDC.resolved(DesignSpec(delay_max=0.03)).actuator.deadline(T) == pytest.approx(3 * T)
    assert NDC.resolved(DesignSpec(delay_max=0.03)).delays == (0.0, 3.0)
    for bad in (0.0, -0.01, 0.0500001, float("nan")):
        with pytest.raises(DesignSpecError, match="delay_max must be"):
            DesignSpec(delay_max=bad)
    r = ncsgs("generate", "--delay-max", "6T", "--out", "/nonexistent")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "delay_max must be in (0, 0.05]" in r.stderr
    from ncsgs.certify.buffer import largest_buffer
    with pytest.raises(CertifyError, match=r"top must be a whole number in \[1, 5\]"):
        largest_buffer(Model(ce152()), "ndc", {"m_k": 0.02}, top=6)
    r = ncsgs("generate", "--delay-max", "two", "--out", "/nonexistent")
    assert r.returncode == 2 and "--delay-max must be seconds or a multiple of T" in r.stderr


def test_the_header_and_card_carry_the_buffer(buffered):
    d, model, lib = buffered
    header = (lib.source_dir / "ncsgs_ce152.h").read_text()
    assert f"#define NCSGS_CE152_QUEUE {d - 1}" in header
    assert dict(lib.state_fields)["queue"] == d - 1
    assert lib.design("ndc").traits["buffer"] == d and lib.design("tv").traits["buffer"] == d
    assert lib.design("robust").traits["buffer"] == 0
    assert NodeCard(lib.card).design("ndc").deadline_us == d * 10_000
    shipped = (Library("ce152").source_dir / "ncsgs_ce152.h").read_text()
    assert "QUEUE" not in shipped                         # d = 1: the struct of old


class BufferedPlant:
    """The nonlinear plant behind an actuator that applies u(k - d): ``samples(n)`` gives (y,
    r, measured, lost) of each sample (steps in r, noise, a tenth of the samples missing and
    of the commands lost when due, which the step is told), ``apply(u)`` sends its command."""

    def __init__(self, lib, d, rng, u0):
        from ncsgs.simulation.plant import NonlinearPlant
        self.plant, self.T, self.d, self.rng = NonlinearPlant(ce152(), lib.T), lib.T, d, rng
        self.x = np.array([0.2 / (0.2 * 797.4603), 0.0])
        self.queue, self.held, self.lost = [u0] * d, u0, False

    def samples(self, n):
        for k in range(n):
            r = 0.2 + 0.1 * (k >= 40) + 0.3 * (k >= 150) - 0.2 * (k >= 260)
            self.lost = k > self.d and self.rng.random() < 0.1
            yield (self.plant.output(self.x) + 1e-3 * self.rng.standard_normal(), r,
                   self.rng.random() > 0.1, self.lost)

    def apply(self, u):
        self.queue.append(u)
        due = self.queue.pop(0)                   # u(k - d), due at kT
        self.held = self.held if self.lost else due
        self.x = self.plant.advance(self.x, self.held, self.T)


def test_the_step_is_its_numpy_twin(buffered):
    """C and NumPy step for step behind the buffer (shaped and not, lost samples and commands,
    steps of r): the same u, status and state (the queues too) to 1e-10."""
    d, model, lib = buffered
    ref = ReferenceLibrary("ce152", source_dir=lib.source_dir)
    for shaped in (True, False):
        rng = np.random.default_rng(d)
        c = lib.controller("ndc", 0.2, 0.2, shaped=shaped)
        r = ref.controller("ndc", 0.2, 0.2, shaped=shaped)
        run = BufferedPlant(lib, d, rng, c.state["uss"])
        for y, rr, measured, lost in run.samples(330):
            uc = c.step(y, rr, measured=measured, lost=lost)
            ur = r.step(y, rr, measured=measured, lost=lost)
            assert uc == pytest.approx(ur, rel=1e-10, abs=1e-12)
            assert c.status == r.status
            cs, rs = c.state, r.state
            for name in cs:
                np.testing.assert_allclose(cs[name], rs[name], rtol=1e-10, atol=1e-13, err_msg=name)
            r.load_state(cs)
            run.apply(uc)
        assert np.ndim(cs["queue"]) <= 1 and np.size(cs["queue"]) == d - 1


def test_the_loop_the_certificate_proves_is_what_the_c_does(buffered):
    """The C in the loop of the exact linear plant behind the buffer (the actuator applies
    u(k - d); a quarter of the commands lost when due, the next step told; a quarter of the
    samples lost): the plant's trajectory is the product of the loop matrices' to 1e-9."""
    d, model, lib = buffered
    a = 0.6
    loop = loop_for(model, lib, NDC)
    assert loop.n_state == 7 + d - 1
    c1 = float(model.linearisation(a)[3])
    Phi, Gam = model.zoh(a)
    rng = np.random.default_rng(5)
    n = 24
    lost = rng.random(n) < 0.25           # the command due at (k + 1) T never arrives
    missing = rng.random(n) < 0.25
    lost[:d] = missing[0] = False
    ctrl = lib.controller("ndc", a, a, shaped=False)
    uss = ctrl.state["uss"]
    # the losses make the loop grow (the faster the longer the buffer): it must not saturate
    x0 = np.array([2e-7, -1e-6]) * 0.02 ** (d - 2)
    x, uh, queue, xs_c = x0.copy(), 0.0, [0.0] * (d - 1), []   # sent, due from (k + 1) T
    for k in range(n):
        u = ctrl.step(np.nan if missing[k] else a + c1 * x[0], a, measured=not missing[k],
                      lost=bool(k and lost[k - 1])) - uss
        assert ctrl.status & ~int(Status.PREDICTED) == 0, (k, ctrl.status)
        x = Phi @ x + Gam * uh
        queue.append(u)
        due = queue.pop(0)
        uh = uh if lost[k] else due
        xs_c.append(x)
    z = np.zeros(loop.n_state)
    z[:2] = x0
    xs_m = []
    for k in range(n):
        z = loop.matrix(a, d * T, lost=bool(lost[k]), sample_lost=bool(missing[k])) @ z
        xs_m.append(z[:2].copy())
    xs_c, xs_m = np.array(xs_c), np.array(xs_m)
    assert np.max(np.abs(xs_c - xs_m) / np.max(np.abs(xs_c), axis=0)) < 1e-9
    assert lost.sum() >= 4 and missing.sum() >= 4


def test_the_prediction_keeps_the_poles_of_one_sample(buffered, ce152_model, lib):
    """Behind d samples the loop's characteristic polynomial is that of the NDC of one sample
    (its placed poles, some of them double) times z^(d - 1): the law acts on the state the
    buffer determines."""
    d, model, blib = buffered
    one = loop_for(ce152_model, lib, NDC)
    more = loop_for(model, blib, NDC)
    for a in (0.0, 0.5, 1.0):
        p1 = np.real(np.poly(one.matrix(a, T)))
        pd = np.real(np.poly(more.matrix(a, d * T)))
        np.testing.assert_allclose(pd, np.r_[p1, np.zeros(d - 1)], atol=1e-9)


def test_certified_for_every_delay_up_to_d_samples(buffered):
    d, model, lib = buffered
    cert = certify(model, NDC, (0.0, d * T), 3, source_dir=lib.source_dir, workers=1, cache=False)
    assert cert.certified
    assert max(r.rho_upper for r in cert.by_alpha) < 0.68          # 0.6703 frozen, as d = 1
    with pytest.raises(CertifyError, match=rf"MAX <= {d}T \(the NDC buffer\)"):
        certify(model, NDC, (0.0, (d + 0.5) * T), 1, source_dir=lib.source_dir, workers=1)


def test_tracks_the_staircase_with_delays_up_to_d_samples(buffered):
    """On the nonlinear plant, random delays in [0, d T] (commands overtake each other; the
    node applies each at t_k + d T): every step tolerated, no overshoot, the settling time
    of d = 1 (0.10 s) plus the extra samples; the compiled loop is the Python one."""
    d, model, lib = buffered
    r = scenario("steps", model.plant.alpha_range)
    res = simulate(model, NDC, r, r.duration, RandomDelay(0.0, d * T, 3), library=lib)
    s = summary(res)
    assert tolerated(res) and s["overshoot"] <= 0.01
    assert s["settling"] <= 0.1 + (d - 1) * T + 1e-9
    assert np.allclose(res.tau[:-d], d * T)                  # every command applied at d T
    py = simulate(model, NDC, r, 1.0, RandomDelay(0.0, d * T, 3), library=lib, backend="python")
    assert np.max(np.abs(py.y - res.y[:len(py.y)])) < 1e-9
    with pytest.raises(NetworkError, match=rf"tau_max must be in \[0, {d}T\]"):
        simulate(model, NDC, r, 1.0, RandomDelay(0.0, (d + 0.5) * T, 3), library=lib)
    assert parse_network("ndc", T, 3, d * T).tau_max == d * T        # the CLI's default
    # an adversarial schedule (0, d T alternating) and a sensor delay on top: the buffer
    # applies every command at t_k + d T all the same, so the run is the same run (to the
    # integrator: an arrival splits the plant's RK4 steps of its sample)
    for other in (CyclicSchedule((0.0, d * T)),
                  SensorDelayed(RandomDelay(0.0, (d - 0.5) * T, 4), RandomDelay(0.0, 0.5 * T, 5))):
        res2 = simulate(model, NDC, r, r.duration, other, library=lib)
        assert np.max(np.abs(res2.y - res.y)) < 1e-9, other.describe()
        assert np.array_equal(res2.tau[:-d], res.tau[:-d])


def test_lost_samples_and_commands_behind_the_buffer(buffered):
    """A fifth of the samples lost: tracked at d = 2 and 3; a tenth of the commands lost (the
    step told at the instant each was due, u(k - d)): tracked at d = 2, and the compiled loop
    is the Python one (1e-9) either way."""
    from ncsgs.simulation.faults import Faults
    d, model, lib = buffered
    r = scenario("steps", model.plant.alpha_range)
    cases = [Faults(sensor_loss=0.2, seed=2)] + ([Faults(loss=0.1, seed=2)] if d == 2 else [])
    for faults in cases:
        runs = [simulate(model, NDC, r, r.duration, RandomDelay(0.0, d * T, 1), library=lib,
                         faults=faults, backend=b) for b in ("c", "python")]
        assert tolerated(runs[0]), faults.describe()
        assert np.max(np.abs(runs[0].y - runs[1].y)) < 1e-9


def test_the_node_applies_an_overtaken_command_in_its_turn(buffered):
    """Behind the buffer, a command that arrives after a newer one is still applied in its
    turn (C and twin alike, hostile frames between); a replay of it, or one older than the
    command in force, is STALE."""
    from test_wire import Driver, both, command_frame, hostile_traffic
    d, model, lib = buffered
    card = NodeCard(lib.card)
    P = card.period_us
    drv = Driver(both(lib, card, "ndc", safe_after=0), card)
    for k in range(3):
        drv.sample(k * P, 0.5)
    # commands 2 and 1 arrive in that order, both before their due instants
    assert drv.receive(command_frame(card, 2, 2 * P, 0.30), 2 * P + 100) == Status.OK
    assert drv.receive(command_frame(card, 1, P, 0.20), 2 * P + 200) == Status.OK
    assert drv.receive(command_frame(card, 1, P, 0.20), 2 * P + 300) == Status.E_FRAME_STALE
    (_, u), _, applied, _ = drv.command((1 + d) * P)
    assert (u, applied) == (0.20, (1, d * P))
    (_, u), _, applied, _ = drv.command((2 + d) * P)
    assert (u, applied) == (0.30, (2, d * P))
    drv.sample((2 + d) * P + 1, 0.5)
    assert drv.receive(command_frame(card, 0, 0, 0.1), (2 + d) * P + 2) == Status.E_FRAME_STALE
    # random arrivals within d T and hostile frames: C and twin answer alike throughout
    counts = hostile_traffic(drv, card, (3 + d) * P, 300, d * P, d)
    assert counts["stale"] > 0 and sum(counts.values()) > 100


def test_casadi_step_is_the_c_behind_the_buffer(buffered):
    """CasADi's step_ndc of the same spec gives the C's u, state and status to 1e-12."""
    pytest.importorskip("casadi")
    from helpers import casadi_step_matches, casadi_twin
    from ncsgs.codes import Flag
    from ncsgs.interop.casadi import functions
    d, model, lib = buffered
    fns = functions("ce152", delay_max=d * T)
    c = casadi_twin(lib, fns, 0.2, 0.2)
    run = BufferedPlant(lib, d, np.random.default_rng(d), float(lib.state_view(lib.state_values(c))["uss"]))
    for y, r, measured, lost in run.samples(200):
        flags = (0 if measured else Flag.NO_MEASUREMENT) | (Flag.COMMAND_LOST if lost else 0)
        run.apply(casadi_step_matches(lib, fns, "ndc", c, y, r, (), flags))


def test_the_buffered_c_compiles_strictly(buffered, tmp_path):
    """gcc -std=c99 with every warning an error, double and float (the queue's loops too)."""
    from helpers import STRICT, cc
    d, model, lib = buffered
    for real in ("double", "float"):
        for source in ("ncsgs_ce152.c", "ncsgs_ce152_node.c", "ncsgs_ce152_sim.c"):
            cc(*STRICT, "-O2", f"-DNCSGS_REAL={real}", f"-I{lib.source_dir}", "-c",
               lib.source_dir / source, "-o", tmp_path / f"{real}_{source}.o")


@pytest.mark.slow
def test_the_buffered_c_is_clean_under_the_analysers(buffered3):
    """cppcheck and clang-tidy's analyser find nothing in the C behind the buffer (as in the
    shipped one: tests/test_faults.py)."""
    import subprocess
    from helpers import require
    d, model, lib = buffered3
    src = lib.source_dir
    files = [str(src / f) for f in ("ncsgs_ce152.c", "ncsgs_ce152_node.c", "ncsgs_ce152_sim.c")]
    r = subprocess.run([require("cppcheck"), "--enable=warning,style,performance,portability",
                        "--std=c99", "--error-exitcode=1", "--inline-suppr", "--quiet",
                        f"-I{src}", *files], capture_output=True, text=True)
    assert r.returncode == 0 and not r.stderr.strip(), r.stderr
    for real in ("double", "float"):
        for f in files:
            r = subprocess.run([require("clang-tidy"), "-header-filter=.*ncsgs_.*", f, "--",
                                "-std=c99", f"-DNCSGS_REAL={real}", f"-I{src}"],
                               capture_output=True, text=True)
            assert r.returncode == 0 and "warning:" not in r.stdout, (f, r.stdout[-3000:])


@pytest.mark.slow
@pytest.mark.parametrize("harness,source,runs", [
    ("fuzz_api.c", "ncsgs_ce152.c", 200_000),           # the steps with the queues
    ("fuzz_frame.c", "ncsgs_ce152_node.c", 200_000),    # the node's window behind a buffer
])
def test_libfuzzer_under_sanitizers_behind_the_buffer(buffered3, tmp_path, harness, source, runs):
    """The harnesses of tests/test_faults.py (every invariant they check: a refused frame
    changes one counter, the command in force is one accepted, no step error changes state)
    on the C generated for the buffer, under ASan and UBSan."""
    import subprocess
    from helpers import ROOT, cc
    d, model, lib = buffered3
    exe = tmp_path / "fuzz"
    cc("-std=c99", "-g", "-O1", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
       f"-I{lib.source_dir}", ROOT / "tests" / "c" / harness, lib.source_dir / source, "-lm",
       "-o", exe, compiler="clang")
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    r = subprocess.run([str(exe), f"-runs={runs}", "-max_len=2000", "-seed=1",
                        "-print_final_stats=1", str(corpus)], capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"stat::number_of_executed_units: {runs}" in r.stderr
    assert "ERROR" not in r.stderr and "runtime error" not in r.stderr


def test_generate_says_what_the_buffer_covers(tmp_path):
    """``ncsgs generate --delay-max 2T`` writes the C (its header: QUEUE 1) and says in one
    line what takes delays up to 2T and that robust still takes them up to T only."""
    r = ncsgs("generate", "--delay-max", "2T", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "NCSGS_CE152_QUEUE 1" in (tmp_path / "ncsgs_ce152.h").read_text()
    note = [line for line in r.stderr.splitlines() if line.startswith("ncsgs: note:")]
    assert len(note) == 1 and "ndc (buffered to 2T) and tv (held to 1T)" in note[0]
    assert "robust still takes delays up to T" in note[0]


@pytest.mark.slow
def test_the_largest_buffer_over_a_box_falls_towards_the_coil(tmp_path):
    """The limit mode of the NDC with a parameter box: at ±2 % the C of d = 3 is proved at
    alpha = 0 but not at alpha = 1, where d = 2 is and a corner of d = 3 grows; its JSON and
    the CLI say the same."""
    import json
    from ncsgs.certify.buffer import largest_buffer
    model = Model(ce152())
    lim = largest_buffer(model, "ndc", {"m_k": 0.02, "k_f": 0.02}, [0.0, 1.0], top=3)
    assert lim.buffer_max == [3, 2] and lim.tried == 3
    assert lim.rho[0] < 1 and lim.rho[1] < 1 and lim.next_growth[1] > 1.0
    assert "a corner grows" in lim.table()
    out = tmp_path / "b.json"
    r = ncsgs("certify", "--controller", "ndc", "--largest-range", "--param-box",
              "m_k=0.02,k_f=0.02", "--alpha-grid", "1", "--json", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["alpha"] == [0.5] and data["buffer_max"] == [4] and data["delay_max"] == [0.04]
