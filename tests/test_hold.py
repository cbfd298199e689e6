"""The tv told delays up to d T (``--delay-max``): its node holds every command to (d - 1) T at
least, and its C predicts the state d - 1 samples on.  The C, its twin, the loop the
certificate proves, the node's hold, and the nonlinear plant with delays up to d T."""


import numpy as np
import pytest

from helpers import delayed_c

from ncsgs.certify.certificate import Options, certify, loop_for
from ncsgs.codes import Status
from ncsgs.errors import CertifyError, FlagsError, NetworkError, TauRangeError
from ncsgs.runtime.node import NodeCard
from ncsgs.runtime.reference import ReferenceLibrary
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.network import CyclicSchedule, RandomDelay, SensorDelayed
from ncsgs.simulation.robustness import tolerated
from ncsgs.simulation.scenarios import scenario, summary
from ncsgs.symbolic.designs import TV
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152
from ncsgs.symbolic.spec import DesignSpec

T = 0.01


@pytest.fixture(scope="module", params=[2, 3], ids=lambda d: f"d{d}")
def held(request):
    return delayed_c(request.param)


def test_the_tv_resolves_a_hold_of_d_minus_one_samples():
    for d in (2, 3, 5):
        tv = TV.resolved(DesignSpec(delay_max=d * T))
        assert tv.held and tv.buffer == d and tv.delays == (0.0, float(d))
        act = tv.actuator
        assert (act.buffer, act.reach) == (d - 1, d) and act.deadline(T) == pytest.approx(d * T)
        assert tv.sigma(0.3 * T, T) == 0.0 and tv.sigma((d - 0.25) * T, T) == pytest.approx(0.75 * T)
        assert tv.step_traits(DesignSpec(delay_max=d * T))["buffer"] == d
    assert not TV.resolved(DesignSpec()).held and TV.resolved(DesignSpec()).actuator.buffer == 0
    # the thesis's gains (poles) have no current estimator: no hold, delays up to T
    poles = TV.resolved(DesignSpec(delay_max=2 * T, synthesis="poles"))
    assert not poles.held and poles.reach(DesignSpec(delay_max=2 * T, synthesis="poles")) == T


def test_the_card_and_the_node_carry_the_hold(held):
    d, model, lib = held
    assert lib.design("tv").traits["buffer"] == d
    assert dict(lib.state_fields)["ahead"] == d - 1
    node = NodeCard(lib.card).design("tv")
    assert (node.buffer, node.deadline_us, node.certified_us) == (d - 1, d * 10_000, d * 10_000)


class HeldPlant:
    """The nonlinear plant behind the node's hold: command k lands at (k + d - 1) T + sigma_k.
    ``samples(n)`` gives (y, r, tau, measured) of each sample (steps in r, noise, a tenth of
    the samples missing, delays uniform in [0, d T]), ``apply(u, tau)`` sends its command.
    The noise is 1e-4: predicting d - 1 samples on multiplies it by about Phi^(d-1) (1e-3
    and a tenth of the samples lost: tracked at d = 2, not at d = 3)."""

    def __init__(self, lib, d, rng, u0):
        from ncsgs.simulation.plant import NonlinearPlant
        self.plant, self.d, self.rng = NonlinearPlant(ce152(), T), d, rng
        self.x = np.array([0.2 / (0.2 * 797.4603), 0.0])
        self.sent, self.held = [(u0, 0.0)] * (d - 1), u0

    def samples(self, n):
        for k in range(n):
            r = 0.2 + 0.1 * (k >= 40) + 0.3 * (k >= 150) - 0.2 * (k >= 260)
            yield (self.plant.output(self.x) + 1e-4 * self.rng.standard_normal(), r,
                   self.rng.uniform(0.0, self.d * T), self.rng.random() > 0.1)

    def apply(self, u, tau):
        self.sent.append((u, max(tau - (self.d - 1) * T, 0.0)))
        u_new, sigma = self.sent.pop(0)           # u(k - d + 1) lands in this sample
        self.x = self.plant.advance(self.plant.advance(self.x, self.held, sigma), u_new, T - sigma)
        self.held = u_new


def test_the_step_is_its_numpy_twin(held):
    """C and NumPy step for step behind the hold (shaped and not, lost samples, steps of r,
    delays in [0, d T]): the same u, status and state (the predictions too) to 1e-10; the
    staircase is tracked."""
    d, model, lib = held
    ref = ReferenceLibrary("ce152", source_dir=lib.source_dir)
    for shaped in (True, False):
        rng = np.random.default_rng(d)
        c = lib.controller("tv", 0.2, 0.2, shaped=shaped)
        r = ref.controller("tv", 0.2, 0.2, shaped=shaped)
        run = HeldPlant(lib, d, rng, c.state["uss"])
        errors = []
        for y, rr, tau, measured in run.samples(330):
            uc = c.step(y, rr, tau, measured=measured)
            ur = r.step(y, rr, tau, measured=measured)
            assert uc == pytest.approx(ur, rel=1e-10, abs=1e-12)
            assert c.status == r.status
            cs, rs = c.state, r.state
            for name in cs:
                np.testing.assert_allclose(cs[name], rs[name], rtol=1e-10, atol=1e-13, err_msg=name)
            r.load_state(cs)
            run.apply(uc, tau)
            errors.append(abs(y - rr))
        assert np.mean(errors[-40:]) < 0.003, shaped         # at 0.4


def test_what_the_hold_refuses(held):
    """A delay beyond d T is E_TAU; a lost command is not corrected for behind the hold: the
    flag and command_lost are refused (C and twin alike), no state changed."""
    d, model, lib = held
    ref = ReferenceLibrary("ce152", source_dir=lib.source_dir)
    for backend in (lib, ref):
        c = backend.controller("tv", 0.3, 0.3)
        c.step(0.3, 0.3, 0.5 * T)
        before = c.state_bytes()
        with pytest.raises(TauRangeError, match=rf"tau must be in \[0, {d * T:g}\]"):
            c.step(0.3, 0.3, (d + 0.01) * T)
        with pytest.raises(FlagsError, match="unknown bits"):
            c.step(0.3, 0.3, T, lost=True)
        with pytest.raises(FlagsError, match="not corrected for"):
            c.command_lost()
        assert c.state_bytes() == before
        c.step(0.3, 0.3, d * T)                            # the end of the range: accepted
        assert c.status == Status.OK


def test_the_loop_the_certificate_proves_is_what_the_c_does(held):
    """The C in the loop of the exact linear plant behind the hold (command k lands at
    (k + d - 1) T + sigma_k; a quarter of the samples lost, and four commands, of which the C
    is not told): the plant's trajectory is the product of the loop matrices' to
    1e-9."""
    d, model, lib = held
    a = 0.6
    loop = loop_for(model, lib, TV)
    assert loop.held and loop.n_state == 7 + 2 * (d - 1)
    c1 = float(model.linearisation(a)[3])
    Phi, Gam = model.zoh(a)
    rng = np.random.default_rng(7)
    n = 40
    taus = rng.uniform(0.0, d * T, n)
    missing = rng.random(n) < 0.25
    missing[0] = False
    dropped = np.isin(np.arange(n), [5, 6, 17, 30])      # a burst of two among them
    ctrl = lib.controller("tv", a, a, shaped=False)
    uss = ctrl.state["uss"]
    x0 = np.array([2e-6, -1e-5])
    # the plant d - 1 samples on is fixed by what was sent: with no command yet, x0 held
    xs = [x0.copy()]
    for _ in range(d - 1):
        xs.append(Phi @ xs[-1])
    x, sent, uh, xs_c = x0.copy(), [(0.0, 0.0)] * (d - 1), 0.0, []
    for k in range(n):
        u = ctrl.step(np.nan if missing[k] else a + c1 * x[0], a, float(taus[k]),
                      measured=not missing[k]) - uss
        assert ctrl.status & ~int(Status.PREDICTED) == 0, (k, ctrl.status)
        sent.append((None if dropped[k] else u, TV.resolved(model.spec).sigma(taus[k], T)))
        u_new, sig = sent.pop(0)
        if u_new is None:                                  # never lands: the actuator holds
            x = Phi @ x + Gam * uh
        else:
            G0 = model.delay_input(a, sig)[0]
            x = Phi @ x + G0 * u_new + (Gam - G0) * uh
            uh = u_new
        xs_c.append(x)
    # the loop's state: the plant at (d - 1) T on and its x1 before; the C's predictions 0
    z = np.zeros(loop.n_state)
    z[0:2] = xs[-1]
    z[7:7 + d - 1] = [v[0] for v in xs[:-1]]
    xs_m = []
    for k in range(n):
        z = loop.matrix(a, float(taus[k]), lost=bool(dropped[k]),
                        sample_lost=bool(missing[k])) @ z
        xs_m.append(z[7] if d > 1 else z[0])
    # z[7] is x1 at (k + 1) T: the C's run
    x1_c = np.array([v[0] for v in xs_c])
    err = np.max(np.abs(x1_c - np.array(xs_m))) / np.max(np.abs(x1_c))
    assert err < 1e-9 and missing.sum() >= 5


def test_certified_for_every_delay_up_to_d_samples():
    """The C of d = 2 is certified on [0, 2T] at every alpha (0.725 ... 0.854 at the grid, the
    issue's target 0.95), and its counterexample search finds nothing above the frozen
    loop; single lost commands (of which the C is not told) are proved every 20 samples at
    alpha = 0.5, and a pattern every 5 grows; a range beyond the hold's reach is refused."""
    d, model, lib = delayed_c(2)
    cert = certify(model, TV, (0.0, d * T), 3, source_dir=lib.source_dir, workers=1, cache=False)
    assert cert.certified
    assert max(r.rho_upper for r in cert.by_alpha) < 0.87
    with pytest.raises(CertifyError, match=r"MAX <= 2T"):
        certify(model, TV, (0.0, 2.5 * T), 1, source_dir=lib.source_dir, workers=1)
    lossy = certify(model, TV, (0.0, d * T), 1, source_dir=lib.source_dir, workers=1,
                    opts=Options(drops=1), cache=False)
    losses = lossy.results[0].drops.kinds
    assert lossy.drops_certified and losses["commands"].gap <= 20
    assert losses["commands"].broken_gap >= 5 and losses["commands"].broken_growth > 1.0


@pytest.mark.slow
def test_a_parameter_box_behind_the_hold_is_proved():
    """README: the C of d = 2 around every plant of m_k, k_f ± 2 % is certified at alpha = 0.5
    (0.910; ±5 % is not, and near the coil a corner of it grows)."""
    from ncsgs.certify.box import certify_box
    d, model, lib = delayed_c(2)
    c = certify_box(model, TV, (0.0, d * T), {"m_k": 0.02, "k_f": 0.02}, [0.5],
                    source_dir=lib.source_dir)
    assert c.certified and c.rho_upper[0] < 0.92, c.table()


def test_the_box_behind_the_hold_encloses_every_corner_plant(held):
    """The held loop over a parameter box: at every corner plant and delay of a cell, the
    loop of the nominal C around that plant (its own split of the delay against the plant's)
    lies in the hull of the cell's vertices, to within the margin the cell carries."""
    from scipy.optimize import linprog
    from ncsgs.certify.box import BoxLoop, box_points, scaled_plant
    d, model, lib = held
    box = {"m_k": 0.05, "k_f": 0.05}
    loop = BoxLoop(model, lib, TV.resolved(model.spec), {n: (0.95, 1.05) for n in box})
    a = 0.5
    lo, hi = loop.cell_edges(0.0, d * T, 8)[-4:-2]            # a cell of the gains' table
    cell = loop.cells(a, [lo, hi])[0]
    V = np.array([v.ravel() for v in cell.vertices]).T
    assert len(cell.vertices) >= 16 and cell.rounding.max() > 0
    unit = 1.0 / np.maximum(np.abs(V).max(axis=1), 1e-300)     # every entry to order 1
    for _, factors in box_points(box)[1:]:
        corner = loop_for(Model(scaled_plant(model.plant, factors), model.spec), lib, TV)
        for tau in np.linspace(lo, hi, 5)[:-1]:         # hi is the next cell's (its gains)
            M = corner.matrix(a, tau).ravel()
            # weights w >= 0 summing to 1 with |V w - M| within the margin: an LP
            slack = unit * (cell.rounding.ravel() + 1e-13)
            A = unit[:, None] * V
            lp = linprog(np.zeros(V.shape[1]), A_ub=np.vstack([A, -A]),
                         b_ub=np.r_[unit * M + slack, -unit * M + slack],
                         A_eq=np.ones((1, V.shape[1])), b_eq=[1.0], bounds=(0, None))
            assert lp.status == 0, (factors, tau, lp.message)


def test_tracks_the_staircase_with_delays_up_to_d_samples(held):
    """On the nonlinear plant, random delays in [0, d T] (the node holds what comes early),
    an adversarial schedule (0 and d T alternating) and a sensor delay on top: every step
    tolerated, overshoot <= 1 %, the compiled loop is the Python one."""
    d, model, lib = held
    r = scenario("steps", model.plant.alpha_range)
    nets = (RandomDelay(0.0, d * T, 3), CyclicSchedule((0.0, d * T)),
            SensorDelayed(RandomDelay(0.0, (d - 0.5) * T, 4), RandomDelay(0.0, 0.5 * T, 5)))
    for net in nets:
        res = simulate(model, TV, r, r.duration, net, library=lib)
        s = summary(res)
        assert tolerated(res) and s["overshoot"] <= 1.0, net.describe()      # in %
        assert s["settling"] <= 0.11 + d * T + 1e-9, net.describe()
        applied = res.tau[np.isfinite(res.tau)]
        assert np.all(applied >= (d - 1) * T - 1e-9) and np.all(applied <= d * T + 1e-9)
    py = simulate(model, TV, r, 1.0, nets[0], library=lib, backend="python")
    res = simulate(model, TV, r, r.duration, nets[0], library=lib)
    assert np.max(np.abs(py.y - res.y[:len(py.y)])) < 1e-9
    with pytest.raises(NetworkError, match=rf"tau_max must be in \[0, {d}T\]"):
        simulate(model, TV, r, 1.0, RandomDelay(0.0, (d + 0.5) * T, 3), library=lib)


def test_the_node_holds_what_comes_early(held):
    """Behind the hold a command that arrives before t_k + (d - 1) T is applied then, one that
    arrives later on arrival (C and twin alike); with random arrivals and hostile frames the
    two answer alike throughout."""
    from test_wire import Driver, both, command_frame, hostile_traffic
    d, model, lib = held
    card = NodeCard(lib.card)
    P = card.period_us
    drv = Driver(both(lib, card, "tv", safe_after=0), card)
    drv.sample(0, 0.5)
    drv.sample(P, 0.5)
    assert drv.receive(command_frame(card, 1, P, 0.20), P + 100) == Status.OK   # early
    for k in range(2, d):
        drv.sample(k * P, 0.5)
    (_, u), _, applied, _ = drv.command(d * P - 1)
    assert applied is None or applied[0] != 1                # held to P + (d - 1) T
    drv.sample(d * P, 0.5)
    (_, u), _, applied, _ = drv.command(d * P)
    assert (u, applied) == (0.20, (1, (d - 1) * P))
    drv.sample((d + 1) * P, 0.5)
    late = (d + 1) * P + 1234                                # command 2, after its hold
    assert drv.receive(command_frame(card, 2, 2 * P, 0.30), late) == Status.OK
    (_, u), _, applied, _ = drv.command(late)
    assert (u, applied) == (0.30, (2, (d - 1) * P + 1234))
    counts = hostile_traffic(drv, card, (d + 3) * P, 300, d * P, d)
    assert sum(counts.values()) > 100


def test_the_held_c_compiles_strictly(held, tmp_path):
    """gcc -std=c99 with every warning an error, double and float (the predictions' loops)."""
    from helpers import STRICT, cc
    d, model, lib = held
    for real in ("double", "float"):
        cc(*STRICT, "-O2", f"-DNCSGS_REAL={real}", f"-I{lib.source_dir}", "-c",
           lib.source_dir / "ncsgs_ce152.c", "-o", tmp_path / f"{real}.o")


def test_casadi_step_is_the_c_behind_the_hold(held):
    """CasADi's step_tv of the same spec gives the C's u, state and status to 1e-12, and
    refuses a lost command and a delay beyond d T as the C does."""
    pytest.importorskip("casadi")
    import casadi as ca
    from helpers import casadi_step_matches, casadi_twin
    from ncsgs.codes import Flag
    from ncsgs.interop.casadi import functions
    d, model, lib = held
    fns = functions("ce152", delay_max=d * T)
    c = casadi_twin(lib, fns, 0.2, 0.2)
    run = HeldPlant(lib, d, np.random.default_rng(d), float(lib.state_view(lib.state_values(c))["uss"]))
    for y, r, tau, measured in run.samples(200):
        flags = 0 if measured else Flag.NO_MEASUREMENT
        run.apply(casadi_step_matches(lib, fns, "tv", c, y, r, (tau,), flags), tau)
    before = lib.state_values(c)
    assert int(ca.DM(fns["step_tv_ex"](before, 0.3, 0.3, T, int(Flag.COMMAND_LOST))[2])) \
        == Status.E_FLAGS
    assert int(ca.DM(fns["step_tv_ex"](before, 0.3, 0.3, (d + 0.1) * T, 0)[2])) == Status.E_TAU


def test_the_limit_mode_answers_with_the_c_of_each_d(tmp_path):
    """``--largest-range --delay-max`` for the tv proves the C of d = 1, 2, ... on [0, d T]
    per alpha (here d = 2 at both ends of the range); a design whose C takes delays up to T
    only is told to ask --tau beyond T instead."""
    import json
    from helpers import ncsgs
    from ncsgs.certify.buffer import largest_buffer
    lim = largest_buffer(Model(ce152()), "tv", None, [0.0, 1.0], top=2)
    assert lim.buffer_max == [2, 2] and lim.tried == 2 and all(r < 1 for r in lim.rho)
    assert "largest d proved for tv on the nominal plant" in lim.table()
    with pytest.raises(CertifyError, match="takes delays up to T only"):
        largest_buffer(Model(ce152()), "robust", None, [0.5], top=2)
    out = tmp_path / "l.json"
    r = ncsgs("certify", "--controller", "tv", "--largest-range", "--delay-max", "2T",
              "--alpha-grid", "1", "--json", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads(out.read_text())["delay_max"] == [2 * T]
    r = ncsgs("certify", "--controller", "robust", "--largest-range", "--delay-max", "2T")
    assert r.returncode == 2 and "--tau 0:2T" in r.stderr and r.stderr.count("\n") == 1


def _robust_behind_a_hold(lib, a, sigma, acknowledged, n=600):
    """Growth per sample of the robust C's loop (its gains of d = 1) behind a hold of one
    sample with every command landing at T + sigma: the prediction of x(k + 1) takes T/4
    for the command landing in the sample ahead (unknown), and x(k) the acknowledged delay
    of the one before (``acknowledged``) or T/4 as well.  The exact linear plant, run from
    a small deviation for n samples."""
    from ncsgs.symbolic.designs import ROBUST
    model = Model(ce152())
    loop = loop_for(model, lib, ROBUST)
    Phi_c, _, _, L, H = loop.controller(a, 0.0)
    c1 = float(model.linearisation(a)[3])
    Phi, Gam = model.zoh(a)

    def G0(s):
        return model.delay_input(a, s)[0]
    guess = 0.25 * T
    x, xh, xa = np.array([1e-4, 0.0]), np.zeros(2), 0.0
    u = [0.0, 0.0, 0.0]                      # u(k - 3), u(k - 2), u(k - 1)
    size = []
    for _ in range(n):
        known = sigma if acknowledged else guess
        xm = Phi_c @ xh + Gam * u[0] + G0(known) * (u[1] - u[0])   # x(k) from x(k - 1)
        e = c1 * x[0] - c1 * xm[0]
        xh = xm + H[:2] * e
        p = Phi_c @ xh + Gam * u[1] + G0(guess) * (u[2] - u[1])    # x(k + 1)
        uk = -L[0] * p[0] - L[1] * p[1] - L[2] * u[2] - L[3] * xa
        xa += c1 * p[0] + e
        x = Phi @ x + Gam * u[1] + G0(sigma) * (u[2] - u[1])       # u(k - 1) lands
        u = [u[1], u[2], uk]
        size.append(np.linalg.norm(x))
    return (size[-1] / size[-201]) ** (1 / 200)


@pytest.mark.parametrize("acknowledged", [False, True], ids=["guessed", "acknowledged"])
def test_the_robust_gains_do_not_survive_a_hold(lib, acknowledged):
    """Why robust's C takes delays up to T only: its gains (one per alpha, every tau_k in
    [0, T/2] at d = 1) grow behind a hold of one sample where the commands land at T (sigma
    = 0, the hold's shortest) and the step guesses T/4 beyond it, with or without the
    acknowledgement (README, "Not done yet"); at sigma = T/4 it is the d = 1 loop."""
    grows = [_robust_behind_a_hold(lib, a, 0.0, acknowledged) for a in (0.0, 0.5, 1.0)]
    assert all(g > 1.04 for g in grows) and grows[2] > 1.5, grows
    assert _robust_behind_a_hold(lib, 0.5, 0.25 * T, acknowledged) < 0.7
