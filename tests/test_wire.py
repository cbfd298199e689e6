"""Both ends of the wire: the frame (ncsgs.wire), the generated node and link C, the node's twin."""

import heapq
import os
import random
import subprocess

import numpy as np
import pytest

from helpers import GENERATED, ROOT, STRICT, cc
from ncsgs import wire
from ncsgs.codes import REASONS, Status
from ncsgs.errors import FrameRejected, NcsgsValueError, TimeError
from ncsgs.runtime import Library
from ncsgs.runtime.node import NodeCard, NodeTwin, reason
from ncsgs.symbolic.designs import get

#: SipHash-2-4 of the reference's inputs (key 00..0f, message 00..n-1, n = 0..63): the
#: published vectors (vectors.h of github.com/veorq/SipHash), bytes in hex
VECTORS = """
310e0edd47db6f72 fd67dc93c539f874 5a4fa9d909806c0d 2d7efbd796666785 b7877127e09427cf
8da699cd64557618 cee3fe586e46c9cb 37d1018bf50002ab 6224939a79f5f593 b0e4a90bdf82009e
f3b9dd94c5bb5d7a a7ad6b22462fb3f4 fbe50e86bc8f1e75 903d84c02756ea14 eef27a8e90ca23f7
e545be4961ca29a1 db9bc2577fcc2a3f 9447be2cf5e99a69 9cd38d96f0b3c14b bd6179a71dc96dbb
98eea21af25cd6be c7673b2eb0cbf2d0 883ea3e395675393 c8ce5ccd8c030ca8 94af49f6c650adb8
eab8858ade92e1bc f315bb5bb835d817 adcf6b0763612e2f a5c91da7acaa4dde 716595876650a2a6
28ef495c53a387ad 42c341d8fa92d832 ce7cf2722f512771 e37859f94623f3a7 381205bb1ab0e012
ae97a10fd434e015 b4a31508beff4d31 81396229f0907902 4d0cf49ee5d4dcca 5c73336a76d8bf9a
d0a704536ba93e0e 925958fcd6420cad a915c29bc8067318 952b79f3bc0aa6d4 f21df2e41d4535f9
87577519048f53a9 10a56cf5dfcd9adb eb75095ccd986cd0 51a9cb9ecba312e6 96afadfc2ce666c7
72fe52975a4364ee 5a1645b276d592a1 b274cb8ebf87870a 6f9bb4203de7b381 eaecb2a30b22a87f
9924a43cc1315724 bd838d3aafbf8db7 0b1a2a3265d51aea 135079a3231ce660 932b2846e4d70666
e1915f5cb1eca46c f325965ca16d629f 575ff28e60381be5 724506eb4c328a95
""".split()
KEY = bytes(range(16))
DESIGNS = ("digital", "ndc", "tv", "robust")


@pytest.fixture(scope="module")
def card(lib):
    return NodeCard(lib.card)


def test_siphash_published_vectors():
    assert len(VECTORS) == 64
    for n, v in enumerate(VECTORS):
        assert wire.siphash24(KEY, bytes(range(n))).to_bytes(8, "little").hex() == v


def test_generated_siphash_published_vectors(tmp_path):
    exe = tmp_path / "vectors"
    cc(*STRICT, "-Wno-unused-function", f"-I{GENERATED}", ROOT / "tests" / "c" / "wire_vectors.c",
       "-o", exe, "-lm")
    assert subprocess.run([exe], capture_output=True, text=True, check=True).stdout.split() == VECTORS


def test_byte_table_is_the_documented_one():
    """docs/wire.md carries the layout as the table renders it (one table, no drift)."""
    doc = (ROOT / "docs" / "wire.md").read_text()
    assert wire.byte_table() in doc
    assert wire.SIZE == 48 and wire.SIGNED == 40 and f"{wire.SIZE} bytes" in doc


def test_frame_round_trip_and_each_check():
    build = 0x0123456789ABCDEF
    f = wire.encode(KEY, wire.COMMAND, build, 7, 70_000, 0.25)
    assert len(f) == wire.SIZE
    assert wire.decode(KEY, f, build, wire.COMMAND) == wire.Frame(wire.COMMAND, 0, build, 7, 0,
                                                                  70_000, 0, 0.25)
    assert wire.peek(f) == (wire.COMMAND, 7) and wire.peek(f[:-1]) is None
    bad = {
        Status.E_FRAME_SIZE: f + b"\0",
        Status.E_FRAME_VERSION: f[:1] + b"\x02" + f[2:],
        Status.E_FRAME_MAC: f[:20] + bytes([f[20] ^ 1]) + f[21:],
        Status.E_FRAME_KIND: wire.encode(KEY, wire.SAMPLE, build, 7, 70_000, 0.25),
        Status.E_FRAME_BUILD: wire.encode(KEY, wire.COMMAND, build + 1, 7, 70_000, 0.25),
        Status.E_FRAME_VALUE: wire.encode(KEY, wire.COMMAND, build, 7, 70_000, float("nan")),
    }
    for status, data in bad.items():
        with pytest.raises(FrameRejected) as exc:
            wire.decode(KEY, data, build, wire.COMMAND)
        assert exc.value.status == status
    with pytest.raises(FrameRejected):                 # another key
        wire.decode(bytes(16), f, build, wire.COMMAND)
    assert wire.decode(None, f, build, wire.COMMAND).value == 0.25       # unauthenticated
    with pytest.raises(FrameRejected, match="not finite|value"):
        wire.decode(KEY, wire.encode(KEY, wire.COMMAND, build, 7, 0, 2.0 ** 127), build, wire.COMMAND)
    with pytest.raises(NcsgsValueError, match="does not fit"):
        wire.encode(KEY, wire.COMMAND, build, -1, 0, 0.0)


def test_key_files(tmp_path):
    raw = os.urandom(16)
    (tmp_path / "raw").write_bytes(raw)
    (tmp_path / "hex").write_text(raw.hex()[:16] + "\n" + raw.hex()[16:] + "\n")
    (tmp_path / "short").write_text("abcd")
    assert wire.read_key(tmp_path / "raw") == raw == wire.read_key(tmp_path / "hex")
    with pytest.raises(NcsgsValueError, match="expected 16 bytes or 32 hex digits"):
        wire.read_key(tmp_path / "short")
    with pytest.raises(NcsgsValueError, match="No such file"):
        wire.read_key(tmp_path / "missing")


def test_a_key_is_required_unless_said_otherwise(lib, card):
    with pytest.raises(NcsgsValueError, match="key is required"):
        lib.node("tv", 0.2)
    with pytest.raises(NcsgsValueError, match="key is required"):
        NodeTwin(card, "tv", 0.2)
    with pytest.raises(NcsgsValueError, match="key must be 16 bytes"):
        lib.link(b"short")
    lib.node("tv", 0.2, unauthenticated=True)
    with pytest.raises(NcsgsValueError, match="design must be one of"):
        lib.node("continuous", 0.2, KEY)


# -- the node: C and twin, event for event ---------------------------------------------------

def both(lib, card, design, **kw):
    """The generated node and its twin, started alike."""
    return lib.node(design, 0.2, KEY, **kw), NodeTwin(card, design, 0.2, KEY, **kw)


def state(node):
    return node.due(), node.applied(), node.rejected, node.uncertified, node.command(node_time(node))


def node_time(node):
    return node.t_last if isinstance(node, NodeTwin) else None


class Driver:
    """Feeds the same events to nodes and checks they answer alike."""

    def __init__(self, nodes, card):
        self.nodes, self.card, self.t = nodes, card, 0
        self.samples = []             # (seq, t_us) of the samples taken

    def same(self, fn):
        out = [fn(n) for n in self.nodes]
        for o in out[1:]:
            assert o == out[0]
        return out[0]

    def sample(self, t, y):
        st, frame = self.same(lambda n: n.sample(t, y))
        self.samples.append((len(self.samples), t))
        self.t = t
        return st, frame

    def receive(self, data, t):
        self.t = t
        return self.same(lambda n: n.receive(data, t))

    def command(self, t):
        self.t = t
        return self.same(lambda n: (n.command(t), n.due(), n.applied(), n.rejected))


def command_frame(card, seq, t_k, u, key=KEY, **kw):
    return wire.encode(key, wire.COMMAND, card.build, seq, t_k, u, **kw)


def hostile(rng, card, drv, good):
    """A frame a stranger or a broken network could deliver."""
    seq, t_k = drv.samples[-rng.randrange(1, min(len(drv.samples), 20) + 1)]
    u = rng.uniform(0, 0.5)
    choice = rng.randrange(12)
    if choice == 0:
        return bytes(rng.randrange(256) for _ in range(rng.randrange(80)))
    if choice == 1 and good:
        return rng.choice(good)                                   # a replay
    if choice == 2:
        return command_frame(card, seq, t_k, u, key=os.urandom(16))
    if choice == 3:
        return command_frame(card, seq + rng.randrange(1, 40), t_k, u)   # the future
    if choice == 4:
        return command_frame(card, seq, t_k + rng.randrange(1, 5000), u)   # wrong instant
    if choice == 5:
        return command_frame(card, seq, t_k, rng.choice([float("inf"), -1.0, 0.51, 1e300]))
    if choice == 6:
        f = bytearray(command_frame(card, seq, t_k, u))
        f[rng.randrange(wire.SIZE)] ^= 1 << rng.randrange(8)
        return bytes(f)
    if choice == 7:
        return wire.encode(KEY, wire.SAMPLE, card.build, seq, t_k, u)
    if choice == 8:
        return wire.encode(KEY, wire.COMMAND, card.build ^ 1, seq, t_k, u)
    f = command_frame(card, seq, t_k, u)
    return f[:rng.randrange(wire.SIZE)] if choice == 9 else f + bytes(rng.randrange(1, 9))


def hostile_traffic(drv, card, start, n, reach_us, seed):
    """``n`` samples every period from ``start`` [us], each answered by its command arriving
    within ``reach_us``, a hostile frame and a query of the command in force within a period
    of it, all in time order, on ``drv`` (C and twin); the refusals by reason, the same in
    both."""
    rng = random.Random(seed)
    P = card.period_us
    good, events, order = [], [], 0
    for i in range(n):
        t = start + i * P
        for at, _, f in sorted(e for e in events if e[0] < t):
            drv.command(at) if f is None else drv.receive(f, at)
        events = [e for e in events if e[0] >= t]
        drv.sample(t, 0.5)
        f = command_frame(card, len(drv.samples) - 1, t, rng.uniform(0, 0.5))
        good.append(f)
        for at, g in ((t + rng.randrange(0, reach_us + 1), f),
                      (t + rng.randrange(0, P), hostile(rng, card, drv, good[-20:])),
                      (t + rng.randrange(0, P), None)):
            order += 1
            events.append((at, order, g))
    return drv.same(lambda node: node.rejected)


@pytest.mark.parametrize("design", DESIGNS)
def test_twin_is_the_generated_node(lib, card, design):
    """3000 samples of commands with delays across and beyond the deadline, losses, jittered
    sampling, stalls that engage the safe command, and hostile frames between them: the C
    and the twin answer every call alike (status, frame bytes, command, due, counters)."""
    rng = random.Random(DESIGNS.index(design))
    drv = Driver(both(lib, card, design, safe_after=6), card)
    P = card.period_us
    deadline = card.design(design).deadline_us
    good, heap, order = [], [], 0
    for k in range(3000):
        t = k * P + rng.randrange(0, 300)
        while heap and heap[0][0] < t:                   # what arrives before the sample
            at, _, f = heapq.heappop(heap)
            drv.command(at) if f is None else drv.receive(f, at)
        drv.sample(t, rng.uniform(-0.1, 1.1))
        stalled = (k // 200) % 5 == 4 and k % 200 < 20          # 20 samples without commands
        events = []
        if not stalled and rng.random() > 0.1:
            delay = rng.choice([rng.randrange(0, deadline + 1), rng.randrange(0, 2 * deadline),
                                deadline, 0])
            f = command_frame(card, k, t, rng.uniform(0, 0.5))
            events.append((t + delay, f))
            good.append(f)
            if rng.random() < 0.1:
                events.append((t + delay + rng.randrange(0, P), f))          # duplicated
        for _ in range(rng.randrange(3)):
            events.append((t + rng.randrange(0, P), hostile(rng, card, drv, good[-30:])))
        events.append((t + rng.randrange(0, P), None))                        # a command call
        for at, f in events:
            order += 1
            heapq.heappush(heap, (at, order, f))
    counts = drv.same(lambda n: n.rejected)
    assert all(counts[reason(r)] > 0 for r in REASONS), counts
    assert drv.same(lambda n: n.command(t + P))[0] in (Status.OK, Status.SAFE)


@pytest.mark.parametrize("impl", ["c", "twin"])
def test_each_refusal_leaves_the_node_as_it_was(lib, card, impl):
    """One frame per reason: refused with it, counted once, and the node answers the rest of
    a run exactly as one that never saw the frame (the C's struct: only that counter moved)."""
    P = card.period_us

    def fresh():
        return lib.node("ndc", 0.2, KEY) if impl == "c" else NodeTwin(card, "ndc", 0.2, KEY)
    ok = command_frame(card, 3, 3 * P, 0.3)
    cases = {
        Status.E_FRAME_SIZE: ok[:-1],
        Status.E_FRAME_VERSION: ok[:1] + b"\x07" + ok[2:],
        Status.E_FRAME_MAC: command_frame(card, 3, 3 * P, 0.3, key=bytes(16)),
        Status.E_FRAME_KIND: wire.encode(KEY, wire.SAMPLE, card.build, 3, 3 * P, 0.3),
        Status.E_FRAME_BUILD: wire.encode(KEY, wire.COMMAND, card.build + 1, 3, 3 * P, 0.3),
        Status.E_FRAME_VALUE: command_frame(card, 3, 3 * P, float("nan")),
        Status.E_FRAME_STALE: command_frame(card, 1, 1 * P, 0.3),     # older than the accepted 2
        Status.E_FRAME_FUTURE: command_frame(card, 4, 4 * P, 0.3),
        Status.E_FRAME_TIME: command_frame(card, 3, 3 * P + 1, 0.3),
        Status.E_FRAME_LATE: command_frame(card, 3, 3 * P, 0.3),       # sent at 4.5 P below
    }
    assert set(cases) == set(REASONS)
    for status, data in cases.items():
        a, b = fresh(), fresh()
        for n in (a, b):
            for k in range(4):
                n.sample(k * P, 0.3)
                if k < 3:
                    n.receive(command_frame(card, k, k * P, 0.25 + 0.01 * k), k * P + 100)
            n.receive(command_frame(card, 2, 2 * P, 0.3), 3 * P + 200)        # a duplicate
        late = status == Status.E_FRAME_LATE
        at = 4 * P + P // 2 if late else 3 * P + 300
        for n in (a, b):
            if late:
                n.sample(4 * P, 0.3)
            n.command(at)
        before = bytes(a.handle.raw) if impl == "c" else None
        assert a.receive(data, at) == status
        if impl == "c":
            after = bytes(a.handle.raw)
            moved = [i for i in range(len(after)) if after[i] != before[i]]
            assert moved and moved[-1] - moved[0] < 4                      # one uint32
        assert a.rejected[reason(status)] - b.rejected[reason(status)] == 1
        for k in range(5 if late else 4, 12):
            t = k * P
            assert a.sample(t, 0.31) == b.sample(t, 0.31)
            f = command_frame(card, k, t, 0.2 + 0.01 * k)
            assert a.receive(f, t + 4000) == b.receive(f, t + 4000)
            assert a.command(t + 5000) == b.command(t + 5000) and a.due() == b.due()


@pytest.mark.parametrize("design", DESIGNS)
def test_the_node_is_what_the_certificate_assumes(lib, card, design):
    """Delays in [0, deadline], no loss (certify/loops.py): the command in force just before
    t_(k+1) is u(k); it was applied at t_k + tau_k (the NDC's buffer: at t_k + T), and the
    sample at t_(k+1) acknowledges k with that delay."""
    rng = np.random.default_rng(3)
    node = lib.node(design, 0.2, KEY)
    P, d = card.period_us, card.design(design)
    u = rng.uniform(0, 0.5, 400)
    tau = rng.integers(0, d.deadline_us + 1, 400)
    for k in range(400):
        st, frame = node.sample(k * P, 0.3)
        s = wire.decode(KEY, frame, card.build, wire.SAMPLE)
        if k:
            assert s.flags & wire.ACK and s.ack_seq == k - 1
            assert s.ack_delay_us == (d.buffer * P if d.buffer else tau[k - 1])
        # accepted; beyond the design's certified delay flagged and counted (#25)
        st = node.receive(command_frame(card, k, k * P, u[k]), k * P + int(tau[k]))
        assert st == (Status.UNCERTIFIED if tau[k] > d.certified_us else Status.OK)
        _, held = node.command((k + 1) * P - 1 if tau[k] < P else (k + 1) * P)
        assert held == u[k] if (not d.buffer and tau[k] < P) else held == (u[k - 1] if k else 0.2)
    assert node.uncertified == int(np.sum(tau > d.certified_us))
    assert d.certified_us == round(get(design).delays[1] * P)          # [s] -> [us] per T
    assert (node.uncertified > 0) == (design in ("digital", "tv", "robust"))


def test_safe_fallback(lib, card):
    """safe_after commands in a row not accepted: the safe command (CE152: the coil off), flagged
    in the status and in the samples; the next command applied ends it; 0: never."""
    for node in both(lib, card, "tv", safe_after=5):
        P = card.period_us
        node.sample(0, 0.3)
        node.receive(command_frame(card, 0, 0, 0.27), 1000)
        for k in range(1, 6):              # commands 1..5 lost: 5 in a row
            st, frame = node.sample(k * P, 0.3)
            assert st == Status.OK and node.command(k * P) == (Status.OK, 0.27)
        st, frame = node.sample(6 * P, 0.3)
        s = wire.decode(KEY, frame, card.build, wire.SAMPLE)
        assert st == Status.SAFE and s.flags == wire.SAFE and node.command(6 * P) == (Status.SAFE, 0.0)
        assert node.applied() is None and card.safe_u == 0.0
        assert node.receive(command_frame(card, 6, 6 * P, 0.26), 6 * P + 10) == 0
        assert node.command(6 * P + 20) == (Status.OK, 0.26)
        st, frame = node.sample(7 * P, 0.3)
        assert st == Status.OK and wire.decode(KEY, frame, card.build, wire.SAMPLE).flags == wire.ACK
    for node in both(lib, card, "tv", safe_after=0):
        for k in range(100):
            assert node.sample(k * card.period_us, 0.3)[0] == Status.OK


def test_node_misuse_raises(lib, card):
    for node in both(lib, card, "robust"):
        node.sample(10_000, 0.3)
        with pytest.raises(TimeError, match="t_us = 5000"):
            node.sample(5000, 0.3)
        with pytest.raises(TimeError):
            node.receive(command_frame(card, 0, 10_000, 0.2), 9000)
        with pytest.raises(NcsgsValueError, match="finite"):
            node.sample(20_000, float("nan"))


def test_link_refuses_replays_and_forgeries(lib, card):
    """The controller's end: each sample once, newer than the last; forged, altered and
    foreign frames refused by reason; its command frames are what the node accepts."""
    node, link = lib.node("robust", 0.2, KEY), lib.link(KEY)
    frames = [node.sample(k * card.period_us, 0.3 + k * 1e-3)[1] for k in range(3)]
    s0 = link.receive(frames[0])
    assert (s0.seq, s0.t_us, s0.value) == (0, 0, 0.3)
    assert link.receive(frames[2]).seq == 2
    for data, why in ((frames[1], "stale"), (frames[2], "stale"),
                      (frames[0][:-1] + bytes([frames[0][-1] ^ 1]), "mac"),
                      (command_frame(card, 3, 0, 0.2), "kind"), (b"C" * 21, "size")):
        with pytest.raises(FrameRejected, match=f"E_FRAME_{why.upper()}"):
            link.receive(data)
    assert link.rejected["stale"] == 2 and sum(link.rejected.values()) == 5
    s2 = wire.decode(KEY, frames[2], card.build, wire.SAMPLE)
    f = link.command(s2, 0.31)
    assert f == command_frame(card, 2, s2.t_us, 0.31)                 # C and Python agree
    assert node.receive(f, 2 * card.period_us + 10) == 0


def test_generated_node_compiles_strictly(tmp_path):
    for real in ("double", "float"):
        for compiler in ("gcc", "clang"):
            cc(*STRICT, f"-DNCSGS_REAL={real}", f"-I{GENERATED}", "-c",
               GENERATED / "ncsgs_ce152_node.c", "-o", tmp_path / "node.o", compiler=compiler)


def test_float_build_reads_and_writes_the_double_on_the_wire_exactly():
    """The float build converts the wire's double in integer arithmetic (no soft-float double
    routine in the firmware): rounding as a cast does, ties to even, subnormals and all."""
    lib = Library("ce152", real="float")
    card = NodeCard(lib.card)
    rng = np.random.default_rng(1)
    f = rng.uniform(0.1, 1, 300).astype(np.float32)
    ties = [(float(a) + float(np.nextafter(a, np.float32(2)))) / 2 for a in f]
    values = [*rng.normal(size=500), *(10.0 ** rng.uniform(-46, 38.2, 1500)
                                       * rng.choice([-1, 1], 1500)),
              *(rng.uniform(-1, 1, 300) * 1e-40), *ties, 2.0 ** -149, 2.0 ** -150,
              1.5 * 2.0 ** -150, 3 * 2.0 ** -150, 2.0 ** -126, (2 - 2 ** -24) * 2.0 ** 126, 0.0, -0.0]
    for v in values:
        s = lib.link(KEY).receive(wire.encode(KEY, wire.SAMPLE, card.build, 0, 0, float(v)))
        assert np.float32(s.value).tobytes() == np.float32(v).tobytes(), v
    node = lib.node("tv", 0.2, KEY)
    ys = np.float32(rng.normal(size=300)) * np.float32(10.0) ** rng.integers(-40, 38, 300).astype(np.float32)
    for k, y in enumerate(ys[np.isfinite(ys)]):
        _, frame = node.sample(k * card.period_us, float(y))
        assert wire.decode(KEY, frame, card.build, wire.SAMPLE).value == float(y)
