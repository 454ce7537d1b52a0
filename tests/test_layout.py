"""The layout is the architecture: imports flow one way between the packages, and inside ``equinn``
and ``dreamer`` no module imports one that (directly or not) imports it back. (``groups.Group``'s
``regular``/``trivial`` shortcuts and the ``envs`` families' facades import their own modules
lazily, from inside functions, which these packages do on purpose.)"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("groups", "equinn", "envs", "dreamer")
# what each top-level unit may import of ours
ALLOWED = {"cli": set(), "groups": set(), "equinn": {"groups"}, "envs": {"groups", "cli"},
           "dreamer": {"groups", "equinn", "envs", "cli"}}


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Our modules that ``path`` imports anywhere in it (function-level imports included)."""
    name = _module(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            found |= {f"{base}.{alias.name}" for alias in node.names} | {base}
    return {m for m in found if m.split(".")[0] in (*PACKAGES, "cli")}


def _graph() -> dict[str, set[str]]:
    files = [ROOT / "cli.py", *(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))]
    modules = {_module(p): p for p in files}
    return {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}


@pytest.mark.parametrize("unit", ALLOWED)
def test_imports_flow_one_way(unit):
    graph = _graph()
    for module, targets in graph.items():
        if module.split(".")[0] == unit:
            bad = {t for t in targets if t.split(".")[0] not in ALLOWED[unit] | {unit}}
            assert not bad, f"{module} imports {sorted(bad)}"


@pytest.mark.parametrize("package", ["equinn", "dreamer"])
def test_no_import_cycle_inside_the_package(package):
    graph = _graph()
    for start in (m for m in graph if m.split(".")[0] == package):
        seen, stack = set(), [t for t in graph[start] if t.split(".")[0] == package]
        while stack:
            node = stack.pop()
            # a package's __init__ importing its own modules is how it exports them, not a cycle
            if node == package or node in seen:
                continue
            assert node != start, f"{start} imports itself through {sorted(seen)}"
            seen.add(node)
            stack += [t for t in graph[node] if t.split(".")[0] == package]
