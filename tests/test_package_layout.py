"""The package's shape: short units, one module a concept, each public name defined once.

Limits: no function or method longer than 80 lines (its docstring excluded; a nested
function counts within its parent), no module of ``design`` longer than 500 lines, and no
name exported twice across the public API of ``linmodel`` and ``design``'s subpackages.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("linmodel", "design", "reports")
MAX_FUNCTION_LINES = 80
MAX_DESIGN_MODULE_LINES = 500


def _modules():
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _function_lengths(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            first = body[0]
            if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                    and isinstance(first.value.value, str)):
                if len(body) == 1:
                    continue
                first = body[1]
            start = min([first.lineno] + [d.lineno for d in getattr(first, "decorator_list", [])])
            yield node.name, node.lineno, node.end_lineno - start + 1


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_function_over_80_lines(path):
    long = [f"{name} (line {line}): {n} lines" for name, line, n in _function_lengths(path)
            if n > MAX_FUNCTION_LINES]
    assert not long, "; ".join(long)


@pytest.mark.parametrize("path", sorted((ROOT / "design").rglob("*.py")), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_design_module_over_500_lines(path):
    n = len(path.read_text().splitlines())
    assert n <= MAX_DESIGN_MODULE_LINES, f"{n} lines"


def test_each_public_name_is_defined_once():
    """Across every module's ``__all__``: a name that two modules both define is a clash."""
    defined = defaultdict(set)
    for pkg in ("linmodel", "design"):
        root = importlib.import_module(pkg)
        for info in pkgutil.walk_packages(root.__path__, prefix=f"{pkg}."):
            mod = importlib.import_module(info.name)
            for name in getattr(mod, "__all__", []):
                obj = getattr(mod, name)
                if isinstance(obj, type(mod)):
                    continue  # a submodule re-exported by its package
                home = getattr(obj, "__module__", None) if callable(obj) else None
                # a function or class is known by its home module; a constant by its identity
                defined[name].add(home if home else f"object {id(obj):#x}")
    clashes = {n: sorted(m) for n, m in defined.items() if len(m) > 1}
    assert not clashes, clashes


def test_subpackages_reexport_their_modules():
    """``from design.<family> import X`` works for every public name of the family's modules."""
    import design
    for sub in ("blocks", "loops", "simulation", "stability", "zmp", "contact", "cooperative"):
        pkg = importlib.import_module(f"design.{sub}")
        for info in pkgutil.iter_modules(pkg.__path__):
            mod = importlib.import_module(f"design.{sub}.{info.name}")
            missing = [n for n in getattr(mod, "__all__", []) if n not in pkg.__all__]
            assert not missing, f"design.{sub} does not re-export {missing} of {info.name}"
            assert all(hasattr(design, n) for n in getattr(mod, "__all__", [])), sub
