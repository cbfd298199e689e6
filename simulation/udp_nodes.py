"""The three processes of ``ncsgs udp-loop``: plant, relay and controller over UDP.

Every datagram is one frame of ``ncsgs.wire`` (authenticated with the run's key unless the
run is explicitly unauthenticated); times are CLOCK_MONOTONIC, which every process of the
machine shares, in microseconds after the run's start.

* The **plant** process is the generated node C (``runtime.node.Node``, through ctypes) in
  front of the simulation layer's nonlinear model, integrated between events: it samples at
  the nominal instants t_k (a hardware-clocked A/D converter), hands every datagram to the
  node, which refuses what is not a fresh, authentic command of this build and applies the
  rest as the design needs (on arrival, or from the NDC's buffer at t_k + T), and sends the
  node's sample frames, which acknowledge the newest command applied.
* The **relay** is the network: it reads a frame's clear-text kind and sequence number
  (``wire.peek``) and delays each command to t_k + tau_k (tau_k from the network model),
  dropping samples and commands with probability ``loss`` (drawn per sequence number up
  front, so that a stranger's datagrams cannot move the genuine ones' fate).
* The **controller** process is the generated controller and the controller's end of the
  wire (``runtime.node.Link``): one step per accepted sample (or, when none came by
  t_k + T/2, with ``NCSGS_NO_MEASUREMENT``), its command frame sent at once.  A sample that
  says the node applies its safe command restarts the controller from that sample
  (``Controller.reset``): the plant ran on something else than its commands.

Each process writes its log (``<role>.npz``), with the frames it refused by reason, into the
run's folder and exits; an error in any of them sets ``stop``, which ends the others.  A
datagram never ends a process: every one is read whole (up to ``RECV_MAX`` bytes) and either
carried or refused.
"""

from __future__ import annotations

import heapq
import os
import select
import signal
import time

import numpy as np

from ncsgs import wire
from ncsgs.codes import Flag, Status
from ncsgs.errors import FrameRejected
from ncsgs.pool import die_with_parent
from ncsgs.runtime.node import NodeCard

from .plant import NonlinearPlant

#: the controller steps without a measurement when the sample is this late (fraction of T),
#: or SAMPLE_MARGIN later than the sensor's delay of that sample (but SAMPLE_MARGIN before T)
SAMPLE_DEADLINE = 0.5
SAMPLE_MARGIN = 0.2
#: the largest datagram read whole (a larger one is truncated, and refused for its size)
RECV_MAX = 2048
#: SCHED_FIFO priority of the three processes when they may have it (1..99; low, so that the
#: kernel's own real-time threads still come first)
FIFO_PRIORITY = 10


def child_setup(cfg) -> bool:
    """Leave Ctrl-C to the parent (it stops every process), end with the parent, even when it
    dies by kill -9 (no orphans), and, if ``cfg["realtime"]``, ask for SCHED_FIFO: a control
    loop's processes must not wait behind the machine's other work (an attacker's flood, a
    build).  Returns whether this process runs under SCHED_FIFO (not without the privilege;
    the kernel's real-time throttling still leaves the rest of the machine 5 %)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(cfg["parent"], signal.SIGTERM)
    if not cfg.get("realtime"):
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(FIFO_PRIORITY))
    except (OSError, AttributeError):
        return False
    return True


def _clock(t0):
    """Microseconds since t0 on CLOCK_MONOTONIC."""
    return lambda: int((time.monotonic() - t0) * 1e6)


def plant_node(cfg, sock, relay_addr, stop, out):
    """The generated node in front of the plant: sample every T, hand it every datagram."""
    fifo = child_setup(cfg)
    n, clock = cfg["n"], _clock(cfg["t0"])
    node = cfg["library"].node(cfg["design"], cfg["u0"], cfg["key"], cfg["safe_after"],
                               unauthenticated=cfg["key"] is None)
    period = node.card.period_us
    plant = NonlinearPlant(cfg["plant"], cfg["T"], param_scale=cfg.get("scale"))
    x = np.array(cfg["x0"], float)
    plant.advance(x, cfg["u0"], cfg["T"])         # its functions are made now, before t0
    held, now = cfg["u0"], 0                      # now: plant time [us]
    y = np.full(n, np.nan)
    sent_at = np.full(n, np.nan)
    applied_at = np.full(n, np.nan)
    safe = np.zeros(n, bool)
    inbox = []                                    # (arrived [us], datagram) not yet handed over
    sock.setblocking(False)

    def run_to(t):
        """Integrate the plant to t, switching at every buffered command due before."""
        nonlocal x, held, now
        while (due := node.due()) is not None and due <= t:
            x, now = plant.advance(x, held, (due - now) * 1e-6), due
            held = node.command(due)[1]
            note_applied()
        x, now = plant.advance(x, held, (t - now) * 1e-6), t

    def note_applied():
        got = node.applied()
        if got is not None and got[0] < n and np.isnan(applied_at[got[0]]):
            applied_at[got[0]] = (got[0] * period + got[1]) * 1e-6

    for k in range(n + 1):           # the last command is applied before t_n, not sampled
        t_k = k * period
        while not stop.is_set():
            if inbox and inbox[0][0] <= t_k:
                at, data = inbox.pop(0)
                run_to(at)
                node.receive(data, at)
                held = node.command(at)[1]
                note_applied()
                continue
            if inbox:                 # what came after t_k waits until the sample is taken
                break
            t, due = clock(), node.due()
            if due is not None and due <= min(t, t_k):
                run_to(due)
                continue
            if t >= t_k:
                break
            wake = t_k if due is None else min(due, t_k)
            ready, _, _ = select.select([sock], [], [], (wake - t) * 1e-6)
            if ready:
                data = sock.recv(RECV_MAX)
                inbox.append((max(clock(), now), data))
        if stop.is_set() or k == n:
            break
        run_to(t_k)
        y[k] = plant.output(x)
        st, frame = node.sample(t_k, y[k])
        held = node.command(t_k)[1]
        safe[k] = bool(st & Status.SAFE)
        sock.sendto(frame, relay_addr)
        sent_at[k] = clock() * 1e-6
    np.savez(out, y=y, sent_at=sent_at, applied_at=applied_at, safe=safe,
             rejected=list(node.rejected.values()), uncertified=node.uncertified, fifo=fifo)


def relay_node(cfg, sock, plant_addr, ctrl_addr, stop, out):
    """Forward samples at t_k + tau_sc[k] (the sensor's delay; at once without one) and
    commands at t_k + tau_k (the total); drop either with ``loss``."""
    fifo = child_setup(cfg)
    T, n, clock = cfg["T"], cfg["n"], _clock(cfg["t0"])
    tau_us = np.round(np.asarray(cfg["tau"], float) * 1e6).astype(np.int64)
    sensor_us = np.round(np.asarray(cfg["tau_sensor"], float) * 1e6).astype(np.int64)
    period = round(T * 1e6)
    rng = np.random.default_rng(cfg["seed"])
    lose = {wire.SAMPLE: rng.random(n) < cfg["loss"], wire.COMMAND: rng.random(n) < cfg["loss"]}
    dropped = {kind: np.zeros(n, bool) for kind in lose}
    unroutable = 0
    queue = []                      # (deliver at [us], arrival order, datagram, to whom)
    order = 0
    end = n * period + 100_000
    while not stop.is_set() and clock() < end:
        timeout = 0.05 if not queue else max(queue[0][0] - clock(), 0) * 1e-6
        ready, _, _ = select.select([sock], [], [], timeout)
        while queue and queue[0][0] <= clock():
            _, _, datagram, to = heapq.heappop(queue)
            sock.sendto(datagram, to)
        if not ready:
            continue
        data = sock.recv(RECV_MAX)
        head = wire.peek(data)
        if head is None or head[0] not in lose:
            unroutable += 1                      # not a frame: nowhere to carry it
            continue
        kind, k = head
        if k < n and lose[kind][k]:
            dropped[kind][k] = True
        else:                 # at t_k + its delay (a stranger's: now; the queue keeps order)
            order += 1
            if kind == wire.SAMPLE:
                at, to = (k * period + sensor_us[k] if k < n else clock()), ctrl_addr
            else:
                at, to = (k * period + tau_us[k] if k < n else clock()), plant_addr
            heapq.heappush(queue, (at, order, data, to))
    np.savez(out, dropped_samples=dropped[wire.SAMPLE], dropped_commands=dropped[wire.COMMAND],
             unroutable=unroutable, fifo=fifo)


def controller_node(cfg, sock, relay_addr, stop, out):
    """The generated controller and link: one step per sample, or per deadline without."""
    fifo = child_setup(cfg)
    T, n, clock = cfg["T"], cfg["n"], _clock(cfg["t0"])
    period = round(T * 1e6)
    r, tau = np.asarray(cfg["r"], float), np.asarray(cfg["tau"], float)
    sensor = np.asarray(cfg["tau_sensor"], float)
    lib, design = cfg["library"], cfg["design"]
    link = lib.link(cfg["key"], unauthenticated=cfg["key"] is None)
    # the newest command applied by t_k: u(k-1), or u(k-d) behind the C's NDC buffer or tv
    # hold for delays up to d T (the tv's step, behind the hold, is not told a lost one)
    lag = NodeCard(lib.card).reach(design)
    tells_lost = not lib.design(design.name).held
    build = wire.build_of(lib.card["source_key"])
    ctrl = lib.controller(design, cfg["y0"], r[0])
    u = np.full(n, np.nan)
    y = np.full(n, np.nan)
    status = np.zeros(n, int)
    flags = np.zeros(n, int)
    told = np.full(n, np.nan)
    arrived = np.full(n, np.nan)                 # when each sample reached the controller [s]
    restarts = 0
    sock.setblocking(False)
    got = None
    for k in range(n):
        # a late sample is missing: later than the sensor's delay and a fifth of T after it
        wait = min(max(SAMPLE_DEADLINE, sensor[k] / T + SAMPLE_MARGIN), 1.0 - SAMPLE_MARGIN)
        deadline = k * period + round(wait * period)
        while (got is None or got.seq < k) and not stop.is_set():
            left = deadline - clock()
            if left <= 0:
                break
            ready, _, _ = select.select([sock], [], [], left * 1e-6)
            if ready:
                try:
                    got = link.receive(sock.recv(RECV_MAX))
                    if got.seq < n:
                        arrived[got.seq] = clock() * 1e-6
                except FrameRejected:
                    pass                         # counted by the link
        if stop.is_set():
            break
        measured = got is not None and got.seq == k
        acked = measured and bool(got.flags & wire.ACK) and got.ack_seq == k - lag
        if measured and got.flags & wire.SAFE:
            ctrl.reset(got.value, r[k])
            restarts += 1
        y[k] = got.value if measured else np.nan
        tau_prev = got.ack_delay_us * 1e-6 if acked else None
        # the node applied nothing newer than u(k-lag-1) by t_k: u(k-lag) was lost (or late)
        lost = measured and k >= lag and not acked and tells_lost
        said = design.told(tau[k], 0.0 if k == 0 else tau_prev)
        told[k] = np.nan if said is None else said
        u[k] = ctrl.step(y[k] if measured else float("nan"), r[k], said, measured, lost=lost)
        status[k] = ctrl.status
        flags[k] = ((0 if measured else Flag.NO_MEASUREMENT) | (Flag.COMMAND_LOST if lost else 0)
                    | (Flag.NO_ACK if "NO_ACK" in design.step_flags and said is None else 0))
        # answer the sample (none came: the one it would have been, by the node's nominal clock)
        sample = got if measured else wire.Frame(wire.SAMPLE, 0, build, k, 0, k * period, 0, 0.0)
        sock.sendto(link.command(sample, u[k]), relay_addr)
    np.savez(out, u=u, y=y, status=status, flags=flags, told=told, arrived=arrived,
             restarts=restarts,
             rejected=list(link.rejected.values()), fifo=fifo)
