"""The README describes the package that exists: its Layout section names every module, its
```python blocks run as written (``# slow`` on a first line: only under ``pytest -m slow``) and
its ``ddc`` command lines parse."""

from __future__ import annotations

import importlib
import re
import shlex
from pathlib import Path

import pytest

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


# -- the README's examples run -----------------------------------------------------------
SLOW_MARK = "# slow"


def _fenced_blocks(language: str) -> list[tuple[int, str]]:
    """(line number, text) of every fenced block of ``language`` in the README, in order."""
    return [(README[:m.start()].count("\n") + 2, m.group(1))
            for m in re.finditer(rf"^```{language}\n(.*?)^```", README, re.S | re.M)]


def _python_block_params():
    params = []
    for line, src in _fenced_blocks("python"):
        first = src.splitlines()[0]
        marks = [pytest.mark.slow] if first.startswith(SLOW_MARK) else []
        params.append(pytest.param(line, src, id=f"line{line}", marks=marks))
    return params


def _run_block(line: int, src: str) -> None:
    """Execute one block as written, in a namespace of its own; raise AssertionError naming its first line."""
    try:
        exec(compile(src, f"README.md:{line}", "exec"), {"__name__": "__readme__"})
    except Exception as exc:  # any failure of a documented example is the README's
        first = src.splitlines()[0]
        raise AssertionError(f"README.md line {line}, block starting {first!r}: "
                             f"{type(exc).__name__}: {exc}") from exc


@pytest.mark.parametrize("line, src", _python_block_params())
def test_python_block_runs(line, src, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a block that writes files writes them here
    _run_block(line, src)


def test_the_readme_has_python_blocks_of_both_kinds():
    firsts = [src.splitlines()[0] for _, src in _fenced_blocks("python")]
    assert any(f.startswith(SLOW_MARK) for f in firsts), "no slow block: `pytest -m slow` would run nothing"
    assert sum(not f.startswith(SLOW_MARK) for f in firsts) >= 3


def test_a_failing_block_is_reported_by_its_first_line():
    with pytest.raises(AssertionError, match=r"line 7, block starting 'x = 1'.*NameError.*planner_step"):
        _run_block(7, "x = 1\nplanner_step(x)\n")
    with pytest.raises(AssertionError, match=r"line 9, block starting 'def f\(:'.*SyntaxError"):
        _run_block(9, "def f(:\n")


# -- the README's command lines parse -----------------------------------------------------
def _ddc_command_lines() -> list[tuple[int, list[str]]]:
    """The argument lists of every ``ddc ...`` command in the README's sh blocks (no execution):
    commands split at ``&&``, ``||``, ``;`` and ``|``; comments and redirections dropped."""
    commands = []
    for line, src in _fenced_blocks("sh"):
        for i, text in enumerate(src.splitlines()):
            words, current = shlex.split(text, comments=True), []
            groups = [current]
            skip = False
            for w in words:
                if skip:
                    skip = False
                elif w in ("&&", "||", ";", "|"):
                    current = []
                    groups.append(current)
                elif w in (">", ">>", "<", "2>"):
                    skip = True
                else:
                    current.append(w)
            commands += [(line + i, g[1:]) for g in groups if g and g[0] == "ddc"]
    return commands


def test_the_readme_quotes_ddc_commands():
    assert len(_ddc_command_lines()) >= 3


@pytest.mark.parametrize("line, argv", [pytest.param(line, argv, id=f"line{line}-{argv[0] if argv else ''}")
                                         for line, argv in _ddc_command_lines()])
def test_ddc_command_line_parses(line, argv):
    from reports.cli import InputError, build_parser
    try:
        args = build_parser().parse_args(argv)
    except InputError as exc:
        raise AssertionError(f"README.md line {line}: ddc {' '.join(argv)}: {exc}") from exc
    assert args.command == argv[0]


def _commands_table() -> list[tuple[str, list[str]]]:
    """(command, its options) of each row of the Commands section's table."""
    rows = re.findall(r"^\| `ddc (\w+)([^`]*)` \|", _section("Commands"), re.M)
    return [(name, re.findall(r"--[\w-]+", synopsis)) for name, synopsis in rows]


def test_commands_table_names_every_command_and_only_real_options():
    from reports.cli import build_parser
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    table = _commands_table()
    assert sorted(name for name, _ in table) == sorted(sub.choices)
    for name, options in table:
        known = {s for action in sub.choices[name]._actions for s in action.option_strings}
        unknown = sorted(set(options) - known)
        assert not unknown, f"README's Commands table: ddc {name} has no option {unknown}"


def _resolve(dotted: str):
    """The object a dotted name such as ``design.zmp.filter.DATA_LIMIT`` names (modules imported)."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(dotted)


def test_dotted_names_in_the_readme_resolve():
    names = set(re.findall(r"`((?:linmodel|design|reports)(?:\.\w+)+)", README))
    assert len(names) >= 10
    broken = []
    for name in sorted(names):
        try:
            _resolve(name)
        except (ImportError, AttributeError) as exc:
            broken.append(f"{name} ({exc})")
    assert not broken, f"README names what does not exist: {broken}"
