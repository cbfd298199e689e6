"""``ncsgs verify`` as a function: every closed form checked, the thesis's numbers compared,
and every shipped design certified on its documented delay range.

``verification(model)`` returns a ``Verification`` whose ``failed`` lists what did not pass:
a family outside its tolerance, a disagreement with the thesis that ERRATA.md does not
explain (or an erratum that now agrees), a design that is not certified (or a recorded
failure, ``known.py``, that stopped failing).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ncsgs.codegen.cache import generated_for
from ncsgs.errors import UsageError
from ncsgs.symbolic import designs, thesis, verify
from ncsgs.synthesis import store

from .certificate import format_verdicts, verify_designs


@dataclass
class Verification:
    """What ``verification`` found (see the module docstring)."""

    title: str
    rows: list                                   # symbolic.verify.Check
    numbers: list = field(default_factory=list)  # the thesis's printed numbers (--thesis)
    formulas: list = field(default_factory=list)
    verdicts: list = field(default_factory=list)  # certificate.DesignVerdict

    @property
    def unexplained(self) -> list:
        """Disagreements with the thesis without an ERRATA entry."""
        return [x for x in self.numbers + self.formulas if not x.agrees and not x.erratum]

    @property
    def stale_errata(self) -> list:
        """ERRATA entries whose formula now agrees."""
        return [x for x in self.numbers + self.formulas if x.agrees and x.erratum]

    @property
    def checks(self) -> list:
        return self.rows + self.verdicts

    @property
    def failed(self) -> list:
        return ([r for r in self.rows if not r.ok] + self.unexplained + self.stale_errata
                + [v for v in self.verdicts if not v.ok])

    def text(self) -> str:
        out = [verify.format_table(self.rows, self.title)]
        if self.numbers or self.formulas:
            out += ["", thesis.format_tables(self.numbers, self.formulas)]
            disagree = [x for x in self.numbers + self.formulas if not x.agrees]
            out.append(f"\n{len(disagree)} DISAGREES row(s), each explained by its ERRATA.md "
                       f"entry; {len(self.unexplained)} without an entry, "
                       f"{len(self.stale_errata)} entr(ies) that now agree")
        if self.verdicts:
            out += ["", format_verdicts(self.verdicts)]
        return "\n".join(out)


def verification(model, thesis_numbers=False, certificates=True, workers=None,
                 progress=None) -> Verification:
    """Verify ``model``'s formulas, optionally against the thesis, and certify its C.

    Parameters
    ----------
    model : Model
    thesis_numbers : bool
        Compare with the thesis's printed numbers and formulas (CE152 only).
    certificates : bool
        Certify every design with a sampled loop on its documented delay range, as the C
        generated for ``model`` runs it.
    workers : int, optional
    progress : callable, optional
        Called with 1 after each alpha of each certificate.

    Returns
    -------
    Verification
    """
    if thesis_numbers and model.plant.name != "ce152":
        raise UsageError("--thesis compares with the thesis's CE152 numbers: use --plant ce152")
    title = f"ncsgs verify: plant {model.plant.name}, T = {model.spec.T:g} s"
    # the certificates' C needs the tables: their SDPs run while the formulas are checked
    syntheses = designs.table_syntheses(model.spec) if certificates else []
    with store.solving(model, syntheses) as solved:
        out = Verification(title, verify.run(model))
        solved()
    if thesis_numbers:
        out.numbers, out.formulas = thesis.printed_numbers(model), thesis.printed_formulas(model)
    if certificates:
        out.verdicts = verify_designs(model, generated_for(model), workers=workers,
                                      progress=progress)
    return out
