"""Figures in the style of the thesis: reference vs output, and the command.

Drawn through matplotlib's object API on an Agg canvas: importing this module
never switches the global backend of the caller's matplotlib.
"""

from __future__ import annotations


def new_figure(**kw):
    """A ``Figure`` with its own Agg canvas (no pyplot state)."""
    # matplotlib takes most of a second to import: only the commands that draw pay for it
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kw)
    FigureCanvasAgg(fig)
    return fig


def axis_label(which, units=None, names=None) -> str:
    """``position y [MU]``: what ``which`` (y or u) is (``Plant.labels``; default output,
    command), its symbol and its unit."""
    default = {"y": "output", "u": "command"}[which]
    return f"{(names or {}).get(which, default)} {which} [{(units or {}).get(which, '')}]"


def plot(results, title, path, units=None, labels=None, names=None):
    """One PNG: top, r and y of every result; bottom, the commands u (and delays); ``names``:
    what y and u are (``Plant.labels``)."""
    units = units or {}
    fig = new_figure(figsize=(8, 5.2))
    ax1, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2.2, 1]})
    ax1.step(results[0].t, results[0].r, where="post", color="k", lw=1.2, ls="--",
             label="reference r")
    for i, res in enumerate(results):
        lab = (labels[i] if labels else f"output y ({res.design})")
        ax1.plot(res.t, res.y, lw=1.1, label=lab)
        ax2.step(res.t, res.u, where="post", lw=0.9,
                 label=f"u ({labels[i] if labels else res.design})")
    ax1.set_ylabel(axis_label("y", units, names))
    ax1.set_title(title, fontsize=10)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8, loc="best")
    ax2.set_ylabel(axis_label("u", units, names))
    ax2.set_xlabel("time t [s]")
    ax2.grid(alpha=0.3)
    if len(results) > 1:
        ax2.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
