"""Faults on top of a network model: losses, late commands, lost samples, noise, wrong tau.

``Faults.draw(n, T, actual, known)`` turns the delays of a network into what
happens to each command and sample:

* command k is lost with the events of ``loss`` (an event starts with that
  probability and takes ``burst`` consecutive commands), and at the indices ``lost_at``
  (a certificate's burst pattern, ``certify.drops``);
* with probability ``late`` its delay exceeds T (uniform in (T, 2T)); then
  ``late_policy='drop'`` discards it at the actuator (deadline T) and
  ``'apply'`` applies it when it arrives, unless a newer command came first;
* sample k is lost with the events of ``sensor_loss`` / ``sensor_burst``;
* y gets additive Gaussian noise of standard deviation ``noise``;
* the time-varying controller is told tau_k + ``tau_bias`` + U(-tau_error, tau_error),
  clipped to [0, T] (the robust controller: the measured delay of the previous
  command, with the same error);
* the acknowledgement of command k (the robust controller's tau_prev) is lost with
  probability ``ack_loss``; a command that never arrives, or arrives after the next
  sample, is never acknowledged;
* sample k is a glitch with probability ``glitch`` (and at the indices ``glitch_at``):
  the controller receives y + ``glitch_size`` with a random sign (``glitch_at``: as given),
  a finite outlier (EMI, a bit error); ``Result.y`` keeps the true reading.

``notify``: the controller learns of a lost or dropped command before its next
step (``NCSGS_COMMAND_LOST``); otherwise it is never told.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.errors import FaultError
from ncsgs.symbolic.traits import Actuator


@dataclass
class Faults:
    loss: float = 0.0
    burst: int = 1
    late: float = 0.0
    late_policy: str = "drop"
    sensor_loss: float = 0.0
    sensor_burst: int = 1
    noise: float = 0.0
    tau_error: float = 0.0
    tau_bias: float = 0.0
    notify: bool = True
    ack_loss: float = 0.0
    glitch: float = 0.0
    glitch_size: float = 0.5
    glitch_at: tuple = ()
    lost_at: tuple = ()
    seed: int = 0

    def __post_init__(self):
        for name in ("loss", "late", "sensor_loss", "ack_loss", "glitch"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise FaultError(f"{name} must be a probability in [0, 1], got {v!r}")
        for name in ("burst", "sensor_burst"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise FaultError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("glitch_at", "lost_at"):
            if any(int(k) != k or k < 0 for k in getattr(self, name)):
                raise FaultError(f"{name} must hold sample indices >= 0, got "
                                 f"{getattr(self, name)!r}")
        for name in ("noise", "tau_error"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise FaultError(f"{name} must be >= 0, got {v!r}")
        for name in ("tau_bias", "glitch_size"):
            if not np.isfinite(getattr(self, name)):
                raise FaultError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.late_policy not in ("drop", "apply"):
            raise FaultError(f"late_policy must be 'drop' or 'apply', got {self.late_policy!r}")

    @staticmethod
    def _events(rng, n, p, length):
        lost = np.zeros(n, bool)
        starts = np.nonzero(rng.random(n) < p)[0]
        for s in starts:
            lost[s:s + length] = True
        return lost

    def draw(self, n, T, actual, known, node=Actuator()):
        """dict of arrays: delay (inf = never arrives), told tau, sample lost, noise, ...; and
        the node's deadline [s] (None: the design's).  ``node``: the design's ``Actuator``."""
        rng = np.random.default_rng(self.seed)
        lost = self._events(rng, n, self.loss, self.burst)
        lost[[int(k) for k in self.lost_at if k < n]] = True
        late = rng.random(n) < self.late
        reach = node.deadline(T)              # T, or d T behind a buffer or a hold
        buffer = node.buffer
        delay = np.where(late, reach + rng.uniform(0, T, n) * (1 - 1e-12) + 1e-12 * T, actual)
        if self.late_policy == "drop" or buffer:     # a buffer or hold cannot apply it later
            dropped = late
        else:
            dropped = np.zeros(n, bool)
        delay = np.where(lost | dropped, np.inf, delay)
        told = np.clip(known + self.tau_bias + rng.uniform(-self.tau_error, self.tau_error, n)
                       * (self.tau_error > 0), 0.0, reach)
        sensor_lost = self._events(rng, n, self.sensor_loss, self.sensor_burst)
        noise = rng.normal(0.0, self.noise, n) if self.noise > 0 else np.zeros(n)
        # drawn last: the other faults of a seed stay what they were without this one
        ack_lost = rng.random(n) < self.ack_loss if self.ack_loss > 0 else np.zeros(n, bool)
        glitch = np.zeros(n)
        if self.glitch > 0:
            hit = rng.random(n) < self.glitch
            glitch[hit] = self.glitch_size * rng.choice((-1.0, 1.0), int(hit.sum()))
        at = [int(k) for k in self.glitch_at if k < n]
        glitch[at] = self.glitch_size
        return {"delay": delay, "told": told, "sensor_lost": sensor_lost, "noise": noise,
                "failed": lost | dropped, "ack_lost": ack_lost, "glitch": glitch,
                # 'apply': an actuator that applies what comes up to 2 T late (not the design's)
                "deadline": 2 * T if self.late_policy == "apply" and not buffer else None}

    def describe(self):
        parts = []
        if self.loss:
            parts.append(f"command loss {self.loss:g}" + (f" x{self.burst}" if self.burst > 1 else ""))
        if self.lost_at:
            parts.append(f"{len(self.lost_at)} commands lost as given")
        if self.late:
            parts.append(f"late {self.late:g} ({self.late_policy})")
        if self.sensor_loss:
            parts.append(f"sample loss {self.sensor_loss:g}"
                         + (f" x{self.sensor_burst}" if self.sensor_burst > 1 else ""))
        if self.noise:
            parts.append(f"noise {self.noise:g}")
        if self.tau_error or self.tau_bias:
            parts.append(f"tau error ±{self.tau_error * 1e3:g} ms, bias {self.tau_bias * 1e3:g} ms")
        if self.ack_loss:
            parts.append(f"acknowledgement loss {self.ack_loss:g}")
        if self.glitch or self.glitch_at:
            where = f"{self.glitch:g}" if self.glitch else f"at {len(self.glitch_at)} samples"
            parts.append(f"glitches {where} of ±{self.glitch_size:g}")
        if parts and not self.notify:
            parts.append("not notified")
        return ", ".join(parts) or "no faults"
