"""The plants that ship with ncsgs: Humusoft CE152 and a hanging pendulum."""

from __future__ import annotations

import sympy as sp

from ncsgs.errors import UnknownPlantError
from .plant import Parameter, Plant, x1, x2, u
from .plant_file import load_plant, with_parameters


def _params(*rows):
    return tuple(Parameter(*r) for r in rows)


def ce152() -> Plant:
    """Magnetic ball levitation CE152 (thesis chapter 5, Table 5.1).

    Model (5.2) with the amplifier as a current source (5.1): the command
    ``u`` (machine units) drives the D/A converter, v = k_DA u + u0, the
    coil current is i = k_i v and the force is k_c i^2 / (x - x0)^2, with the
    aggregated coil constant k_f = k_c k_i^2 that the thesis uses in (5.12)-(5.17):

        x2' = k_f (k_DA u + u0)^2 / (m_k (x1 - x0)^2) - (K_Fv / m_k) x2 - g
        y   = k_AD k_x x1 + y_MU0
    """
    S = sp.Symbol
    P = _params(
        ("D_k", "12.7e-3", "m", "ball diameter"),
        ("m_k", "0.0084", "kg", "ball mass"),
        ("T_d", "0.019", "m", "distance from the ground to the edge of the coil"),
        ("L", "0.0063", "m", "distance of limits = T_d - D_k",
         S("T_d", positive=True) - S("D_k", positive=True)),
        ("g", "9.81", "m/s^2", "gravity acceleration"),
        ("U_DAm", "5", "V", "maximum D/A converter output voltage"),
        ("R_c", "3.5", "Ohm", "coil resistance"),
        ("L_c", "30e-3", "H", "coil inductance"),
        ("R_s", "0.25", "Ohm", "current sensor resistance"),
        ("K_s", "13.33", "1", "current sensor gain"),
        ("K_am", "100", "1", "power amplifier gain"),
        ("I_am", "1.2", "A", "maximum power amplifier output current"),
        ("T_a", "1.8694e-5", "s", "amplifier time constant = L_c/((R_c+R_s)+R_s K_s K_am)",
         S("L_c", positive=True) / ((S("R_c", positive=True) + S("R_s", positive=True))
                                    + S("R_s", positive=True) * S("K_s", positive=True)
                                    * S("K_am", positive=True))),
        ("k_i", "0.2967", "A/V", "amplifier gain = K_am/((R_c+R_s)+R_s K_s K_am)",
         S("K_am", positive=True) / ((S("R_c", positive=True) + S("R_s", positive=True))
                                     + S("R_s", positive=True) * S("K_s", positive=True)
                                     * S("K_am", positive=True))),
        ("K_Fv", "0.02", "N s/m", "viscous friction"),
        ("k_DA", "10", "V/MU", "D/A converter gain"),
        ("u_0", "0", "V", "D/A converter offset"),
        ("k_AD", "0.2", "MU/V", "A/D converter gain"),
        ("y_MU0", "0", "MU", "A/D converter offset"),
        ("k_x", "797.4603", "V/m", "position sensor constant"),
        ("x_0", "8.26e-3", "m", "coil bias"),
        ("k_f", "0.606e-6", "N m^2/V^2", "aggregated coil constant"),
        ("k_c", "6.8823e-6", "N m^2/A^2", "coil constant = k_f/k_i^2",
         S("k_f", positive=True) / S("k_i", positive=True) ** 2),
    )
    p = {q.name: q.symbol for q in P}
    v = p["k_DA"] * u + p["u_0"]
    f = p["k_f"] * v**2 / (p["m_k"] * (x1 - p["x_0"]) ** 2) - p["K_Fv"] / p["m_k"] * x2 - p["g"]
    h = p["k_AD"] * p["k_x"] * x1 + p["y_MU0"]
    return Plant(
        name="ce152",
        description="Humusoft CE152 magnetic ball levitation (thesis ch. 5, Table 5.1)",
        parameters=P, f=f, h=h,
        alpha_range=(0.0, 1.0),          # thesis 6.3.1, from [25]
        u_range=(0.0, 0.5),              # U_DAm / k_DA: the D/A converter's 5 V
        x1_range=(0.0, 0.0063),          # ball on the bottom .. ball at the coil (L)
        safe_u=0.0,                      # the coil off: the ball rests on the bottom stop
        units={"x1": "m", "x2": "m/s", "u": "MU", "y": "MU", "t": "s"},
        labels={"y": "position", "u": "coil command"},
        source="thesis (5.1)-(5.6), Table 5.1",
    )


def pendulum() -> Plant:
    """Hanging pendulum driven by a torque motor; sensor: horizontal bob offset.

    x1 is the angle from the downward vertical, u the motor torque, and the
    sensor reads y = l sin(x1).  Its linearisation is oscillatory
    (a1^2 < 4 a2, psi imaginary) for small angles, critically damped
    (psi = 0) at alpha = l sin(arccos(a1^2 l / (4 g))) ~ 0.4896 m, and
    overdamped (psi real) above; so the general closed forms are exercised on
    every branch.
    """
    P = _params(
        ("m", "0.2", "kg", "bob mass"),
        ("l", "0.5", "m", "rod length"),
        ("b", "0.2", "N m s", "viscous friction at the pivot"),
        ("g", "9.81", "m/s^2", "gravity acceleration"),
    )
    p = {q.name: q.symbol for q in P}
    ml2 = p["m"] * p["l"] ** 2
    f = -p["g"] / p["l"] * sp.sin(x1) - p["b"] / ml2 * x2 + u / ml2
    h = p["l"] * sp.sin(x1)
    return Plant(
        name="pendulum",
        description="hanging pendulum, torque input, horizontal bob position output",
        parameters=P, f=f, h=h,
        alpha_range=(0.0, 0.495),
        u_range=(-1.5, 1.5),
        x1_range=(-sp.pi.evalf() / 2, sp.pi.evalf() / 2),
        units={"x1": "rad", "x2": "rad/s", "u": "N m", "y": "m", "t": "s"},
        labels={"y": "bob position", "u": "torque"},
    )


PLANTS = {"ce152": ce152, "pendulum": pendulum}


def get_plant(name: str, overrides: dict | None = None) -> Plant:
    """The registered plant ``name`` (see ``PLANTS``) or the plant file ``name`` (a path
    ending in .toml, ``plant_file``), with parameter ``overrides`` ({name: value})."""
    if str(name).endswith(".toml"):
        plant = load_plant(name)
    else:
        try:
            plant = PLANTS[name]()
        except (KeyError, TypeError):
            raise UnknownPlantError(
                f"unknown plant {name!r}; known plants: {', '.join(sorted(PLANTS))}, "
                "or a plant file FILE.toml") from None
    return with_parameters(plant, overrides or {})
