"""The shape of the code: one home for each design trait, layers whose arrows point one way."""

import ast
from pathlib import Path

from helpers import ROOT

#: the package's folders (the layers) and the examples that use them
SOURCES = ["src/ncsgs", "symbolic", "synthesis", "codegen", "runtime", "simulation", "certify",
           "bench", "examples"]
#: a design's traits and what is derived from them alone (symbolic/traits.py)
TRAIT_ATTRIBUTES = {"split", "estimator", "knows", "current", "acknowledged", "needs_tau",
                    "delay_state"}
TRAIT_CLASSES = {"Split", "Estimator", "Knows"}
TRAIT_VALUES = {"no_delay", "buffered", "scheduled", "prediction", "current", "tau", "tau_prev",
                "analog"}
#: where a trait may be read: the registry, and the three implementations of the step law
#: the tests hold equal (the C template reads the design table, not Python)
TRAIT_READERS = {"symbolic/designs.py", "symbolic/traits.py", "runtime/reference.py",
                 "certify/loops.py"}


def python_files():
    for folder in SOURCES:
        yield from sorted((ROOT / folder).rglob("*.py"))


def trait_uses(tree) -> list:
    """(line, what) of every read of a design trait: an attribute of that name that is not a
    method call (``text.split(",")`` is not a trait), the trait classes, their values as
    strings compared or looked up."""
    calls = {id(n.func) for n in ast.walk(tree) if isinstance(n, ast.Call)}
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Attribute) and n.attr in TRAIT_ATTRIBUTES and id(n) not in calls:
            out.append((n.lineno, n.attr))
        elif isinstance(n, ast.Name) and n.id in TRAIT_CLASSES:
            out.append((n.lineno, n.id))
        elif isinstance(n, ast.Compare):
            for c in [n.left, *n.comparators]:
                if isinstance(c, ast.Constant) and c.value in TRAIT_VALUES:
                    out.append((n.lineno, repr(c.value)))
    return out


def test_traits_are_read_in_the_registry_and_the_three_step_laws_only():
    """Every layer asks a design (``Design.step_traits``, ``told``, ``actuator``, ...); only the
    registry and the step law's implementations (runtime/reference.py, certify/loops.py, and
    the C template codegen/templates/source.c.j2, which reads the design table) branch on
    a trait."""
    found = {}
    for path in python_files():
        rel = path.relative_to(ROOT).as_posix()
        uses = trait_uses(ast.parse(path.read_text(), rel))
        if uses and rel not in TRAIT_READERS:
            found[rel] = uses
    assert not found, found


def test_the_c_template_reads_the_design_table_not_python_traits():
    """The templates never test a design's traits in Jinja: the step core reads its row of the
    design table (``tr->``), which the card's ``traits`` carry to the NumPy twin."""
    templates = ROOT / "codegen" / "templates"
    for path in templates.rglob("*.j2"):
        text = path.read_text()
        for attr in TRAIT_ATTRIBUTES:
            assert f"design.{attr}" not in text and f'"{attr}")' not in text, (path.name, attr)
    assert "tr->current" in (templates / "source.c.j2").read_text()
