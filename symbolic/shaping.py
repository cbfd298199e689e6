"""The reference plan: the second degree of freedom of every per-sample controller.

When r changes, the step functions do not feed the new value to the feedback as a
step.  They run a *plan*: the plant's own nonlinear sampled model
x1' = x2, x2' = f(x1, x2, u), integrated by RK4 inside the controller, driven by a
virtual state feedback towards the equilibrium of alpha = clamp(r).  The plan's
command u_p is the feed-forward, its state z the trajectory; the feedback acts on
the estimate minus the plan and the integral on y minus the plan's output.  The
plan is sampled-exact: it is integrated over the real hold intervals of its own
commands (each lands at kT + tau_k: 0 for digital, T for NDC, the known tau_k for
tv, the acknowledged tau_(k-1) for robust), so a plant equal to the model is on the
plan at every sample and at rest at the end (docs/tracking.md).

The virtual feedback is computed for the instant its command lands: the plan is
first advanced by the landing delay with the command in force, then
u_p = u_ss - F (z_land - x_ss), F the 2-state Ackermann gain of (Phi(h), Gamma(h))
with poles exp(-shaping h), h the hold the command is expected to have (T; tv:
T - tau_k + the middle of its delay range).

The plan is outside the feedback loop: the deviation from it obeys the same linear
loop the certificate is about (``ncsgs certify``), so every certificate still applies.
"""

from __future__ import annotations

import sympy as sp

from .plant import Plant

#: RK4 steps of the plan per sampling period (each segment [0, tau], [tau, T] gets its
#: share, at least one): a CE152 step then stays within 3.4e-6 (relative, in x1) of the
#: simulator's 40-step integration (tests/test_simulation.py), far below what the
#: feedback corrects.
PLAN_SUBSTEPS = 4
#: The plan is snapped to the equilibrium (and the controller's alpha-only cache is used
#: again) once it is this close to it, in units of the design range of alpha per
#: component (output, velocity over a sample, command effect over a sample).
PLAN_SNAP = 1e-6


def dynamics(plant: Plant) -> sp.Expr:
    """f(x1, x2, u) with the plant's parameter values substituted (what the plan integrates)."""
    return plant.f.subs(plant.values)

