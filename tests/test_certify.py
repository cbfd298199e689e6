"""Switching stability: certificates, counterexamples, and the checks behind them."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import ncsgs

from ncsgs.certify import check, lmi, search
from ncsgs.certify.certificate import Options, certify, certify_alpha, loop_for, verify_designs
from ncsgs.synthesis.enclosure import delay_parallelogram
from ncsgs.certify.known import KNOWN_FAILURES
from ncsgs.errors import CertifyError
from ncsgs.runtime import Library
from ncsgs.symbolic.designs import DIGITAL, NDC, ROBUST, TV

T = 0.01
NCSGS = str(Path(sys.executable).with_name("ncsgs"))


@pytest.fixture(scope="module")
def poles_dir(poles_model):
    from ncsgs.codegen.cache import generated_for
    return generated_for(poles_model)


def _schur_feasible(cells, rho):
    """The proof's LMIs as the 2n x 2n Schur complements [[rho^2 P_i, M^T P_j], [P_j M, P_j]]
    (the form certify/lmi.py used before its n x n one): feasible or not."""
    from ncsgs.synthesis.sdp import SDP, T as tr, bmat
    n = cells[0][0].shape[0]
    sdp = SDP()
    P = [sdp.symmetric(n) for _ in cells]
    for Pi in P:
        sdp.lmi(lambda x, Pi=Pi: Pi(x) - np.eye(n), [Pi])
        sdp.lmi(lambda x, Pi=Pi: lmi.KAPPA * np.eye(n) - Pi(x), [Pi])
    for i, verts in enumerate(cells):
        for M in verts:
            for j in range(len(cells)):
                def F(x, Pi=P[i], Pj=P[j], M=M):
                    PM = Pj(x) @ M
                    return bmat([[rho * rho * Pi(x), tr(PM)], [PM, Pj(x)]])
                sdp.lmi(F, [P[i]] if i == j else [P[i], P[j]])
    return sdp.solve() is not None


def test_proof_lmis_in_n_by_n_form_decide_as_the_schur_complements_do():
    """lmi.feasible poses rho^2 P_i - M^T P_j M >= 0 (M a number): on random switched
    systems it is feasible exactly where the Schur form is (a margin from the fastest rate
    either way), and its matrices satisfy the inequality it stands for."""
    rng = np.random.default_rng(7)
    for _ in range(4):
        base = rng.normal(size=(3, 3))
        base *= 0.8 / max(abs(np.linalg.eigvals(base)))
        cells = [[base + 0.15 * rng.normal(size=(3, 3)) for _ in range(2)] for _ in range(2)]
        lo, hi = 0.0, 3.0
        for _ in range(14):
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if lmi.feasible(cells, mid) is not None else (mid, hi)
        assert _schur_feasible(cells, 1.02 * hi) and not _schur_feasible(cells, 0.98 * hi)
        P = lmi.feasible(cells, 1.02 * hi)
        for i, verts in enumerate(cells):
            for M in verts:
                for Pj in P:
                    gap = (1.02 * hi) ** 2 * P[i] - M.T @ Pj @ M
                    assert np.linalg.eigvalsh(gap)[0] > 0


def test_enclosure_contains_the_delay_curve(ce152_model, pendulum_model):
    """Every Gd0(tau) of a cell is a convex combination of the parallelogram's vertices."""
    rng = np.random.default_rng(4)
    for m in (ce152_model, pendulum_model):
        lo_a, hi_a = m.plant.alpha_range
        for _ in range(12):
            a = rng.uniform(lo_a, hi_a)
            ta = rng.uniform(0, 0.95 * T)
            tb = min(T, ta + rng.uniform(0, T / 8))
            a1, a2, b2, _ = (float(v) for v in m.linearisation(a))
            V = delay_parallelogram(a1, a2, b2, T, ta, tb)
            basis = np.column_stack([V[2] - V[0], V[1] - V[0]])
            G = np.array([m.delay_input(a, t)[0] for t in np.linspace(ta, tb, 101)])
            c = np.linalg.solve(basis, (G - V[0]).T)
            assert c.min() >= 0 and c.max() <= 1, (a, ta, tb)


def test_known_answers_both_ways(ce152_model, poles_model, poles_dir):
    """ndc certified on [0, T]; the thesis's tv (pole placement) not on [0, 0.9T], the
    shipped switched tv is; uncompensated digital not on [0.2T, 0.9T] (alpha 0.1, 0.9)."""
    alphas = [0.1, 0.9]
    ndc = certify(ce152_model, NDC, (0, T), alphas, dense=False, workers=1)
    assert ndc.certified and max(r.rho_upper for r in ndc.results) < 0.69
    switched = certify(ce152_model, TV, (0, 0.9 * T), alphas, dense=False, workers=1)
    assert switched.certified and switched.synthesis == "switched"
    assert max(r.rho_upper for r in switched.results) < 0.85
    assert all(r.rho_upper - r.rho_lower < 0.03 for r in switched.results)   # tight
    tv = certify(poles_model, TV, (0, 0.9 * T), alphas, dense=False, workers=1,
                 source_dir=poles_dir)
    assert tv.synthesis == "poles"
    assert not tv.certified and tv.counterexample["growth"] > 1.4
    assert all(r.rho_upper is None and r.rho_lower > 1.34 for r in tv.results)
    assert sorted(tv.counterexample["taus"]) == pytest.approx([0.0, 0.9 * T])
    dig = certify(ce152_model, DIGITAL, (0.2 * T, 0.9 * T), alphas, dense=False, workers=1)
    assert not dig.certified and dig.counterexample["growth"] > 1.0


@pytest.mark.slow
def test_tv_counterexample_breaks_the_nonlinear_plant_too(poles_model, poles_lib, poles_dir, lib,
                                                         ce152_model):
    """The thesis's tv diverges on the nonlinear plant under its counterexample; the switched
    tv tracks the same schedule."""
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.network import CyclicSchedule
    from ncsgs.simulation.scenarios import staircase, summary
    cert = certify(poles_model, TV, (0, 0.9 * T), [0.9], dense=False, workers=1,
                   source_dir=poles_dir)
    taus = tuple(cert.counterexample["taus"])
    ref = staircase()
    res = simulate(poles_model, TV, ref, ref.duration, CyclicSchedule(taus), library=poles_lib)
    assert summary(res)["diverged"]
    res = simulate(ce152_model, TV, ref, ref.duration, CyclicSchedule(taus), library=lib)
    s = summary(res)
    assert not s["diverged"] and s["overshoot"] < 0.05 and s["settling"] < 0.25


@pytest.mark.parametrize("design,tau", [(NDC, (0, T)), (DIGITAL, (0, 0.05 * T)),
                                        (TV, (0.45 * T, 0.47 * T))],
                         ids=lambda v: getattr(v, "name", None) or f"{v[0] / T:g}T-{v[1] / T:g}T")
def test_certificate_never_contradicts_brute_force(ce152_model, lib, design, tau):
    """Every periodic product on a grid grows by at most the certified rate."""
    loop = loop_for(ce152_model, lib, design)
    r = certify_alpha(loop, 0.6, tau, Options(lyapunov="common"))
    assert r.rho_upper is not None and r.rho_upper < 1
    grid = np.linspace(*tau, 7)
    mats = [loop.matrix(0.6, t) for t in grid]
    brute = search.exhaustive(mats, list(grid), 3)
    assert brute.growth <= r.rho_upper
    assert r.rho_lower <= r.rho_upper


def test_planted_lyapunov_matrices_are_rejected(ce152_model, poles_lib):
    """The a-posteriori check does not trust a P: the identity, a non-definite matrix, or a
    solver answer nudged off the LMIs prove nothing (or less)."""
    loop = loop_for(ce152_model, poles_lib, TV)
    cells = loop.cells(0.5, np.linspace(0.45 * T, 0.47 * T, 3))
    verts, E = [c.vertices for c in cells], [c.rounding for c in cells]
    eye = np.eye(7)
    assert check.proved([eye, eye], verts, E) > 1.0            # |M| is not a decay rate
    bad = eye.copy()
    bad[0, 0] = -1.0
    assert check.proved([bad, bad], verts, E) == float("inf")
    r = certify_alpha(loop, 0.5, (0.45 * T, 0.47 * T), Options(lyapunov="common"))
    assert r.rho_upper < 0.7
    from ncsgs.certify.certificate import _lyapunov, _scale
    sol, W = next(_lyapunov(cells, _scale(loop, 0.5, 0.46 * T),
                            "common", r.rho_lower))
    good = check.proved(sol.P, verts, E, W)
    planted = [p + 0.5 * np.outer(np.eye(7)[0], np.eye(7)[0]) * np.max(p) for p in sol.P]
    assert good < 1.0 and check.proved(planted, verts, E, W) > good


@pytest.mark.xdist_group("certificates")     # shares its certificates (certify/store.py)
@pytest.mark.slow
def test_verify_certifies_every_shipped_design(ce152_model):
    # the grid of `ncsgs verify` (11), so that its certificates are shared (and run first)
    rows = {r.design: r for r in verify_designs(ce152_model, workers=1)}
    assert set(rows) == {"digital", "ndc", "tv", "robust"}
    for r in rows.values():
        assert r.ok and r.known_failure is None and r.certificate.certified, r.design


def test_a_failed_verdict_names_the_alphas_to_keep():
    """#26: a design certified on part of its range says where (the widest run of certified
    neighbours, grid and midpoints together) instead of refusing the whole plant."""
    from ncsgs.certify.certificate import AlphaResult, Certificate, DesignVerdict, format_verdicts

    def row(a, up):
        return AlphaResult(a, 0.7, 0.7, up, search.Growth((0.0,), 0.7))
    grid = [row(0.0, 0.9), row(0.25, 0.95), row(0.5, None), row(0.75, 0.9), row(1.0, 0.92)]
    dense = [row(0.125, 0.93), row(0.375, 0.96), row(0.625, None), row(0.875, 0.91)]
    cert = Certificate("tv", "switched", (0.0, 0.009), grid, dense)
    assert not cert.certified and cert.certified_alphas == (0.0, 0.375)
    text = format_verdicts([DesignVerdict("tv", (0.0, 0.009), cert, None)])
    assert ("FAIL: not certified at alpha = 0.5, 0.625; certified on alpha in [0, 0.375] "
            "(narrow the plant's alpha_range)") in text
    assert Certificate("tv", "switched", (0, 0.009), [row(0.0, None)]).certified_alphas is None


@pytest.mark.xdist_group("certificates")     # shares its certificates (certify/store.py)
@pytest.mark.slow
def test_verify_records_the_thesis_tv_as_a_known_failure(poles_model, poles_dir):
    """With the thesis's synthesis the recorded failure of tv still fails as recorded: if it
    ever certifies, or its counterexample stops growing, this fails until certify/known.py
    changes."""
    rows = {r.design: r for r in verify_designs(poles_model, poles_dir)}
    assert rows["digital"].ok and rows["ndc"].ok and rows["digital"].known_failure is None
    tv = rows["tv"]
    assert tv.known_failure is KNOWN_FAILURES["tv"] and tv.ok
    assert not tv.certificate.certified
    assert tv.certificate.counterexample["growth"] >= KNOWN_FAILURES["tv"]["growth_at_least"]
    assert min(r.rho_lower for r in tv.certificate.results) >= KNOWN_FAILURES["tv"]["growth_at_least"]


def test_cli_exit_codes_and_json(tmp_path):
    out = tmp_path / "c.json"
    r = ncsgs("certify", "--controller", "ndc", "--tau", "0:T", "--alpha-grid",
                        "3", "--json", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert set(data) >= {"controller", "tau", "alpha", "rho_frozen", "rho_upper", "rho_lower",
                         "certified", "counterexample"}
    assert data["certified"] is True and data["counterexample"] is None and data["tau"] == [0, T]
    assert all(0.67 < v < 0.69 for v in data["rho_upper"])
    r = ncsgs("certify", "--controller", "tv", "--synthesis", "poles", "--tau",
                        "0:0.9T", "--alpha-grid", "2", "--json", str(out))
    assert r.returncode == 1 and "NOT stable" in r.stdout
    data = json.loads(out.read_text())
    assert data["certified"] is False and data["counterexample"]["growth"] > 1.3
    assert all(v is None for v in data["rho_upper"])
    for args, msg in ((["--tau", "0.5T:0.2T"], "tau must satisfy 0 <= MIN <= MAX"),
                      (["--tau", "nope"], "--tau must be MIN:MAX"),
                      (["--tau", "0:2T"], "generated with --delay-max 2T"),
                      (["--delay-max", "2T", "--tau", "0:2.5T"], "generated with --delay-max 3T"),
                      (["--tau", "0:6T"], "answered up to 5T")):
        r = ncsgs("certify", "--controller", "ndc", *args)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_robustness_schedules_show_the_switching_failure(ce152_model, lib):
    """i.i.d. delays are tracked by the thesis's tv; the periodic schedules of a cyclic-service
    network that reach 0.9T are not; the certified tv and the NDC buffer track them all."""
    from ncsgs.simulation.robustness import schedule_study
    rows = schedule_study(ce152_model, lib, (0.0, 0.9 * T), seeds=(1,))
    thesis, certified = ("time-varying, thesis (known delay <= 0.9T)",
                         "time-varying, certified (known delay <= 0.9T)")
    assert rows["i.i.d. uniform in [0, 0.9T]"][thesis][0]
    for name, row in rows.items():
        assert row["NDC (random delay <= T)"][0] and row[certified][0], name
        assert row[certified][1] < 3.0, name                  # worst overshoot, %
        if "0.9T" in name and not name.startswith("i.i.d."):
            assert not row[thesis][0], name


def test_param_box_encloses_the_linearisation_and_refuses_bad_boxes(ce152_model):
    """The box's points and sub-boxes, the linearisation's enclosure over it, the small margin
    for the a1 nonlinearity; bad boxes are one line, exit 2 (the proofs: below)."""
    from ncsgs.certify.box import (_interpolation_margin, box_points, linearisation_box,
                                   parse_box, sub_boxes)
    box = parse_box("m_k=0.1,k_f=0.1")
    assert len(box_points(box)) == 5 and box_points(box)[0] == ("nominal", {})
    assert sub_boxes(box, 2)[0] == {"k_f": (0.9, 1.0), "m_k": (0.9, 1.0)}
    q = linearisation_box(ce152_model.plant, 0.5, {"m_k": (0.9, 1.1), "k_f": (0.9, 1.1)})
    a1, a2, b2, c1 = (float(v) for v in ce152_model.linearisation(0.5))
    assert q["a2"] == (a2, a2) and q["c1"] == (c1, c1)             # do not depend on m_k, k_f
    assert q["a1"][0] <= a1 / 1.1 and q["a1"][1] >= a1 / 0.9 and q["a1"][1] < 1.001 * a1 / 0.9
    assert q["b2"][0] <= b2 * (0.9 / 1.1) ** 0.5 and q["b2"][1] >= b2 * (1.1 / 0.9) ** 0.5
    loop = loop_for(ce152_model, Library("ce152"), TV)
    L, H = loop.controller(0.5, 0.3 * T)[3:]
    E = loop.carried(_interpolation_margin(q, T, L), H, max(abs(v) for v in q["c1"]))
    M = np.abs(loop.matrix(0.5, 0.3 * T))
    assert not E[M == 0].any() and 0 < np.max(E[M > 0] / M[M > 0]) < 3e-4   # a1 nonlinearity
    for arg, msg in (("m_k=2", "0 < REL <= 0.5"), ("mass=0.1", "has no parameter mass"),
                     ("m_k", "NAME=REL")):
        r = ncsgs("certify", "--controller", "tv", "--tau", "0:0.9T", "--param-box", arg)
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_param_box_pairs_the_plants_split_with_the_nominal_cs(ce152_model):
    """A corner plant of the box and the nominal C told the same delay: the pair (the plant's
    Gd0(tau), the C's own Gd0(tau)) lies in the hull of the box loop's 4 vertex pairs, to
    within the margin r they carry, at every tau of a cell (the C computes its split from its
    own model, not the corner's); and the plant's own split paired with itself, which the C
    never computes, does not."""
    from scipy.optimize import nnls
    from ncsgs.certify.box import BoxLoop
    from ncsgs.synthesis.enclosure import delay_parallelogram
    loop = BoxLoop(ce152_model, Library("ce152"), TV.resolved(ce152_model.spec),
                   {"m_k": (0.9, 1.1), "k_f": (0.9, 1.1)})
    a, lo, hi = 0.5, 0.3 * T, 0.4 * T
    q = loop.q_box(a)
    corner = [min(q[k]) for k in ("a1", "a2", "b2")]      # split_vertices' first corner
    nominal = [float(v) for v in ce152_model.linearisation(a)[:3]]
    _, _, _, pairs, r = loop.split_vertices(a, lo, hi)[0]
    V = np.array([np.r_[G0, D[0]] for G0, D in pairs]).T
    assert V.shape == (4, 4) and np.all(r < 1e-4 * np.abs(V).max())

    def gd0(lin, tau):                  # the exact point: a parallelogram of no width
        return delay_parallelogram(*lin, T, tau, tau).mean(axis=0)

    def inside(x):                      # in the hull, to within the remainder r it carries
        w = nnls(np.vstack([V, 1e3 * np.ones(V.shape[1])]), np.r_[x, 1e3])[0]
        return abs(w.sum() - 1) < 1e-9 and np.all(np.abs(V @ w - x) <= r)
    for tau in np.linspace(lo, hi, 7):
        assert inside(np.r_[gd0(corner, tau), gd0(nominal, tau)]), tau
    assert not inside(np.r_[gd0(corner, lo), gd0(corner, lo)])


def test_split_margin_bounds_what_the_pair_leaves_out(ce152_model):
    """``split_margin``: moving the plant's Gd0 and the C's split (D1 = Gamma^ - D0 with it)
    by at most r per component moves the loop matrix by at most the margin, entry by entry
    (the loop is affine in both; random moves, and the corners of r)."""
    from functools import partial
    from ncsgs.certify.box import BoxLoop
    from ncsgs.certify.loops import loop_matrix
    loop = BoxLoop(ce152_model, Library("ce152"), TV.resolved(ce152_model.spec),
                   {"m_k": (0.9, 1.1), "k_f": (0.9, 1.1)})
    a, lo, hi = 0.5, 0.3 * T, 0.4 * T
    Phi, Gam, c1, pairs, r = loop.split_vertices(a, lo, hi)[0]
    Phi_c, _, _, L, H = loop.controller(a, 0.5 * (lo + hi))
    G0, (D0, D1) = pairs[0]
    c1c = loop.controller_c1(a)
    mode = dict(lost=False, corrected=True, integrated=True)
    E = loop.split_margin(partial(loop_matrix, current=True, c1c=c1c, **mode),
                          (Phi, G0, c1, Phi_c, D0, D1, L, H, Gam), r)
    base = loop_matrix(Phi, G0, c1, Phi_c, D0, D1, L, H, Gam, current=True, c1c=c1c, **mode)
    size = loop_matrix(Phi, G0, c1, Phi_c, D0, D1, L, H, Gam, absolute=True, current=True,
                       c1c=c1c, **mode)
    assert E.max() > 0
    rng = np.random.default_rng(3)
    moves = [rng.uniform(-1, 1, 4) for _ in range(20)] + [np.sign(rng.uniform(-1, 1, 4))]
    for m in moves:
        dg, dd = m[:2] * r[:2], m[2:] * r[2:]
        moved = loop_matrix(Phi, G0 + dg, c1, Phi_c, D0 + dd, D1 - dd, L, H, Gam, current=True,
                            c1c=c1c, **mode)
        # the test's own float64 arithmetic rounds too (the proof bounds that apart)
        assert np.all(np.abs(moved - base) <= E + 1e-14 * size), m


@pytest.mark.slow
def test_param_box_of_two_percent_is_proved_at_alpha_zero(ce152_model):
    """The whole box m_k, k_f within ±2 % around the nominal C at alpha = 0, one Lyapunov
    function (the SDPs: slow)."""
    from ncsgs.certify.box import certify_box
    c = certify_box(ce152_model, TV, (0.0, 0.9 * T), {"m_k": 0.02, "k_f": 0.02}, [0.0],
                    splits=1, workers=1, opts=Options(lyapunov="common"))
    assert c.certified and c.alpha == [0.0] and c.rho_upper[0] < 0.9, c.table()


@pytest.mark.slow
def test_param_box_finds_the_unstable_corner_near_the_coil(ce152_model, tmp_path):
    """±10 % of m_k and k_f at alpha = 1: the corner m_k -10 %, k_f +10 % has a periodic delay
    sequence that grows (docs/rig.md); the JSON says what it covers."""
    from ncsgs.certify.box import certify_box, parse_box
    c = certify_box(ce152_model, "tv", (0.0, 0.9 * T), parse_box("m_k=0.1,k_f=0.1"), [1.0],
                    workers=1)
    assert not c.certified and np.max(c.rho_lower[:, 0]) > 1.0
    assert c.points[int(np.argmax(c.rho_lower[:, 0]))] == "k_f +10 %, m_k -10 %"
    out = tmp_path / "b.json"
    c.to_json(out)
    data = json.loads(out.read_text())
    assert data["box"] == {"k_f": [0.9, 1.1], "m_k": [0.9, 1.1]} and data["rho_upper"] == [None]
    assert "every plant of the box" in data["covers"]


@pytest.mark.slow
def test_param_box_at_the_coil_is_five_percent(ce152_model):
    """docs/rig.md: at alpha = 1 the box m_k, k_f ± 5 % is open with 2 sub-boxes per
    parameter (no proof, no growing sequence; the table says what to try) and proved with 4."""
    from ncsgs.certify.box import certify_box
    box = {"m_k": 0.05, "k_f": 0.05}
    two = certify_box(ce152_model, TV, (0.0, 0.9 * T), box, [1.0])
    assert not two.certified and np.max(two.rho_lower) < 1.0
    assert "open at alpha = 1 (no growing sequence found either): --box-splits 3" in two.table()
    four = certify_box(ce152_model, TV, (0.0, 0.9 * T), box, [1.0], splits=4)
    assert four.certified and four.rho_upper[0] < 1.0, four.table()


@pytest.mark.slow
def test_gains_retuned_over_the_box_prove_it_where_the_shipped_do_not(ce152_model, tmp_path):
    """docs/rig.md: the shipped C's ±10 % box is open at alpha = 0.75 (2 ... 5 sub-boxes) and
    its worst corner misses level 0.8 of the staircase on the nonlinear plant (0.0108 MU).
    The tv's gains synthesised again at the nodes 0.65 ... 0.8 with the estimator in the
    loop over the box's corner plants, the nominal plant held to 0.82: the nominal loop is
    still proved on the whole range, ±10 % is proved at 0.75 with 2 sub-boxes, and every
    corner tracks every level."""
    from ncsgs.certify import retune
    from ncsgs.certify.box import box_points, certify_box
    from ncsgs.codegen.generate import generate, write
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.network import RandomDelay
    from ncsgs.simulation.plant import NonlinearPlant
    from ncsgs.simulation.robustness import _staircase, tolerated
    from ncsgs.symbolic.designs import SWITCHED
    from ncsgs.synthesis import store
    box = {"m_k": 0.1, "k_f": 0.1}
    loop = loop_for(ce152_model, Library("ce152"), TV)
    gains = {}
    for a in (0.65, 0.7, 0.75, 0.8):
        g = retune.box_gains(loop, a, box, 0.9 * T, nominal_rate=0.82)
        assert g is not None and g.L.shape == (8, 4) and g.rho < 1.0, (a, g)
        gains[a] = g.L
    tables = store.tables(ce152_model, SWITCHED)
    tabs = retune.retuned_tables(tables, gains)
    assert tabs["L"][15] == gains[0.75].tolist() and tabs["L"][12] == tables["L"][12]
    write(generate(ce152_model, tables={"switched": tabs}), tmp_path)
    c = certify_box(ce152_model, TV, (0.0, 0.9 * T), box, [0.75], source_dir=tmp_path)
    assert c.certified and c.rho_upper[0] < 0.97, c.table()
    nominal = certify(ce152_model, TV, (0.0, 0.9 * T), 21, source_dir=tmp_path)
    assert nominal.certified and max(r.rho_upper for r in nominal.results if
                                     0.6 < r.alpha < 0.85) < 0.82, nominal.table()
    ref, span = _staircase(ce152_model)

    def tracks(lib, factors):
        return all(tolerated(simulate(ce152_model, TV, ref, ref.duration,
                                      RandomDelay(0.0, 0.9 * T, seed), library=lib,
                                      plant=NonlinearPlant(ce152_model.plant, T,
                                                           param_scale=factors)), span)
                   for seed in (1, 2, 3))
    assert not tracks(Library("ce152"), {"m_k": 1.1, "k_f": 0.9})     # the shipped C
    lib = Library("ce152", source_dir=tmp_path)
    for _, factors in box_points(box)[1:]:
        assert tracks(lib, factors), factors
    with pytest.raises(CertifyError, match="no node"):
        retune.retuned_tables(tables, {0.76: gains[0.75]})
    with pytest.raises(CertifyError, match="must have shape"):
        retune.retuned_tables(tables, {0.75: gains[0.75][:4]})
    with pytest.raises(CertifyError, match="current estimator"):
        retune.box_gains(loop_for(ce152_model, Library("ce152"), ROBUST), 0.75, box, 0.5 * T)


@pytest.mark.slow
def test_region_by_bisection_is_every_point_computed(ce152_model):
    """The certified region found by bisection over the delay bounds (the rest inferred from
    a certificate or a counterexample) equals every point computed on its own, an OPEN point
    among them (robust at alpha = 0.2, [0, 0.5 T])."""
    from ncsgs.certify.certificate import OPEN, region, region_state
    fractions = (0.05, 0.3, 0.5, 0.7, 0.9)
    opts = Options(cells=4, lyapunov="common", bnb_depth=8, max_split=1)
    loop = loop_for(ce152_model, Library("ce152"), ROBUST)
    T = ce152_model.spec.T
    every = [[region_state(certify_alpha(loop, a, (0.0, f * T), opts)) for f in fractions]
             for a in (0.0, 0.2)]
    assert OPEN in every[1]
    assert region(ce152_model, ROBUST, (0.0, 0.2), fractions, cache=False).tolist() == every
    with pytest.raises(CertifyError, match="fractions must increase"):
        region(ce152_model, ROBUST, (0.0,), (0.5, 0.3))


def test_by_bound_is_the_region_with_what_each_point_proves(ce152_model):
    """limits.by_bound solves every (alpha, bound): its states are the region's, its
    envelope is the smallest decay proved at a bound or above (so it never falls as the
    bound grows), and the gaps it proves after runs of M losses grow with M."""
    from ncsgs.certify.certificate import region, region_state
    from ncsgs.certify.limits import by_bound
    fractions = (0.3, 0.5, 0.7)
    grid = by_bound(ce152_model, ROBUST, (0.0, 0.2), fractions, 0.5, cache=False)
    states = [[region_state(r) for r in row] for row in grid.results]
    assert region(ce152_model, ROBUST, (0.0, 0.2), fractions, cache=False).tolist() == states
    env = grid.envelope()
    for i, row in enumerate(grid.results):
        for j, r in enumerate(row):
            if r.certified:
                assert env[i, j] <= r.rho_upper
                assert all(env[i, j] <= s.rho_upper for s in row[j:] if s.certified)
            elif not any(s.certified for s in row[j:]):
                assert np.isnan(env[i, j])
    assert np.all(np.diff(env[:, :2], axis=1) >= 0)          # both certified up to T/2
    gaps = grid.gaps((1, 2, 3))
    assert np.isfinite(gaps).all() and np.all(np.diff(gaps, axis=1) > 0), gaps
    assert np.isnan(by_bound(ce152_model, ROBUST, (0.0,), (0.3,), cache=False).gaps((1,))).all()
    with pytest.raises(CertifyError, match="drops_at must be one of the fractions"):
        by_bound(ce152_model, ROBUST, (0.0,), fractions, 0.9)
    with pytest.raises(CertifyError, match="fractions must increase"):
        by_bound(ce152_model, ROBUST, (0.0,), (0.5, 0.3))


@pytest.mark.slow
def test_a_finer_certificate_settles_the_region_inside_its_range(ce152_model, monkeypatch):
    """The report seeds each region with the design's own certificate (verify's finer search):
    robust certified on [0, T/2] at alpha = 0 and 0.2 settles the bounds 0.05 ... 0.5 there,
    the OPEN point at 0.2 among them; only 0.7 and 0.9 are solved, as the plain region
    solves them."""
    from ncsgs.certify import certificate as cm
    fractions = (0.05, 0.3, 0.5, 0.7, 0.9)
    cert = certify(ce152_model, ROBUST, (0.0, 0.5 * T), [0.0, 0.2], dense=False, cache=False)
    assert cert.certified
    solved = []
    answers = cm.answers

    def counted(model, design, jobs, *args, **kw):
        solved.extend((a, tau[1] / T) for a, tau, _ in jobs)
        return answers(model, design, jobs, *args, **kw)
    monkeypatch.setattr(cm, "answers", counted)
    seeded = cm.region(ce152_model, ROBUST, (0.0, 0.2), fractions, cache=False, known=[cert])
    assert (seeded[:, :3] == cm.CERTIFIED).all()
    assert {round(f, 9) for _, f in solved} <= {0.7, 0.9}
    plain = cm.region(ce152_model, ROBUST, (0.0, 0.2), fractions, cache=False)
    np.testing.assert_array_equal(seeded[:, 3:], plain[:, 3:])


def test_certificates_are_kept_by_content(ce152_model, tmp_path, monkeypatch):
    """One alpha's answer is stored under a key of the C, design, range, options and code:
    the same call reads it back (a planted number comes back, so it was read, not solved),
    cache=False solves again, another range or option is another key, a damaged file is
    solved again."""
    monkeypatch.setenv("NCSGS_CACHE", str(tmp_path))
    T = ce152_model.spec.T
    opts = Options(cells=2, lyapunov="common")

    def run(tau=(0.0, T), o=opts, cache=True):
        return certify(ce152_model, NDC, tau, [0.5], opts=o, dense=False, workers=1,
                       cache=cache).results[0]

    first = run()
    stored = list((tmp_path / "certificates").glob("*.json"))
    assert len(stored) == 1 and first.certified
    assert json.loads(stored[0].read_text()) == first.to_dict()
    planted = {**first.to_dict(), "rho_upper": 0.123}
    stored[0].write_text(json.dumps(planted))
    assert run().rho_upper == 0.123
    assert run(cache=False).to_dict() == first.to_dict()
    run(tau=(0.0, 0.5 * T))
    run(o=Options(cells=2, lyapunov="common", frozen_grid=21))
    assert len(list((tmp_path / "certificates").glob("*.json"))) == 3
    stored[0].write_text("{not json")
    assert run().to_dict() == first.to_dict()
    # C of the same content key from other tables is another C
    import shutil
    from ncsgs.certify import store
    from ncsgs.runtime.capi import generated_dir
    other = tmp_path / "other"
    shutil.copytree(generated_dir(), other)
    assert store.c_key(other, "ce152") == store.c_key(generated_dir(), "ce152")
    with open(other / "ncsgs_ce152.c", "a") as fh:
        fh.write("/* other gains */\n")
    assert store.c_key(other, "ce152") != store.c_key(generated_dir(), "ce152")


def _scan_one_word_at_a_time(mats, taus, depth, tol, max_nodes):
    """Gripenberg's pruned search as a plain scan (the definition ``branch_and_bound`` keeps)."""
    best = search.Growth((taus[0],), search.spectral_radius(mats[0]))
    frontier, nodes = [((k,), m) for k, m in enumerate(mats)], 0
    for length in range(1, depth + 1):
        nxt = []
        for word, M in frontier:
            g = search.spectral_radius(M) ** (1.0 / length)
            if g > best.growth:
                best = search.Growth(tuple(taus[k] for k in search.primitive(word)), g)
            if length < depth and np.linalg.norm(M, 2) ** (1.0 / length) > best.growth + tol:
                nxt.extend((word + (k,), mats[k] @ M) for k in range(len(mats)))
            nodes += 1
            if nodes > max_nodes:
                return best
        frontier = nxt
    return best


@pytest.mark.parametrize("max_nodes", [7, 100, 200_000])
def test_branch_and_bound_by_lengths_is_the_scan_word_by_word(max_nodes):
    """The stacked search finds the same periodic sequence and growth as the scan, up to
    where the node budget stops it: the same cycle of delays (where it starts may differ:
    its rotations have one growth, and a stacked and a single eigenvalue computation break
    that tie in their last bits differently, by CPU) and the growth to 1e-12."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        mats = [m / max(search.spectral_radius(m), 1e-9) * rng.uniform(0.8, 1.05)
                for m in rng.normal(size=(4, 4, 4))]
        taus = [0.0, 0.001, 0.002, 0.003]
        want = _scan_one_word_at_a_time(mats, taus, 8, 1e-3, max_nodes)
        got = search.branch_and_bound(mats, taus, 8, tol=1e-3, max_nodes=max_nodes)
        rotations = {want.taus[i:] + want.taus[:i] for i in range(len(want.taus))}
        assert got.taus in rotations and abs(got.growth - want.growth) <= 1e-12 * want.growth
