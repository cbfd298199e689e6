"""The three processes of ``ncsgs udp-loop``: plant, relay and controller over UDP.

Datagrams (little-endian ``struct``; times on CLOCK_MONOTONIC, which every process of
the machine shares):

* sample, plant -> relay -> controller: ``b"S"``, k, the nominal sampling instant t_k,
  y(t_k), and the acknowledgement of the newest command the actuator applied (its
  sequence number, -1 for none, and the delay it saw from its own sampling instant):
  the acknowledgement rides on the next sample, so a lost sample loses it too;
* command, controller -> relay -> plant: ``b"C"``, k, t_k, u(k).

The plant is the simulation layer's nonlinear model, integrated between events: it
is exact at the nominal instants t_k (a hardware-clocked A/D converter), and applies
each command at the instant it arrives (NDC: at t_k + T, from its buffer) unless a
newer one came first.  The relay delays each command to t_k + tau_k (tau_k from the
network model) and drops samples and commands with probability ``loss``.  The
controller steps once per sample (or, when none came by t_k + T/2, with
``NCSGS_NO_MEASUREMENT``) and sends u(k) at once.

Each process writes its log (``<role>.npz``) into the run's folder and exits; an
error in any of them sets ``stop``, which ends the others.
"""

from __future__ import annotations

import ctypes
import heapq
import select
import signal
import struct
import time

import numpy as np

from ncsgs.codes import Flag

from .plant import NonlinearPlant

SAMPLE = struct.Struct("<cIddid")
COMMAND = struct.Struct("<cIdd")
#: the controller steps without a measurement when the sample is this late (fraction of T)
SAMPLE_DEADLINE = 0.5


def child_setup():
    """Leave Ctrl-C to the parent (it stops every process) and ask Linux to end this one
    when the parent dies, even by kill -9 (no orphans)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:             # not Linux: the parent's terminate() still ends us
        pass


def plant_node(cfg, sock, relay_addr, stop, out):
    """Advance the plant in real time, sample every T, apply commands as they arrive."""
    child_setup()
    T, n, t0, node = cfg["T"], cfg["n"], cfg["t0"], cfg["actuator"]
    plant = NonlinearPlant(cfg["plant"], T, param_scale=cfg.get("scale"))
    x = np.array(cfg["x0"], float)
    u, newest, now = cfg["u0"], -1, 0.0           # now: plant time (s after t0)
    ack_seq, ack_delay = -1, 0.0
    y = np.full(n, np.nan)
    sent_at = np.full(n, np.nan)
    applied_at = np.full(n, np.nan)
    pending = []                                  # (apply time, seq, u, t_k); NDC: its buffer
    sock.setblocking(False)

    def apply(seq, value, t_k, at):
        nonlocal x, u, newest, now, ack_seq, ack_delay
        at = max(at, now)
        x = plant.advance(x, u, at - now)
        now = at
        if seq > newest:
            u, newest = value, seq
            ack_seq, ack_delay = seq, at - t_k
            applied_at[seq] = at

    for k in range(n + 1):           # the last command is applied before t_n, not sampled
        t_k = k * T
        # until the sampling instant: commands as they arrive (NDC: when their buffer is due)
        while not stop.is_set():
            clock = time.monotonic() - t0
            if pending and pending[0][0] <= min(clock, t_k):
                at, seq, value, tk_cmd = heapq.heappop(pending)
                apply(seq, value, tk_cmd, at)
                continue
            if clock >= t_k:
                break
            wake = min(t_k, pending[0][0]) if pending else t_k
            ready, _, _ = select.select([sock], [], [], wake - clock)
            if not ready:
                continue
            data = sock.recv(64)
            arrived = time.monotonic() - t0
            if len(data) != COMMAND.size or data[:1] != b"C":
                continue
            _, seq, tk_cmd, value = COMMAND.unpack(data)
            # through the heap even when applied on arrival: one that came just after t_k
            # waits until the sample of t_k is taken
            at = node.apply_at(tk_cmd, arrived, T)
            if at != float("inf"):
                heapq.heappush(pending, (at, seq, value, tk_cmd))
        if stop.is_set() or k == n:
            break
        x = plant.advance(x, u, t_k - now)
        now = t_k
        y[k] = plant.output(x)
        sock.sendto(SAMPLE.pack(b"S", k, t_k, y[k], ack_seq, ack_delay), relay_addr)
        sent_at[k] = time.monotonic() - t0
    np.savez(out, y=y, sent_at=sent_at, applied_at=applied_at)


def relay_node(cfg, sock, plant_addr, ctrl_addr, stop, out):
    """Forward samples at once and commands at t_k + tau_k; drop either with ``loss``."""
    child_setup()
    T, n, t0, loss = cfg["T"], cfg["n"], cfg["t0"], cfg["loss"]
    tau = np.asarray(cfg["tau"], float)
    rng = np.random.default_rng(cfg["seed"])
    dropped_samples = np.zeros(n, bool)
    dropped_commands = np.zeros(n, bool)
    queue = []                                   # (deliver at, seq, datagram)
    end = n * T + 0.1
    while not stop.is_set() and time.monotonic() - t0 < end:
        timeout = 0.05 if not queue else max(queue[0][0] - (time.monotonic() - t0), 0.0)
        ready, _, _ = select.select([sock], [], [], timeout)
        while queue and queue[0][0] <= time.monotonic() - t0:
            _, _, data = heapq.heappop(queue)
            sock.sendto(data, plant_addr)
        if not ready:
            continue
        data = sock.recv(64)
        if data[:1] == b"S" and len(data) == SAMPLE.size:
            k = SAMPLE.unpack(data)[1]
            if rng.random() < loss:
                dropped_samples[min(k, n - 1)] = True
            else:
                sock.sendto(data, ctrl_addr)
        elif data[:1] == b"C" and len(data) == COMMAND.size:
            _, k, t_k, _ = COMMAND.unpack(data)
            if k < n and rng.random() < loss:
                dropped_commands[k] = True
            elif k < n:
                heapq.heappush(queue, (t_k + tau[k], k, data))
    np.savez(out, dropped_samples=dropped_samples, dropped_commands=dropped_commands)


def controller_node(cfg, sock, relay_addr, stop, out):
    """The generated C through the runtime: one step per sample, or per deadline without."""
    child_setup()
    T, n, t0 = cfg["T"], cfg["n"], cfg["t0"]
    r, tau = np.asarray(cfg["r"], float), np.asarray(cfg["tau"], float)
    lib = cfg["library"]
    ctrl = lib.controller(cfg["design"], cfg["y0"], r[0])
    design = cfg["design"]
    u = np.full(n, np.nan)
    y = np.full(n, np.nan)
    status = np.zeros(n, int)
    flags = np.zeros(n, int)
    told = np.full(n, np.nan)
    sock.setblocking(False)
    got = None
    for k in range(n):
        deadline = k * T + SAMPLE_DEADLINE * T
        while (got is None or got[1] < k) and not stop.is_set():
            left = deadline - (time.monotonic() - t0)
            if left <= 0:
                break
            ready, _, _ = select.select([sock], [], [], left)
            if ready:
                data = sock.recv(64)
                if len(data) == SAMPLE.size and data[:1] == b"S":
                    got = SAMPLE.unpack(data)
        if stop.is_set():
            break
        measured = got is not None and got[1] == k
        y[k] = got[3] if measured else np.nan
        ack_seq, ack_delay = (got[4], got[5]) if measured else (-1, 0.0)
        tau_prev = ack_delay if measured and ack_seq == k - 1 else None
        lost = measured and k > 0 and ack_seq < k - 1 and not cfg["actuator"].buffer
        said = design.told(tau[k], 0.0 if k == 0 else tau_prev)
        told[k] = np.nan if said is None else said
        u[k] = ctrl.step(y[k] if measured else float("nan"), r[k], said, measured, lost=lost)
        status[k] = ctrl.status
        flags[k] = ((0 if measured else Flag.NO_MEASUREMENT) | (Flag.COMMAND_LOST if lost else 0)
                    | (Flag.NO_ACK if "NO_ACK" in design.step_flags and said is None else 0))
        sock.sendto(COMMAND.pack(b"C", k, k * T, u[k]), relay_addr)
    np.savez(out, u=u, y=y, status=status, flags=flags, told=told)
