"""The thesis's printed numbers and formulas, and ERRATA.md, held in both directions."""

import re
from pathlib import Path

import pytest

from ncsgs.symbolic import thesis

ERRATA = Path(__file__).resolve().parents[1] / "ERRATA.md"


@pytest.fixture(scope="module")
def checks(ce152_model):
    return thesis.printed_numbers(ce152_model) + thesis.printed_formulas(ce152_model)


def test_every_disagreement_has_an_erratum_and_every_erratum_disagrees(checks):
    for c in checks:
        assert c.agrees != bool(c.erratum), (c.equation, c.quantity)


def test_errata_file_lists_every_key(checks):
    text = ERRATA.read_text()
    keys = {c.erratum for c in checks if c.erratum}
    assert len(keys) >= 20
    for k in keys:
        assert f"**[{k}]" in text, k
    for k in re.findall(r"\*\*\[([A-Za-z0-9_.]+)\] ", text):
        assert k in keys, f"ERRATA.md entry [{k}] has no check"


@pytest.mark.parametrize("eq,quantity,printed", [
    ("(6.8)", "zeta", 0.6901),
    ("(6.11)", "P(s) coefficient d1", 480), ("(6.11)", "P(s) coefficient d2", 35360),
    ("(6.11)", "P(s) coefficient d3", 1343865.854),
    ("(6.12)", "Po(s) coefficient 1", 800), ("(6.12)", "Po(s) coefficient 2", 335970),
    ("(6.16)", "kz1 slope", 416.6856), ("(6.16)", "kz2 slope", 5.62836),
    ("(6.16)", "ksigma slope", 99.2927), ("(6.19)", "hz1", 5.0010),
    ("(6.20)", "hz2 constant part", 2094.6),
    ("(6.26)-(6.27)", "TF at alpha=0.2, b1", 0.615), ("(6.26)-(6.27)", "TF at alpha=0.2, b0", 0.6102),
    ("(6.26)-(6.27)", "TF at alpha=0.2, a1", -2.26), ("(6.26)-(6.27)", "TF at alpha=0.2, a0", 0.9765),
    ("(6.34)", "P(z) coefficient d1", -1.2427), ("(6.34)", "P(z) coefficient d2", 0.4718),
    ("(6.34)", "P(z) coefficient d3", -0.0082),
    ("(6.37)", "P(z) observer coefficient 1", 0.0181), ("(6.37)", "P(z) observer coefficient 2", 0.0003),
])
def test_thesis_printed_values_reproduced(checks, eq, quantity, printed):
    [c] = [c for c in checks if c.equation == eq and c.quantity == quantity]
    assert c.printed == printed and c.agrees, (c.computed, c.tolerance)
