"""The package layout as the architecture: no import cycles, dependencies one way,
one home for shared names, one ti.init."""
import ast
from pathlib import Path
import re

import pytest

PKG = Path(__file__).resolve().parents[1] / "tibrick"


def _module(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, top_level_only: bool) -> set[str]:
    """tibrick modules imported by a file (module level only, or anywhere)."""
    tree = ast.parse(path.read_text())
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    out = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("tibrick"):
                for alias in node.names:
                    cand = f"{target}.{alias.name}"
                    out.add(cand if (PKG.parent / Path(*cand.split("."))).with_suffix(".py").exists()
                            or (PKG.parent / Path(*cand.split(".")) / "__init__.py").exists() else target)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("tibrick"))
    out.discard(mod)
    return out


MODULES = {_module(p): p for p in PKG.rglob("*.py")}


def test_no_import_cycles_at_module_level():
    graph = {m: {d for d in _imports(p, True) if d in MODULES} for m, p in MODULES.items()}
    state = {}

    def visit(m, stack):
        state[m] = "open"
        for d in graph[m]:
            if state.get(d) == "open":
                cycle = stack[stack.index(d):] + [d] if d in stack else [m, d]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d, stack + [d])
        state[m] = "done"

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


@pytest.mark.parametrize("layer,forbidden", [
    ("tibrick.geometry", ("tibrick.sim", "tibrick.plot", "tibrick.analysis", "tibrick.rundir")),
    ("tibrick.theory", ("tibrick.sim", "tibrick.plot", "tibrick.analysis", "tibrick.rundir")),
    ("tibrick.operators", ("tibrick.sim", "tibrick.plot", "tibrick.analysis", "tibrick.rundir")),
    ("tibrick.analysis", ("tibrick.sim", "tibrick.plot.")),
    ("tibrick.rundir", ("tibrick.sim", "tibrick.plot", "tibrick.analysis")),
])
def test_dependencies_point_one_way(layer, forbidden):
    for m, p in MODULES.items():
        if m == layer or m.startswith(layer + "."):
            bad = {d for d in _imports(p, False) if d.startswith(forbidden)}
            if layer == "tibrick.analysis":      # drawing on request only, imported inside a function
                bad -= {d for d in bad if d.startswith("tibrick.plot.")} - _imports(p, True)
            assert not bad, f"{m} imports {sorted(bad)}"


def test_shared_name_tuples_are_defined_once():
    """A module-level tuple of strings defined in two modules is a vocabulary twice."""
    seen = {}
    for m, p in MODULES.items():
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Tuple) \
                    and node.value.elts and all(isinstance(e, ast.Constant) and isinstance(e.value, str)
                                                for e in node.value.elts) and len(node.value.elts) >= 2:
                key = tuple(e.value for e in node.value.elts)
                if key in seen:
                    pytest.fail(f"{key} is defined in {seen[key]} and {m}: import it from tibrick.vocab")
                seen[key] = m


def test_one_ti_init():
    calls = [m for m, p in MODULES.items() if re.search(r"^\s*ti\.init\(", p.read_text(), re.M)]
    assert calls == ["tibrick.runtime"]
