#!/usr/bin/env python3
"""Build the Cortex-M4F firmware, run it under QEMU, compare with the host, report its cost.

    python examples/firmware/cortex-m4/firmware.py [--out build/firmware] [--plant P] [--param N=V]
                                                   [design options of ncsgs generate | --generated DIR]

Steps (each a function, used by tests/test_firmware.py):

1. ``make_sequence``: a recorded (y, r, tau) sequence from closed-loop
   simulations of the controllers on the nonlinear plant;
2. ``build``: the same ``main.c`` + ``ncsgs_<plant>.c`` (the shipped ``generated/`` for the
   default CE152 design, else the C of exactly the model asked for) for the target
   (arm-none-eabi-gcc, -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard,
   newlib-nano + semihosting) and for the host, in double and float;
3. ``run_qemu``: the firmware on QEMU's mps2-an386 (Cortex-M4) with semihosting;
4. ``compare``: target vs host, bit patterns decoded;
5. ``cost``: flash/RAM of the controller object (-Os, -O2), sizeof(ctrl), stack
   (-fstack-usage along the call graph), instructions of one step_tv (QEMU
   TB trace with one instruction per TB), and the float link map checked for
   double-precision runtime routines (__aeabi_d*).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ncsgs.cliargs import add_design_args, model_from_args
from ncsgs.codegen.cache import generated_for
from ncsgs.errors import NcsgsError
from ncsgs.runtime import Library
from ncsgs.runtime.node import NodeCard
from ncsgs.simulation.closed_loop import simulate
from ncsgs.simulation.network import NoDelay, RandomDelay
from ncsgs.simulation.scenarios import staircase
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.plants import ce152

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(HERE))
import node_session  # noqa: E402  (beside this file)

GENERATED = ROOT / "generated"
TARGET_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-ld", "arm-none-eabi-size", "arm-none-eabi-nm",
         "qemu-system-arm")
#: float32 target vs double host, |u_f - u_d| in MU (u in [0, 0.5]); see bound_float().
QEMU = ["qemu-system-arm", "-M", "mps2-an386", "-cpu", "cortex-m4", "-nographic",
        "-monitor", "none", "-serial", "none", "-semihosting-config", "enable=on,target=native"]


class FirmwareError(NcsgsError, RuntimeError):
    pass


@dataclass(frozen=True)
class Source:
    """The generated C that the firmware builds: its folder, the model it was made from."""

    dir: Path
    model: object                  # ncsgs.symbolic.model.Model

    @property
    def prefix(self) -> str:
        return f"ncsgs_{self.model.plant.name}"

    @property
    def c_file(self) -> Path:
        return self.dir / f"{self.prefix}.c"

    @property
    def node_file(self) -> Path:
        return self.dir / f"{self.prefix}_node.c"

    @classmethod
    def of(cls, model):
        """The C of ``model``, generated into the content-keyed cache (``ncsgs.codegen.cache``)."""
        return cls(Path(generated_for(model)).resolve(), model)


def missing_tools():
    return [t for t in TOOLS if shutil.which(t) is None]


def _run(cmd, **kw):
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)
    if r.returncode != 0:
        raise FirmwareError(f"{' '.join(map(str, cmd))}\n{r.stderr}{r.stdout[-2000:]}")
    return r


#: the designs main.c runs, in its order
DESIGNS = ("digital", "ndc", "tv", "robust")


def make_sequence(path: Path, src: Source, n: int = 300, n_replay: int = 25,
                  alpha0: float = 0.35, seed: int = 4):
    """Write ``sequence.h`` (see main.c): the plant's header and function names, a replay
    window recorded from closed-loop runs on the nonlinear plant (digital: no delay, ndc:
    buffered random delay, tv: known random delay, robust: random delay in [0, T/2] told
    one sample late), and the linearised plant at ``alpha0`` (a fraction of the design
    range of alpha) with Gd0, Gd1 per step."""

    model = src.model
    T = model.spec.T
    lo, hi = (float(v) for v in model.plant.alpha_range)
    span = hi - lo
    alpha0 = lo + alpha0 * span
    ref = staircase(lo + 0.3 * span, lo + 0.4 * span, 0.1 * span, 5 * T)   # a step after 5 samples
    nets = {"digital": NoDelay(), "ndc": RandomDelay(0.0, T, seed),
            "tv": RandomDelay(0.0, 0.9 * T, seed), "robust": RandomDelay(0.0, 0.5 * T, seed)}
    lib = Library(model.plant.name, source_dir=src.dir)
    runs = {d: simulate(model, d, ref, n_replay * T, net, library=lib) for d, net in nets.items()}
    r_loop = alpha0 + span * (0.01 * (np.arange(n) >= 20) - 0.02 * (np.arange(n) >= 150))
    # the delay of each step in the linear loop, as the plant sees it
    taus = {"digital": np.zeros(n), "ndc": np.full(n, T),
            "tv": RandomDelay(0.0, 0.9 * T, seed).delays(n, T)[0],
            "robust": RandomDelay(0.0, 0.5 * T, seed).delays(n, T)[0]}

    def lits(v, wrap="NCSGS_LIT"):
        return ",\n".join(f"    {wrap}({float(x).hex()})" if wrap else f"    {float(x).hex()}"
                           for x in np.ravel(v))
    Phi, _ = model.zoh(alpha0)
    gd = []
    for d in DESIGNS:
        g0, g1 = model.delay_input(alpha0, taus[d])
        gd.append(np.hstack([g0, g1]))
    x1s, us = (float(v) for v in model.equilibrium(alpha0))
    c1 = float(model.linearisation(alpha0)[3])
    nd = len(DESIGNS)

    def rows(arrays):
        return ",\n".join("  {\n" + lits(a) + "\n  }" for a in arrays)
    names = "".join(f"#define STEP_{d.upper()} {src.prefix}_step_{d}\n" for d in DESIGNS)
    text = ("/* Written by firmware.py; see main.c. */\n"
            f'#include "{src.prefix}.h"\n'
            f"#define CTRL {src.prefix}_ctrl\n#define CTRL_INIT {src.prefix}_init\n{names}"
            f"#define N_DESIGNS {nd}\n#define REPLAY_N {n_replay}L\n"
            f"static const ncsgs_real rep_y[{nd}][{n_replay}] = {{\n"
            f"{rows(runs[d].y for d in DESIGNS)}\n}};\n"
            f"static const ncsgs_real rep_r[{n_replay}] = {{\n{lits(runs['tv'].r)}\n}};\n"
            f"static const ncsgs_real rep_tau[{nd}][{n_replay}] = {{\n"
            f"{rows(runs[d].tau for d in DESIGNS)}\n}};\n"
            f"#define SEQ_N {n}L\n"
            f"static const ncsgs_real seq_r[{n}] = {{\n{lits(r_loop)}\n}};\n"
            f"static const ncsgs_real seq_tau[{nd}][{n}] = {{\n"
            f"{rows(taus[d] for d in DESIGNS)}\n}};\n"
            f"#define PLANT_C1 ({c1.hex()})\n#define PLANT_X1SS ({x1s.hex()})\n"
            f"#define PLANT_USS ({us.hex()})\n"
            f"static const double plant_phi[4] = {{\n{lits(Phi, '')}\n}};\n"
            f"static const double plant_gd[{nd}][{n}][4] = {{\n{lits(np.array(gd), '')}\n}};\n")
    path.write_text(text)
    return runs


def build(out: Path, src: Source, real: str, target: bool, count_only=False,
          program: str = "main.c", defines=(), name=None) -> Path:
    """Compile ``program`` (main.c: the controllers; node_main.c: the node) with the generated
    C it needs; return the executable."""
    out.mkdir(parents=True, exist_ok=True)
    name = name or f"{'fw' if target else 'host'}-{real}{'-count' if count_only else ''}"
    exe = out / (name + (".elf" if target else ""))
    common = [f"-DNCSGS_REAL={real}", f"-I{src.dir}", f"-I{out}", "-std=c99", "-O2",
              "-Wall", "-Wextra"] + (["-DCOUNT_ONLY"] if count_only else []) + \
        [f"-D{d}" for d in defines]
    srcs = [HERE / program, src.node_file if program == NODE_PROGRAM else src.c_file]
    if target:
        _run(["arm-none-eabi-gcc", *TARGET_FLAGS, *common, "-ffunction-sections",
              "-fdata-sections", "--specs=nano.specs", "--specs=rdimon.specs",
              "-T", HERE / "mps2_an386.ld", HERE / "startup.c", *srcs, "-lm",
              f"-Wl,-Map={exe.with_suffix('.map')}", "-Wl,--gc-sections", "-o", exe])
    else:
        _run(["gcc", *common, *srcs, "-lm", "-o", exe])
    return exe


def run_qemu(elf: Path, extra=(), timeout=300) -> str:
    return _run([*QEMU, *extra, "-kernel", elf], timeout=timeout).stdout


def run_host(exe: Path) -> str:
    return _run([exe], timeout=120).stdout


def parse(output: str, real: str) -> dict:
    """{'replay digital': array of u, ..., 'loop tv': ...} decoded from the bit patterns."""
    fmt, width = (">f", 8) if real == "float" else (">d", 16)
    out = {}
    for m in re.finditer(rf"^(replay|loop) ({'|'.join(DESIGNS)}) (\d+) ([0-9a-f]{{{width}}})$",
                         output, re.M):
        out.setdefault(f"{m.group(1)} {m.group(2)}", []).append(
            struct.unpack(fmt, bytes.fromhex(m.group(4)))[0])
    if "done" not in output or len(out) != 2 * len(DESIGNS):
        raise FirmwareError(f"unexpected firmware output:\n{output[-1000:]}")
    return {k: np.array(v) for k, v in out.items()}


def compare(a: dict, b: dict) -> dict:
    """{run: max |a - b| / max |b|} over the samples."""
    return {k: float(np.max(np.abs(a[k] - b[k])) / np.max(np.abs(b[k]))) for k in b}


def max_abs(a: dict, b: dict) -> dict:
    return {k: float(np.max(np.abs(a[k] - b[k]))) for k in b}


def bound_float(u_range=(0.0, 0.5)) -> float:
    """Bound on |u_float - u_double| (in u's units) for the recorded sequence.

    In closed loop (the ``loop`` runs).  The float build evaluates the design
    functions with a normwise relative error below 1e-5 (tests/test_runtime.py,
    measured 2.3e-6); u is a combination of those gains with the state and of
    u_ss, w, all inside the actuator range (CE152: [0, 0.5]), so one step errs by at
    most ~1e-5 max |u|, and the closed loop (all poles inside |z| < 0.68)
    does not accumulate it beyond that order.  Bound: 1e-5 max |u| (CE152: 5e-6 MU).
    """
    return 1e-5 * max(abs(float(v)) for v in u_range)


def sizes(out: Path, src: Source, c_file=None, name="ctrl") -> dict:
    """arm-none-eabi-size of the object of ``c_file`` (the controller's) at -Os and -O2, float
    and double."""
    res = {}
    for real in ("float", "double"):
        for opt in ("-Os", "-O2"):
            obj = out / f"{name}-{real}{opt}.o"
            _run(["arm-none-eabi-gcc", *TARGET_FLAGS, "-std=c99", opt, f"-DNCSGS_REAL={real}",
                  f"-I{src.dir}", "-c", c_file or src.c_file, "-o", obj])
            line = _run(["arm-none-eabi-size", obj]).stdout.splitlines()[1].split()
            res[f"{real} {opt}"] = {"text": int(line[0]), "data": int(line[1]), "bss": int(line[2])}
    return res


def footprints(out: Path, src: Source) -> dict:
    """Flash of the controller in a firmware that calls one design (init, step, step_ex,
    command_lost): the -Os object with -ffunction-sections, garbage-collected by a
    relocatable link that keeps those symbols ({real: {design: text bytes}})."""
    res = {}
    for real in ("float", "double"):
        obj = out / f"ctrl-{real}-sections.o"
        _run(["arm-none-eabi-gcc", *TARGET_FLAGS, "-std=c99", "-Os", f"-DNCSGS_REAL={real}",
              "-ffunction-sections", "-fdata-sections", f"-I{src.dir}", "-c",
              src.c_file, "-o", obj])
        res[real] = {}
        for d in DESIGNS:
            kept = out / f"ctrl-{real}-{d}.o"
            keep = [a for f in ("init", f"step_{d}", f"step_{d}_ex", "command_lost")
                    for a in ("-u", f"{src.prefix}_{f}")]
            _run(["arm-none-eabi-ld", "-r", "--gc-sections", *keep, obj, "-o", kept])
            res[real][d] = int(_run(["arm-none-eabi-size", kept]).stdout.splitlines()[1].split()[0])
    return res


def stack(out: Path, src: Source, real: str, c_file=None, roots=("step_tv",)) -> dict:
    """Worst-case stack of each of ``roots`` (functions of ``c_file``, default the controller):
    the sum of -fstack-usage frames along the deepest path."""
    c_file = c_file or src.c_file
    d = out / f"su-{real}-{c_file.stem}"
    d.mkdir(parents=True, exist_ok=True)
    _run(["arm-none-eabi-gcc", *TARGET_FLAGS, "-std=c99", "-O2", f"-DNCSGS_REAL={real}",
          "-fstack-usage", "-fcallgraph-info", f"-I{src.dir}", "-c", c_file,
          "-o", d / "c.o"], cwd=d)
    frames = {}
    for line in (d / "c.su").read_text().splitlines():
        m = re.match(r".*:(\w+)\s+(\d+)\s+(\w+)", line)
        if m:
            frames[m.group(1)] = int(m.group(2))
    edges = {}
    for a, b in re.findall(r'edge: \{ sourcename: "(?:[^":]*:)?(\w+)" targetname: "(?:[^":]*:)?(\w+)"',
                           (d / "c.ci").read_text()):
        edges.setdefault(a, set()).add(b)
    external = set()

    def worst(f, seen=()):
        if f not in frames:
            external.add(f)
            return 0
        return frames[f] + max([worst(g, seen + (f,)) for g in edges.get(f, ()) if g not in seen] or [0])
    out_ = {f"{r}_bytes": worst(f"{src.prefix}_{r}") for r in roots}
    return {**out_, "libm_calls": sorted(external)}


def count_instructions(out: Path, src: Source, real: str, program="main.c", defines=(),
                       name=None) -> int:
    """Instructions executed between the markers (main.c: one step_tv; node_main.c: the call
    ``defines`` select) on the target (QEMU, one instruction per TB)."""
    elf = build(out, src, real, target=True, count_only=program == "main.c", program=program,
                defines=defines, name=name)
    nm = _run(["arm-none-eabi-nm", elf]).stdout
    addr = {n: int(a, 16) & ~1 for a, t, n in re.findall(r"^([0-9a-f]+) (\w) (\w+)$", nm, re.M)}
    begin, end = addr["ncsgs_bench_begin"], addr["ncsgs_bench_end"]
    log = out / f"trace-{elf.stem}.log"
    run_qemu(elf, ["-singlestep", "-d", "exec,nochain", "-D", log], timeout=600)
    pcs = [int(m, 16) for m in re.findall(r"Trace \d+: \w+ \[\w+/([0-9a-f]+)/", log.read_text())]
    log.unlink()
    i0 = pcs.index(begin)
    i1 = pcs.index(end, i0)
    # count from the instruction after begin returns to the call of end:
    # the markers' own instructions (2-3 each) are excluded below
    begin_len = next(k for k in range(i0, i1) if pcs[k + 1] < begin or pcs[k + 1] > begin + 16) - i0 + 1
    return i1 - i0 - begin_len


#: the node's program, the designs its session runs, its safe_after and u0
NODE_PROGRAM = "node_main.c"
NODE_DESIGNS = ("ndc", "robust")
NODE_SAFE_AFTER = 8
NODE_U0 = 0.25


def node_firmware(out: Path, src: Source, log=print) -> dict:
    """The generated node on the target: a scripted session (node_session.py) against its twin,
    line for line and frame for frame in double and float, the target's sample frames decoded
    on the host; its flash, RAM, stack and instructions per frame."""
    card = NodeCard(json.loads((src.dir / f"{src.prefix}_model.json").read_text()))
    rep = {"session": {}}
    for design in NODE_DESIGNS:
        ops, frames = node_session.session(card, design)
        node_session.write_script(out / "node_script.h", src, design, ops, frames,
                                  NODE_SAFE_AFTER, NODE_U0)
        for real in ("double", "float"):
            fw = build(out, src, real, target=True, program=NODE_PROGRAM,
                       name=f"node-{design}-{real}")
            text = run_qemu(fw)
            rep["sizeof_node_" + real] = int(re.search(r"sizeof_node (\d+)", text).group(1))
            lines = [ln for ln in text.splitlines()
                     if ln.split(" ", 1)[0] in ("sample", "receive", "command", "rejected")]
            want = node_session.expected(card, design, ops, frames, NODE_SAFE_AFTER, NODE_U0, real)
            first = next((i for i, (a, b) in enumerate(zip(lines, want)) if a != b),
                         None if len(lines) == len(want) else min(len(lines), len(want)))
            decoded = node_session.decoded(card, lines)
            rep["session"][f"{design} {real}"] = {
                "operations": len(ops), "equal_to_twin": first is None,
                "first_difference": None if first is None else [lines[first:first + 1],
                                                                 want[first:first + 1]],
                "frames_decoded_on_host": len(decoded),
                "rejected": lines[-1] if lines else None}
        log(f"node {design}: {len(ops)} operations on the target, as its twin: "
            f"{all(v['equal_to_twin'] for k, v in rep['session'].items() if k.startswith(design))}")
    rep["sizes"] = sizes(out, src, src.node_file, "node")
    rep["stack"] = {real: stack(out, src, real, src.node_file, ("node_receive", "node_sample",
                                                                "node_command"))
                    for real in ("float", "double")}
    rep["instructions"] = {real: {
        what: count_instructions(out, src, real, NODE_PROGRAM, (f"BENCH_{what.upper()}",),
                                 name=f"node-count-{what}-{real}")
        for what in ("receive", "sample")} for real in ("float", "double")}
    rep["double_routines_float"] = link_has_double_routines(out / "node-count-receive-float.map")
    return rep


def link_has_double_routines(map_file: Path) -> list:
    return sorted(set(re.findall(r"__aeabi_d\w+|__aeabi_[fil]2d|__aeabi_d2\w+", map_file.read_text())))


def run_all(out: Path, log=print, src: Source | None = None) -> dict:
    """Every step for the C of ``src`` (default: the shipped CE152 controller)."""
    missing = missing_tools()
    if missing:
        raise FirmwareError(f"missing tools: {', '.join(missing)} (Debian: apt-get install "
                            "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm)")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    src = src or Source(GENERATED, _default_model())
    make_sequence(out / "sequence.h", src)
    report = {"plant": src.model.plant.name, "generated": str(src.dir), "agreement": {}}
    outputs = {}
    for real in ("double", "float"):
        fw = build(out, src, real, target=True)
        host = build(out, src, real, target=False)
        t_out, h_out = run_qemu(fw), run_host(host)
        outputs[real] = (parse(t_out, real), parse(h_out, real))
        report["sizeof_ctrl_" + real] = int(re.search(r"sizeof_ctrl (\d+)", t_out).group(1))
        log(f"{real}: target and host ran {sum(map(len, outputs[real][0].values()))} steps")
    report["agreement"]["double target vs host (relative)"] = compare(*outputs["double"])
    report["agreement"]["float target vs float host (relative)"] = compare(*outputs["float"])
    report["agreement"]["float target vs double host (abs, MU)"] = max_abs(outputs["float"][0],
                                                                        outputs["double"][1])
    report["float_bound_MU"] = bound_float(src.model.plant.u_range)
    report["sizes"] = sizes(out, src)
    report["footprint_one_design"] = footprints(out, src)
    report["stack"] = {real: stack(out, src, real) for real in ("float", "double")}
    report["instructions_step_tv"] = {real: count_instructions(out, src, real)
                                      for real in ("float", "double")}
    # The count-only firmware links the controller with nothing but integer printf: its map
    # shows what the controller pulls in (the full firmware's plant model is double on purpose).
    for real in ("float", "double"):
        report["double_routines_" + real] = link_has_double_routines(
            out / f"fw-{real}-count.map")
    undefined = _run(["arm-none-eabi-nm", "-u", out / "ctrl-float-O2.o"]).stdout.split()
    report["controller_float_undefined"] = sorted(u for u in undefined if u != "U")
    report["node"] = node_firmware(out, src, log)
    (out / "firmware.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def check(rep) -> bool:
    """The acceptance criteria: double within 1e-12 relative everywhere; float target
    equal to the float host; float vs double within the stated bound in the closed
    loops (the open-loop replays amplify float rounding by the controllers' unstable
    poles, so they are compared within one precision only); no double routines in the
    float link."""
    a = rep["agreement"]
    loops = {k: v for k, v in a["float target vs double host (abs, MU)"].items() if k.startswith("loop")}
    return (max(a["double target vs host (relative)"].values()) <= 1e-12
            and max(a["float target vs float host (relative)"].values()) <= 1e-6
            and max(loops.values()) <= rep["float_bound_MU"]
            and not rep["double_routines_float"]
            and all(s["equal_to_twin"] for s in rep["node"]["session"].values()))


def _default_model():
    return Model(ce152())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "build" / "firmware"))
    add_design_args(ap)
    ap.add_argument("--generated", metavar="DIR",
                    help="the generated C to build, made from the same design options (default: "
                         "the shipped generated/ for the default CE152 design, else generated "
                         "into the cache; e.g. ncsgs generate --synthesis poles --out DIR)")
    args = ap.parse_args(argv)
    try:
        model = model_from_args(args)
        default = args.plant == "ce152" and model.spec == _default_model().spec and not args.param
        src = (Source(Path(args.generated).resolve(), model) if args.generated
               else Source(GENERATED, model) if default else Source.of(model))
        if not src.c_file.exists():
            raise FirmwareError(f"{src.c_file} not found: --generated must hold the C of "
                                f"plant {model.plant.name!r}")
        rep = run_all(Path(args.out).resolve(), src=src)
    except (FirmwareError, NcsgsError, ValueError) as exc:
        print(f"firmware: error: {exc}", file=sys.stderr)
        return 2
    ok = check(rep)
    print(json.dumps(rep, indent=2))
    print("target and host outputs agree" if ok else "target and host outputs DISAGREE")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
