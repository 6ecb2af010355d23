"""Imports only go down: hil -> teachers -> sim -> sim.base (ARCHITECTURE.md).

Every import statement of the Python packages (also those inside functions) is parsed with ast and
its target ranked: sim.base 0, the rest of sim 1, teachers 2, hil 3. A module may import its own
rank or a lower one. sim.base imports nothing of the project outside sim.base and, at import time,
no third-party package but numpy (the teacher file's arrays), so it cannot pull a layer in.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "teachers", "hil")
# no exceptions: firmware/ holds no Python (issue 13 item 2)
KNOWN_UPWARD: set[tuple[str, str]] = set()


def _rank(module: str) -> int | None:
    if module == "sim.base" or module.startswith("sim.base."):
        return 0
    top = module.split(".")[0]
    return {"sim": 1, "teachers": 2, "hil": 3}.get(top, 9 if top in ("firmware", "tests") else None)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for every import in the file."""
    tree = ast.parse(path.read_text(), str(path))
    me = _module_name(path)
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    top_level = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, id(node) in top_level) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((mod, node.lineno, id(node) in top_level))
    return out


def _files() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def import_graph() -> dict[str, set[str]]:
    """{package: the packages it imports} over sim.base, sim, teachers, hil (for ARCHITECTURE.md)."""
    names = {0: "sim.base", 1: "sim", 2: "teachers", 3: "hil", 9: "firmware"}
    graph: dict[str, set[str]] = {n: set() for n in ("hil", "teachers", "sim", "sim.base")}
    for f in _files():
        src = names[_rank(_module_name(f)) or 0]
        for mod, _, _ in _imports(f):
            r = _rank(mod)
            if r is not None and names[r] != src:
                graph[src].add(names[r])
    return graph


def test_imports_only_go_down() -> None:
    bad = []
    for f in _files():
        me = _module_name(f)
        mine = _rank(me)
        assert mine is not None
        for mod, line, _ in _imports(f):
            r = _rank(mod)
            if r is not None and r > mine and (me, mod) not in KNOWN_UPWARD:
                bad.append(f"{f.relative_to(ROOT)}:{line}: {me} (layer {mine}) imports {mod} (layer {r})")
    assert not bad, "imports that go up:\n" + "\n".join(bad)


def test_the_base_layer_imports_only_the_standard_library_and_numpy_at_import_time() -> None:
    stdlib = set(sys.stdlib_module_names) | {"__future__", "numpy"}
    bad = []
    for f in sorted((ROOT / "sim" / "base").rglob("*.py")):
        for mod, line, top in _imports(f):
            top_name = mod.split(".")[0]
            if top and top_name not in stdlib and _rank(mod) != 0:
                bad.append(f"{f.relative_to(ROOT)}:{line}: {mod}")
    assert not bad, "sim.base imports beyond the standard library and numpy at import time:\n" + "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fake = ROOT / "sim" / "base" / "x.py"
    monkeypatch.setattr(Path, "read_text", lambda self, *a, **k: "from hil.run import RunConfig\n")
    assert _imports(fake) == [("hil.run", 1, True)]
    assert _rank("hil.run") > _rank(_module_name(fake))  # type: ignore[operator]


if __name__ == "__main__":
    for pkg, deps in import_graph().items():
        print(f"{pkg} -> {', '.join(sorted(deps)) or '(nothing of the project)'}")
