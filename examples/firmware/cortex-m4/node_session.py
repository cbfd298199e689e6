"""The node's scripted session for node_main.c, and what the node's twin says it must print.

``session`` draws a run of the node at the plant: a sample every T, genuine commands with
delays across the design's deadline, and between them the frames a hostile network delivers
(replayed, forged under another key, altered, truncated, oversized, of another build or
kind, answering the future, with a wrong time stamp or a non-finite value), with stalls
long enough for the safe command.  Every y and u is a float exactly, so that the float
build's frames are the double build's bit for bit.  ``write_script`` renders it into
node_script.h; ``expected`` runs ``NodeTwin`` on it and returns the lines node_main.c must
print; ``decoded`` reads the target's sample frames back with ``ncsgs.wire``.
"""

from __future__ import annotations

import random
import struct
from dataclasses import dataclass

from ncsgs import wire
from ncsgs.runtime.node import NodeCard, NodeTwin

#: the session's key (a test key: the firmware prints what it signs)
KEY = bytes(range(0x40, 0x50))
#: the room a frame has in node_script.h (an oversized datagram is up to this long)
ROW = 64
SAMPLE, RECEIVE, COMMAND = 0, 1, 2


@dataclass(frozen=True)
class Op:
    op: int
    t_us: int
    y: float = 0.0
    frame: int = 0            # index into the frames
    length: int = wire.SIZE


def _f32(v):
    """v rounded to a float (and so exact in both builds)."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def session(card: NodeCard, design: str, n: int = 120, seed: int = 5):
    """(ops, frames): ``n`` samples of a run of ``design``'s node (see the module docstring)."""
    rng = random.Random(seed)
    P = card.period_us
    deadline = card.design(design).deadline_us
    frames, ops, genuine = [], [], []

    def add(frame, at, length=None):
        frames.append(frame.ljust(ROW, b"\0")[:ROW])
        ops.append(Op(RECEIVE, at, frame=len(frames) - 1,
                      length=len(frame) if length is None else length))

    def cmd(seq, t_k, u, key=KEY, build=None, kind=wire.COMMAND):
        return wire.encode(key, kind, card.build if build is None else build, seq, t_k, u)

    frames.append(cmd(0, 0, 0.25).ljust(ROW, b"\0"))      # node_main.c's -DBENCH_RECEIVE frame
    for k in range(n):
        t = k * P
        ops.append(Op(SAMPLE, t, _f32(0.25 + 0.5 * rng.random())))
        events = []
        if not 60 <= k < 75 and rng.random() > 0.1:               # a stall of 15 samples
            delay = rng.choice([rng.randrange(deadline + 1), rng.randrange(2 * deadline), 0])
            f = cmd(k, t, _f32(0.5 * rng.random()))
            events.append((t + delay, f, None))
            genuine.append(f)
        hostile = [
            lambda: genuine[-1] if genuine else b"",                       # replayed
            lambda: cmd(k, t, 0.25, key=bytes(16)),                        # another key
            lambda: cmd(k, t + 1, 0.25),                                   # another instant
            lambda: cmd(k + 3, t + 3 * P, 0.25),                           # the future
            lambda: cmd(k, t, float("nan")),
            lambda: cmd(k, t, 0.75),                                       # out of range
            lambda: cmd(k, t, 0.25, build=card.build ^ 0xFF),
            lambda: cmd(k, t, 0.25, kind=wire.SAMPLE),
            lambda: cmd(k, t, 0.25)[:rng.randrange(wire.SIZE)],            # truncated
            lambda: cmd(k, t, 0.25) + bytes(rng.randrange(1, ROW - wire.SIZE + 1)),
            lambda: bytes(rng.randrange(256) for _ in range(wire.SIZE)),
        ]
        for _ in range(rng.randrange(3)):
            events.append((t + rng.randrange(P), rng.choice(hostile)(), None))
        events.append((t + rng.randrange(P), None, None))
        for at, f, _ in sorted(events, key=lambda e: e[0]):
            if at >= t + P:
                continue            # one that comes after the next sample is simply lost here
            if f is None:
                ops.append(Op(COMMAND, at))
            else:
                add(f, at)
    return ops, frames


def write_script(path, src, design, ops, frames, safe_after, u0):
    """node_script.h for node_main.c."""
    P = src.prefix
    rows = ",\n".join("    {" + ", ".join(f"0x{b:02x}" for b in f) + "}" for f in frames)
    lits = ",\n".join(f"    {{{o.op}, {o.t_us}u, NCSGS_LIT({o.y.hex()}), {o.frame}, {o.length}u}}"
                      for o in ops)
    text = (f"/* Written by firmware.py (node_session.py); see node_main.c. */\n"
            f'#include "{P}_node.h"\n'
            f"#define NODE {P}_node\n#define NODE_INIT {P}_node_init\n"
            f"#define NODE_SAMPLE {P}_node_sample\n#define NODE_RECEIVE {P}_node_receive\n"
            f"#define NODE_COMMAND {P}_node_command\n#define NODE_REJECTED {P}_node_rejected\n"
            f"#define DESIGN {P.upper()}_NODE_{design.upper()}\n"
            f"#define U0 NCSGS_LIT({float(u0).hex()})\n#define SAFE_AFTER {safe_after}u\n"
            f"#define OP_SAMPLE {SAMPLE}\n#define OP_RECEIVE {RECEIVE}\n"
            "#define BENCH_FRAME 0   /* the genuine command answering sample 0 */\n"
            "typedef struct { int op; uint64_t t_us; ncsgs_real y; int frame; size_t len; } "
            "script_op;\n"
            f"static const uint8_t KEY[16] = {{{', '.join(f'0x{b:02x}' for b in KEY)}}};\n"
            f"#define N_OPS {len(ops)}L\n"
            f"static const script_op ops[{len(ops)}] = {{\n{lits}\n}};\n"
            f"static const uint8_t frames[{len(frames)}][{ROW}] = {{\n{rows}\n}};\n")
    path.write_text(text)


def expected(card: NodeCard, design, ops, frames, safe_after, u0, real) -> list:
    """The lines node_main.c prints for this session, from the twin."""
    node = NodeTwin(card, design, u0, KEY, safe_after)
    fmt, code = ("%08x", "<f") if real == "float" else ("%016x", "<d")
    int_of = {"<f": "<I", "<d": "<Q"}[code]

    def bits(u):
        return fmt % struct.unpack(int_of, struct.pack(code, u))[0]
    lines = []
    for o in ops:
        if o.op == SAMPLE:
            st, frame = node.sample(o.t_us, o.y)
            lines.append(f"sample {int(st)} {frame.hex()}")
        elif o.op == RECEIVE:
            lines.append(f"receive {node.receive(frames[o.frame][:o.length], o.t_us)}")
        else:
            st, u = node.command(o.t_us)
            lines.append(f"command {int(st)} {bits(u)}")
    lines.append("rejected " + " ".join(str(v) for v in node.rejected.values()))
    return lines


def decoded(card: NodeCard, lines) -> list:
    """The target's sample frames, read with ``ncsgs.wire`` (its MAC checked)."""
    return [wire.decode(KEY, bytes.fromhex(line.split()[2]), card.build, wire.SAMPLE)
            for line in lines if line.startswith("sample ")]
