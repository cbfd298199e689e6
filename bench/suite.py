"""``ncsgs bench``: what one control step costs, side by side with the alternatives.

Every comparison is measured in the same run and reported as a ratio; instruction counts
come from ``valgrind --tool=callgrind`` (deterministic), times from ``time.perf_counter`` /
``CLOCK_MONOTONIC`` (noisy: read the ratios).  The pieces: ``measure`` (the C in a tight
loop, callgrind, the arithmetic floor), ``baselines`` (ctypes, the NumPy twin, SciPy +
python-control without ncsgs, CasADi), ``timing`` (generation, simulation, batches,
certificates), ``report`` (BENCHMARKS.md).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from ncsgs.codegen.cache import generated_for
from ncsgs.errors import ToolMissingError
from ncsgs.pool import cores
from ncsgs.runtime import Library, ReferenceLibrary
from ncsgs.runtime.capi import load_card
from ncsgs.simulation import nmpc, tracking
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152

from . import baselines
from .measure import (DESIGNS, FIXED, HEADLINE, build_casadi_loop, build_loop, c_loop_ns,
                      callgrind_instructions, floor_ops, libm_instructions, machine, poles_model)
from .report import format_markdown, format_plant_markdown
from .timing import certify_seconds, generation_seconds, run_batch, sim_throughput


def _require_valgrind():
    if shutil.which("valgrind") is None:
        raise ToolMissingError("valgrind not found (Debian: apt-get install valgrind)")


def _c_steps(exe, nt, ni) -> dict:
    """ns and instructions per step of every design in ``exe``, r moving and r constant."""
    return {des: {"ns": c_loop_ns(exe, des, nt), "instructions": callgrind_instructions(exe, des, ni),
                  "ns_fixed": c_loop_ns(exe, des, nt, period=FIXED),
                  "instructions_fixed": callgrind_instructions(exe, des, ni, period=FIXED)}
            for des in DESIGNS}


def nmpc_comparison(model, lib) -> dict:
    """The NMPC anchor beside the generated controllers (``simulation.nmpc``): the tracking
    metrics, the tolerated levels of the robustness sweeps, microseconds per NMPC step."""
    shipped = [r for r in tracking.runs(model, lib) if r.shaped]
    rows = shipped + nmpc.tracking_rows(model, lib)
    return {"horizon": nmpc.HORIZON,
            "tracking": [{"label": r.label, "nmpc": bool(r.mode), **tracking.metrics(r)}
                         for r in rows],
            "robustness": [{"sweep": sw.name, "unit": sw.unit, "levels": lv}
                           for sw, lv in nmpc.robustness_rows(model, lib)],
            "cost_us": nmpc.step_cost(model, lib)}


def run(out_dir: Path, quick=False, batch_runs=1000, log=print) -> dict:
    """The whole suite; writes BENCHMARKS.md and benchmarks.json into ``out_dir``; returns
    the numbers."""
    _require_valgrind()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    res = {"machine": machine()}
    poles_dir = generated_for(poles_model())
    nt, ni = (200_000, 5000) if quick else (1_000_000, 20000)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        res["c"] = {real: _c_steps(build_loop(d, real), nt, ni) for real in ("double", "float")}
        res["c_poles"] = {real: _c_steps(build_loop(d, real, poles_dir), nt, ni)[HEADLINE]
                          for real in ("double", "float")}
        log("C loop done")
        if quick:
            return res
        res["libm"] = libm_instructions(d)
        exe = build_casadi_loop(d, Model(ce152()))
        res["casadi_c"] = {des: {"ns": c_loop_ns(exe, des, nt // 5),
                                 "instructions": callgrind_instructions(exe, des, ni // 4)}
                           for des in DESIGNS}
        log("CasADi's C done")
    lib, ref = Library("ce152"), ReferenceLibrary("ce152")
    res["ctypes_ns"] = {des: baselines.ctypes_step_ns(lib, des) for des in DESIGNS}
    res["controller_api_ns"] = {des: baselines.controller_api_ns(lib, des) for des in DESIGNS}
    res["reference_ns"] = {des: baselines.reference_step_ns(ref, des) for des in DESIGNS}
    res["naive_tv_ns"] = baselines.naive_tv_step_ns()
    res["casadi_tv_ns"], f = baselines.casadi_step_ns(poles_model())
    L_ca = np.array(f(0.35, 0.004)[0]).ravel()
    L_c = Library("ce152", source_dir=poles_dir).gains(registry.TV, 0.35, 0.004)[0]
    res["casadi_check_rel"] = float(np.max(np.abs(L_ca - L_c) / np.abs(L_c)))
    log("Python-side alternatives done")
    for key, m in (("floor", Model(ce152())), ("floor_poles", poles_model())):
        fl = floor_ops(m)
        fl["instructions"] = fl["flops"] + sum(res["libm"][k] * v
                                               for k, v in fl["transcendental"].items())
        res[key] = fl
    res["generation"] = {p: generation_seconds(p) for p in ("ce152", "pendulum")}
    log("generation timing done")
    res["sim"] = {s: sim_throughput(s) for s in (40, 20)}
    res["certify"] = certify_seconds()
    log("certificates done")
    t0 = time.perf_counter()
    errs = run_batch(range(batch_runs), "process")
    res["batch"] = {"runs": batch_runs, "wall_s": time.perf_counter() - t0, "substeps": 20,
                    "max_ramp_error": float(np.max(errs)), "workers": cores()}
    log("batch done")
    res["nmpc"] = nmpc_comparison(Model(ce152()), lib)
    log("NMPC done")
    (out_dir / "BENCHMARKS.md").write_text(format_markdown(res))
    (out_dir / "benchmarks.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    return res


def run_plant(out_dir: Path, model, quick=False, log=print) -> dict:
    """The generated C of ``model`` (any plant, design options) in the tight C loop: ns and
    callgrind instructions per step of every design, double and float, with the reference
    moving and at rest.  Writes BENCHMARKS_<plant>.md into ``out_dir``; the comparisons with
    the other implementations are the CE152's (``run``)."""
    _require_valgrind()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gen = generated_for(model)
    name = model.plant.name
    res = {"machine": machine(), "plant": name, "regenerate": load_card(gen, name)["regenerate"]}
    nt, ni = (200_000, 5000) if quick else (1_000_000, 20000)
    with tempfile.TemporaryDirectory() as d:
        res["c"] = {real: _c_steps(build_loop(Path(d), real, gen, name), nt, ni)
                    for real in ("double", "float")}
    log("C loop done")
    (out_dir / f"BENCHMARKS_{name}.md").write_text(format_plant_markdown(res))
    return res
