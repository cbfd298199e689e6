"""How many samples the NDC's buffer may hold on a rig: the largest d whose C is proved over a
parameter box.

Behind a buffer of d samples (``DesignSpec.delay_max``) every delay up to d T gives one
loop, whose nominal decay is that of d = 1 (the law acts on the state the buffered commands
determine).  What the extra samples cost shows under a model error: each one more sample
of prediction with the wrong model.  ``largest_buffer`` generates the C of d = 1, 2, ...
(the content-keyed cache) and proves each over ``box`` (``certify_box``) at every alpha,
until no alpha is proved: per alpha the largest d proved (every smaller d proved as well),
its decay, and the next d's verdict.  ``ncsgs certify --controller ndc --largest-range
--param-box ...``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.codegen.cache import generated_for
from ncsgs.errors import CertifyError
from ncsgs.symbolic.designs import NDC
from ncsgs.symbolic.model import Model
from ncsgs.symbolic.spec import MAX_BUFFER

from .box import certify_box
from .certificate import alpha_points, write_json


@dataclass
class BufferLimits:
    """``largest_buffer``'s answer (``to_json``: the CLI's --json)."""

    box: dict
    T: float
    alpha: list
    buffer_max: list          # per alpha, samples (0: not even d = 1 is proved)
    rho: list                 # the decay proved at buffer_max (None where none)
    next_growth: list         # the worst corner's growth at buffer_max + 1 (None: not tried)
    tried: int                # the largest d tried

    def to_dict(self) -> dict:
        return {"controller": "ndc", "T": self.T,
                "box": {k: [1 - v, 1 + v] for k, v in sorted(self.box.items())},
                "alpha": self.alpha, "buffer_max": self.buffer_max,
                "delay_max": [d * self.T for d in self.buffer_max], "rho_upper": self.rho,
                "next_growth": self.next_growth, "tried": self.tried}

    def to_json(self, path):
        write_json(path, self.to_dict())

    def table(self) -> str:
        box = ", ".join(f"{k} ±{v * 100:g} %" for k, v in sorted(self.box.items()))
        lines = [f"largest NDC buffer proved for every plant with {box} (the C of each d, "
                 f"every delay up to d T; d = 1 .. {self.tried} tried)",
                 f"{'alpha':>7}  {'d':>3}  {'delay max':>10}  {'rho upper':>11}  next d",
                 "-" * 64]
        for a, d, rho, g in zip(self.alpha, self.buffer_max, self.rho, self.next_growth):
            nxt = "—" if d >= self.tried else ("a corner grows %.4g" % g if g is not None
                                                and g >= 1 else "not proved")
            lines.append(f"{a:7.3f}  {d:3d}  {d * self.T * 1e3:7.3g} ms  "
                         f"{'—' if rho is None else f'{rho:11.6f}':>11}  {nxt}")
        return "\n".join(lines)


def largest_buffer(model, box: dict, alpha_grid=5, *, splits=2, top=MAX_BUFFER, workers=None,
                   progress=None) -> BufferLimits:
    """Per alpha, the largest NDC buffer d <= ``top`` whose generated C is proved over ``box``.

    Parameters
    ----------
    model : Model
        The nominal plant and design (``delay_max`` is set for each d).
    box : dict
        {parameter name: relative half-width}, as ``certify_box``'s.
    alpha_grid : int or sequence of float
        As ``certify``'s.
    splits, workers, progress
        As ``certify_box``'s.
    top : int
        The largest d tried (at most ``MAX_BUFFER``).

    Returns
    -------
    BufferLimits
    """
    if not (isinstance(top, (int, np.integer)) and 1 <= top <= MAX_BUFFER):
        raise CertifyError(f"top must be a whole number in [1, {MAX_BUFFER}], got {top!r}")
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
        cert = certify_box(m, NDC, (0.0, d * T), box, [alphas[i] for i in open_], splits=splits,
                           source_dir=generated_for(m), workers=workers, progress=progress)
        tried = d
        still = []
        for j, i in enumerate(open_):
            if cert.certified_at()[j]:
                best[i], rho[i] = d, float(cert.rho_upper[j])
                still.append(i)
            else:
                growth[i] = float(np.max(cert.rho_lower[:, j]))
        open_ = still
    return BufferLimits(dict(box), T, alphas, best, rho, growth, tried)


__all__ = ["largest_buffer", "BufferLimits"]
