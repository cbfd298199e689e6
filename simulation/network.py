"""Network models, error-free: the delay of each sample's command, and of the sample itself.

Each model gives, for samples k = 0..n-1, the delay ``actual[k]`` after which
command u(k) reaches the actuator, counted from the sampling instant kT (0 <= tau_k <= T,
so commands never overtake each other) and the delay ``known[k]`` the time-varying
controller is told (from a time stamp or the schedule).  ``SensorDelayed`` adds the
sample's own delay on the way to the controller: tau_k is then the total, sensor's plus
command's, as the step functions take it.  What the actuator does with a command
that arrived (apply it at once, or buffer it to T as the NDC design needs) is the
design's node (``Design.actuator``), not the network's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, ClassVar

import numpy as np

from ncsgs.errors import NetworkError


def _check_tau(name, v, T, reach=None):
    """A ``NetworkError`` unless every delay of ``v`` lies in [0, reach] (default T)."""
    reach = T if reach is None else reach
    if not np.all(np.isfinite(v)) or np.any(np.asarray(v) < 0) or np.any(np.asarray(v) > reach):
        bound = "T" if reach == T else f"{reach / T:g}T"
        raise NetworkError(f"{name} must be in [0, {bound}] = [0, {reach:g}] s, got {v!r}")


class Network:
    """Base class: ``delays(n, T, reach)`` -> (actual, known), arrays of shape (n,): delays in
    [0, reach] (default T; behind an NDC buffer of d samples the loop takes up to d T), a
    ``NetworkError`` for a model that gives longer ones."""

    name: ClassVar[str] = "none"

    def delays(self, n: int, T: float, reach: float | None = None):
        z = np.zeros(n)
        return z, z.copy()

    def describe(self) -> str:
        return "no delay"

    def largest(self, T: float) -> float:
        """The largest delay it can give a command [s]."""
        return 0.0

    def sensor_delays(self, n: int, T: float) -> np.ndarray:
        """tau_sc[k], shape (n,): when each sample reaches the controller after kT [s] (here
        at once: only the commands are delayed)."""
        return np.zeros(n)

    @property
    def commands(self) -> "Network":
        """The network of the commands alone (itself, unless the samples are delayed too)."""
        return self


@dataclass
class NoDelay(Network):
    name: ClassVar[str] = "none"


@dataclass
class ConstantDelay(Network):
    tau: float = 0.0
    name: ClassVar[str] = "constant"

    def delays(self, n, T, reach=None):
        _check_tau("tau", self.tau, T, reach)
        return np.full(n, float(self.tau)), np.full(n, float(self.tau))

    def describe(self):
        return f"constant delay {self.tau * 1e3:g} ms"

    def largest(self, T):
        return float(self.tau)


@dataclass
class RandomDelay(Network):
    """Bounded random delay tau_k in [tau_min, tau_max] from a seeded generator.

    ``distribution`` (optional) maps a ``numpy.random.Generator`` and ``n`` to
    n samples in [0, 1] that are scaled into [tau_min, tau_max]; default uniform.
    """

    tau_min: float = 0.0
    tau_max: float = 0.01
    seed: int = 0
    distribution: Callable | None = None
    name: ClassVar[str] = "random"

    def delays(self, n, T, reach=None):
        _check_tau("tau_min", self.tau_min, T, reach)
        _check_tau("tau_max", self.tau_max, T, reach)
        if self.tau_min > self.tau_max:
            raise NetworkError(f"tau_min ({self.tau_min:g}) must not exceed tau_max ({self.tau_max:g})")
        rng = np.random.default_rng(self.seed)
        if self.distribution is None:
            q = rng.uniform(0.0, 1.0, n)
        else:
            q = np.asarray(self.distribution(rng, n), float)
            if q.shape != (n,) or np.any(~np.isfinite(q)) or np.any(q < 0) or np.any(q > 1):
                raise NetworkError("distribution(rng, n) must return n values in [0, 1]")
        tau = self.tau_min + (self.tau_max - self.tau_min) * q
        return tau, tau.copy()

    def describe(self):
        kind = "uniform" if self.distribution is None else "user distribution"
        return (f"random delay in [{self.tau_min * 1e3:g}, {self.tau_max * 1e3:g}] ms "
                f"({kind}, seed {self.seed})")

    def largest(self, T):
        return float(self.tau_max)


@dataclass
class CyclicSchedule(Network):
    """Cyclic-service (TDMA-like) network: slot delays repeat with period len(slots).

    The controller knows the nominal slot delay in advance; ``jitter`` adds an
    unknown uniform error in [-jitter, jitter] to the actual delay (clipped to [0, T]).
    """

    slots: tuple = (0.002, 0.005, 0.008)
    jitter: float = 0.0
    seed: int = 0
    name: ClassVar[str] = "cyclic"

    def delays(self, n, T, reach=None):
        reach = T if reach is None else reach
        if len(self.slots) == 0:
            raise NetworkError("slots must not be empty")
        _check_tau("slots", np.asarray(self.slots, float), T, reach)
        if not (np.isfinite(self.jitter) and 0 <= self.jitter <= T):
            raise NetworkError(f"jitter must be in [0, T], got {self.jitter!r}")
        known = np.resize(np.asarray(self.slots, float), n)
        rng = np.random.default_rng(self.seed)
        actual = np.clip(known + rng.uniform(-self.jitter, self.jitter, n), 0.0, reach)
        return actual, known

    def describe(self):
        s = ", ".join(f"{v * 1e3:g}" for v in self.slots)
        return f"cyclic schedule [{s}] ms" + (f", jitter {self.jitter * 1e3:g} ms" if self.jitter else "")

    def largest(self, T):
        # an upper bound: its delays are clipped to the reach ``delays`` is given
        return float(max(self.slots)) + float(self.jitter)


@dataclass
class SensorDelayed(Network):
    """A network that delays the sample as well: tau_sc[k] from ``sensor`` on the way to the
    controller, which knows it when the sample arrives (its time stamp) and computes then;
    the command follows with its delay from ``command``.  The plant sees the total
    tau_k = tau_sc + tau_ca, which must stay in [0, T]; a design told the delay is told the
    total (the sensor's part measured, the command's as ``command`` knows it).

    Parameters
    ----------
    command, sensor : Network
        The two directions, each giving delays in [0, T] (a random one draws from its own
        seed: give the two different seeds).
    """

    command: Network = field(default_factory=lambda: NoDelay())
    sensor: Network = field(default_factory=lambda: NoDelay())
    name: ClassVar[str] = "sensor-delayed"

    def sensor_delays(self, n, T):
        return self.sensor.delays(n, T)[0]

    @property
    def commands(self):
        return self.command

    def delays(self, n, T, reach=None):
        self.check(T, reach)
        sc = self.sensor.delays(n, T, reach)[0]
        ca, known = self.command.delays(n, T, reach)
        return sc + ca, sc + known

    def check(self, T: float, reach: float | None = None):
        """A ``NetworkError`` unless every total delay it can give lies in [0, reach]
        (default T)."""
        reach = T if reach is None else reach
        sc, ca = self.sensor.largest(T), self.command.largest(T)
        if sc + ca > reach * (1 + 1e-12):          # 0.005 + 0.025 is 0.030000000000000002
            bound = "T" if reach == T else f"{reach / T:g}T"
            raise NetworkError(f"the total delay (sensor + command) must be in [0, {bound}] = "
                               f"[0, {reach:g}] s, got up to {sc:g} + {ca:g} = {sc + ca:g} s")

    def describe(self):
        return f"{self.command.describe()}; sensor: {self.sensor.describe()}"

    def largest(self, T):
        return self.sensor.largest(T) + self.command.largest(T)


def with_sensor_delay(network: Network, sensor: str | None, T: float, seed: int = 0,
                      reach: float | None = None) -> Network:
    """``network`` with each sample delayed as well by the CLI string ``sensor`` (none |
    constant:TAU | random:MIN:MAX | cyclic:S1,S2,..[:JITTER]; its random delays from seed + 1),
    a ``SensorDelayed`` checked against ``reach`` (default T); ``network`` itself for None or
    none."""
    if sensor is None or sensor == "none":
        return network
    if sensor.startswith("ndc"):
        raise NetworkError(f"sensor delay must be none | constant:TAU | random:MIN:MAX | "
                           f"cyclic:S1,S2,...[:JITTER] (seconds), got {sensor!r}")
    out = SensorDelayed(network, parse_network(sensor, T, seed + 1))
    out.check(T, reach)
    return out


def parse_network(spec: str, T: float, seed: int = 0, reach: float | None = None) -> Network:
    """Network from a CLI string: none | constant:TAU | random:MIN:MAX | cyclic:S1,S2,..[:JITTER] |
    ndc[:MIN:MAX] (the random delays in [MIN, MAX], default [0, reach] (reach: T, or d T
    behind the NDC's buffer of d samples), behind an NDC buffer: the buffer is the NDC
    design's node, so this is random:MIN:MAX by another name).

    Delays are in seconds.
    """
    parts = spec.split(":")
    kind, args = parts[0], parts[1:]
    try:
        if kind == "none" and not args:
            return NoDelay()
        if kind == "constant" and len(args) == 1:
            return ConstantDelay(float(args[0]))
        if kind == "random" and len(args) == 2:
            return RandomDelay(float(args[0]), float(args[1]), seed)
        if kind == "cyclic" and len(args) in (1, 2):
            return CyclicSchedule(tuple(float(v) for v in args[0].split(",")),
                                  float(args[1]) if len(args) == 2 else 0.0, seed)
        if kind == "ndc" and len(args) in (0, 2):
            return RandomDelay(float(args[0]), float(args[1]), seed) if args else \
                RandomDelay(0.0, T if reach is None else reach, seed)
    except ValueError:
        pass
    raise NetworkError(f"network must be none | constant:TAU | random:MIN:MAX | "
                       f"cyclic:S1,S2,...[:JITTER] | ndc[:MIN:MAX] (seconds), got {spec!r}")
