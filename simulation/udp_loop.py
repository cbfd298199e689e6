"""``ncsgs udp-loop``: plant, network and controller as three processes over UDP, in real time.

``run_loop`` starts the processes of ``udp_nodes`` on localhost sockets bound to
ports the system picks (two runs never collide), waits for them, and merges their
logs into one ``Result``: y at the nominal sampling instants, the commands, the
delay each command really saw by the plant's clock (NaN: never applied), the flags
the controller stepped with.  ``replay`` runs the offline simulation on the same
delay trace, lost samples and lost commands; the difference between the two is
what the real-time effects cost.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import socket
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ncsgs import wire
from ncsgs.codegen.cache import library_for
from ncsgs.codes import Flag, Status
from ncsgs.errors import LoopError, NetworkError
from ncsgs.symbolic import designs as registry
from ncsgs.runtime.node import counts_by_reason
from ncsgs.symbolic.traits import Actuator

from .closed_loop import LinearisationCache, Result, simulate
from .faults import Faults
from .figures import axis_label, new_figure
from .network import ConstantDelay, CyclicSchedule, NoDelay
from .plant import NonlinearPlant
from .scenarios import summary
from .udp_nodes import controller_node, plant_node, relay_node

#: the processes start this long after they are spawned (the C is loaded before)
START_DELAY = 0.5
#: extra time the parent waits for the processes beyond the run itself
GRACE = 10.0


@dataclass
class LoopRun:
    """A real-time run and what was measured of it."""

    result: Result
    tau_configured: np.ndarray      # (n,) the delay the relay aimed each command at
    sample_jitter: np.ndarray       # (n,) when each sample left the plant, minus its instant
    sensor_lost: np.ndarray         # (n,) bool: the controller stepped without it
    command_lost: np.ndarray        # (n,) bool: never applied
    flags: np.ndarray               # (n,) the flags of each step
    told: np.ndarray                # (n,) the delay the controller was told at step k (tv: tau_k,
                                    # robust: tau_(k-1) acknowledged; NaN: none)
    dropped: tuple = (0, 0)         # samples and commands the relay dropped (--loss)
    rejected: dict = None           # frames refused: {"plant": {reason: n}, "controller": {...},
                                    # "relay": n not frames at all}
    restarts: int = 0               # the controller restarted after the node's safe command
    realtime: tuple = ()            # the roles that ran under SCHED_FIFO
    planned: int = 0                # samples asked for; more than len(result.t) if interrupted
    node_uncertified: int = 0       # commands the plant's node accepted beyond the certified delay
    sensor_delay: np.ndarray = None  # (n,) when each sample reached the controller, after kT
    sensor_configured: np.ndarray = None  # (n,) the delay the relay aimed each sample at
    certified: tuple | None = None  # the delays [s] the design's C is certified on (verify)

    @property
    def interrupted(self) -> bool:
        """Stopped by Ctrl-C: the arrays hold the samples taken before it."""
        return self.planned > len(self.result.t)


def _socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def run_loop(model, design, reference, duration, network=None, loss=0.0, seed=1,
             library=None, key=None, unauthenticated=False, safe_after=None,
             on_start=None, realtime=True) -> LoopRun:
    """Run ``design`` against the plant of ``model`` over real UDP for ``duration`` s.

    Parameters
    ----------
    model : Model
    design : Design or str
        A discrete design of the registry.
    reference : callable
        r(t) for an array of times.
    duration : float
        Seconds of real time (rounded to whole samples).
    network : Network, optional
        The forward channel's delays (default: none); NDC meets it through its buffer.
    loss : float
        Probability that the relay drops a sample or a command.
    seed : int
        Seed of the relay's losses (the network's delays have their own).
    library : Library, optional
        The generated C the node and the controller run (default: the C generated for
        ``model``); loaded here, so that the forked processes start at once.
    key : bytes, optional
        The 16-byte pre-shared key of the frames (default: a fresh random one, this run's).
    unauthenticated : bool
        Frames without a MAC (anyone on the machine can then command the plant).
    safe_after : int, optional
        Samples without a valid command before the node applies the safe command (0: never;
        default the generated NODE_SAFE_AFTER).
    on_start : callable, optional
        Called with {role: (host, port)} of the three sockets once the processes run.
    realtime : bool
        The three processes ask for SCHED_FIFO priority, as a control loop's would; without
        the privilege they run at normal priority (``LoopRun.realtime`` says which did).

    Returns
    -------
    LoopRun
    """
    design = registry.get(design)
    if design.continuous:
        raise NetworkError(f"udp-loop runs the discrete designs: {', '.join(registry.names(step_only=True))}")
    if not 0.0 <= loss < 1.0:
        raise NetworkError(f"loss must be a probability in [0, 1), got {loss!r}")
    T = model.spec.T
    n = int(round(duration / T))
    if n < 2:
        raise NetworkError(f"duration must be at least 2 T = {2 * T:g} s, got {duration!r}")
    network = network or NoDelay()
    resolved = design.resolved(model.spec)          # behind the NDC's buffer or tv's hold
    node = resolved.actuator
    tau, _ = network.delays(n, T, node.deadline(T))
    if design.needs_schedule and not isinstance(network.commands,
                                                CyclicSchedule | ConstantDelay | NoDelay):
        raise NetworkError(f"{design.name} is told each delay before it sends: give it a "
                           "cyclic schedule (--network cyclic:...), whose slots are known")
    t = np.arange(n) * T
    r = np.asarray(reference(t), float)
    lin = LinearisationCache(model)
    lo, hi = model.plant.alpha_range
    a0 = min(max(r[0], lo), hi)
    x0 = [float(lin(a0)[4]), 0.0]
    y0 = NonlinearPlant(model.plant, T).output(x0)
    if library is None:
        library = library_for(model)
    if unauthenticated and key is not None:
        raise NetworkError("an unauthenticated run takes no key")
    key = None if unauthenticated else (os.urandom(wire.KEY_SIZE) if key is None
                                        else wire.check_key(key))
    # what every process needs (passed by fork: the plant, the loaded C, the key)
    cfg = {"T": T, "n": n, "plant": model.plant, "tau": tau.tolist(),
           "tau_sensor": network.sensor_delays(n, T).tolist(), "x0": x0,
           "u0": float(lin(a0)[5]), "y0": y0, "r": r.tolist(), "loss": loss, "seed": seed,
           "design": design, "library": library, "key": key, "safe_after": safe_after,
           "realtime": realtime, "parent": os.getpid()}
    with tempfile.TemporaryDirectory(prefix="ncsgs-udp-") as tmp:
        logs = _run_processes(cfg, Path(tmp), on_start)
    plant, relay, ctrl = (logs[role] for role in ("plant", "relay", "controller"))
    planned = n
    if logs.get("interrupted"):      # keep the samples taken before Ctrl-C
        n = int(np.sum(np.isfinite(plant["y"])))
        t, r, tau = t[:n], r[:n], tau[:n]
        plant = {k: (v[:n] if np.ndim(v) and len(v) == planned else v) for k, v in plant.items()}
        ctrl = {k: (v[:n] if np.ndim(v) and len(v) == planned else v) for k, v in ctrl.items()}
    applied = plant["applied_at"]
    measured = applied - t                       # the delay each command saw, by the plant's clock
    res = Result(t, r, plant["y"], ctrl["u"], measured, design.name,
                 f"UDP, {network.describe()}" + (f", loss {loss:g}" if loss else ""),
                 ctrl["status"], _on_stop(model, plant["y"]), getattr(reference, "kind", "steps"),
                 plant["safe"].astype(bool))
    rejected = {"plant": counts_by_reason(plant["rejected"]),
                "controller": counts_by_reason(ctrl["rejected"]),
                "relay": int(relay["unroutable"])}
    # what the network planned, as the node applies it: on arrival, not before its buffer
    return LoopRun(res, np.maximum(tau, node.buffer * T), plant["sent_at"] - t,
                   ~np.isfinite(ctrl["y"]), ~np.isfinite(applied), ctrl["flags"], ctrl["told"],
                   (int(relay["dropped_samples"].sum()), int(relay["dropped_commands"].sum())),
                   rejected, int(ctrl["restarts"]),
                   tuple(role for role in ("plant", "relay", "controller") if logs[role]["fifo"]),
                   planned, int(plant["uncertified"]), ctrl["arrived"] - t,
                   np.asarray(cfg["tau_sensor"][:n], float),
                   certified=None if resolved.delays is None else resolved.certified_delays(T))


def _run_processes(cfg, work, on_start=None) -> dict:
    """Start plant, relay and controller on fresh sockets, wait for them, return their logs
    ({role: arrays}); any failure or the deadline stops all three.  Ctrl-C stops them too and
    returns what they logged until then, with ``"interrupted": True``."""
    n, T = cfg["n"], cfg["T"]
    ctx = mp.get_context("fork")      # the children inherit the loaded C and the bound sockets
    stop = ctx.Event()
    socks = {role: _socket() for role in ("plant", "relay", "controller")}
    addr = {role: s.getsockname() for role, s in socks.items()}
    cfg = {**cfg, "t0": time.monotonic() + START_DELAY}
    procs = [ctx.Process(target=plant_node, name="plant", daemon=True,
                         args=(cfg, socks["plant"], addr["relay"], stop, work / "plant.npz")),
             ctx.Process(target=relay_node, name="relay", daemon=True,
                         args=(cfg, socks["relay"], addr["plant"], addr["controller"], stop,
                               work / "relay.npz")),
             ctx.Process(target=controller_node, name="controller", daemon=True,
                         args=(cfg, socks["controller"], addr["relay"], stop,
                               work / "controller.npz"))]
    interrupted = False
    try:
        for p in procs:
            p.start()
        if on_start is not None:
            on_start(dict(addr))
        deadline = cfg["t0"] + n * T + GRACE
        while any(p.is_alive() for p in procs):
            failed = [p for p in procs if p.exitcode not in (None, 0)]
            if failed or time.monotonic() > deadline:
                stop.set()
                what = (f"the {failed[0].name} process failed (exit {failed[0].exitcode})"
                        if failed else "the run did not end in time")
                raise LoopError(f"udp-loop: {what}")
            time.sleep(0.05)
        failed = [p for p in procs if p.exitcode != 0]
        if failed:
            raise LoopError(f"udp-loop: the {failed[0].name} process failed "
                             f"(exit {failed[0].exitcode})")
    except KeyboardInterrupt:        # the nodes ignore SIGINT: they stop on the event, log, exit
        interrupted = True
    finally:
        stop.set()
        for p in procs:
            p.join(1.0)
            if p.is_alive():
                p.terminate()
                p.join(1.0)
        for s in socks.values():
            s.close()
    roles = ("plant", "relay", "controller")
    if interrupted and not all((work / f"{role}.npz").exists() for role in roles):
        raise KeyboardInterrupt      # nothing to keep
    logs = {role: dict(np.load(work / f"{role}.npz")) for role in roles}
    return {**logs, "interrupted": True} if interrupted else logs


def _on_stop(model, y):
    if not model.plant.x1_range:
        return np.zeros(len(y), bool)
    p = NonlinearPlant(model.plant, model.spec.T)
    stops = [p.output([v, 0.0]) for v in model.plant.x1_range]
    return np.isin(y, stops)


class _TraceFaults:
    """``Faults`` of a recorded run: its delays, lost samples and commands, acknowledgements."""

    notify = True

    def __init__(self, run: LoopRun):
        self.run = run

    def draw(self, n, T, actual, known, node=None):
        run = self.run
        told = np.nan_to_num(run.told)
        ack_lost = np.ones(n, bool)
        if registry.get(run.result.design).actuator.acknowledges:
            # the replay's node acknowledges what the run's did (each command's recorded
            # delay): no error on top; step k + 1 was told command k's unless it was lost
            told = np.zeros(n)
            ack_lost = np.r_[~np.isfinite(run.told[1:]), True]
        return {"delay": np.where(run.command_lost, np.inf, run.result.tau), "told": told,
                "sensor_lost": run.sensor_lost.copy(), "noise": np.zeros(n),
                # simulate notifies the step after a failed command: as the controller was
                "failed": np.r_[(run.flags[1:] & Flag.COMMAND_LOST) > 0, False],
                "ack_lost": ack_lost, "glitch": np.zeros(n)}

    def describe(self):
        return "the recorded UDP trace"


def replay(model, run: LoopRun, reference, library=None) -> Result:
    """The offline simulation of ``run``'s delay trace, lost samples and commands."""
    design = registry.get(run.result.design)
    T = model.spec.T
    # the trace records when each command was applied: the replay's node applies it then
    return simulate(model, design, reference, len(run.result.t) * T, NoDelay(), library=library,
                    faults=_TraceFaults(run), node=Actuator(0, design.actuator.acknowledges))


def _of_finite(stat, v):
    """``stat`` (np.mean, np.max) of the finite entries of ``v``; None if there are none."""
    v = np.asarray([] if v is None else v, float)
    v = v[np.isfinite(v)]
    return float(stat(v)) if v.size else None


def metrics(run: LoopRun, replayed: Result, ideal: Result | None = None) -> dict:
    """What a run measured: tracking, delays against the configuration, jitter, the replay
    of the measured trace and (``ideal``) the simulation of the configured network."""
    res = run.result
    T = res.t[1] - res.t[0]
    s = summary(res)
    tail = slice(-int(0.2 / T), None)
    ok = np.isfinite(res.tau)
    err = res.tau[ok] - run.tau_configured[ok]
    jitter = run.sample_jitter[np.isfinite(run.sample_jitter)]
    both = np.isfinite(replayed.y) & np.isfinite(res.y)
    end_error = float(np.max(np.abs(res.y[tail] - res.r[tail])))
    # where the run left what `ncsgs verify` certifies: delays outside the design's documented
    # range (as measured, and as the controller flagged what it was told), and the longest
    # run of samples that lost their command or sample
    certified = run.certified
    beyond = 0 if certified is None else int(np.sum(
        (res.tau[ok] < certified[0] - 1e-9) | (res.tau[ok] > certified[1] + 1e-9)))
    status = np.asarray(res.status, int)
    flagged = int(np.sum((status > 0) & ((status & Status.UNCERTIFIED) != 0)))
    lossy = np.r_[run.command_lost | run.sensor_lost, False]
    edges = np.flatnonzero(np.diff(np.r_[False, lossy].astype(int)))
    longest = int(np.max(edges[1::2] - edges[::2])) if edges.size else 0
    return {
        **{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in s.items()},
        "end_error": end_error, "tracked": bool(not s["diverged"] and end_error < 0.01),
        "samples": len(res.t), "planned_samples": run.planned, "interrupted": run.interrupted,
        "samples_lost": int(run.sensor_lost.sum()),
        "commands_lost": int(run.command_lost.sum()),
        "dropped_by_relay": {"samples": run.dropped[0], "commands": run.dropped[1]},
        "rejected": run.rejected, "safe_samples": int(run.result.safe.sum()),
        "controller_restarts": run.restarts, "sched_fifo": list(run.realtime),
        "tau_measured_mean_s": float(np.mean(res.tau[ok])) if ok.any() else None,
        "tau_configured_mean_s": float(np.mean(run.tau_configured[ok])) if ok.any() else None,
        "tau_error_mean_s": float(np.mean(err)) if ok.any() else None,
        "tau_error_max_s": float(np.max(np.abs(err))) if ok.any() else None,
        "certified_delays_s": None if certified is None else [float(v) for v in certified],
        "delays_beyond_certified": beyond, "uncertified_steps": flagged,
        "node_uncertified": run.node_uncertified,
        "longest_loss_run": longest,
        "sensor_delay_mean_s": _of_finite(np.mean, run.sensor_delay),
        "sensor_delay_max_s": _of_finite(np.max, run.sensor_delay),
        "sensor_delay_configured_mean_s": _of_finite(np.mean, run.sensor_configured),
        "sample_jitter_mean_s": float(np.mean(jitter)), "sample_jitter_max_s": float(np.max(jitter)),
        "sample_jitter_std_s": float(np.std(jitter)),
        "replay_max_difference": float(np.max(np.abs(replayed.y[both] - res.y[both]))),
        **({} if ideal is None else {"ideal_max_difference": float(np.nanmax(np.abs(ideal.y - res.y)))}),
    }


def metric_lines(m: dict, y_unit: str = "") -> list:
    """[(name, text)]: the metrics of ``metrics`` a user reads first, with their units."""
    def ms(v):
        return "n/a" if v is None else f"{v * 1e3:.3g} ms"

    def y(v):
        return "n/a" if v is None else f"{v:.3g} {y_unit}".rstrip()
    cert = m["certified_delays_s"]
    return [("tracked", "yes" if m["tracked"] else "no"),
            ("end error", y(m["end_error"])),
            ("overshoot", "n/a" if m["overshoot"] is None else f"{m['overshoot']:.2f} %"),
            ("settling", "n/a" if m["settling"] is None else f"{m['settling']:.3f} s"),
            ("samples lost", f"{m['samples_lost']} of {m['samples']}"),
            ("commands lost", f"{m['commands_lost']} of {m['samples']}"),
            ("longest run of losses", f"{m['longest_loss_run']} samples"),
            ("delays beyond certified", "n/a (no documented range)" if cert is None else
             f"{m['delays_beyond_certified']} commands outside [{cert[0] * 1e3:g}, "
             f"{cert[1] * 1e3:g}] ms (ncsgs verify); flagged NCSGS_UNCERTIFIED by the node "
             f"{m['node_uncertified']}, by the controller {m['uncertified_steps']} steps"),
            ("safe samples", str(m["safe_samples"])),
            ("delay error mean / max", f"{ms(m['tau_error_mean_s'])} / {ms(m['tau_error_max_s'])}"),
            ("sensor delay mean / max", f"{ms(m['sensor_delay_mean_s'])} / "
                                        f"{ms(m['sensor_delay_max_s'])} (configured mean "
                                        f"{ms(m['sensor_delay_configured_mean_s'])})"),
            ("sample jitter std / max", f"{ms(m['sample_jitter_std_s'])} / "
                                        f"{ms(m['sample_jitter_max_s'])}"),
            ("replay difference", y(m["replay_max_difference"])),
            ("ideal difference", y(m.get("ideal_max_difference"))),
            ("SCHED_FIFO", ", ".join(m["sched_fifo"]) or "none")]


def write_outputs(run: LoopRun, replayed: Result, out: Path, units=None, ideal=None,
                  names=None) -> dict:
    """udp_loop.csv, udp_loop_metrics.json, udp_loop.png (and the replay's CSV) in ``out``."""
    res = run.result
    data = np.column_stack([res.t, res.r, res.y, res.u, res.tau, run.flags, res.status])
    np.savetxt(out / "udp_loop.csv", data, delimiter=",", fmt="%.10g",
               header="t_s,r,y,u,tau_measured_s,flags,status", comments="")
    replayed.to_csv(out / "udp_loop_replay.csv")
    m = metrics(run, replayed, ideal)
    (out / "udp_loop_metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    units = units or {}
    fig = new_figure(figsize=(8, 6.4))
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [2.2, 1, 1]})
    ax1.step(res.t, res.r, where="post", color="k", lw=1.2, ls="--", label="reference r")
    ax1.plot(res.t, res.y, lw=1.1, label=f"y, real time over UDP ({res.design})")
    ax1.plot(replayed.t, replayed.y, lw=0.9, ls=":", label="y, offline replay of the trace")
    ax1.set_ylabel(axis_label("y", units, names))
    ax1.set_title(f"{res.design} on {res.network}: replay within "
                  f"{m['replay_max_difference']:.2g} {units.get('y', '')}", fontsize=10)
    ax1.legend(fontsize=8, loc="best")
    ax2.step(res.t, res.u, where="post", lw=0.9)
    ax2.set_ylabel(axis_label("u", units, names))
    ax3.plot(res.t, 1e3 * res.tau, ".", ms=2, label="measured at the plant")
    ax3.plot(res.t, 1e3 * run.tau_configured, ".", ms=1, alpha=0.5, label="configured")
    ax3.set_ylabel("τ_k [ms]")
    ax3.set_xlabel("time t [s]")
    ax3.legend(fontsize=7, loc="best")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "udp_loop.png", dpi=110)
    return m


def study(model, design, reference, duration, network, out, loss=0.0, seed=1,
          library=None, **options) -> dict:
    """``ncsgs udp-loop``: the real-time run, its offline replay and the simulation of the
    configured network, written into ``out`` (``write_outputs``); the metrics.  ``options``
    go to ``run_loop`` (key, unauthenticated, safe_after, realtime)."""
    library = library or library_for(model)
    run = run_loop(model, design, reference, duration, network, loss, seed, library=library,
                   **options)
    done = len(run.result.t)
    if run.interrupted and done < 2:
        raise KeyboardInterrupt      # Ctrl-C before two samples: nothing worth writing
    ideal = simulate(model, design, reference, done * model.spec.T, network, library=library,
                     faults=Faults(loss=loss, seed=seed) if loss else None)
    m = write_outputs(run, replay(model, run, reference, library=library), Path(out),
                      model.plant.units, ideal, model.plant.labels)
    if run.interrupted:
        print(f"udp-loop: interrupted after {done} of {run.planned} samples; the partial trace "
              f"is in {out}", file=sys.stderr)
        raise KeyboardInterrupt
    return m
