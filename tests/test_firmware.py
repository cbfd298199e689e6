"""The generated controller in Cortex-M4F firmware under QEMU, against the host build."""

import importlib.util
import shutil
import sys

import pytest

from helpers import ROOT

spec = importlib.util.spec_from_file_location(
    "firmware", ROOT / "examples" / "firmware" / "cortex-m4" / "firmware.py")
firmware = importlib.util.module_from_spec(spec)
sys.modules["firmware"] = firmware          # dataclasses look their module up there
spec.loader.exec_module(firmware)



@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """The whole firmware run; fails (not skips) without the tools: make test installs them."""
    missing = firmware.missing_tools()
    assert not missing, (f"ARM toolchain / QEMU not installed ({', '.join(missing)}): run "
                         "'make test' (apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                         "qemu-system-arm)")
    return firmware.run_all(tmp_path_factory.mktemp("fw"), log=lambda *a: None)


@pytest.mark.slow
def test_target_matches_host(report):
    a = report["agreement"]
    assert len(a["double target vs host (relative)"]) == 8          # replay + loop, 4 designs
    assert max(a["double target vs host (relative)"].values()) <= 1e-12
    assert max(a["float target vs float host (relative)"].values()) <= 1e-6
    loops = [v for k, v in a["float target vs double host (abs, MU)"].items() if k.startswith("loop")]
    assert max(loops) <= firmware.bound_float()
    assert firmware.check(report)


@pytest.mark.slow
def test_float_build_has_no_double_runtime(report):
    assert report["double_routines_float"] == []
    math = [f for f in report["controller_float_undefined"] if not f.startswith("mem")]
    assert math and all(f.endswith("f") for f in math)      # expf, expm1f, ...: float libm only
    assert any(r.startswith("__aeabi_d") for r in report["double_routines_double"])


@pytest.mark.slow
def test_embedded_cost(report):
    lib = __import__("ncsgs.runtime", fromlist=["Library"]).Library("ce152")
    assert report["sizeof_ctrl_double"] == lib.ctrl_size              # host and target agree
    assert report["sizeof_ctrl_float"] * 2 == report["sizeof_ctrl_double"]       # 4-byte vs 8-byte reals
    s = report["sizes"]
    assert s["float -Os"]["text"] < s["float -O2"]["text"] < s["double -Os"]["text"]
    assert all(v["data"] == 0 and v["bss"] == 0 for v in s.values())    # no static state
    assert 0 < report["stack"]["float"]["step_tv_bytes"] < 640     # 472 before the reference plan
    # 9 KiB of flash for the certified tv in a firmware that calls it (gain tables included)
    fp = report["footprint_one_design"]
    # (7186 B before the reference plan: its RK4, the plant dynamics and the plan gain add 1.5 KB)
    assert fp["float"]["tv"] <= 9216 and fp["float"]["tv"] < s["float -Os"]["text"]
    assert all(0 < v < fp["double"][d] for d, v in fp["float"].items())
    # the certified tv's table look-up is no dearer than the thesis's closed-form kernel (1075)
    assert 500 < report["instructions_step_tv"]["float"] <= 1075
    assert report["instructions_step_tv"]["double"] > 10 * report["instructions_step_tv"]["float"]


def test_missing_tool_message(monkeypatch):
    """Needs no tools: the message names what is missing."""
    monkeypatch.setattr(shutil, "which", lambda t: None)
    with pytest.raises(firmware.FirmwareError, match="missing tools: arm-none-eabi-gcc"):
        firmware.run_all(ROOT / "build" / "never")


@pytest.mark.slow
def test_another_plant_builds_and_agrees_in_double(tmp_path):
    """--plant: the firmware of the pendulum (generated into the cache, prefix
    ncsgs_pendulum_) runs on the target and agrees with the host in double.  Its float
    build does not agree bit for bit: its dynamics call sinf, and newlib's differs from
    glibc's in the last bit (measured 9e-5 relative in the loop runs)."""
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import pendulum
    src = firmware.Source.of(Model(pendulum()))
    rep = firmware.run_all(tmp_path, log=lambda *a: None, src=src)
    assert rep["plant"] == "pendulum" and src.prefix == "ncsgs_pendulum"
    assert max(rep["agreement"]["double target vs host (relative)"].values()) <= 1e-12
    assert 0 < rep["instructions_step_tv"]["float"] < 2000
    assert all(v["data"] == 0 and v["bss"] == 0 for v in rep["sizes"].values())


def test_cli_plant_option_errors():
    """A bad plant is one line and exit 2 (no tools needed)."""
    assert firmware.main(["--plant", "nosuch"]) == 2


@pytest.mark.slow
def test_node_on_the_target_is_its_twin(report):
    """The generated node in the firmware: a scripted session of samples, genuine and hostile
    datagrams and command queries prints, line for line and frame for frame, what the twin
    does in both builds, and every sample frame the target signed verifies on the host."""
    node = report["node"]
    assert set(node["session"]) == {f"{d} {r}" for d in firmware.NODE_DESIGNS
                                    for r in ("double", "float")}
    for run in node["session"].values():
        assert run["equal_to_twin"], run["first_difference"]
        assert run["operations"] > 300 and run["frames_decoded_on_host"] == 120
        assert all(int(c) > 0 for c in run["rejected"].split()[1:8])     # hostile frames refused


@pytest.mark.slow
def test_node_embedded_cost(report):
    """What the node costs on a Cortex-M4F (measured: float -Os 3108 B of flash, no RAM of
    its own, 304 B struct, about 1380 instructions to check and take a command frame, 1205 to
    sample and sign): small beside the controller, and no double routine in the float build."""
    node = report["node"]
    s = node["sizes"]
    assert all(v["data"] == 0 and v["bss"] == 0 for v in s.values())
    assert s["float -Os"]["text"] <= 3500
    assert node["double_routines_float"] == [] and node["stack"]["float"]["libm_calls"] == []
    assert node["sizeof_node_float"] <= 320 and node["stack"]["float"]["node_receive_bytes"] < 200
    for real in ("float", "double"):
        assert 800 < node["instructions"][real]["receive"] < 2000
        assert 800 < node["instructions"][real]["sample"] < 2000
