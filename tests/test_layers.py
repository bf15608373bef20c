"""The package's layers only point down, and no two packages import each other.

Every import statement of every module in ``ranger_est`` counts, wherever it stands: at the top,
inside a function (a lazy import), under ``if TYPE_CHECKING``. The layers follow the data flow
(README, "Layout"):

    model -> control -> sim (truth) -> sensors -> fusion -> loop -> datasets -> reports -> cli

with the leaf modules (:data:`LEAVES`) below them all. A module may import its own package, the
layers before it and the leaves; a leaf imports leaves only. ``ranger_est/__init__.py`` is the
facade above everything; the others may take only ``__version__`` from it.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ranger_est"

#: Sub-packages from the bottom of the data flow to the top.
LAYERS = ("model", "control", "sim", "sensors", "fusion", "loop", "datasets", "reports", "cli")
#: Modules below every layer: exception types, record dtypes, the compiled-code cache, strict JSON.
LEAVES = ("errors", "records", "jit", "layout", "strict_json")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_package(module: str) -> bool:
    return (PACKAGE.parent / Path(*module.split(".")) / "__init__.py").is_file()


def _exists(module: str) -> bool:
    base = PACKAGE.parent / Path(*module.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports_of(path: Path) -> list[tuple[int, str, str | None]]:
    """(line, imported ranger_est module, name taken from it) of every import in ``path``."""
    module = _module_name(path)
    package = module if _is_package(module) else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, None) for a in node.names if a.name.split(".")[0] == "ranger_est"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "ranger_est":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                # ``from . import x`` imports the module x when there is one
                out.append((node.lineno, sub, None) if _exists(sub) else (node.lineno, target, alias.name))
    return out


def layer_of(module: str) -> str:
    """The layer (or leaf) a ``ranger_est`` module belongs to; ``""`` for the facade."""
    parts = module.split(".")
    if len(parts) == 1:
        return ""
    if parts[1] in LAYERS or parts[1] in LEAVES:
        return parts[1]
    raise AssertionError(f"{module} is in no layer: add its package to LAYERS or LEAVES")


def _rank(layer: str) -> int:
    return -1 if layer in LEAVES else LAYERS.index(layer)


def edges() -> list[tuple[str, int, str, str | None]]:
    """(importing module, line, imported module, name) over the whole package."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = _module_name(path)
        out += [(source, line, target, name) for line, target, name in imports_of(path)]
    return out


EDGES = edges()


def test_the_walk_sees_lazy_imports_and_every_package():
    lazy = [e for e in EDGES if e[0] == "ranger_est.reports.closed_loop_section"]
    assert any(target.startswith("ranger_est.loop") for _, _, target, _ in lazy)
    seen = {layer_of(m) for m, _, _, _ in EDGES}
    assert seen >= set(LAYERS) and set(LEAVES) <= {layer_of(t) for _, _, t, _ in EDGES} | seen


def test_a_toy_package_with_an_upward_lazy_import_is_caught(tmp_path, monkeypatch):
    """The check itself: a lazy upward import in a function body is found and named."""
    root = tmp_path / "ranger_est"
    for sub in ("model", "fusion"):
        (root / sub).mkdir(parents=True)
        (root / sub / "__init__.py").write_text("")
    (root / "__init__.py").write_text("")
    (root / "model" / "dynamics.py").write_text("def f():\n    from ..fusion import base\n")
    (root / "fusion" / "base.py").write_text("from ..model import dynamics\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", root)
    assert imports_of(root / "model" / "dynamics.py") == [(2, "ranger_est.fusion.base", None)]
    assert imports_of(root / "fusion" / "base.py") == [(1, "ranger_est.model.dynamics", None)]
    toy = [("ranger_est.model.dynamics", 2, "ranger_est.fusion.base", None),
           ("ranger_est.fusion.base", 1, "ranger_est.model.dynamics", None)]
    assert upward(toy) == ["ranger_est.model.dynamics:2 imports ranger_est.fusion.base (fusion is above model)"]
    assert package_cycles(toy) == [["fusion", "model"]]


def upward(edges_: list) -> list[str]:
    """Every import from a lower layer (or a leaf) into a higher one, or into the facade."""
    bad = []
    for source, line, target, name in edges_:
        src, dst = layer_of(source), layer_of(target)
        if dst == "":
            if src != "" and name != "__version__":
                bad.append(f"{source}:{line} imports {name} from the facade ranger_est")
            continue
        if src == "" or src == dst:
            continue
        if (src in LEAVES and dst not in LEAVES) or _rank(dst) > _rank(src):
            bad.append(f"{source}:{line} imports {target} ({dst} is above {src})")
    return bad


def package_cycles(edges_: list) -> list[list[str]]:
    """The strongly connected groups of two or more packages in the package import graph."""
    graph: dict[str, set[str]] = {}
    for source, _, target, _ in edges_:
        src, dst = layer_of(source), layer_of(target)
        if src and dst and src != dst:
            graph.setdefault(src, set()).add(dst)
            graph.setdefault(dst, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    groups = []

    def visit(node: str) -> None:  # Tarjan's strongly connected components
        index[node] = low[node] = len(index)
        stack.append(node)
        for nxt in graph[node]:
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            group = []
            while True:
                member = stack.pop()
                group.append(member)
                if member == node:
                    break
            if len(group) > 1:
                groups.append(sorted(group))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return sorted(groups)


def test_imports_only_point_down():
    assert upward(EDGES) == []


def test_no_cycle_between_packages():
    assert package_cycles(EDGES) == []


@pytest.mark.parametrize("layer", LAYERS)
def test_every_layer_is_a_package(layer):
    assert _is_package(f"ranger_est.{layer}")
