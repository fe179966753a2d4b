"""Every ``register_module`` in the package's source is visible where users look for it.

A component registered in a module that no registry location imports works only after something
else imported that module (``EMAHook`` was such a case: a config naming it failed to build outside
the runner). The source is scanned, not a list kept by hand, so the next such module cannot be
missed; the look-up runs in a fresh interpreter, where nothing has been imported yet.
"""
import ast
import json
import pathlib
import subprocess
import sys

import pytest

from dort_plugin import registry as project_registries

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "dort_plugin"


def _string_names(node):
    """Names given as ``'A'`` or ``['A', 'B']`` in a ``register_module`` argument, else None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.List, ast.Tuple)):
        return [e.value for e in node.elts if isinstance(e, ast.Constant)]
    return None


def _registered_names(call: ast.Call, decorated=None):
    """Names one ``X.register_module(...)`` call registers (the decorated object's name by default)."""
    kwargs = {k.arg: k.value for k in call.keywords}
    given = kwargs.get("name", call.args[0] if call.args else None)
    names = _string_names(given) if given is not None else None
    if names:
        return names
    module = kwargs.get("module")
    if isinstance(module, ast.Name):
        return [module.id]
    return [decorated] if decorated else []


def _project_registries_imported(tree) -> set:
    """Names a module imported from ``dort_plugin.registry`` (the registries it registers into);
    ``register_module`` on anything else (e.g. the mmengine bridge's registries) is not ours."""
    return {alias.asname or alias.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
            and node.module == "dort_plugin.registry" for alias in node.names}


def scan_registrations():
    """``[(registry attribute, name, 'file:line')]`` of every ``register_module`` in the package."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        ours = _project_registries_imported(tree)
        for node in ast.walk(tree):
            decorated = None
            calls = []
            if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
                decorated = node.name
                calls = [d for d in node.decorator_list if isinstance(d, ast.Call)]
            elif isinstance(node, ast.Expr) and isinstance(node.value, ast.Call):
                calls = [node.value]
            for call in calls:
                func = call.func
                if (isinstance(func, ast.Attribute) and func.attr == "register_module"
                        and isinstance(func.value, ast.Name) and func.value.id in ours):
                    site = f"{path.relative_to(PACKAGE.parent)}:{call.lineno}"
                    for name in _registered_names(call, decorated):
                        found.append((func.value.id, name, site))
    return found


REGISTRATIONS = scan_registrations()


def test_the_scan_finds_the_known_registrations():
    names = {(reg, name) for reg, name, _ in REGISTRATIONS}
    # one of each form: a decorator, a call with module=, a class of each package
    for expected in [("HOOKS", "EMAHook"), ("HOOKS", "Hook"), ("MODELS", "DORT"),
                     ("TRANSFORMS", "LoadMultiViewImages"), ("METRICS", "NuScenesMetric"),
                     ("TASK_UTILS", "Tracker"), ("DATASETS", "NuScenesDataset")]:
        assert expected in names
    assert len(REGISTRATIONS) >= 37


def test_every_registered_name_is_listed_and_found_in_a_fresh_interpreter():
    registry_of = {attr: getattr(project_registries, attr).name for attr in project_registries.__all__}
    unknown_registries = sorted({reg for reg, _, _ in REGISTRATIONS} - set(registry_of))
    assert not unknown_registries, f"register_module on registries not in __all__: {unknown_registries}"

    listed = json.loads(subprocess.run(
        [sys.executable, "-m", "dort_plugin.cli", "registry", "list", "--json"],
        check=True, capture_output=True, text=True).stdout)
    missing = [f"{name} ({reg}, {site})" for reg, name, site in REGISTRATIONS
               if name not in listed[registry_of[reg]]]
    assert not missing, f"registered but not listed by `dort registry list`: {missing}"

    probe = ("import json, sys\nfrom dort_plugin import registry as r\n"
             "pairs = json.loads(sys.argv[1])\n"
             "print(json.dumps([[a, n] for a, n in pairs if getattr(r, a).get(n) is None]))")
    pairs = [[reg, name] for reg, name, _ in REGISTRATIONS]
    not_found = json.loads(subprocess.run([sys.executable, "-c", probe, json.dumps(pairs)],
                                          check=True, capture_output=True, text=True).stdout)
    assert not not_found, f"registered but not found by the registry's get: {not_found}"


@pytest.mark.parametrize("source, expected", [
    ("@MODELS.register_module()\nclass A: pass", [("MODELS", "A")]),
    ("@HOOKS.register_module(name='B')\nclass A: pass", [("HOOKS", "B")]),
    ("@HOOKS.register_module(['B', 'C'])\ndef f(): pass", [("HOOKS", "B"), ("HOOKS", "C")]),
    ("HOOKS.register_module(module=Hook)", [("HOOKS", "Hook")]),
    ("other.register_module(module=Hook)", []),  # not a project registry
])
def test_scan_reads_each_form(tmp_path, monkeypatch, source, expected):
    (tmp_path / "m.py").write_text("from dort_plugin.registry import HOOKS, MODELS\n" + source + "\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", tmp_path)
    assert [(reg, name) for reg, name, _ in scan_registrations()] == expected
