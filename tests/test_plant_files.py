"""Your plant, your rig: plant files, --param overrides, traceability, python-control."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import ROOT, STRICT, cc, ncsgs

from ncsgs.codegen.cache import generated_for
from ncsgs.codegen.generate import generate
from ncsgs.errors import PlantError
from ncsgs.runtime import Library, ReferenceLibrary
from ncsgs.runtime.capi import generated_dir
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic import verify
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plant import Parameter
from ncsgs.symbolic.plants import ce152, get_plant
from ncsgs.symbolic.spec import DesignSpec

PLANTS = ROOT / "examples" / "plants"
NCSGS = str(Path(sys.executable).with_name("ncsgs"))


def test_ce152_file_is_the_built_in_plant(ce152_model):
    """The example file gives exactly the built-in gains, and so the shipped C itself."""
    m = Model(get_plant(str(PLANTS / "ce152.toml")))
    for d in registry.REGISTRY:
        for a in (0.0, 0.35, 1.0):
            tau = 0.004 if d.split is registry.Split.SCHEDULED else None
            for x, y in zip(m.gains(d, a, tau), ce152_model.gains(d, a, tau)):
                np.testing.assert_array_equal(x, y)
    assert generated_for(m) == generated_dir()


def test_dc_motor_arm_verifies():
    m = Model(get_plant(str(PLANTS / "dc_motor_arm.toml")))
    rows = verify.run(m)
    assert len(rows) > 30 and all(r.ok for r in rows), [r.family for r in rows if not r.ok]


def test_make_demo_certifies_every_plant_it_ships():
    """``make demo`` runs ``ncsgs verify`` with its certificates on every built-in plant and
    every example plant file (the CE152 file is the built-in plant, test above)."""
    from ncsgs.symbolic.plants import PLANTS as BUILT_IN
    recipe = (ROOT / "Makefile").read_text().split("\ndemo:")[1].split("\n\n")[0]
    verifies = [line.split("ncsgs verify", 1)[1] for line in recipe.splitlines()
                if "ncsgs verify" in line]
    assert verifies and not any("--no-certify" in v for v in verifies), verifies
    verified = {v.split("--plant")[1].split()[0] if "--plant" in v else "ce152"
                for v in verifies}
    files = {f"examples/plants/{p.name}" for p in PLANTS.glob("*.toml") if p.stem not in BUILT_IN}
    assert set(BUILT_IN) | files <= verified, verified


@pytest.mark.slow
def test_dc_motor_arm_generates_compiles_and_simulates(tmp_path):
    """generate (with its syntheses), compile strictly in double and float, the C equal to the
    NumPy reference backend, and the staircase simulated on the arm."""
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.network import RandomDelay
    from ncsgs.simulation.scenarios import scenario, summary
    m = Model(get_plant(str(PLANTS / "dc_motor_arm.toml")))
    src = generated_for(m)
    for real in ("double", "float"):
        cc(*STRICT, f"-DNCSGS_REAL={real}", "-c", str(src / "ncsgs_dc_motor_arm.c"), "-o",
           str(tmp_path / f"arm_{real}.o"))
    lib, ref = Library("dc_motor_arm", source_dir=src), ReferenceLibrary("dc_motor_arm", src)
    for d in ("digital", "ndc"):
        for a in (0.1, 0.5, 0.9):
            for x, y in zip(lib.gains(d, a), ref.gains(d, a)):
                np.testing.assert_allclose(x, y, rtol=1e-9)
    res = simulate(m, "tv", scenario("steps", m.plant.alpha_range), 4.5,
                   RandomDelay(0.0, 0.9 * m.spec.T, 1), library=lib)
    s = summary(res)
    assert not s["diverged"] and s["ss_error"] < 0.005, s


@pytest.mark.slow
def test_param_override_gives_the_reference_backends_gains():
    """--param m_k=0.0086: a new plant, the same name and prefix; the C's gains are the
    NumPy reference backend's, and differ from the shipped ones.  (The tv gains placed, not
    synthesised: a from-scratch synthesis of the CE152 is test_runtime's, of new plants the
    tests below.)"""
    m = Model(get_plant("ce152", {"m_k": "0.0086", "k_f": "0.62e-6"}), DesignSpec(synthesis="poles"))
    src = generated_for(m)
    assert src != generated_dir() and (src / "ncsgs_ce152.h").exists()
    lib, ref, shipped = Library("ce152", source_dir=src), ReferenceLibrary("ce152", src), Library("ce152")
    for a in (0.2, 0.8):
        K, _ = lib.gains("digital", a)
        np.testing.assert_allclose(K, ref.gains("digital", a)[0], rtol=1e-9)
        assert not np.allclose(K, shipped.gains("digital", a)[0], rtol=1e-4)


def test_overrides_and_parameters():
    p = get_plant("ce152", {"k_f": "0.62e-6"})
    by = {q.name: q for q in p.parameters}
    assert p.name == "ce152" and by["k_f"].value == "0.62e-6"
    assert float(by["k_c"].exact) == pytest.approx(0.62e-6 / 0.2967 ** 2, rel=1e-12)   # recomputed
    assert by["k_i"].value == "0.2967"                     # untouched: not derived from k_f
    for over, msg in (({"nope": "1"}, "has no parameter 'nope'"), ({"k_c": "1"}, "k_c is derived"),
                      ({"m_k": "heavy"}, "must be a number")):
        with pytest.raises(PlantError, match=msg):
            get_plant("ce152", over)
    assert Parameter("k", 2.0).value == "2.0" and Parameter("k", 3).exact == 3
    # a value with many digits is an exact rational beyond int64 (NumPy has no sqrt of it)
    m = Model(get_plant("ce152", {"m_k": str(0.0084 * 0.9)}))         # 0.007560000000000001
    assert m.linearisation(0.5)[2] == pytest.approx(
        Model(get_plant("ce152", {"m_k": "0.00756"})).linearisation(0.5)[2], rel=1e-14)
    with pytest.raises(PlantError, match="value must be a number"):
        Parameter("k", True)


BAD_FILES = {
    'name = "my-arm"': "must be a C identifier",
    'f = "u - q*x1"': "unknown symbols ['q']",
    'f = "-x1 - x2"': "must depend on u",
    'h = "x1**2"': "admissible solutions",
    'f = "u*x1 - x1"\nalpha_range = [0.0, 1.0]': "loses controllability",
    'h = "x2"': "must depend on x1 only",
    # #29: the cause named with the numbers, not "0 admissible solutions" alone
    'u_range = [0.0, 0.7]': "at alpha = 0.775 the equilibrium needs u_ss = 0.775, outside "
                            "u_range [0.0, 0.7]",
    'x1_range = [0.0, 0.7]': "alpha_range [0.1, 1.0] reaches past the stops: at alpha = 0.775",
    'u_range = [0.0, 0.5]': "(u = 0.55, inside u_range [0.0, 0.5]",
}


def _write(tmp_path, change, i):
    base = {"name": '"arm"', "f": '"u - x1 - x2"', "h": '"x1"', "alpha_range": "[0.1, 1.0]",
            "u_range": "[-5.0, 5.0]"}
    for line in change.splitlines():
        k, v = line.split(" = ", 1)
        base[k] = v
    path = tmp_path / f"p{i}.toml"
    path.write_text("[plant]\n" + "".join(f"{k} = {v}\n" for k, v in base.items()))
    return path


def test_bad_plant_files_one_line_exit_2(tmp_path):
    for i, (change, msg) in enumerate(BAD_FILES.items()):
        path = _write(tmp_path, change, i)
        r = ncsgs("verify", "--no-certify", "--plant", str(path))
        assert r.returncode == 2 and msg in r.stderr, (change, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    missing = tmp_path / "missing.toml"
    missing.write_text('[plant]\nname = "a"\nf = "u"\n')
    r = ncsgs("verify", "--plant", str(missing))
    assert r.returncode == 2 and "missing key plant.h" in r.stderr
    r = ncsgs("verify", "--param", "m_k")
    assert r.returncode == 2 and "expected NAME=VALUE, got 'm_k'" in r.stderr
    r = ncsgs("verify", "--no-certify", "--param", "m_k=-0.0086")
    assert r.returncode == 2 and ("--param m_k=-0.0086: m_k is positive in plant ce152 (0.0084); "
                                  "a value that changes its sign is another plant") in r.stderr


GOOD = ('[plant]\nname = "arm"\nf = "u - x1 - x2"\nh = "x1"\nalpha_range = [0.1, 1.0]\n'
        'u_range = [-5.0, 5.0]\n')


@pytest.mark.parametrize("text,msg", [
    ("[plant]\nalpha_rnage = [0.0, 1.0]\n",
     "unknown key plant.alpha_rnage (did you mean plant.alpha_range?)"),
    (GOOD + 'units = { y = "K", time = "s" }\n',
     "unknown key plant.units.time (allowed: x1, x2, u, y, t)"),
    (GOOD + '[parameters]\nm = { value = 1.0, unti = "kg" }\n',
     "unknown key parameters.m.unti (did you mean parameters.m.unit?)"),
    (GOOD + '[parameter]\nm = 1.0\n', "unknown key parameter (did you mean parameters?)"),
], ids=["plant key", "unit key", "parameter key", "table"])
def test_unknown_keys_are_named_with_the_nearest_valid_one(tmp_path, text, msg):
    """#29: a typo in a plant file is named, at whatever level, with the key it was meant to
    be (before a 'missing key' that it caused)."""
    path = tmp_path / "typo.toml"
    path.write_text(text)
    r = ncsgs("verify", "--no-certify", "--plant", str(path))
    assert r.returncode == 2 and msg in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_header_and_card_record_the_plant_and_the_command():
    import json
    m = Model(get_plant("ce152", {"m_k": "0.0086"}), DesignSpec(T=0.005))
    from ncsgs.codegen.generate import regenerate_command
    assert regenerate_command(m) == "ncsgs generate --plant ce152 --param m_k=0.0086 --T 0.005"
    # the shipped files are what generate(Model(ce152())) writes (test_codegen holds them equal)
    h = (ROOT / "generated" / "ncsgs_ce152.h").read_text()
    assert "Regenerate with:  ncsgs generate --plant ce152\n" in h
    assert "m_k = 0.0084 kg" in h and "Content key:" in h
    card = json.loads((ROOT / "generated" / "ncsgs_ce152_model.json").read_text())
    assert card["regenerate"] == "ncsgs generate --plant ce152"
    # a plant file: its path as given (not its source = "..." citation) and the overrides
    path = str(PLANTS / "ce152.toml")
    m = Model(get_plant(path, {"m_k": "0.0086", "k_f": "0.62e-6"}))
    assert regenerate_command(m) == (f"ncsgs generate --plant {path} --param k_f=0.62e-6 "
                                     "--param m_k=0.0086")
    # a derived value for people: a decimal, not the exact fraction it is computed as
    k_c = {p.name: p for p in get_plant("ce152", {"k_f": "0.62e-6"}).parameters}["k_c"]
    assert "/" in k_c.value and "/" not in k_c.decimal
    assert float(k_c.decimal) == pytest.approx(float(k_c.exact), rel=1e-9)
    assert {"name": "m_k", "value": "0.0084", "unit": "kg", "description": "ball mass"} in card["parameters"]


def test_python_control_closed_loop_has_the_designed_poles():
    control = pytest.importorskip("control")
    from ncsgs import interop
    m = Model(ce152(), DesignSpec(synthesis="poles"))
    lib = Library("ce152", source_dir=generated_for(m))
    for d, tau in ((registry.DIGITAL, None), (registry.NDC, None), (registry.TV, 0.004)):
        for a in (0.2, 0.7):
            sys_ = interop.closed_loop(m, d, a, tau, library=lib)
            want = np.r_[d.feedback_poles(m.spec), d.observer_poles(m.spec)]
            want = np.r_[want, np.zeros(sys_.nstates - len(want))]
            # characteristic polynomials: repeated poles make the roots themselves ill-conditioned
            np.testing.assert_allclose(np.poly(sys_.A), np.real(np.poly(want)), atol=1e-9)
            assert control.dcgain(sys_) == pytest.approx(1.0, rel=1e-9)    # integral action
    p = interop.plant(m, 0.5)
    assert p.nstates == 2 and p.dt == 0
    dsys = interop.discrete(m, 0.5, 0.004)
    assert dsys.dt == m.spec.T and dsys.nstates == 3


OVEN = ('[plant]\nname = "oven"\nf = "(k*u - x1)/(t1*t2) - (t1 + t2)/(t1*t2)*x2"\nh = "x1"\n'
        'alpha_range = [20.0, 200.0]\nu_range = [0.0, 300.0]\n'
        '[parameters]\nk = 1.0\nt1 = 300.0\nt2 = 60.0\n')


def test_a_design_that_does_not_fit_the_plant_says_what_would(tmp_path):
    """#29: the CE152's default design on a thermal plant 2400x slower is named, with a
    settling time and T that fit (and the built-in and example plants get no warning)."""
    path = tmp_path / "oven.toml"
    path.write_text(OVEN)
    msg = Model(get_plant(str(path))).spec_fit()
    assert msg is not None and "does not fit plant oven" in msg
    assert "time constants 60 .. 300 s" in msg and "try --settling-time 240 --T 24" in msg
    assert Model(get_plant(str(path)), DesignSpec(settling_time=240, T=24)).spec_fit() is None
    for name in ("ce152", "pendulum", str(PLANTS / "dc_motor_arm.toml")):
        assert Model(get_plant(name)).spec_fit() is None, name
    r = ncsgs("verify", "--no-certify", "--plant", str(path), "--settling-time", "240", "--T", "24")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    r = ncsgs("verify", "--no-certify", "--plant", str(path))
    assert "ncsgs: warning: the design (settling 0.1 s, T = 0.01 s) does not fit" in r.stderr


def test_named_references_scale_with_the_settling_time(ce152_model):
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.scenarios import scenario
    base, slow = scenario("steps"), scenario("steps", time_scale=2400.0)
    assert slow.duration == pytest.approx(2400 * base.duration)
    assert slow(np.array([0.6 * 2400]))[0] == base(np.array([0.6]))[0]
    ramp = scenario("ramp", (20.0, 200.0), 2400.0)
    assert ramp.duration == pytest.approx(2400 * scenario("ramp").duration)
    with pytest.raises(ValueError, match="time_scale must be > 0"):
        scenario("steps", time_scale=0.0)
    with pytest.raises(ValueError, match="not two samples of T = 0.01 s"):
        simulate(ce152_model, "digital", base, 0.012)


def test_figures_name_the_plant_s_own_output(tmp_path):
    """#29: the axes say what y and u are for this plant (``labels``), not "position"."""
    from ncsgs.simulation.figures import axis_label
    path = tmp_path / "oven.toml"
    path.write_text(OVEN.replace('u_range = [0.0, 300.0]\n', 'u_range = [0.0, 300.0]\n'
                                 'units = { y = "K", u = "W" }\n'
                                 'labels = { y = "temperature", u = "heater power" }\n'))
    p = get_plant(str(path))
    assert axis_label("y", p.units, p.labels) == "temperature y [K]"
    assert axis_label("u", p.units, p.labels) == "heater power u [W]"
    assert axis_label("y", {"y": "K"}) == "output y [K]"             # no labels: neutral
    assert get_plant("ce152").labels["y"] == "position"
    path.write_text(OVEN.replace('u_range = [0.0, 300.0]\n', 'u_range = [0.0, 300.0]\n'
                                 'labels = { x = "temperature" }\n'))
    r = ncsgs("verify", "--no-certify", "--plant", str(path))
    assert r.returncode == 2 and "unknown key plant.labels.x (allowed: y, u)" \
        in r.stderr, r.stderr


DUFFING = ('[plant]\nname = "duffing"\nf = "(u - c*x2 - k*x1 - k3*x1**3)/m"\nh = "x1"\n'
           'alpha_range = [0.0, 0.02]\nu_range = [-5.0, 10.0]\n'
           '[parameters]\nm = 0.05\nc = 0.5\nk = 200.0\nk3 = 2.0e5\n')
SHIP = ('[plant]\nname = "ship"\nf = "(K*u - x2)/Ts"\nh = "x1"\nalpha_range = [-1.0, 1.0]\n'
        'u_range = [-0.6, 0.6]\n[parameters]\nK = 0.1\nTs = 20.0\n')


@pytest.mark.slow
def test_plants_it_was_not_tuned_to_get_a_design_that_tracks(tmp_path):
    """#29: a hardening spring (poles 63-94 rad/s, lightly damped) with the default design and
    a ship's heading (Nomoto, an integrator and a 20 s time constant) with the settling time
    and T its refusal names: every shipped controller tracks its own staircase on the
    nonlinear plant (generate's check), digital and tv among them."""
    from ncsgs.codegen.cache import library_for
    from ncsgs.simulation.tracking import own_staircase
    duffing, ship = tmp_path / "duffing.toml", tmp_path / "ship.toml"
    duffing.write_text(DUFFING)
    ship.write_text(SHIP)
    r = ncsgs("generate", "--plant", str(ship), "--out", str(tmp_path / "no"))
    assert r.returncode == 2 and "try --settling-time 80 --T 8" in r.stderr, r.stderr
    for path, spec in ((duffing, DesignSpec()), (ship, DesignSpec(settling_time=80.0, T=8.0))):
        model = Model(get_plant(str(path)), spec)
        assert model.spec_fit() is None
        rows = own_staircase(model, library_for(model))
        assert {n.split(" (")[0] for n, _ in rows} >= {"digital", "time-varying, certified"}
        assert all(why is None for _, why in rows), (path.name, rows)
