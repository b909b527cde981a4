"""The README describes the package that exists: its Layout section names every module."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()


def _section(title: str) -> str:
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## )", README, re.S | re.M)
    assert m, f"README has no '## {title}' section"
    return m.group(1)


def _layout_tree(block: str) -> set[str]:
    """The file paths of the Layout section's tree (two spaces of indent per level; globs expanded)."""
    paths, stack = set(), []
    for line in block.splitlines():
        if not line.strip():
            continue
        depth = (len(line) - len(line.lstrip(" "))) // 2
        name = line.split()[0]
        stack = stack[:depth]
        if name.endswith("/"):
            stack.append(name.rstrip("/"))
            continue
        pattern = "/".join(stack + [name])
        found = {str(p.relative_to(ROOT)) for p in ROOT.glob(pattern)} if "*" in name else {pattern}
        paths |= {p for p in found if not p.endswith("__init__.py")}
    return paths


def test_layout_section_lists_every_module():
    block = re.search(r"```\n(.*?)```", _section("Layout"), re.S).group(1)
    listed = _layout_tree(block)
    modules = {str(p.relative_to(ROOT)) for pkg in ("linmodel", "design", "reports")
               for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py"}
    missing, stale = sorted(modules - listed), sorted(p for p in listed - modules if p.endswith(".py"))
    assert not missing, f"modules not in the README's Layout: {missing}"
    assert not stale, f"README's Layout names modules that do not exist: {stale}"


def test_module_paths_named_in_the_readme_exist():
    for path in set(re.findall(r"`((?:linmodel|design|reports)/[\w/]+\.py)`", README)):
        assert (ROOT / path).exists(), path
