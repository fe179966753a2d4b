"""Layers only point down: which part of ``dort_plugin`` may import which (docs/internals.md).

An AST scan of every module, lazy imports inside functions included. A part is a top-level
subpackage or module of ``dort_plugin`` (``models``, ``engine``, ``demo``, ...); the standalone
``registry`` package (configs and registries) sits below all of them and imports none.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "dort_plugin"

_BASE = {"registry", "utils"}  # dort_plugin/registry.py and dort_plugin/utils/: below everything
_LIBRARY = {"analysis", "datasets", "engine", "evaluation", "models", "structures", "tracking", "vis"} | _BASE
# Each part and the parts it may import (besides itself and the package root's ``__version__``).
ALLOWED = {
    "utils": set(),
    "registry": {"utils"},
    "structures": _BASE,
    "datasets": {"structures"} | _BASE,
    "analysis": {"datasets", "structures"} | _BASE,
    "evaluation": {"datasets", "structures"} | _BASE,
    "models": {"datasets", "structures"} | _BASE,
    "engine": _BASE,
    "vis": {"datasets", "structures"} | _BASE,
    "tracking": {"datasets", "engine", "evaluation", "structures"} | _BASE,
    "apis": _LIBRARY,
    "demo": {"apis"} | _LIBRARY,
    "mmengine": _BASE,
    "commands": {"apis", "demo"} | _LIBRARY,
    "cli": {"commands"},
    "__init__": set(),
}


def _imported_modules(path: Path, package: list) -> list:
    """``(line, dotted name)`` of every import in ``path`` (relative ones resolved against ``package``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))
            # ``from pkg import name`` may import a submodule: count ``pkg.name`` too.
            found += [(node.lineno, base)] + [(node.lineno, f"{base}.{alias.name}") for alias in node.names]
    return found


def _part(path: Path) -> str:
    rel = path.relative_to(PACKAGE).parts
    return rel[0] if len(rel) > 1 else rel[0][:-3]


def _imports_of(path: Path) -> list:
    package = ["dort_plugin", *path.relative_to(PACKAGE).parts[:-1]]
    return _imported_modules(path, package)


def _project_modules():
    return sorted(PACKAGE.rglob("*.py"))


def test_every_part_is_in_the_table():
    assert {_part(p) for p in _project_modules()} <= set(ALLOWED)


def test_layers_only_point_down():
    wrong = []
    for path in _project_modules():
        part = _part(path)
        for line, name in _imports_of(path):
            parts = name.split(".")
            if parts[0] != "dort_plugin" or len(parts) < 2 or parts[1] == "__version__":
                continue
            target = parts[1]
            if target != part and target not in ALLOWED[part]:
                wrong.append(f"{path.relative_to(ROOT)}:{line} ({part}) imports {name} ({target})")
    assert not wrong, "imports against the layering:\n" + "\n".join(sorted(set(wrong)))


def test_commands_are_only_argument_parsing_and_import_no_other_command():
    wrong = []
    for path in sorted((PACKAGE / "commands").glob("*.py")):
        for line, name in _imports_of(path):
            parts = name.split(".")
            if parts[:2] == ["dort_plugin", "commands"] and len(parts) > 2 and parts[2] != path.stem:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not wrong, "\n".join(wrong)


def test_the_registry_package_imports_nothing_of_dort_plugin():
    wrong = [f"{p.relative_to(ROOT)}:{line} imports {name}"
             for p in sorted((ROOT / "registry").glob("*.py")) for line, name in _imported_modules(p, ["registry"])
             if name.split(".")[0] == "dort_plugin"]
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("source, expected", [
    ("from dort_plugin.engine.checkpoint import load_checkpoint", "dort_plugin.engine.checkpoint"),
    ("from ...engine import checkpoint", "dort_plugin.engine.checkpoint"),
    ("def f():\n    import dort_plugin.engine.runner", "dort_plugin.engine.runner"),
])
def test_the_scan_sees_absolute_relative_and_lazy_imports(tmp_path, source, expected):
    path = tmp_path / "mod.py"
    path.write_text(source)
    assert expected in [name for _, name in _imported_modules(path, ["dort_plugin", "models", "detectors"])]


def test_the_tracking_classes_have_one_source():
    from dort_plugin.datasets.classes import CLASSES, TRACKING_CLASSES
    from dort_plugin.evaluation.tracking import TRACKING_CONFIG
    assert TRACKING_CLASSES == tuple(sorted(TRACKING_CONFIG["class_range"]))
    assert TRACKING_CLASSES == tuple(sorted(TRACKING_CONFIG["tracking_names"]))
    assert set(TRACKING_CLASSES) <= set(CLASSES)
