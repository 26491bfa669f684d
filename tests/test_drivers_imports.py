"""drivers/ is the bottom of the bridge: it imports nothing from sim/, the bridge or the locomotion code."""

from __future__ import annotations

import ast
from pathlib import Path

DRIVERS = Path(__file__).resolve().parents[1] / "drivers"
PACKAGE = "poda_hw.drivers"  # what drivers/ installs as
FORBIDDEN = ("poda_hw.sim", "poda_hw.locomotion", "poda_hw.limb", "poda_hw.compiled", "poda_hw.bridge")


def imported(source: str, package: str = PACKAGE) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in `source`, relative ones resolved against
    `package`; `from M import n` yields both M and M.n (n may be a submodule)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parent + ([base] if base else []))
            out.append((node.lineno, base))
            out += [(node.lineno, f"{base}.{a.name}") for a in node.names]
    return sorted(out)


def forbidden(source: str) -> list[tuple[int, str]]:
    """(line, module) of each import line that reaches into a FORBIDDEN package (the first name)."""
    out: dict[int, str] = {}
    for line, m in imported(source):
        if any(m == f or m.startswith(f + ".") for f in FORBIDDEN):
            out.setdefault(line, m)
    return sorted(out.items())


def test_the_checker_sees_relative_absolute_and_deferred_imports():
    src = ("from ..errors import PodaError\nfrom .base import Driver\n"
           "def f():\n    from ..sim.twin import Twin\n"
           "from .. import locomotion\nimport poda_hw.bridge.rig\n")
    assert forbidden(src) == [(4, "poda_hw.sim.twin"), (5, "poda_hw.locomotion"), (6, "poda_hw.bridge.rig")]


def test_drivers_import_nothing_from_sim_bridge_or_locomotion():
    files = sorted(DRIVERS.glob("*.py"))
    assert files
    bad = [f"drivers/{p.name}:{line}: imports {m}" for p in files for line, m in forbidden(p.read_text())]
    assert not bad, "\n".join(bad)
