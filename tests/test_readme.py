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


def test_layout_section_lists_every_module():
    layout = _section("Layout")
    listed = set(re.findall(r"[\w/]+\.py", layout))
    modules = {str(p.relative_to(ROOT)) for pkg in ("linmodel", "design", "reports")
               for p in (ROOT / pkg).rglob("*.py") if p.name != "__init__.py"}
    missing, stale = sorted(modules - listed), sorted(listed - modules)
    assert not missing, f"modules not in the README's Layout: {missing}"
    assert not stale, f"README's Layout names modules that do not exist: {stale}"


def test_module_paths_named_in_the_readme_exist():
    for path in set(re.findall(r"`((?:linmodel|design|reports)/[\w/]+\.py)`", README)):
        assert (ROOT / path).exists(), path
