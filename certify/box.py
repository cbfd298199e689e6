"""The certificate over a box of plant parameters: the nominal C on a plant that differs.

A rig is never the model: its ball mass or coil constant is known to a few per
cent.  ``certify_box`` runs the switching-stability certificate of ``certificate``
for the loop of the *nominal* generated C closed around the plant with other
parameter values (``PredictionLoop``: the plant side from a ``Model`` of the
changed plant, linearised where its output is alpha; the controller side from
the C), at every corner of the box and at its centre.

What it proves: a decay rate for every delay sequence at each of those points
(rigorous there, as ``certify``).  What it does not: the points between them.
The loop is affine in the plant's (Phi, Gamma, Gd0) and those are smooth in the
parameters, so the corners are where the loop moves most (b2, the gain that
parameters such as k_f / m_k change, enters Gamma and Gd0 linearly), but an
interior point is not covered by a proof; the report says so.
"""

from __future__ import annotations

import itertools
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from ncsgs.errors import CertifyError
from ncsgs.symbolic import designs as registry

from .certificate import Options, certify_alpha, loop_for

#: most relative change of one parameter a box may ask for
MAX_REL = 0.5


def parse_box(text: str) -> dict:
    """``'m_k=0.1,k_f=0.1'`` (relative half-widths) as ``{name: 0.1, ...}``."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        try:
            rel = float(value)
        except ValueError:
            rel = float("nan")
        if not sep or not name.strip() or not np.isfinite(rel) or not 0 < rel <= MAX_REL:
            raise CertifyError(f"--param-box must be NAME=REL[,NAME=REL...] with 0 < REL <= "
                               f"{MAX_REL:g} (a relative half-width, 0.1 for ±10 %), got {text!r}")
        if name.strip() in out:
            raise CertifyError(f"--param-box names {name.strip()} twice")
        out[name.strip()] = rel
    return out


def box_points(box: dict) -> list:
    """[(label, {name: factor})]: the centre, then every corner of the box."""
    names = sorted(box)
    pts = [("nominal", {})]
    for signs in itertools.product((-1, 1), repeat=len(names)):
        f = {n: 1.0 + s * box[n] for n, s in zip(names, signs)}
        pts.append((", ".join(f"{n} {s * box[n] * 100:+g} %" for n, s in zip(names, signs)), f))
    return pts


def scaled_plant(plant, factors: dict):
    """``plant`` with each parameter of ``factors`` multiplied by its factor (derived
    parameters recomputed)."""
    from ncsgs.symbolic.plant_file import with_parameters
    names = {p.name for p in plant.parameters}
    bad = sorted(set(factors) - names)
    if bad:
        raise CertifyError(f"plant {plant.name} has no parameter {', '.join(bad)}; its "
                           f"parameters: {', '.join(sorted(names))}")
    return with_parameters(plant, {n: repr(float(plant.parameter(n).exact) * f)
                                   for n, f in factors.items()})


@dataclass
class BoxCertificate:
    """``certify_box``'s answer: per alpha and per point of the box, the certificate."""

    controller: str
    tau: tuple
    box: dict
    points: list              # labels, as ``box_points``
    alpha: list
    rho_upper: np.ndarray     # (points, alphas), nan where none was proved
    rho_lower: np.ndarray     # (points, alphas)

    def certified_at(self) -> np.ndarray:
        """(alphas,) bool: proved at every point of the box."""
        up = np.where(np.isnan(self.rho_upper), np.inf, self.rho_upper)
        return np.all(up < 1.0, axis=0)

    @property
    def certified(self) -> bool:
        return bool(np.all(self.certified_at()))

    def to_dict(self) -> dict:
        def rows(M):
            return [[None if np.isnan(v) else float(v) for v in r] for r in M]
        return {"controller": self.controller, "tau": list(self.tau),
                "box": {k: [1 - v, 1 + v] for k, v in self.box.items()},
                "points": self.points, "alpha": self.alpha,
                "rho_upper": rows(self.rho_upper), "rho_lower": rows(self.rho_lower),
                "certified_alpha": [bool(v) for v in self.certified_at()],
                "certified": self.certified,
                "covers": "the box's corners and centre (not a proof for its interior)"}

    def to_json(self, path):
        import json
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=2)
            fh.write("\n")

    def table(self) -> str:
        box = ", ".join(f"{k} ±{v * 100:g} %" for k, v in sorted(self.box.items()))
        lines = [f"certify {self.controller} for tau in [{self.tau[0]:g}, {self.tau[1]:g}] s on "
                 f"the plant with {box} (nominal C; the box's corners and centre)",
                 f"{'alpha':>7}  {'max rho upper':>13}  {'max rho lower':>13}  worst point / verdict",
                 "-" * 72]
        up = np.where(np.isnan(self.rho_upper), np.inf, self.rho_upper)
        for j, a in enumerate(self.alpha):
            i = int(np.argmax(np.where(np.isinf(up[:, j]), 1e9, up[:, j])))
            u = up[i, j]
            low = float(np.max(self.rho_lower[:, j]))
            verdict = "certified at every point" if u < 1 else (
                "NOT stable at " if np.max(self.rho_lower[:, j]) >= 1 else "not certified at ") \
                + self.points[int(np.argmax(self.rho_lower[:, j])) if low >= 1 else i]
            lines.append(f"{a:7.3f}  {('—' if np.isinf(u) else f'{u:.4f}'):>13}  {low:13.4f}  "
                         + (f"{self.points[i]}: " if u < 1 else "") + verdict)
        ok = self.certified_at()
        lines.append("CERTIFIED at every point of the box for every delay sequence" if ok.all()
                     else f"certified at every point for alpha in "
                          f"{_ranges([a for a, v in zip(self.alpha, ok) if v])}; not elsewhere")
        return "\n".join(lines)


def _ranges(values) -> str:
    return ", ".join(f"{v:g}" for v in values) if values else "none"


_LOOPS: dict = {}


def _init(plant, spec, source_dir, real, design_name):
    _LOOPS.clear()
    _LOOPS["args"] = (plant, spec, source_dir, real, design_name)


def _job(args):
    i, factors, a, tau_range, opts = args
    if i not in _LOOPS:
        from ncsgs.runtime import Library
        from ncsgs.symbolic.model import Model
        plant, spec, source_dir, real, name = _LOOPS["args"]
        lib = Library(plant.name, source_dir=source_dir, real=real)
        _LOOPS[i] = loop_for(Model(scaled_plant(plant, factors), spec), lib,
                             registry.get(name), real)
    r = certify_alpha(_LOOPS[i], a, tau_range, opts)
    return i, a, (np.nan if r.rho_upper is None else r.rho_upper), r.rho_lower


def certify_box(model, design, tau_range, box: dict, alpha_grid=11, *, source_dir=None,
                opts: Options = None, workers=None, progress=None) -> BoxCertificate:
    """The certificate of the nominal C on the plant at each corner and the centre of ``box``.

    Parameters
    ----------
    model : Model
        The nominal plant and design (its C is what runs).
    design : Design or str
    tau_range : (float, float)
        Delays in seconds, 0 <= min <= max <= T.
    box : dict
        {parameter name: relative half-width}, e.g. {'m_k': 0.1, 'k_f': 0.1}.
    alpha_grid : int
        Equally spaced alphas over the design range.
    source_dir : path, optional
        The generated C (default: the installed ``ncsgs.generated``).

    Returns
    -------
    BoxCertificate
    """
    design = registry.get(design)
    opts = opts or Options()
    T = model.spec.T
    lo, hi = (float(v) for v in tau_range)
    if not (0.0 <= lo <= hi <= T):
        raise CertifyError(f"tau must satisfy 0 <= MIN <= MAX <= T = {T:g} s, got [{lo:g}, {hi:g}]")
    points = box_points(box)
    for _, f in points[1:]:
        scaled_plant(model.plant, f)                  # a bad name or value: one line, now
    alphas = [float(a) for a in np.linspace(*model.plant.alpha_range, int(alpha_grid))]
    jobs = [(i, f, a, (lo, hi), opts) for i, (_, f) in enumerate(points) for a in alphas]
    up = np.full((len(points), len(alphas)), np.nan)
    low = np.zeros_like(up)
    init = (model.plant, model.spec, source_dir, opts.real, design.name)
    with ProcessPoolExecutor(workers or os.cpu_count() or 1, initializer=_init,
                             initargs=init) as ex:
        for i, a, u, r in ex.map(_job, jobs, chunksize=len(alphas)):
            j = alphas.index(a)
            up[i, j], low[i, j] = u, r
            if progress:
                progress(1)
    return BoxCertificate(design.name, (lo, hi), dict(box), [p for p, _ in points], alphas,
                          up, low)
