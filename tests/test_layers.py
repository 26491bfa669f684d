"""The layers of docs/architecture.md hold: each package imports only the layers below it, drivers/
knows nothing of sim/ or the locomotion code, and no module imports itself round a circle (imports
inside functions count; `if TYPE_CHECKING:` blocks do not)."""

import ast
import functools
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folders and the installed package each one is
PACKAGES = {"poda_hw": ROOT / "poda_hw", "poda_hw.drivers": ROOT / "drivers", "poda_hw.sim": ROOT / "sim"}
#: a layer → the layers it may import (besides itself): a module's layer is its first name below poda_hw,
#: but for the figure, whose description (figure.model) sits below locomotion and whose file loader
#: (figure.loader, which parses gaits, steps and dynamics into locomotion's objects) above it
ALLOWED = {
    "errors": set(),
    "config": {"errors"},
    "limb": {"errors"},
    "compiled": {"errors", "limb"},
    "figure.model": {"errors", "limb"},
    "figure.loader": {"errors", "config", "limb", "locomotion", "figure.model"},
    "locomotion": {"errors", "config", "limb", "compiled", "figure.model"},
    "files": {"errors"},
    "drivers": {"errors"},
    "bridge": {"errors", "files", "config", "figure.model", "figure.loader", "drivers"},
    "plotting": {"errors"},
    "live": {"errors", "files", "config", "limb", "figure.model", "figure.loader", "locomotion", "bridge"},
    "sim": {"errors", "files", "config", "limb", "figure.model", "figure.loader", "locomotion", "bridge", "drivers"},
    "studio": {"errors", "files", "config", "figure.model", "figure.loader", "limb", "locomotion", "live"},
    "cli": {"errors", "files", "config", "limb", "compiled", "figure.model", "figure.loader", "locomotion", "bridge",
            "drivers", "sim", "plotting", "live", "studio"},
    "__init__": {"compiled", "figure.model", "figure.loader", "limb", "locomotion"},
}


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in PACKAGES.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder)
            if pkg == "poda_hw" and rel.parts[0] in ("drivers", "sim"):
                continue
            parts = list(rel.with_suffix("").parts)
            name = ".".join([pkg] + parts[:-1]) if parts[-1] == "__init__" else ".".join([pkg] + parts)
            out[name] = path
    return out


def _type_checking_only(node: ast.If) -> bool:
    return isinstance(node.test, ast.Name | ast.Attribute) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports_of(name: str, path: Path, known: set[str]) -> set[str]:
    """The poda_hw modules `name` imports (a package's `from . import x` names module x)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    skip = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If) and _type_checking_only(node)
            for n in ast.walk(node)}
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("poda_hw")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("poda_hw"):
                continue
            subs = {f"{mod}.{a.name}" for a in node.names} & known
            out |= subs or {mod}
    return {m for m in out if m in known and m != name}


def layer(name: str) -> str:
    parts = name.split(".")
    if len(parts) == 1:
        return "__init__"
    return ".".join(parts[1:3]) if parts[1] == "figure" and len(parts) > 2 else parts[1]


#: module name → its source file, found once (import_graph() and the tests below read it)
MODULES = modules()


@functools.cache
def import_graph() -> dict[str, set[str]]:
    """Module → the poda_hw modules it imports; parsed at the first test that asks (not at collection,
    in every worker)."""
    return {n: imports_of(n, p, set(MODULES)) for n, p in MODULES.items()}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_a_module_imports_only_the_layers_below_it(name):
    here = layer(name)
    wrong = sorted(m for m in import_graph()[name] if layer(m) != here and layer(m) not in ALLOWED[here])
    assert not wrong, f"{name} ({here}) imports {wrong}; {here} may import {sorted(ALLOWED[here])}"


def find_circle(graph: dict[str, set[str]]) -> list[str] | None:
    """A circle of imports in `graph` (module → the modules it imports), as a path back to its start."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (found := visit(m)):
                return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state and (found := visit(n)):
            return found
    return None


def test_no_import_circle():
    circle = find_circle(import_graph())
    assert circle is None, "import circle: " + " → ".join(circle or [])


def test_the_circle_check_finds_a_circle_and_reads_real_imports():
    assert find_circle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_circle({"a": {"b"}, "b": {"c"}, "d": {"a", "c"}}) is None
    assert "poda_hw.locomotion.gait" in import_graph()["poda_hw.locomotion.engine"]
    assert "poda_hw.locomotion.engine" in import_graph()["poda_hw"]


#: the engine's layers run on numpy alone (numba only through compiled/backend.py)
ENGINE_LAYERS = {"errors", "config", "compiled", "limb", "figure.model", "figure.loader", "locomotion", "__init__"}


def third_party_imports(path: Path) -> set[str]:
    """The top-level names of what a module imports from outside poda_hw and the standard library."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names.add(node.module.split(".")[0])
    return {n for n in names if n != "poda_hw" and n not in sys.stdlib_module_names}


@pytest.mark.parametrize("name", sorted(n for n in MODULES if layer(n) in ENGINE_LAYERS))
def test_the_engine_imports_numpy_alone(name):
    allowed = {"numpy", "numba"} if name == "poda_hw.compiled.backend" else {"numpy"}
    extra = third_party_imports(MODULES[name]) - allowed
    assert not extra, f"{name} imports {sorted(extra)}: the engine depends on numpy (numba in compiled/backend.py)"


def test_mujoco_is_imported_only_by_sim_and_the_cli():
    wrong = sorted(n for n, p in MODULES.items() if "mujoco" in third_party_imports(p)
                   and layer(n) not in ("sim", "cli"))
    assert not wrong, f"{wrong} import mujoco"
