"""Design specification: overshoot, settling time, T and the beta factors.

They give zeta, omega_n, omega_d and the desired characteristic polynomials
of the thesis, in s and in z (poles mapped by z = e^{sT}, (3.11)):

=========================  ==========  ======================================
polynomial                 thesis      roots
=========================  ==========  ======================================
``continuous``             (2.43)      -zeta wn +- j wd, -beta1 zeta wn
``continuous_observer``    (2.59)      beta0 (-zeta wn +- j wd)
``digital``                (3.12)      e^{T s} of ``continuous``
``digital_observer``       (3.14)      e^{T s} of ``continuous_observer``
``ndc``                    (4.35)      pair, e^{-beta1 zeta wn T}, e^{-beta2 zeta wn T}
``ndc_observer``           (4.38)      e^{beta3 T (-zeta wn +- j wd)}, e^{-beta4 zeta wn T}
``tv_observer``            (see ERRATA) e^{beta3 T (-zeta wn +- j wd)}, 0
=========================  ==========  ======================================

Coefficients are returned highest power first without the leading 1:
``[d1, d2, ...]`` for ``s^n + d1 s^(n-1) + ...``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from .errors import DesignSpecError, check_finite_range

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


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
    """

    overshoot: float = 0.05
    settling_time: float = 0.1
    T: float = 0.01
    beta0: float = 10.0
    beta1: float = 10.0
    beta2: float = 10.0
    beta3: float = 10.0
    beta4: float = 40.0

    def __post_init__(self):
        E = DesignSpecError
        object.__setattr__(self, "overshoot", check_finite_range(
            "overshoot", self.overshoot, 0.0, 1.0, lo_open=True, hi_open=True, error=E))
        object.__setattr__(self, "settling_time", check_finite_range(
            "settling_time", self.settling_time, 0.0, None, lo_open=True, error=E))
        object.__setattr__(self, "T", check_finite_range(
            "T", self.T, 0.0, None, lo_open=True, error=E))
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

    # -- poles -------------------------------------------------------------
    def s_poles(self, design: str) -> np.ndarray:
        """Desired s-plane poles of ``design`` (see module table)."""
        pair = np.array([-self.sigma + 1j * self.omega_d, -self.sigma - 1j * self.omega_d])
        if design == "continuous" or design == "digital":
            return np.r_[pair, -self.beta1 * self.sigma]
        if design == "continuous_observer" or design == "digital_observer":
            return self.beta0 * pair
        if design == "ndc":
            return np.r_[pair, -self.beta1 * self.sigma, -self.beta2 * self.sigma]
        if design == "ndc_observer":
            return np.r_[self.beta3 * pair, -self.beta4 * self.sigma]
        if design == "tv_observer":
            return np.r_[self.beta3 * pair, -np.inf]
        raise DesignSpecError(f"design must be one of {', '.join(DESIGNS)}; got {design!r}")

    def poles(self, design: str) -> np.ndarray:
        """Desired poles of ``design``: s-plane for continuous, z = e^{sT} otherwise."""
        s = self.s_poles(design)
        if design.startswith("continuous"):
            return s
        finite = np.isfinite(s.real)
        return np.where(finite, np.exp(np.where(finite, s, 0) * self.T), 0)

    def coefficients(self, design: str) -> list:
        """Monic polynomial coefficients [d1, d2, ...] of ``design``, real."""
        return [float(c) for c in np.real(np.poly(self.poles(design)))[1:]]

    def closed_form_coefficients(self, design: str) -> list:
        """The same coefficients from the thesis's closed forms.

        (2.44)/(2.60) continuous, (3.13)/(3.15) digital, (4.35)/(4.38) NDC,
        with the errors of (2.44) (missing factors) and (4.38) (sign of P3)
        corrected (see ERRATA.md).
        """
        z, wn, wd, T = self.zeta, self.omega_n, self.omega_d, self.T
        b0, b1, b2, b3, b4 = self.beta0, self.beta1, self.beta2, self.beta3, self.beta4
        s = z * wn
        e = lambda k: math.exp(-k * s * T)  # noqa: E731
        c = math.cos(wd * T)
        if design == "continuous":
            return [(b1 + 2) * s, (1 + 2 * b1 * z**2) * wn**2, b1 * z * wn**3]
        if design in ("continuous_observer",):
            return [2 * b0 * s, b0**2 * wn**2]
        if design == "digital":
            return [-e(1) * (e(b1 - 1) + 2 * c), e(2) * (1 + 2 * e(b1 - 1) * c), -e(b1 + 2)]
        if design == "digital_observer":
            return [-2 * e(b0) * math.cos(b0 * wd * T), e(2 * b0)]
        if design == "ndc":
            return [-(2 * e(1) * c + e(b1) + e(b2)),
                    e(b1 + b2) + e(2) + 2 * (e(b1 + 1) + e(b2 + 1)) * c,
                    -(e(b1 + 2) + e(b2 + 2)) - 2 * e(b1 + b2 + 1) * c,
                    e(b1 + b2 + 2)]
        if design == "ndc_observer":
            c3 = math.cos(b3 * wd * T)
            return [-(2 * e(b3) * c3 + e(b4)), 2 * e(b3 + b4) * c3 + e(2 * b3), -e(2 * b3 + b4)]
        if design == "tv_observer":
            c3 = math.cos(b3 * wd * T)
            return [-2 * e(b3) * c3, e(2 * b3), 0.0]
        raise DesignSpecError(f"design must be one of {', '.join(DESIGNS)}; got {design!r}")

    # -- I/O -----------------------------------------------------------------
    def as_dict(self) -> dict:
        return asdict(self)

    def replace(self, **changes) -> "DesignSpec":
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise DesignSpecError(f"unknown design parameter(s): {', '.join(sorted(unknown))}")
        return DesignSpec(**{**self.as_dict(), **changes})

    @classmethod
    def from_toml(cls, path) -> "DesignSpec":
        """Read a design from a TOML file with keys named as the fields.

        A ``[design]`` table is used if present, otherwise the top level.
        """
        try:
            with open(path, "rb") as fh:
                data = tomllib.load(fh)
        except OSError as exc:
            raise DesignSpecError(f"cannot read design file {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise DesignSpecError(f"design file {path} is not valid TOML: {exc}") from None
        data = data.get("design", data)
        return cls().replace(**data)


DESIGNS = ("continuous", "continuous_observer", "digital", "digital_observer",
           "ndc", "ndc_observer", "tv_observer")
