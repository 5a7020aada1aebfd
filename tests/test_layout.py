"""The rooms of SPEC sect. 1 meet only where the real system's parts meet.

Every module's imports are read with ``ast`` (top level and inside functions):
satellite_fw and groundstation never import each other and never import testbed
(they meet only over the link); sim_plant imports no controller package; protocol
imports none of the others; only testbed imports everything. No import of project code may
sit in a ``try`` that catches ImportError (no silent fallback to other code).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("satellite_fw", "groundstation", "sim_plant", "protocol", "testbed")
FORBIDDEN = {
    "satellite_fw": {"groundstation", "testbed"},
    "groundstation": {"satellite_fw", "testbed"},
    "sim_plant": {"satellite_fw", "groundstation", "testbed"},
    "protocol": {"satellite_fw", "groundstation", "sim_plant", "testbed"},
    "testbed": set(),
}


def _modules(room: str) -> list[Path]:
    return sorted(p for p in (ROOT / room).rglob("*.py") if "generated" not in p.parts)


def imported_rooms(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, top-level package) of every absolute import in a module."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name.split(".")[0]) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module.split(".")[0]))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == \
                "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            out.append((node.lineno, str(node.args[0].value).split(".")[0]))
    return out


def fallback_imports(tree: ast.AST) -> list[int]:
    """Lines of ``try: import <a project room> ... except ImportError/ModuleNotFoundError`` blocks
    (a silent switch to other project code when a module is missing)."""
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Try):
            continue
        has_import = any(pkg in ROOMS for b in node.body for _, pkg in imported_rooms(b))
        catches = any(h.type is not None and any(isinstance(n, ast.Name) and n.id in
                                                 ("ImportError", "ModuleNotFoundError") for n in ast.walk(h.type))
                      for h in node.handlers)
        if has_import and catches:
            lines.append(node.lineno)
    return lines


@pytest.mark.parametrize("room", ROOMS)
def test_room_imports_only_what_it_may(room):
    bad = []
    for path in _modules(room):
        for line, pkg in imported_rooms(ast.parse(path.read_text(), str(path))):
            if pkg in FORBIDDEN[room]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {pkg}")
    assert not bad, "layout rule broken (SPEC sect. 1):\n" + "\n".join(bad)


@pytest.mark.parametrize("room", ROOMS)
def test_no_silent_fallback_imports(room):
    bad = [f"{p.relative_to(ROOT)}:{line}" for p in _modules(room)
           for line in fallback_imports(ast.parse(p.read_text(), str(p)))]
    assert not bad, "try/except ImportError around an import:\n" + "\n".join(bad)


def test_checker_sees_violations():
    """The checker itself: a function-level import, an import_module call and a fallback are all found."""
    src = ("import numpy\n"
           "def f():\n    from groundstation.mpc import sqp\n"
           "def g():\n    importlib.import_module('testbed.cli')\n"
           "try:\n    import satellite_fw.gnc\nexcept ImportError:\n    pass\n")
    tree = ast.parse(src)
    assert {p for _, p in imported_rooms(tree)} == {"numpy", "groundstation", "testbed", "satellite_fw"}
    assert fallback_imports(tree) == [6]


def test_no_file_points_outside_the_repo():
    """A person with only a clone can follow every reference: no path to material outside the clone."""
    import subprocess

    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    needles = ("../" + "shared", "shared/" + "reference", "shared/" + "SPEC")
    hits = []
    for name in files:
        p = ROOT / name
        if not p.is_file() or p.stat().st_size > 2**20:
            continue
        try:
            text = p.read_text()
        except UnicodeDecodeError:
            continue
        if any(n in text for n in needles):
            hits.append(name)
    assert not hits, f"files pointing outside the repo: {hits}"
