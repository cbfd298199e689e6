"""Design specification: overshoot, settling time, T and the beta factors.

They give zeta, omega_n, omega_d and the s-plane building blocks (the
dominant pair, extra real poles) from which every design of
``symbolic.designs`` takes its desired poles, mapped by z = e^{sT} (3.11).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ncsgs.errors import DesignSpecError, check_finite_range

from . import tomlfile
from .designs import TV

#: the longest NDC buffer a spec may ask for, in samples (``DesignSpec.delay_max``)
MAX_BUFFER = 5


@dataclass(frozen=True)
class DesignSpec:
    """Transient-response specification and pole-placement factors.

    Parameters
    ----------
    overshoot : float
        Maximum overshoot as a fraction, 0 < overshoot < 1 (default 0.05).
    settling_time : float
        2 % settling time t_s in seconds; omega_n = 4 / (zeta t_s).
    T : float
        Sampling period in seconds.
    beta0 : float
        Observer speed factor of the continuous and digital designs (2.59).
    beta1 : float
        Third pole of the continuous/digital designs, first extra pole of the
        NDC and time-varying designs (2.43), (4.34); at least 4 in the thesis.
    beta2 : float
        Second extra pole of the NDC and time-varying designs (4.34).
    beta3 : float
        Observer pair factor of the NDC and time-varying designs (4.36).
    beta4 : float
        Observer delay-state pole factor of the NDC design (4.37).
    synthesis : str
        How the time-varying design's gains are made: 'switched' (default: a
        gain per cell of tau, stable for every delay sequence) or 'poles' (the
        thesis's pole placement for each frozen delay).
    delay_max : float or None
        The longest total delay (sensor's plus command's) the network may give a
        command, in seconds, at most ``MAX_BUFFER`` T (None: T).  The NDC buffers every
        command to d T, d = ``buffer``; the tv (switched synthesis) is told delays up to
        d T, its node holding every command to (d - 1) T; the others take delays up to T.
    """

    overshoot: float = 0.05
    settling_time: float = 0.1
    T: float = 0.01
    beta0: float = 10.0
    beta1: float = 10.0
    beta2: float = 10.0
    beta3: float = 10.0
    beta4: float = 40.0
    synthesis: str = "switched"
    delay_max: float | None = None

    def __post_init__(self):
        E = DesignSpecError
        choices = [s.name for s in TV.syntheses]
        if self.synthesis not in choices:
            raise E(f"synthesis must be one of {', '.join(choices)}, got {self.synthesis!r}")
        object.__setattr__(self, "overshoot", check_finite_range(
            "overshoot", self.overshoot, 0.0, 1.0, lo_open=True, hi_open=True, error=E))
        object.__setattr__(self, "settling_time", check_finite_range(
            "settling_time", self.settling_time, 0.0, None, lo_open=True, error=E))
        object.__setattr__(self, "T", check_finite_range(
            "T", self.T, 0.0, None, lo_open=True, error=E))
        if self.delay_max is not None:
            object.__setattr__(self, "delay_max", check_finite_range(
                "delay_max", self.delay_max, 0.0, MAX_BUFFER * self.T, lo_open=True, error=E))
        for name in ("beta0", "beta1", "beta2", "beta3", "beta4"):
            object.__setattr__(self, name, check_finite_range(
                name, getattr(self, name), 1.0, 1000.0, lo_open=True, error=E))
        # The dominant pair must stay in the primary strip |omega_d T| < pi,
        # or z = e^{sT} aliases it.  (The thesis's observer pair, beta0 = 10,
        # does alias: beta0 omega_d T = 4.19 rad; its z-poles are still a valid
        # choice, so the observers are not checked.)
        if self.omega_d * self.T >= math.pi:
            raise E(f"omega_d * T = {self.omega_d * self.T:.4g} must be < pi: "
                    "sample faster (smaller T) or relax settling_time")

    @property
    def buffer(self) -> int:
        """d: the delay_max in whole samples, ceil(delay_max / T) and at least 1 (a
        delay_max within a few ulps of a whole number of samples is that number)."""
        if self.delay_max is None:
            return 1
        return max(1, math.ceil(self.delay_max / self.T * (1.0 - 1e-12)))

    # -- prototype second-order ------------------------------------------
    @property
    def zeta(self) -> float:
        """Damping ratio from the overshoot, (6.8)."""
        lnos = math.log(self.overshoot)
        return -lnos / math.sqrt(math.pi**2 + lnos**2)

    @property
    def omega_n(self) -> float:
        """Natural frequency, omega_n = 4 / (zeta t_s), (6.8)."""
        return 4.0 / (self.zeta * self.settling_time)

    @property
    def omega_d(self) -> float:
        """Damped natural frequency omega_n sqrt(1 - zeta^2), (4.33)."""
        return self.omega_n * math.sqrt(1.0 - self.zeta**2)

    @property
    def sigma(self) -> float:
        """Real part magnitude zeta omega_n of the dominant pair."""
        return self.zeta * self.omega_n

    # -- s-plane building blocks of the designs' poles (symbolic.designs) ---
    @property
    def pair(self) -> np.ndarray:
        """The dominant s-plane pair -zeta omega_n +- j omega_d, (4.33)."""
        return np.array([-self.sigma + 1j * self.omega_d, -self.sigma - 1j * self.omega_d])

    def real_pole(self, beta: float) -> float:
        """An extra real s-plane pole -beta zeta omega_n, (2.43), (4.34), (4.37)."""
        return -beta * self.sigma

    def to_z(self, s_poles) -> np.ndarray:
        """z = e^{s T} (3.11); s = -inf (an infinitely fast pole) maps to z = 0."""
        s = np.asarray(s_poles, complex)
        finite = np.isfinite(s.real)
        return np.where(finite, np.exp(np.where(finite, s, 0) * self.T), 0)

    # -- I/O -----------------------------------------------------------------
    def as_dict(self) -> dict:
        """The fields by name; ``delay_max`` only when set (a spec without it is the one of
        every key made before it existed)."""
        out = asdict(self)
        if out["delay_max"] is None:
            del out["delay_max"]
        return out

    def replace(self, **changes) -> "DesignSpec":
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise DesignSpecError(f"unknown design parameter(s): {', '.join(sorted(unknown))}")
        return DesignSpec(**{**self.as_dict(), **changes})

    @classmethod
    def from_toml(cls, path) -> "DesignSpec":
        """Read a design from a TOML file with keys named as the fields.

        The keys are either all at the top level or all in a ``[design]`` table; values
        are numbers (``synthesis`` a string).  Anything else is refused with one line.
        """
        E = DesignSpecError
        data = tomlfile.read(path, "design", E)
        if "design" in data:
            table, rest = data["design"], sorted(k for k in data if k != "design")
            if not isinstance(table, dict):
                raise E(f"design file {path}: design must be a table, got {table!r}")
            if rest:
                both = sorted(set(rest) & set(table))
                what = f"{', '.join(both)} given twice" if both else f"{', '.join(rest)} outside it"
                raise E(f"design file {path}: keys both at the top level and in [design] "
                        f"({what}); put them in one place")
            data = table
        for k, v in data.items():
            if isinstance(v, dict):
                raise E(f"design file {path}: {k} must be a value, got a table")
        try:
            return cls().replace(**data)
        except E as exc:
            raise E(f"design file {path}: {exc}") from None


