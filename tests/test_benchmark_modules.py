"""Every benchmark module offers benchmarks/run.py its BENCHMARKS (read from the source, not run)."""

import ast
from pathlib import Path

import pytest

BENCHMARKS_DIR = Path(__file__).resolve().parent.parent / "benchmarks"
MODULES = sorted(BENCHMARKS_DIR.glob("bench_*.py"))


def test_the_benchmarks_folder_is_found():
    assert len(MODULES) >= 10


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_a_benchmark_module_lists_functions_of_quick(path):
    tree = ast.parse(path.read_text())
    functions = {node.name: node for node in tree.body if isinstance(node, ast.FunctionDef)}
    listed = [node.value for node in tree.body if isinstance(node, ast.Assign)
              and any(isinstance(t, ast.Name) and t.id == "BENCHMARKS" for t in node.targets)]
    assert len(listed) == 1, f"{path.name} has no single top-level BENCHMARKS list"
    names = [element.id for element in listed[0].elts]
    assert names, f"{path.name}: BENCHMARKS is empty"
    for name in names:
        assert name in functions, f"{path.name}: {name} is not a function of the module"
        assert [a.arg for a in functions[name].args.args] == ["quick"], f"{path.name}: {name}(quick)"
