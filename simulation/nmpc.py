"""The NMPC a CasADi user would write instead, in the same closed loop as the generated C.

``contenders()`` pairs the delay-aware NMPC (``ncsgs.interop.nmpc``) with the information of
each shipped design that is told something about the network, on that design's network: tv
(told tau, this command's delay) and robust (told tau_prev, the last one's, acknowledged).
``tracking_rows`` runs them over the tracking references (the rows of ``tracking.table``),
``robustness_rows`` over the sweeps of the robustness study that matter for a model-based
controller (plant errors, noise, tau errors, losses) beside the shipped generated
controllers, and ``step_cost`` measures microseconds per step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.interop.casadi import available
from ncsgs.interop.nmpc import HORIZON, NMPCLibrary

from .closed_loop import simulate
from .robustness import CONTROLLERS, run_sweep, sweeps
from .tracking import REFERENCES, Row, reference

#: the sweeps of ``robustness.sweeps`` the comparison runs (by the start of their name)
SWEEPS = ("ball mass", "coil constant", "sensor noise", "tau error", "command loss, i.i.d.",
          "sensor sample loss")


@dataclass(frozen=True)
class NMPCContender:
    """The NMPC told what ``base.design`` is told, on ``base``'s network."""

    base: object                 # a robustness.Contender (tv or robust, shipped)
    horizon: int = HORIZON

    @property
    def name(self) -> str:
        return f"NMPC, told {self.design.step_args[0]} (N = {self.horizon})"

    @property
    def design(self):
        return self.base.design

    def network(self, T, seed):
        return self.base.network(T, seed)

    def library(self, model, lib):
        return NMPCLibrary(model, lib, horizon=self.horizon)


def contenders(horizon: int = HORIZON) -> tuple:
    """The NMPC with tv's and with robust's information (``NMPCContender``); none without
    CasADi (``ncsgs.interop.casadi.available``)."""
    if not available():
        return ()
    shipped = [c for c in CONTROLLERS if c.shaped and c.design.step_args]
    return tuple(NMPCContender(c, horizon) for c in shipped)


def samples(model) -> int:
    """How many samples ``tracking_rows`` simulates (for a progress bar)."""
    T = model.spec.T
    per = sum(int(round(reference(n, model.plant.alpha_range).duration / T)) for n in REFERENCES)
    return len(contenders()) * per


def tracking_rows(model, lib, seed=1, horizon: int = HORIZON, progress=None) -> list:
    """[tracking.Row] of the NMPC contenders over ``tracking.REFERENCES``."""
    out = []
    for c in contenders(horizon):
        net, res = c.network(model.spec.T, seed), {}
        for name in REFERENCES:
            r = reference(name, model.plant.alpha_range)
            res[name] = simulate(model, c.design, r, r.duration, net,
                                 library=c.library(model, lib), progress=progress,
                                 backend="python")
        out.append(Row(c.design, c.name, True, res, mode="its own optimisation (CasADi)"))
    return out


def robustness_rows(model, lib, seeds=(1, 2, 3), progress=None) -> list:
    """[(sweep, {controller name: largest tolerated level})]: the shipped generated controllers
    and the NMPC contenders over the sweeps of ``SWEEPS`` (a sweep that applies to some
    designs only, ``Sweep.only``, runs those)."""
    T = model.spec.T
    lo, hi = (float(v) for v in model.plant.alpha_range)
    chosen = [s for s in sweeps(T, hi - lo, model.plant.units.get("y", "MU"))
              if s.name.startswith(SWEEPS)]
    generated = [c for c in CONTROLLERS if c.shaped and c.design.has_step]
    out = []
    for sw in chosen:
        levels = {}
        for c in (*generated, *contenders()):
            if sw.only and c.design not in sw.only:
                continue
            nmpc = isinstance(c, NMPCContender)
            levels[c.name] = run_sweep(model, c.library(model, lib) if nmpc else lib, sw,
                                       c.design, c.network, seeds, progress,
                                       backend="python" if nmpc else None)
        out.append((sw, levels))
    return out


def step_cost(model, lib, seed=1, horizon: int = HORIZON) -> dict:
    """{contender name: (mean, max) microseconds per NMPC step} over the staircase."""
    out = {}
    for c in contenders(horizon):
        nl = c.library(model, lib)
        r = reference("steps", model.plant.alpha_range)
        simulate(model, c.design, r, r.duration, c.network(model.spec.T, seed), library=nl,
                 backend="python")
        s = np.asarray(nl.controllers[0].solve_seconds) * 1e6
        out[c.name] = (float(s.mean()), float(s.max()))
    return out


__all__ = ["available", "NMPCContender", "contenders", "samples", "tracking_rows", "robustness_rows", "step_cost",
           "SWEEPS"]
