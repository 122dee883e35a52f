"""The layout rules of docs/conventions.md, checked on the source (no import needed).

- No module imports another module's private name (``from labeltools.x import _y``):
  what two modules share is public in the lower one.
- No module but the package's own ``__init__`` imports a name from the package root
  (``from labeltools import __version__`` works only because the root is lazy).
- Modules fit in a head (at most ~800 lines), functions do one thing (at most ~120).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "labeltools"
MAX_MODULE_LINES = 820
MAX_FUNCTION_LINES = 125


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def _is_module(dotted: str) -> bool:
    rel = Path(*dotted.split("."))
    root = PACKAGE.parent
    return (root / rel).with_suffix(".py").is_file() or (root / rel / "__init__.py").is_file()


def _violations(path: Path, root: Path = PACKAGE.parent) -> list[str]:
    """What ``path`` (a module under ``root``) breaks of the rules above."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    rel = path.relative_to(root).as_posix()
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("labeltools"):
            module = node.module or ""
            for alias in node.names:
                name = alias.name
                if _is_module(f"{module}.{name}"):
                    continue  # a module (private modules such as _io are meant to be shared)
                if name.startswith("_") and not name.startswith("__"):
                    out.append(f"{rel}:{node.lineno} imports private {module}.{name}")
                elif module == "labeltools" and path.name != "__init__.py":
                    out.append(f"{rel}:{node.lineno} imports {name} from the package root")
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            length = (node.end_lineno or node.lineno) - node.lineno + 1
            if length > MAX_FUNCTION_LINES:
                out.append(f"{rel}:{node.lineno} {node.name} is {length} lines")
    lines = path.read_text(encoding="utf-8").count("\n")
    if lines > MAX_MODULE_LINES:
        out.append(f"{rel} is {lines} lines")
    return out


def test_the_layout_rules_hold() -> None:
    found = [v for p in _modules() for v in _violations(p)]
    assert found == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from labeltools.tables import _read_arrow\n", "imports private labeltools.tables."),
        ("from labeltools import __version__\n", "from the package root"),
        ("def f():\n" + "    x = 1\n" * 130, "f is 131 lines"),
        ("x = 1\n" * 900, "is 900 lines"),
    ],
)
def test_the_checks_catch_what_they_are_for(tmp_path: Path, source: str, expected: str) -> None:
    bad = tmp_path / "labeltools" / "probe.py"
    bad.parent.mkdir()
    bad.write_text(source, encoding="utf-8")
    assert any(expected in v for v in _violations(bad, tmp_path))


def test_shared_private_modules_and_submodules_are_not_flagged() -> None:
    assert _is_module("labeltools._io") and _is_module("labeltools.sync")
    assert not _is_module("labeltools.tables._read_arrow")
