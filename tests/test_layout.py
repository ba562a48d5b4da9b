"""The architecture, checked on the source: private names stay in their module,
each subpackage of pipeline/ imports only the layers its docstring allows, and
the numerical core imports nothing of the pipeline."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGES = ("ucr3core", "pipeline", "ucr3", "benchmarks", "tests")

#: What each subpackage of pipeline/ may import of the others (its docstring says the same).
ALLOWED = {
    "io": set(),
    "tracking": {"io"},
    "kinds": {"tracking", "io"},
    "config": {"io", "kinds"},
    "execution": {"config", "tracking", "io", "kinds"},
    "views": {"tracking", "io", "kinds"},
    "paper": {"io", "views"},
}


def modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield path, ".".join(path.relative_to(ROOT).with_suffix("").parts)


def resolve(module_name, is_package, node):
    """The absolute module an ``ImportFrom`` node names."""
    if not node.level:
        return node.module or ""
    parts = module_name.split(".")
    base = parts if is_package else parts[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports(path, module_name):
    """``(imported module, name or None, line)`` of every import of a file."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_package = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = resolve(module_name, is_package, node)
            for alias in node.names:
                yield target, alias.name, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, None, node.lineno


def rel(path):
    return path.relative_to(ROOT) if path.is_relative_to(ROOT) else path


def is_private(name):
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def own_private_module(target, name):
    """``from . import _fk_numba``: a package's private submodule, imported inside the package."""
    return (ROOT / pathlib.Path(*target.split("."), f"{name}.py")).exists()


def private_imports(files):
    found = []
    for path, module in files:
        for target, name, line in imports(path, module):
            parts = target.split(".")
            if name and is_private(name) and target.split(".")[0] in PACKAGES and not own_private_module(target, name):
                found.append(f"{rel(path)}:{line} imports {name} from {target}")
            if any(is_private(p) for p in parts[1:]) and parts[0] in PACKAGES and not module.startswith(".".join(parts[:-1])):
                found.append(f"{rel(path)}:{line} imports the private module {target}")
    return found


def test_no_module_imports_a_private_name_of_another():
    found = private_imports(modules())
    assert not found, "\n".join(found)


def private_attributes(files):
    found = []
    for path, module in files:
        tree = ast.parse(path.read_text(encoding="utf-8"))
        bound = {
            alias.asname or alias.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom)
            for alias in node.names
            if (ROOT / pathlib.Path(*resolve(module, path.name == "__init__.py", node).split("."), f"{alias.name}.py")).exists()
        }
        bound |= {
            (alias.asname or alias.name).split(".")[0]
            for node in ast.walk(tree)
            if isinstance(node, ast.Import)
            for alias in node.names
            if alias.name.split(".")[0] in PACKAGES
        }
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound and is_private(node.attr):
                found.append(f"{rel(path)}:{node.lineno} reads {node.value.id}.{node.attr}")
    return found


def test_no_module_reads_a_private_attribute_of_an_imported_module():
    found = private_attributes(modules())
    assert not found, "\n".join(found)


def layer(module):
    """``"config"`` for ``pipeline.config.load``; None outside pipeline's subpackages."""
    parts = module.split(".")
    return parts[1] if len(parts) > 2 and parts[0] == "pipeline" and parts[1] in ALLOWED else None


def layer_violations(files, subpackage):
    found = []
    for path, module in files:
        if layer(module) != subpackage:
            continue
        for target, _name, line in imports(path, module):
            other = layer(target + ".x") if target.count(".") == 1 else layer(target)
            if target.startswith("pipeline") and target.split(".")[1:2] in (["cli"],):
                found.append(f"{rel(path)}:{line} imports the CLI")
            if other is None or other == subpackage:
                continue
            rest = target.split(".", 2)[2] if target.count(".") >= 2 else ""
            if other not in ALLOWED[subpackage] and f"{other}.{rest}".rstrip(".") not in ALLOWED[subpackage]:
                found.append(f"{rel(path)}:{line} imports {target} (pipeline.{subpackage} may import {sorted(ALLOWED[subpackage]) or 'no other layer'})")
    return found


@pytest.mark.parametrize("subpackage", sorted(ALLOWED))
def test_each_subpackage_imports_only_the_layers_it_may(subpackage):
    found = layer_violations(modules(), subpackage)
    assert not found, "\n".join(found)


def test_the_core_imports_nothing_of_the_pipeline():
    found = [
        f"{rel(path)}:{line} imports {target}"
        for path, module in modules()
        if module.startswith("ucr3core")
        for target, _name, line in imports(path, module)
        if target.split(".")[0] == "pipeline"
    ]
    assert not found, "\n".join(found)


def runtime_imports(path, module_name):
    """The modules of PACKAGES a file imports when it runs (at any depth, in functions too),
    leaving out type-only imports under ``if TYPE_CHECKING:``."""
    is_package = path.name == "__init__.py"
    found = set()

    def visit(node):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            return
        if isinstance(node, ast.ImportFrom):
            target = resolve(module_name, is_package, node)
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if (ROOT / pathlib.Path(*sub.split("."))).with_suffix(".py").exists() else target)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return {m for m in found if m.split(".")[0] in PACKAGES}


def import_cycles(graph):
    """The cycles of a ``{module: imported modules}`` graph, each as a list of modules."""
    cycles, state = [], {}

    def walk(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                walk(nxt, [*stack, nxt])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            walk(node, [node])
    return cycles


def import_graph(prefixes=("ucr3core", "pipeline", "ucr3")):
    """``{module: modules it imports at run time}`` of the packages named, a package by its own
    name (``pipeline.config``, not ``pipeline.config.__init__``)."""
    graph = {}
    for path, module in modules():
        if module.split(".")[0] in prefixes:
            name = module.removesuffix(".__init__")
            graph[name] = {m.removesuffix(".__init__") for m in runtime_imports(path, name) if m.split(".")[0] in prefixes} - {name}
    return graph


def core_graph():
    return {m: {t for t in targets if t.startswith("ucr3core.")} for m, targets in import_graph(("ucr3core",)).items() if m.startswith("ucr3core.")}


def core_imports_past_its_face(files):
    """Imports of the core by the pipeline that pass by ``ucr3core``'s public names: a
    submodule (``from ucr3core.mechanism.kinematics import ...``) or a name ``__init__.pyi`` does not list."""
    import ucr3core

    public = set(ucr3core.__all__)
    found = []
    for path, module in files:
        for target, name, line in imports(path, module):
            if target.split(".")[0] != "ucr3core":
                continue
            if target != "ucr3core":
                found.append(f"{rel(path)}:{line} imports {target} (use 'from ucr3core import ...')")
            elif name is not None and name not in public:
                found.append(f"{rel(path)}:{line} imports {name}, which ucr3core/__init__.pyi does not list")
    return found


def test_the_pipeline_imports_the_core_only_by_its_public_names(tmp_path):
    found = core_imports_past_its_face(pipeline_modules())
    assert not found, "\n".join(found)
    planted = tmp_path / "planted.py"
    planted.write_text("from ucr3core.mechanism.kinematics import loop_state\nfrom ucr3core.mechanism import _fk_numba\nfrom ucr3core import loop_state\n")
    assert len(core_imports_past_its_face([(planted, "pipeline.planted")])) == 2


def test_the_core_has_no_import_cycle():
    """The modules of ucr3core import one another in layers (lazy imports in functions count)."""
    graph = core_graph()
    assert graph["ucr3core.mechanism.forward"] >= {"ucr3core.mechanism.kinematics", "ucr3core.mechanism.fk_constants"}  # the graph sees the imports
    assert not import_cycles(graph), import_cycles(graph)
    planted = {**graph, "ucr3core.mechanism.fk_constants": {"ucr3core.mechanism.forward"}}  # the kernels' constants importing the solver back
    assert any("ucr3core.mechanism.fk_constants" in c for c in import_cycles(planted))


def test_no_module_of_the_project_is_in_an_import_cycle():
    """Across the core, the pipeline and the ucr3 face, lazy imports in functions included (the
    overrides and the sweep imported each other until issue 38)."""
    graph = import_graph()
    assert graph["pipeline.config.overrides"] >= {"pipeline.config.schema"} and "pipeline.config" in graph  # packages by name
    assert not import_cycles(graph), import_cycles(graph)
    planted = {**graph, "pipeline.config.schema": graph["pipeline.config.schema"] | {"pipeline.config.sweep"}}
    assert any("pipeline.config.schema" in c and "pipeline.config.sweep" in c for c in import_cycles(planted))


#: What each wing of ucr3core/ may import of the others (its docstring says the same); every wing
#: may import the base modules, no wing imports the modules above the wings.
CORE_WINGS = {
    "mechanism": set(),
    "uncertainty": {"mechanism"},
    "calibration": {"mechanism", "uncertainty"},
    "design": {"mechanism", "uncertainty"},
}
CORE_BASE = {"options", "validation", "history", "threads"}
CORE_TOP = {"warmup", "paper_tables"}


def core_part(module):
    """``"mechanism"`` for ``ucr3core.mechanism.forward``, ``"options"`` for ``ucr3core.options``;
    None for the face itself or outside the core."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "ucr3core" else None


def wing_violations(files):
    """Imports (at any depth, type-only ones too) that break the wings' rules."""
    found = []
    for path, module in files:
        here = core_part(module)
        if here is None or here in CORE_TOP:
            continue
        for target, name, line in imports(path, module):
            if target == "ucr3core" and name:  # ``from ucr3core import mechanism``: the wing it names
                target = f"ucr3core.{name}"
            there = core_part(target)
            if there is None or there == here:
                continue
            if target == "ucr3core":
                found.append(f"{rel(path)}:{line} imports the core's face from inside the core")
            elif here in CORE_BASE and there not in CORE_BASE:
                found.append(f"{rel(path)}:{line} imports {target} (a base module imports no wing)")
            elif here in CORE_WINGS and there not in CORE_BASE and there not in CORE_WINGS[here]:
                allowed = sorted(CORE_WINGS[here]) or "no other wing"
                found.append(f"{rel(path)}:{line} imports {target} (ucr3core.{here} may import {allowed} and the base)")
    return found


def test_each_wing_of_the_core_imports_only_the_wings_it_may(tmp_path):
    files = [(path, module) for path, module in modules() if module.startswith("ucr3core.")]
    assert {core_part(m) for _, m in files} >= set(CORE_WINGS) | CORE_BASE | CORE_TOP  # the check sees every part
    found = wing_violations(files)
    assert not found, "\n".join(found)
    for wing, allowed in CORE_WINGS.items():  # each wing's face states its rule
        doc = ast.get_docstring(ast.parse((ROOT / "ucr3core" / wing / "__init__.py").read_text(encoding="utf-8"))) or ""
        assert "Import rule" in doc and all(f"ucr3core.{w}" in doc for w in allowed), wing
    planted = tmp_path / "planted.py"  # a copy of a real module of the mechanism, importing up
    planted.write_text(
        (ROOT / "ucr3core" / "mechanism" / "workspace.py").read_text(encoding="utf-8")
        + "\nfrom ..uncertainty.intervals import Layout\nfrom ucr3core.calibration import calibrate\nfrom .. import warmup\n",
        encoding="utf-8",
    )
    assert len(wing_violations([(planted, "ucr3core.mechanism.planted")])) == 3
    base = tmp_path / "base.py"
    base.write_text("from .mechanism.geometry import Geometry\nfrom .validation import check_choice\n", encoding="utf-8")
    assert len(wing_violations([(base, "ucr3core.options")])) == 1


#: The most positional parameters a function of pipeline/ takes (self aside): past it, keywords.
MAX_POSITIONAL = 6


def long_signatures(files):
    found = []
    for path, _module in files:
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                names = [a.arg for a in (*node.args.posonlyargs, *node.args.args) if a.arg not in ("self", "cls")]
                if len(names) > MAX_POSITIONAL:
                    found.append(f"{rel(path)}:{node.lineno} {node.name} takes {len(names)} positional parameters")
    return found


def test_no_function_of_the_pipeline_takes_more_than_six_positional_parameters(tmp_path):
    found = long_signatures(pipeline_modules())
    assert not found, "\n".join(found)
    planted = tmp_path / "planted.py"
    planted.write_text("def f(a, b, c, d, e, f, g):\n    pass\n\n\ndef ok(self, a, b, c, d, e, f, *, g):\n    pass\n")
    assert long_signatures([(planted, "pipeline.planted")]) == [f"{planted}:1 f takes 7 positional parameters"]


def test_every_folder_says_what_it_owns():
    for package in ("ucr3core", "pipeline", *(f"pipeline/{p}" for p in ALLOWED)):
        doc = ast.get_docstring(ast.parse((ROOT / package / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc) > 100, package


def kind_name_branches(files, names):
    """Where code outside pipeline/kinds/ tells kinds apart: a comparison with a kind's name
    (``==``, ``!=``, ``in``, ``not in``), a ``match`` case on one, a table keyed by two or more
    of them, or a test of a record for a key (``"percentages" in record``) other than the
    ``iteration`` every record has."""
    found = []

    def named(node):
        if isinstance(node, ast.Constant) and node.value in names:
            return True
        return isinstance(node, (ast.Tuple, ast.List, ast.Set)) and any(isinstance(e, ast.Constant) and e.value in names for e in node.elts)

    for path, module in files:
        if module.startswith("pipeline.kinds"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Compare) and any(named(n) for n in (node.left, *node.comparators)):
                found.append(f"{rel(path)}:{node.lineno} compares with a kind's name")
            elif isinstance(node, ast.MatchValue) and named(node.value):
                found.append(f"{rel(path)}:{node.lineno} matches a kind's name")
            elif isinstance(node, ast.Dict) and sum(isinstance(k, ast.Constant) and k.value in names for k in node.keys) >= 2:
                found.append(f"{rel(path)}:{node.lineno} keys a table by kinds' names")
            elif (
                isinstance(node, ast.Compare)
                and isinstance(node.ops[0], (ast.In, ast.NotIn))
                and isinstance(node.left, ast.Constant)
                and node.left.value != "iteration"
                and isinstance(node.comparators[0], ast.Name)
                and "record" in node.comparators[0].id
            ):
                found.append(f"{rel(path)}:{node.lineno} recognises a kind by a key of its record ({node.left.value!r})")
    return found


def pipeline_modules():
    return [(path, module) for path, module in modules() if module.split(".")[0] in ("pipeline", "ucr3")]


def test_no_code_outside_the_kinds_branches_on_a_kind_name(tmp_path):
    from pipeline.kinds import names

    found = kind_name_branches(pipeline_modules(), set(names()))
    assert not found, "\n".join(found)
    planted = tmp_path / "planted.py"  # the check sees each form, planted in a copy of a real module
    planted.write_text(
        (ROOT / "pipeline" / "views" / "compare.py").read_text(encoding="utf-8")
        + (
            "\nif spec.config.kind == 'tolerance':\n    pass\nok = kind in ('x', 'calibration')\nTOPICS = {'tolerance': 1, 'sensitivity': 2}\n"
            "match kind:\n    case 'sensitivity':\n        pass\n"
        ),
        encoding="utf-8",
    )
    assert len(kind_name_branches([(planted, "pipeline.views.planted")], set(names()))) == 4


def test_the_checks_see_a_violation(tmp_path):
    """Planted in a copy of a real module, each kind of violation is found."""
    path = ROOT / "pipeline" / "views" / "queries.py"
    planted = tmp_path / "planted.py"
    planted.write_text(
        path.read_text(encoding="utf-8")
        + (
            "\nfrom ucr3core.mechanism.kinematics import _limb_vectors\nfrom ..execution import runner\n"
            "from ucr3core.mechanism import kinematics\nkinematics._newton_numpy\n"
        ),
        encoding="utf-8",
    )
    files = [(planted, "pipeline.views.planted")]
    assert any("_limb_vectors" in f for f in private_imports(files))
    assert any("kinematics._newton_numpy" in f for f in private_attributes(files))
    assert any("pipeline.execution" in f for f in layer_violations(files, "views"))
    clean = [(path, "pipeline.views.queries")]
    assert not private_imports(clean) and not private_attributes(clean) and not layer_violations(clean, "views")


def test_the_pipeline_floor_table_says_what_the_layers_may_import():
    """``pipeline/__init__.py``'s table lists, per subpackage, the layers :data:`ALLOWED` gives it."""
    import re

    doc = ast.get_docstring(ast.parse((ROOT / "pipeline" / "__init__.py").read_text(encoding="utf-8"))) or ""
    entries = re.split(r":mod:`pipeline\.(\w+)`", doc)[1:]
    said = {}
    for name, text in zip(entries[::2], entries[1::2]):
        groups = re.findall(r"\(([a-z, ]+)\)", text.split("=====")[0])
        said[name] = set(groups[-1].split(", ")) if groups else set()
    assert {name: said.get(name) for name in ALLOWED} == ALLOWED


#: The longest a module of the core or the pipeline may be, in lines, and a function's body
#: (its docstring not counted: the numpydoc of a public function is its documentation).
MAX_MODULE_LINES = 600
MAX_BODY_LINES = 100


def long_code(files):
    """The modules over :data:`MAX_MODULE_LINES` lines and the functions whose body, docstring
    left out, is over :data:`MAX_BODY_LINES`."""
    found = []
    for path, _ in files:
        text = path.read_text(encoding="utf-8")
        if len(text.splitlines()) > MAX_MODULE_LINES:
            found.append(f"{rel(path)} has {len(text.splitlines())} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = node.body[1] if ast.get_docstring(node) is not None and len(node.body) > 1 else node.body[0]
                lines = node.end_lineno - first.lineno + 1
                if lines > MAX_BODY_LINES:
                    found.append(f"{rel(path)}:{node.lineno} {node.name} has a body of {lines} lines")
    return found


def test_no_module_or_function_of_the_core_or_the_pipeline_is_too_long(tmp_path):
    files = [(p, m) for p, m in modules() if m.split(".")[0] in ("ucr3core", "pipeline")]
    found = long_code(files)
    assert not found, "\n".join(found)
    planted = tmp_path / "planted.py"
    planted.write_text(
        'def f():\n    """A docstring\n\n    of four lines.\n    """\n'
        + "    x = 1\n" * MAX_BODY_LINES
        + "\n\ndef g():\n"
        + "    x = 1\n" * (MAX_BODY_LINES + 1)
    )
    assert long_code([(planted, "pipeline.planted")]) == [f"{planted}:{MAX_BODY_LINES + 8} g has a body of {MAX_BODY_LINES + 1} lines"]
