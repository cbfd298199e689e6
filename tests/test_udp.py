"""ncsgs udp-loop: three processes over localhost UDP in real time (short runs)."""

import multiprocessing as mp
import os
import socket
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from helpers import ncsgs

from ncsgs import wire
from ncsgs.errors import FrameRejected, NetworkError
from ncsgs.runtime import Library
from ncsgs.simulation.network import CyclicSchedule, RandomDelay, SensorDelayed
from ncsgs.simulation.scenarios import staircase
from ncsgs.simulation.udp_loop import metrics, replay, run_loop
from ncsgs.symbolic.designs import get

#: every test here runs against the wall clock: make test runs them on their own
pytestmark = pytest.mark.realtime

T = 0.01


def fifo_permitted() -> bool:
    """Whether a process of this user may run under SCHED_FIFO (root with CAP_SYS_NICE, or
    an rtprio limit): the loop's processes then must."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.mark.parametrize("design,network", [
    ("robust", RandomDelay(0.0, 0.5 * T, 1)),
    ("tv", CyclicSchedule((0.1 * T, 0.9 * T))),
    ("ndc", RandomDelay(0.0, 0.9 * T, 1)),
])
def test_real_time_loop_tracks_and_its_replay_agrees(ce152_model, design, network):
    """2.5 s of the staircase: tracked (end error < 0.01 MU), no command applied before its
    configured delay and the stack's latency on top under 1 ms on average when the processes
    run under SCHED_FIFO, as they must where the user may (3 ms without: a loaded machine
    adds more, a CI run measured 1.2-1.4 ms), the offline replay of the trace within 0.005 MU, and no process
    left behind."""
    ref = staircase()
    lib = Library("ce152")
    run = run_loop(ce152_model, design, ref, 2.5, network, library=lib)
    m = metrics(run, replay(ce152_model, run, ref, library=lib))
    assert m["tracked"] and m["end_error"] < 0.01, m
    fifo = fifo_permitted()
    assert run.realtime == (("plant", "relay", "controller") if fifo else ())
    ok = np.isfinite(run.result.tau)
    assert np.min(run.result.tau[ok] - run.tau_configured[ok]) > -2e-6
    assert -1e-6 < m["tau_error_mean_s"] < (1e-3 if fifo else 3e-3), m
    assert m["replay_max_difference"] < 0.005, m
    # the generated node flags and counts exactly the commands applied beyond the certified delay
    assert m["node_uncertified"] == m["delays_beyond_certified"], m
    assert 0 <= m["sample_jitter_mean_s"] < T and np.isfinite(m["sample_jitter_std_s"])
    assert np.all(np.isfinite(run.result.y)) and len(run.result.t) == 250
    assert mp.active_children() == []


@pytest.mark.slow
@pytest.mark.parametrize("design,network", [
    ("tv", SensorDelayed(CyclicSchedule((0.1 * T, 0.5 * T)), RandomDelay(0.0, 0.3 * T, 2))),
    ("robust", SensorDelayed(RandomDelay(0.0, 0.25 * T, 1), RandomDelay(0.0, 0.2 * T, 2))),
])
def test_real_time_loop_with_a_sensor_delay_tracks(ce152_model, design, network):
    """#25: the relay delays every sample too; the controller computes when it arrives (its
    measured delay: never before the configured one, the stack's latency on top), the command
    still lands at the total delay, and the loop tracks; its replay agrees."""
    ref = staircase()
    lib = Library("ce152")
    run = run_loop(ce152_model, design, ref, 2.5, network, library=lib)
    m = metrics(run, replay(ce152_model, run, ref, library=lib))
    assert m["tracked"] and m["replay_max_difference"] < 0.005, m
    ok = np.isfinite(run.sensor_delay)
    assert ok.sum() > 240 and np.min(run.sensor_delay[ok] - run.sensor_configured[ok]) > -2e-6
    assert 0.0 < m["sensor_delay_mean_s"] - m["sensor_delay_configured_mean_s"] < 3e-3, m
    total = network.delays(250, T)[0]
    ok = np.isfinite(run.result.tau)
    np.testing.assert_allclose(run.tau_configured, total)
    assert np.min(run.result.tau[ok] - total[ok]) > -2e-6      # no command before its total


def test_real_time_ndc_beyond_one_sample_with_a_sensor_delay_tracks():
    """#25: the NDC generated for --delay-max 2T over real sockets, every sample delayed up to
    T/2 and every command up to 1.5 T on top (totals up to 2 T; commands overtake each
    other): each applied 2 T after its sampling instant, none outside the certified [0, 2T],
    the staircase tracked, the replay within 0.005 MU."""
    from ncsgs.codegen.cache import generated_for
    from ncsgs.symbolic.model import Model
    from ncsgs.symbolic.plants import ce152
    from ncsgs.symbolic.spec import DesignSpec
    model = Model(ce152(), DesignSpec(delay_max=2 * T))
    lib = Library("ce152", source_dir=generated_for(model))
    ref = staircase()
    network = SensorDelayed(RandomDelay(0.0, 1.5 * T, 1), RandomDelay(0.0, 0.5 * T, 2))
    run = run_loop(model, "ndc", ref, 2.5, network, library=lib)
    m = metrics(run, replay(model, run, ref, library=lib))
    assert m["tracked"] and m["replay_max_difference"] < 0.005, m
    assert m["certified_delays_s"] == [0.0, 2 * T] and m["delays_beyond_certified"] == 0
    ok = np.isfinite(run.result.tau)
    assert ok.sum() >= 240 and np.allclose(run.result.tau[ok], 2 * T, atol=1e-6)
    assert np.max(network.delays(250, T, 2 * T)[0]) > 1.5 * T      # beyond one sample, often
    assert mp.active_children() == []


def test_lost_datagrams_go_through_the_fault_api(ce152_model):
    """10 % of samples and commands dropped by the relay: the controller steps without the
    samples (NO_MEASUREMENT) and is told of missing acknowledgements; the replay agrees."""
    ref = staircase()
    lib = Library("ce152")
    run = run_loop(ce152_model, "robust", ref, 2.0, RandomDelay(0.0, 0.5 * T, 2), loss=0.1,
                   seed=3, library=lib)
    assert 5 < run.sensor_lost.sum() < 45 and 5 < run.command_lost.sum() < 45
    assert np.all(run.flags[run.sensor_lost] & 0x1)
    m = metrics(run, replay(ce152_model, run, ref, library=lib))
    assert m["replay_max_difference"] < 0.005, m


@pytest.mark.slow     # make test runs it; the quick loop keeps one loop per design
def test_cli_exit_codes_and_files(tmp_path):
    out = tmp_path / "o"
    r = ncsgs("udp-loop", "--controller", "robust", "--network", "random:0:0.004",
                        "--duration", "0.9", "--out", str(out))
    assert r.returncode == 0, r.stdout + r.stderr
    header = (out / "udp_loop.csv").read_text().splitlines()[0]
    assert header == "t_s,r,y,u,tau_measured_s,flags,status"
    assert (out / "udp_loop.png").stat().st_size > 10_000 and (out / "udp_loop_metrics.json").exists()
    for args, msg in ((["--controller", "tv", "--network", "random:0:0.005"], "cyclic schedule"),
                      (["--controller", "robust", "--loss", "1.5"], "loss must be a probability"),
                      (["--controller", "robust", "--duration", "0.01"], "duration must be")):
        r = ncsgs("udp-loop", *args, "--out", str(out))
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow     # make test runs it; the quick loop keeps one loop per design
def test_ctrl_c_keeps_the_partial_trace(tmp_path):
    """#29: Ctrl-C during a run: exit 130, no process left, and the samples taken so far
    written (CSV, figure, metrics with interrupted = true) instead of an empty folder."""
    import json
    import signal
    out = tmp_path / "o"
    ncsgs_bin = os.path.join(os.path.dirname(sys.executable), "ncsgs")
    # Ctrl-C's default action in the child: a suite started in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python then keeps it ignored
    proc = subprocess.Popen([ncsgs_bin, "udp-loop", "--controller", "robust", "--network",
                             "random:0:0.004", "--duration", "30", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(6.0)                  # start-up (imports, the C, the processes) and some samples
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted after" in err and "the partial trace is in" in err, err
    m = json.loads((out / "udp_loop_metrics.json").read_text())
    assert m["interrupted"] and 2 <= m["samples"] < m["planned_samples"] == 3000
    rows = (out / "udp_loop.csv").read_text().splitlines()
    assert len(rows) == m["samples"] + 1 and (out / "udp_loop.png").stat().st_size > 10_000
    # the forked nodes carry the parent's command line (and so the out folder): none is left
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True)
    assert left.stdout.strip() == "", left.stdout


def test_bad_arguments_raise_before_any_process_starts(ce152_model):
    with pytest.raises(NetworkError, match="cyclic schedule"):
        run_loop(ce152_model, "tv", staircase(), 1.0, RandomDelay(0.0, 0.005, 1))
    with pytest.raises(NetworkError, match="discrete designs"):
        run_loop(ce152_model, "continuous", staircase(), 1.0)
    assert mp.active_children() == []


KEY = bytes(range(0x40, 0x50))


class Attacker(threading.Thread):
    """A process on the same host that sprays all three ports while the loop runs: the datagram
    that used to kill the plant (``struct.pack("<cIdd", ...)``), random bytes of every size up
    to 4000, frames under another key, and frames under the loop's own key that are wrong in
    one field each (build, version, kind, a NaN, a command far ahead) to reach the checks behind
    the MAC.  As root it also sends them from the relay's address (a raw socket writing its own
    IP and UDP headers) and sniffs the loopback (AF_PACKET) to replay the genuine frames it saw,
    a few samples late."""

    def __init__(self, build):
        super().__init__(daemon=True)
        self.build, self.stop, self.sent, self.replayed = build, threading.Event(), 0, 0
        self.spoofed_sent = 0
        self.addr, self.ports = {}, set()

    def start_on(self, addr):
        self.addr, self.ports = addr, {port for _, port in addr.values()}
        self.start()

    def genuine(self, data):
        """A frame of the loop's (the harness knows the key; the replays need not)."""
        for kind in (wire.SAMPLE, wire.COMMAND):
            try:
                return wire.decode(KEY, data, self.build, kind) is not None
            except FrameRejected:
                pass
        return False

    def spoofed(self, raw, data, src_port, dst_port):
        """``data`` from 127.0.0.1:src_port (the kernel fills in the IP checksum and length)."""
        udp = struct.pack("!HHHH", src_port, dst_port, 8 + len(data), 0)
        ip = struct.pack("!BBHHHBBH4s4s", 0x45, 0, 0, 0, 0, 64, socket.IPPROTO_UDP, 0,
                         socket.inet_aton("127.0.0.1"), socket.inet_aton("127.0.0.1"))
        raw.sendto(ip + udp + data, ("127.0.0.1", 0))

    def forged(self, rng, k):
        yield struct.pack("<cIdd", b"C", 0xFFFFFFF0, 0.0, 0.0)
        yield rng.bytes(int(rng.integers(0, 4000)))
        yield rng.bytes(wire.SIZE)
        yield wire.encode(KEY, wire.COMMAND, self.build, 0xFFFFFFF0, 0, 0.5)     # future
        for kind in (wire.SAMPLE, wire.COMMAND):
            yield wire.encode(bytes(16), kind, self.build, k, 0, 0.5)           # mac
            yield wire.encode(KEY, kind, self.build ^ 1, k, 0, 0.5)             # build
            yield wire.encode(KEY, kind, self.build, k, 0, float("nan"))        # value
            yield wire.encode(KEY, 7, self.build, k, 0, 0.5)                    # kind
            bad = bytearray(wire.encode(KEY, kind, self.build, k, 0, 0.5))
            bad[1] = wire.VERSION + 1                                           # version
            yield bytes(bad)

    def run(self):
        rng = np.random.default_rng(7)
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sniff = raw = None
        if os.geteuid() == 0:
            raw = socket.socket(socket.AF_INET, socket.SOCK_RAW, socket.IPPROTO_RAW)
            sniff = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0800))
            sniff.bind(("lo", 0))
            sniff.setblocking(False)
        seen = []
        k = 0
        while not self.stop.is_set():
            k += 1
            for port in sorted(self.ports):
                for data in self.forged(rng, 5 * k):
                    out.sendto(data, ("127.0.0.1", port))
                    self.sent += 1
                    if raw is not None and port != self.addr["relay"][1]:
                        self.spoofed(raw, data, self.addr["relay"][1], port)
                        self.spoofed_sent += 1
            while sniff is not None:
                try:
                    pkt = sniff.recv(65535)
                except BlockingIOError:
                    break
                ip = pkt[14:]
                head = (ip[0] & 0xF) * 4
                port = struct.unpack("!H", ip[head + 2:head + 4])[0]
                if ip[9] == 17 and port in self.ports and self.genuine(ip[head + 8:]):
                    seen.append((port, ip[head + 8:]))
            if len(seen) > 30:                     # replay what was genuine 3 samples ago
                for port, data in seen[:10]:
                    out.sendto(data, ("127.0.0.1", port))
                    self.replayed += 1
                del seen[:10]
            time.sleep(0.004)


def test_hostile_datagrams_are_refused_counted_and_the_loop_tracks(ce152_model):
    """Issue 24: 2.5 s of the staircase under an attacker on every port: nothing crashes or
    freezes, the loop tracks as without it, and the plant's node and the controller's link
    count the refusals by reason (size, MAC, build, value, version, kind; future commands;
    stale replays, which need root to sniff)."""
    lib = Library("ce152")
    attacker = Attacker(wire.build_of(lib.card["source_key"]))
    try:
        run = run_loop(ce152_model, "robust", staircase(), 2.5, RandomDelay(0.0, 0.5 * T, 1),
                       library=lib, key=KEY, on_start=attacker.start_on)
    finally:
        attacker.stop.set()
        attacker.join()
    m = metrics(run, replay(ce152_model, run, staircase(), library=lib))
    assert m["tracked"] and m["end_error"] < 0.01, m
    assert attacker.sent > 2000 and not run.result.safe.any()
    for end in ("plant", "controller"):
        refused = run.rejected[end]
        for why in ("size", "mac", "build", "value", "version", "kind"):
            assert refused[why] > 0, (end, refused)
        if os.geteuid() == 0:                    # replays of what was sniffed
            assert refused["stale"] > 0, (end, refused)
    assert run.rejected["plant"]["future"] > 0 and run.rejected["relay"] > 0
    assert os.geteuid() != 0 or (attacker.replayed > 50 and attacker.spoofed_sent > 1000)
    assert mp.active_children() == []


@pytest.mark.slow     # make test runs it; the quick loop keeps one loop per design
def test_key_options_of_the_cli(tmp_path):
    """--key-file reads 16 raw bytes or 32 hex digits; a bad file and --unauthenticated with a
    key are refused in one line, before any process starts."""
    good, hexed, bad = tmp_path / "k.bin", tmp_path / "k.hex", tmp_path / "bad"
    good.write_bytes(KEY)
    hexed.write_text(KEY.hex() + "\n")
    bad.write_text("not a key")
    for path in (good, hexed):
        r = ncsgs("udp-loop", "--controller", "robust", "--duration", "0.5", "--key-file",
                  str(path), "--out", str(tmp_path / "o"))
        assert r.returncode == 0, r.stderr
    for args, msg in ((["--key-file", str(bad)], "key"),
                      (["--key-file", str(tmp_path / "missing")], "key"),
                      (["--key-file", str(good), "--unauthenticated"], "not allowed with")):
        r = ncsgs("udp-loop", "--controller", "robust", *args, "--out", str(tmp_path / "o"))
        assert r.returncode == 2 and msg in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1


def test_metrics_say_where_a_run_left_the_certificate(ce152_model, lib):
    """#25: the commands applied with a delay outside the design's documented (verified) range
    and the longest run of samples that lost their command or sample, with units on the
    terminal (a simulated run standing in for a real one)."""
    from ncsgs.simulation.closed_loop import simulate
    from ncsgs.simulation.udp_loop import LoopRun, metric_lines
    ref = staircase()
    res = simulate(ce152_model, "robust", ref, 2.0, RandomDelay(0.0, 0.006, 3), library=lib)
    n = len(res.t)
    lost, missing = np.zeros(n, bool), np.zeros(n, bool)
    lost[[10, 11, 40]] = True
    missing[[12, 60]] = True                 # 10, 11, 12: a run of three
    run = LoopRun(res, res.tau, np.zeros(n), missing, lost, np.zeros(n), np.full(n, np.nan),
                  rejected={"plant": {}, "controller": {}, "relay": 0}, planned=n,
                  certified=get("robust").certified_delays(0.01))
    m = metrics(run, res)
    beyond = int(np.sum(res.tau[np.isfinite(res.tau)] > 0.005 + 1e-9))
    assert m["certified_delays_s"] == [0.0, 0.005] and m["delays_beyond_certified"] == beyond > 20
    assert m["longest_loss_run"] == 3
    lines = dict(metric_lines(m, "MU"))
    # the controller flags what it was told: tau_prev, the delay of the command before
    told = int(np.sum(res.tau[:-1] > 0.005))
    assert m["uncertified_steps"] == told > 20
    assert lines["delays beyond certified"] == (f"{beyond} commands outside [0, 5] ms (ncsgs "
                                                "verify); flagged NCSGS_UNCERTIFIED by the node "
                                                f"0, by the controller {told} steps")
    assert lines["longest run of losses"] == "3 samples" and lines["tracked"] in ("yes", "no")
    assert lines["delay error mean / max"] == "0 ms / 0 ms"
