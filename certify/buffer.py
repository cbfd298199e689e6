"""How many samples of delay a design's own C takes on a rig: the largest d whose C, generated
for delays up to d T, is proved (over a parameter box, for the NDC).

Behind the NDC's buffer of d samples (``DesignSpec.delay_max``) every delay up to d T gives
one loop, whose nominal decay is that of d = 1 (the law acts on the state the buffered
commands determine); the tv behind its hold of d - 1 samples switches on the delay beyond the
hold alone.  What the extra samples cost shows under a model error: each one more sample of
prediction with the wrong model.  ``largest_buffer`` generates the C of d = 1, 2, ... (the
content-keyed cache) and proves each on [0, d T] (``certify``; over ``box``, ``certify_box``)
at every alpha, until no alpha is proved: per alpha the largest d proved (every smaller d
proved as well), its decay, and the next d's verdict.  ``ncsgs certify --controller ndc
--largest-range --param-box ...``, ``ncsgs certify --controller tv --largest-range
--delay-max 5T``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.codegen.cache import generated_for
from ncsgs.errors import CertifyError
from ncsgs.symbolic import designs as registry
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.spec import MAX_BUFFER

from .box import certify_box
from .certificate import Options, alpha_points, certify, write_json


@dataclass
class BufferLimits:
    """``largest_buffer``'s answer (``to_json``: the CLI's --json)."""

    controller: str
    box: dict                 # {} for the nominal plant
    T: float
    alpha: list
    buffer_max: list          # per alpha, samples (0: not even d = 1 is proved)
    rho: list                 # the decay proved at buffer_max (None where none)
    next_growth: list         # the worst corner's growth at buffer_max + 1 (None: not tried)
    tried: int                # the largest d tried

    def to_dict(self) -> dict:
        return {"controller": self.controller, "T": self.T,
                "box": {k: [1 - v, 1 + v] for k, v in sorted(self.box.items())},
                "alpha": self.alpha, "buffer_max": self.buffer_max,
                "delay_max": [d * self.T for d in self.buffer_max], "rho_upper": self.rho,
                "next_growth": self.next_growth, "tried": self.tried}

    def to_json(self, path):
        write_json(path, self.to_dict())

    def table(self) -> str:
        box = ", ".join(f"{k} ±{v * 100:g} %" for k, v in sorted(self.box.items()))
        plants = f"every plant with {box}" if self.box else "the nominal plant"
        lines = [f"largest d proved for {self.controller} on {plants} (the C of each d, every "
                 f"delay up to d T; d = 1 .. {self.tried} tried)",
                 f"{'alpha':>7}  {'d':>3}  {'delay max':>10}  {'rho upper':>11}  next d",
                 "-" * 64]
        for a, d, rho, g in zip(self.alpha, self.buffer_max, self.rho, self.next_growth):
            grows = "a corner grows" if self.box else "a sequence grows"
            nxt = "—" if d >= self.tried else (f"{grows} {g:.4g}" if g is not None
                                                and g >= 1 else "not proved")
            lines.append(f"{a:7.3f}  {d:3d}  {d * self.T * 1e3:7.3g} ms  "
                         f"{'—' if rho is None else f'{rho:11.6f}':>11}  {nxt}")
        return "\n".join(lines)


def largest_buffer(model, design="ndc", box=None, alpha_grid=5, *, splits=2, top=MAX_BUFFER,
                   opts: Options = None, workers=None, progress=None) -> BufferLimits:
    """Per alpha, the largest d <= ``top`` whose generated C of ``design`` (for delays up to
    d T) is proved on [0, d T] (over ``box``).

    Parameters
    ----------
    model : Model
        The nominal plant and design (``delay_max`` is set for each d).
    design : Design or str
        A design whose C takes delays beyond T (``Design.buffers``: the NDC, the tv).
    box : dict, optional
        {parameter name: relative half-width}, as ``certify_box``'s (the NDC; None: the
        nominal plant).
    alpha_grid : int or sequence of float
        As ``certify``'s.
    splits, workers, progress
        As ``certify_box``'s.
    top : int
        The largest d tried (at most ``MAX_BUFFER``).
    opts : Options, optional
        The nominal certificates' knobs (default: one Lyapunov matrix behind a tv's hold,
        the answer in seconds: the CE152's [0, 5T] in 40 s, not minutes).

    Returns
    -------
    BufferLimits
    """
    design = registry.get(design)
    if not (isinstance(top, (int, np.integer)) and 1 <= top <= MAX_BUFFER):
        raise CertifyError(f"top must be a whole number in [1, {MAX_BUFFER}], got {top!r}")
    if not design.beyond_T(model.spec):
        raise CertifyError(f"design {design.name} takes delays up to T only: its largest range "
                           "is answered without --delay-max (and beyond T by a state feedback "
                           "of its kind)")
    T = model.spec.T
    alphas = alpha_points(model, alpha_grid)
    best = [0] * len(alphas)
    rho = [None] * len(alphas)
    growth = [None] * len(alphas)
    open_ = list(range(len(alphas)))          # the alphas still proved at every d so far
    tried = 0
    for d in range(1, top + 1):
        if not open_:
            break
        m = Model(model.plant, model.spec.replace(delay_max=d * T if d > 1 else None))
        at = [alphas[i] for i in open_]
        if box:
            cert = certify_box(m, design, (0.0, d * T), box, at, splits=splits,
                               source_dir=generated_for(m), workers=workers, progress=progress)
            proved, rhos = cert.certified_at(), cert.rho_upper
            lower = np.max(cert.rho_lower, axis=0)
        else:
            lyap = "common" if d > 1 else "auto"
            cert = certify(m, design, (0.0, d * T), at, source_dir=generated_for(m),
                           opts=opts or Options(lyapunov=lyap), workers=workers, dense=False,
                           progress=progress)
            proved = [r.certified for r in cert.results]
            rhos = [r.rho_upper for r in cert.results]
            lower = [r.rho_lower for r in cert.results]
        tried = d
        still = []
        for j, i in enumerate(open_):
            if proved[j]:
                best[i], rho[i] = d, float(rhos[j])
                still.append(i)
            else:
                growth[i] = float(lower[j])
        open_ = still
    return BufferLimits(design.name, dict(box or {}), T, alphas, best, rho, growth, tried)


__all__ = ["largest_buffer", "BufferLimits"]
