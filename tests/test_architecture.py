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


# -- the layers ------------------------------------------------------------------------------

#: the modules of the package's root that every layer may use
BASE = {"ncsgs", "ncsgs.errors", "ncsgs.codes", "ncsgs.wire", "ncsgs.linalg", "ncsgs.paths", "ncsgs.pool",
        "ncsgs.provenance", "ncsgs.progress"}


def layer_of(module: str) -> str:
    """The layer of an ncsgs module: base, cli (every layer's ``cli`` and the entry point),
    else its package (symbolic, synthesis, ...)."""
    parts = module.split(".")
    if module in BASE:
        return "base"
    if module in ("ncsgs.cli", "ncsgs.cliargs") or (len(parts) == 3 and parts[2] == "cli"):
        return "cli"
    return parts[1]


def package_modules() -> list:
    import importlib
    import pkgutil
    out = []
    for pkg in ("ncsgs", "ncsgs.symbolic", "ncsgs.synthesis", "ncsgs.codegen", "ncsgs.runtime",
                "ncsgs.certify", "ncsgs.simulation", "ncsgs.interop", "ncsgs.bench"):
        out.append(pkg)
        out += [f"{pkg}.{m.name}" for m in pkgutil.iter_modules(importlib.import_module(pkg).__path__)]
    return sorted(set(out) - {"ncsgs.generated"})        # C and data, no Python to import


def layer_graph() -> dict:
    """{layer: the layers its modules import} from every import of every module."""
    from ncsgs.provenance import imported
    graph = {}
    for m in package_modules():
        a = layer_of(m)
        graph.setdefault(a, set()).update(b for b in map(layer_of, imported(m)) if b != a)
    return graph


def documented_layers() -> dict:
    """{layer: the layers docs/architecture.md says it imports} (the table's last column)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    table = text[text.index("| layer | folder |"):].split("\n\n")[0].splitlines()[2:]
    out = {}
    for row in table:
        cells = [c.strip() for c in row.strip("|").split("|")]
        if cells[0] != "—":
            out[cells[0]] = set() if cells[-1] == "—" else {c.strip() for c in cells[-1].split(",")}
    return out


def test_the_layer_table_is_the_import_graph():
    """Every layer imports exactly the layers docs/architecture.md lists, no more, no fewer."""
    graph, table = layer_graph(), documented_layers()
    assert set(graph) <= set(table), set(graph) - set(table)
    assert {k: v for k, v in graph.items() if v != table.get(k)} == {}, \
        {k: (sorted(v), sorted(table.get(k, ()))) for k, v in graph.items() if v != table.get(k)}


def test_layers_have_no_cycle_and_the_runtime_stands_alone():
    graph = layer_graph()
    order, seen = [], set()

    def visit(n, path):
        assert n not in path, f"import cycle between layers: {' -> '.join(path + [n])}"
        if n in seen:
            return
        for m in sorted(graph.get(n, ())):
            visit(m, path + [n])
        seen.add(n)
        order.append(n)
    for n in sorted(graph):
        visit(n, [])
    assert graph["runtime"] == {"base"} and graph["symbolic"] == {"base"}


def test_imports_sit_at_module_level_but_optional_dependencies():
    """An import inside a function hides an edge: only optional dependencies wait there, and
    the two third-party modules that would add a second each to every command's start-up
    (scipy.signal, matplotlib), in the functions that draw or cross-check with them."""
    optional = {"control", "casadi", "distributed", "scipy", "matplotlib"}
    hidden = []
    for path in python_files():
        tree = ast.parse(path.read_text())
        for fn in (n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    names = [node.module or ""]
                elif isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                else:
                    continue
                if any(n.split(".")[0] not in optional for n in names):
                    hidden.append(f"{path.relative_to(ROOT)}:{node.lineno} {names}")
    assert not hidden, hidden


def test_no_private_reach_ins():
    """No module reads another's private names (``obj._name`` of anything but self/cls)."""
    allowed = {"_exit", "_print_Function", "_print_Pow"}  # os._exit, SymPy's printer protocol
    found = []
    for path in python_files():
        for n in ast.walk(ast.parse(path.read_text())):
            if (isinstance(n, ast.Attribute) and n.attr.startswith("_")
                    and not n.attr.startswith("__") and n.attr not in allowed
                    and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls"))):
                found.append(f"{path.relative_to(ROOT)}:{n.lineno} {ast.unparse(n)}")
    assert not found, found


# -- documentation -------------------------------------------------------------------------

#: the public API a user programs against: numpydoc sections on each (python-control's rule)
PUBLIC_API = (
    "ncsgs.symbolic.model:Model", "ncsgs.symbolic.model:Model.linearisation",
    "ncsgs.symbolic.model:Model.equilibrium", "ncsgs.symbolic.model:Model.zoh",
    "ncsgs.symbolic.model:Model.zoh_of", "ncsgs.symbolic.model:Model.delay_input",
    "ncsgs.symbolic.model:Model.gains",
    "ncsgs.symbolic.designs:Design", "ncsgs.symbolic.designs:Design.step_traits",
    "ncsgs.symbolic.designs:Design.told", "ncsgs.symbolic.designs:Design.feedback_poles",
    "ncsgs.symbolic.designs:Design.observer_poles", "ncsgs.symbolic.designs:get",
    "ncsgs.runtime.capi:Library", "ncsgs.runtime.capi:Library.zoh",
    "ncsgs.runtime.capi:Library.delay_input", "ncsgs.runtime.capi:Library.gains",
    "ncsgs.runtime.capi:Backend.controller", "ncsgs.runtime.reference:ReferenceLibrary",
    "ncsgs.runtime.capi:Controller", "ncsgs.runtime.capi:Controller.step",
    "ncsgs.codegen.generate:generate", "ncsgs.codegen.generate:write",
    "ncsgs.codegen.cache:generated_for", "ncsgs.codegen.cache:library_for",
    "ncsgs.synthesis.store:tables",
    "ncsgs.certify.certificate:certify", "ncsgs.certify.certificate:verify_designs",
    "ncsgs.certify.box:certify_box", "ncsgs.certify.verification:verification",
    "ncsgs.simulation.closed_loop:simulate", "ncsgs.simulation.udp_loop:run_loop",
    "ncsgs.interop.python_control:plant", "ncsgs.interop.python_control:discrete",
    "ncsgs.interop.python_control:closed_loop",
)


def _resolve(spec):
    import importlib
    module, _, name = spec.partition(":")
    obj = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


def _section(doc, title):
    """The lines of a numpydoc section (``title`` underlined with dashes), or None."""
    lines = doc.splitlines()
    for i, line in enumerate(lines[:-1]):
        if line.strip() == title and set(lines[i + 1].strip()) == {"-"}:
            out = []
            for ln in lines[i + 2:]:
                if ln.strip() and set(ln.strip()) == {"-"}:
                    out.pop()                   # the next section's title
                    break
                out.append(ln)
            return out
    return None


def test_public_api_has_numpydoc_sections():
    """Every public entry point documents each argument (``Parameters``) and what it gives
    back (``Returns``) in numpydoc form; a class documents its constructor's arguments."""
    import inspect
    missing = []
    for spec in PUBLIC_API:
        obj = _resolve(spec)
        doc = inspect.getdoc(obj) or ""
        target = obj.__init__ if inspect.isclass(obj) else obj
        try:
            sig = inspect.signature(target)
        except (TypeError, ValueError):
            continue
        names = [p.name for p in sig.parameters.values() if p.name not in ("self", "cls")
                 and p.kind not in (p.VAR_POSITIONAL,)]
        params = _section(doc, "Parameters")
        if names:
            if params is None:
                missing.append(f"{spec}: no Parameters section")
            else:
                documented = set()
                for ln in params:             # "name : type" or "a, b : type" at the margin
                    if ln and not ln[0].isspace():
                        documented |= {n.strip().lstrip("*") for n in ln.split(":")[0].split(",")}
                lost = [n for n in names if n not in documented]
                if lost:
                    missing.append(f"{spec}: undocumented {lost}")
        if not inspect.isclass(obj) and _section(doc, "Returns") is None \
                and sig.return_annotation not in (None, "None"):
            missing.append(f"{spec}: no Returns section")
    assert not missing, "\n".join(missing)


def test_every_file_the_repository_cites_exists():
    """Paths named in the code, the configuration and the docs (``docs/x.md``,
    ``generated/...``, ``tests/...``) exist in the repository; nothing points outside it."""
    import re
    pattern = re.compile(r"(?<![\w/.-])((?:docs|generated|examples|tests|bench|synthesis|"
                         r"codegen|symbolic|runtime|simulation|certify|src)/[\w./-]*\w)")
    texts = [ROOT / "README.md", ROOT / "ERRATA.md", ROOT / "BENCHMARKS.md", ROOT / "Makefile",
             ROOT / "pyproject.toml", ROOT / ".clang-tidy", *sorted((ROOT / "docs").glob("*.md")),
             *python_files()]
    missing = []
    for path in texts:
        text = path.read_text()
        assert "../shared" not in text and "DESIGN" + ".md" not in text, path
        for m in pattern.finditer(text):
            ref = m.group(1).rstrip(".")
            if set(text[m.end():m.end() + 2]) & set("{<*"):         # ncsgs_<plant>.h, .{c,h}
                continue
            module_attr = ref.rsplit(".", 1)[0] + ".py"            # codegen/cache.generated_for
            if not any((ROOT / r).exists() for r in (ref, module_attr)):
                missing.append(f"{path.relative_to(ROOT)}: {ref}")
    assert not missing, "\n".join(sorted(set(missing)))
