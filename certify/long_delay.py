"""Beyond one sample: the delay bound up to which a design's state feedback can be proved.

The step functions of the generated C take delays up to T.  Beyond T the question a user
asks ("can my network run this rig?") is answered by the physics of the loop: at each alpha,
the largest bound b in [T, delay_max] (delay_max <= 5T) for which a state feedback
scheduled on what the design is told (``synthesis.long_delay``: the tv's per mode of the
delays, the robust design's per acknowledged delay) is proved to decay for every sequence in
[tau_min, b], commands overtaking each other included.  The gains come from the solver; the
decay is proved again here outside it (``lmi`` for Lyapunov matrices of its own, ``check``
for what they prove, with the modes' constrained successors), so an answer is a certificate
of that feedback, not the solver's word.  What it is not: a certificate of generated C (none
is generated beyond T yet).  The observer does not change it (``synthesis.long_delay``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ncsgs.errors import CertifyError
from ncsgs.pool import WorkerPool, cores
from ncsgs.symbolic import designs as registry
from ncsgs.synthesis import long_delay as ld
from ncsgs.synthesis.problem import node
from ncsgs.synthesis.switched import RHO_MAX

from . import search
from .certificate import write_json
from .feedback import closed_loops, proved_rate

#: cells of tau over [tau_min, bound]: measured on the CE152 at alpha = 1, 2 cells a sample
#: prove nothing above T, 8 over the range prove [0, 1.25T]; the LMIs grow with the
#: cube of the cells (8 on [0, 2T]: 40 modes)
CELLS = 8
#: the longest delay answered, in samples
MAX_SAMPLES = ld.MAX_SAMPLES


def edges(lo, hi, cells=CELLS) -> np.ndarray:
    """The ``cells`` equal cells of [lo, hi]."""
    return np.linspace(lo, hi, cells + 1)


def proved_decay(node, T, gains: ld.LongDelayGains) -> float:
    """The decay rate proved for ``gains`` at ``node`` (inf if none below 1): first at the
    rate they were solved for, then at the rates ``lmi.targets`` gives
    (``feedback.proved_rate``, with the modes' successors)."""
    mode_list = gains.modes
    cells, E = closed_loops([m.vertices for m in mode_list], gains.L)
    common = len({m.lyapunov for m in mode_list}) == 1
    kind, succ = ("common", None) if common else ("switched", [m.successors for m in mode_list])
    # a mode that may follow itself repeats: its vertices' spectral radii bound rho below
    rho_lower = max((search.spectral_radius(M) for i, (m, c) in enumerate(zip(mode_list, cells))
                     if i in m.successors for M in c), default=0.0)
    W = ld.coordinates(node, ld.state_size(mode_list) - 3)
    return proved_rate(cells, E, W, gains.rho, rho_lower, kind, succ)


def feasible_bound(node, T, lo, hi, gains, cells=CELLS) -> bool:
    """Whether the LMIs of ``synthesis.long_delay`` are feasible on [lo, hi] at RHO_MAX."""
    mode_list = ld.modes(node, T, edges(lo, hi, cells))
    return ld.lmis(ld.scaled(node, mode_list), mode_list, RHO_MAX,
                   ld.gain_groups(mode_list, gains))[0].feasible()


def node_bound(args):
    """(tau_max, proved decay) at one node, (None, None) if no bound above T is proved:
    bisection of the bound over [T, delay_max] (``steps`` halvings, unless delay_max itself
    is feasible), then the gains at the bound found, proved."""
    node, T, lo, delay_max, steps, gains, floor, cells = args
    if feasible_bound(node, T, lo, delay_max, gains, cells):
        good = delay_max
    else:
        good, a, b = None, T, delay_max      # [lo, T] is the generated C's to answer
        for _ in range(steps):
            mid = 0.5 * (a + b)
            if feasible_bound(node, T, lo, mid, gains, cells):
                a = good = mid
            else:
                b = mid
    if good is not None:
        g = ld.synthesise(node, T, edges(lo, good, cells), gains, floor=floor)
        rho = float("inf") if g is None else proved_decay(node, T, g)
        if rho < 1.0:
            return good, float(rho)
    return None, None


@dataclass
class Beyond:
    """``beyond_T``'s answer (``to_json``: the CLI's --json)."""

    controller: str
    gains: str               # what the feedback is scheduled on (``Design.feedback_schedule``)
    T: float
    tau_min: float
    delay_max: float
    resolution: float        # seconds: the bisection's last step (0: only delay_max tried)
    alpha: list
    tau_max: list            # seconds: the largest bound in (T, delay_max] proved (None: none)
    rho: list                # the decay proved there (None where none)

    def to_dict(self) -> dict:
        return {"controller": self.controller, "gains": self.gains, "T": self.T,
                "tau_min": self.tau_min, "delay_max": self.delay_max,
                "resolution": self.resolution, "alpha": self.alpha, "tau_max": self.tau_max,
                "rho_upper": self.rho, "generated_c": False}

    def to_json(self, path):
        write_json(path, self.to_dict())

    def rows(self) -> list:
        """One line per alpha: the bound proved and its decay."""
        out = [] if self.alpha else ["  (no alpha asked)"]
        for a, t, r in zip(self.alpha, self.tau_max, self.rho):
            out.append(f"{a:7.3f}  none above T" if t is None else
                       f"{a:7.3f}  [{self.tau_min * 1e3:g}, {t * 1e3:.3g}] ms = "
                       f"{t / self.T:.3g} T, rho {r:.4f}")
        return out

    def table(self) -> str:
        head = [f"beyond T: the generated C of {self.controller} takes delays up to T = "
                f"{self.T * 1e3:g} ms (a delay beyond: NCSGS_E_TAU), so it is not certified on "
                f"[{self.tau_min * 1e3:g}, {self.delay_max * 1e3:g}] ms.",
                f"What a state feedback on [x, u(k-1), ..., u(k-d), x_a] scheduled on "
                f"{GAIN_WORDS[self.gains]} is proved to do there (every delay sequence, "
                "commands overtaking each other; the physics of the loop):"]
        return "\n".join(head + self.rows())


#: what each kind of gain is scheduled on, in words
GAIN_WORDS = {"mode": "the delays it is told (as tv: tau_k, and up to 2T tau_(k-1))",
              "previous": "the acknowledged tau_(k-1) (as robust)",
              "common": "nothing (one gain)"}


def checked_delay_max(T, delay_max) -> float:
    """``delay_max`` as a float in (T, MAX_SAMPLES T], or a ``CertifyError``."""
    d = float(delay_max)
    top = MAX_SAMPLES * T
    if not (T < d <= top * (1 + 1e-12)):
        raise CertifyError(f"delay_max must be in (T, {MAX_SAMPLES}T] = ({T:g}, {top:g}] s, "
                           f"got {d:g}")
    return d


def checked(model, design, tau_min=0.0, delay_max=None, cells=CELLS):
    """(design, delay_max) of a ``beyond_T`` job, or a ``CertifyError`` naming what is wrong
    (before anything is solved)."""
    design = registry.get(design)
    T = float(model.spec.T)
    delay_max = checked_delay_max(T, 2 * T if delay_max is None else delay_max)
    if not (0.0 <= tau_min <= T):
        raise CertifyError(f"tau_min must be in [0, T] = [0, {T:g}] s, got {tau_min:g}")
    d = max(2, int(np.ceil(delay_max / T * (1 - 1e-12))))
    if design.beyond_T(model.spec):
        raise CertifyError(f"design {design.name} takes delays beyond T in its own C: its C for "
                           f"delays up to {d}T is generated with --delay-max {d}T (certify it "
                           "with that option)")
    if not design.depends_on_tau:
        raise CertifyError(f"design {design.name} does not schedule on the delay (it ignores "
                           "it): nothing of it to certify over delays beyond T")
    if not (isinstance(cells, (int, np.integer)) and cells >= 1):
        raise CertifyError(f"cells must be a whole number >= 1, got {cells!r}")
    return design, delay_max


def beyond_T(model, design, alphas, tau_min=0.0, delay_max=None, steps=3, cells=CELLS,
             workers=None, progress=None) -> Beyond:
    """The largest delay bound in (T, delay_max] a state feedback of ``design``'s kind is
    proved for, at each alpha (module docstring).

    Parameters
    ----------
    model : Model
    design : Design or str
        A design that compensates the delay (its kind of gain: ``Design.feedback_schedule``).
    alphas : sequence of float
        Operating points (each solved at the plant's linearisation there).
    tau_min : float
        The smallest delay [s], 0 <= tau_min <= T.
    delay_max : float, optional
        The largest bound tried [s], T < delay_max <= MAX_SAMPLES T (default 2T).
    steps : int
        Halvings of [T, delay_max] when delay_max itself is not proved.
    cells : int
        Cells of tau over each range tried (``CELLS``; the time grows with their cube).
    workers : int, optional
        Worker processes (default: the cores, at most one an alpha).
    progress : callable, optional
        Called with 1 after each alpha.

    Returns
    -------
    Beyond
    """
    design, delay_max = checked(model, design, tau_min, delay_max, cells)
    T = float(model.spec.T)
    floor = float(np.exp(-model.spec.sigma * T))
    jobs = [(node(model, a), T, float(tau_min), delay_max, int(steps),
             design.feedback_schedule, floor, int(cells)) for a in alphas]
    out = []
    with WorkerPool(max(1, min(workers or cores(), len(jobs)))) as pool:
        for r in pool.map(node_bound, jobs):
            out.append(r)
            if progress:
                progress(1)
    return Beyond(design.name, design.feedback_schedule, T, float(tau_min), delay_max,
                  (delay_max - T) / 2 ** steps if steps else 0.0, [float(a) for a in alphas],
                  [r[0] for r in out], [r[1] for r in out])
