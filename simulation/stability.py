"""The report's switching-stability section: certified regions and counterexamples on the plant.

``section(model, library, out)`` certifies every design on its documented
delay range (``ncsgs certify``), maps each design's certified region (alpha
against the largest delay tau_max of the range [0, tau_max]), draws for each design
that compensates the delay where the network's physics ends (the decay proved against
tau_max, the gaps proved after runs of lost packets: ``limits_figure``), simulates the
worst periodic delay sequence found on the nonlinear plant, and returns the
Markdown lines and the figures it wrote.
"""

from __future__ import annotations

import numpy as np

from ncsgs.certify.certificate import (CERTIFIED, OPEN, REFUTED, format_verdicts, region,
                                       region_state, verify_designs)
from ncsgs.certify.limits import by_bound
from ncsgs.symbolic import designs as registry

from .closed_loop import Variants, simulate
from .figures import new_figure, plot
from .network import CyclicSchedule
from .scenarios import scenario, summary

#: the report's grid of the certified regions: alphas over the design range, tau_max / T
REGION_ALPHAS = 6
REGION_FRACTIONS = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0)
#: runs of M lost packets in the figure of the gaps proved between them
BURSTS = (1, 2, 3, 4, 5, 6)


def region_figure(regions, path):
    """One panel per design: certified (green), refuted (red), open (grey) over (alpha, tau_max)."""
    from matplotlib.colors import ListedColormap     # (figures.new_figure: start-up)
    fig = new_figure(figsize=(3.2 * len(regions), 3.4))
    axes = np.atleast_1d(fig.subplots(1, len(regions), sharey=True))
    cmap = ListedColormap(["#d62728", "#bbbbbb", "#2ca02c"])
    for ax, (name, (alphas, fractions, states)) in zip(axes, regions.items()):
        ax.pcolormesh(_edges(alphas), _edges(fractions), states.T, cmap=cmap, vmin=REFUTED,
                      vmax=CERTIFIED, shading="flat")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("alpha")
    axes[0].set_ylabel("tau_max / T  (delays in [0, tau_max])")
    fig.suptitle("Certified for every delay sequence (green), a growing periodic sequence found "
                 "(red), neither (grey)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def limits_figure(grid, name, path):
    """Where the network's physics ends for one design (a ``limits.ByBound``): the decay
    proved against the delay bound at each alpha (a growing periodic sequence: x at its
    growth), and the clean samples proved enough between runs of M lost packets."""
    fig = new_figure(figsize=(9.0, 3.6))
    left, right = fig.subplots(1, 2)
    f = np.asarray(grid.fractions)
    rho = grid.envelope()
    colours = [f"C{i}" for i in range(len(grid.alpha))]
    for i, (a, c) in enumerate(zip(grid.alpha, colours)):
        left.plot(f, rho[i], "o-", color=c, ms=3, label=f"alpha = {a:g}")
        grows = [(fj, r.rho_lower) for fj, r in zip(f, grid.results[i]) if r.rho_lower >= 1]
        if grows:
            left.plot(*zip(*grows), "x", color=c, ms=6)
    left.axhline(1.0, color="k", lw=0.6)
    left.set_xlabel("delay bound tau_max / T  (delays in [0, tau_max])")
    left.set_ylabel("decay per sample, every delay sequence")
    left.set_title("proved (o) or broken by a periodic sequence (x)", fontsize=9)
    left.legend(fontsize=7)
    gaps = grid.gaps(BURSTS)
    if grid.drops_at is not None and np.isfinite(gaps).any():
        for i, (a, c) in enumerate(zip(grid.alpha, colours)):
            right.plot(BURSTS, gaps[i], "o-", color=c, ms=3, label=f"alpha = {a:g}")
        right.set_title(f"delays in [0, {grid.drops_at:g} T]: gap proved after runs of M",
                        fontsize=9)
    else:
        right.text(0.5, 0.5, "no run of losses proved", ha="center", va="center",
                   transform=right.transAxes)
    right.set_xlabel("M consecutive lost commands or samples")
    right.set_ylabel("clean samples between runs")
    fig.suptitle(f"{name}: how much network the C is certified for", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def _edges(centres):
    c = np.asarray(centres, float)
    mid = 0.5 * (c[1:] + c[:-1])
    return np.r_[c[0] - (mid[0] - c[0]), mid, c[-1] + (c[-1] - mid[-1])]


def _decay_table(verdicts):
    """Per alpha, every design's certified decay (or the growth of its counterexample)."""
    certs = [(v.design if len(registry.get(v.design).syntheses) < 2 else
              f"{v.design} ({v.certificate.synthesis})", v.certificate) for v in verdicts]
    alphas = certs[0][1].alpha
    if any(c.alpha != alphas for _, c in certs):
        return []
    out = ["Decay per sample for every delay sequence of each design's range: the certified "
           "upper bound, or **the growth of a periodic sequence that breaks the loop** "
           "(frozen-delay spectral radius in brackets):", "",
           "| α | " + " | ".join(n for n, _ in certs) + " |", "|---|" + "---|" * len(certs)]
    for i, a in enumerate(alphas):
        cells = []
        for _, c in certs:
            r = c.results[i]
            cells.append(f"{r.rho_upper:.3f} ({r.rho_frozen:.3f})" if r.rho_upper is not None
                         else f"**{r.rho_lower:.3f}** ({r.rho_frozen:.3f})")
        out.append(f"| {a:.1f} | " + " | ".join(cells) + " |")
    return out + [""]


def section(model, library, out, source_dir=None, progress=None, backend=None):
    """(Markdown lines, [(title, png)]) of the switching-stability section.

    The shipped designs, and next to them the thesis's pole-placement time-varying
    design (when the shipped one is another synthesis), with its counterexample run on
    the nonlinear plant by both.
    """
    variants = Variants(model, library)
    loops = [(model, source_dir, [d for d in registry.REGISTRY if d.has_step])]
    if model.spec.synthesis != "poles" and len(registry.TV.syntheses) > 1:
        thesis_model, thesis_lib = variants("poles")
        loops.append((thesis_model, thesis_lib.source_dir, [registry.TV]))
    verdicts, regions, limits = [], {}, []
    for m, src, designs in loops:
        these = {v.design: v for v in verify_designs(m, src, alpha_grid=11, progress=progress,
                                                      designs=designs)}
        verdicts += these.values()
        for d in designs:
            name = d.name if len(d.syntheses) < 2 else f"{d.name} ({d.synthesis(m.spec).name})"
            alphas = np.linspace(*(float(v) for v in m.plant.alpha_range), REGION_ALPHAS)
            if m is model and d.compensates_delay:
                # every point solved: the figure of its limits draws what each proves
                documented = d.delays[1] if d.delays[1] in REGION_FRACTIONS else None
                grid = by_bound(m, d, alphas, REGION_FRACTIONS, documented, source_dir=src,
                                progress=progress)
                limits.append((name, grid))
                states = np.array([[region_state(r) for r in row] for row in grid.results])
            else:
                # the states alone, by bisection: the verdict's alphas (11 on the range) hold
                # the region's 6, and its certificate settles the bounds inside the documented
                # range, its counterexample those above
                known = [these[d.name].certificate] if d.name in these else []
                states = region(m, d, alphas, REGION_FRACTIONS, src, progress=progress,
                                known=known)
            regions[name] = (alphas, REGION_FRACTIONS, states)
    figs = [("Certified regions of the designs",
             region_figure(regions, out / "certified_region.png").name)]
    figs += [(f"{name}: the decay proved against the delay bound, and the gaps after runs of "
              "lost packets", limits_figure(grid, name, out / f"limits_{grid.design}.png").name)
             for name, grid in limits]
    lines = ["## Switching stability: every delay sequence, not each frozen delay", "",
             "Pole placement for each frozen delay says nothing about a loop whose delay changes "
             "every sample. `ncsgs certify` proves a decay rate for every delay sequence in a "
             "range (a switched quadratic Lyapunov function over rigorous enclosures of the "
             "delay-dependent matrices, re-checked in 34-digit arithmetic) or finds a periodic "
             "sequence that makes the loop grow. The shipped time-varying design is synthesised "
             "for that (`--synthesis switched`); the thesis's (`--synthesis poles`) is shown "
             "next to it.", "", "```text", format_verdicts(verdicts), "```", ""]
    lines += _decay_table(verdicts)
    lines += ["Certified regions (α on 6 points, delays [0, τ_max]):", "",
              "| design | " + " | ".join(f"τ_max = {f:g} T" for f in REGION_FRACTIONS) + " |",
              "|---|" + "---|" * len(REGION_FRACTIONS)]
    mark = {CERTIFIED: "certified", REFUTED: "refuted", OPEN: "open"}
    for name, (_, _, st) in regions.items():
        cells = []
        for j in range(len(REGION_FRACTIONS)):
            col = st[:, j]
            kinds = sorted({mark[int(v)] for v in col})
            cells.append(kinds[0] if len(kinds) == 1 else
                         ", ".join(f"{k} {np.sum(col == v)}/{len(col)}" for v, k in mark.items() if k in kinds))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines.append("")
    if limits:
        lines += ["Where the network's physics ends, per design (the figures `limits_<design>.png`): "
                  "the decay proved for every delay sequence in [0, τ_max] at each α of the "
                  "region's grid (a certificate holds on every range inside its own, so each "
                  "point is the best proved at that bound or above), × the growth of a periodic "
                  "sequence that breaks the loop; and, on the design's documented range, the "
                  "clean samples proved enough between runs of M lost commands or samples (from "
                  "the grid's certificate, one Lyapunov matrix over 4 cells: `ncsgs certify "
                  "--drops M` proves shorter gaps).", ""]
    for v in verdicts:
        cx = v.certificate.counterexample
        if cx is None:
            continue
        taus = tuple(cx["taus"])
        ref = scenario("steps", model.plant.alpha_range)
        m, lib = variants(v.certificate.synthesis)
        runs = [simulate(m, v.design, ref, ref.duration, CyclicSchedule(taus), library=lib,
                         backend=backend)]
        labels = [f"{v.design} ({v.certificate.synthesis})"]
        if m is not model:
            runs.append(simulate(model, v.design, ref, ref.duration, CyclicSchedule(taus),
                                 library=library, backend=backend))
            labels.append(f"{v.design} ({model.spec.synthesis}, shipped)")
        png = out / f"counterexample_{v.design}.png"
        schedule = ", ".join(f"{t * 1e3:.3g}" for t in taus)
        plot(runs, f"{labels[0]}: the counterexample of ncsgs certify, delays [{schedule}] ms "
                   f"repeated\n(growth {cx['growth']:.3f} per sample at alpha = {cx['alpha']:g})",
             png, model.plant.units, labels=labels, names=model.plant.labels)
        figs.append((f"{labels[0]} under its counterexample schedule", png.name))
        said = []
        for lab, res in zip(labels, runs):
            s = summary(res)
            said.append(f"{lab} " + (("diverges (" + ("hits a stop" if s["hit_stop"] else
                                                       "loses track") + ")") if s["diverged"] else
                                      f"tracks it (overshoot {s['overshoot']:.1f} %, settling "
                                      f"{s['settling']:.2f} s)"))
        lines += [f"The counterexample of `{labels[0]}` — the delays [{schedule}] ms in turn, "
                  f"{cx['growth']:.3f} growth per sample of the linearised loop at α = "
                  f"{cx['alpha']:g} — on the nonlinear plant: " + "; ".join(said) + ".", ""]
    return lines, figs
