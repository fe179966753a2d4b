"""New-format (pure Python) configs: ``with read_base():`` inheritance and lazy imports.

The format of mmengine's "pure Python style" configs (mmdet3d's and mmdet's ``configs/`` inside
their packages)::

    from mmengine.config import read_base
    from dort_plugin.models import DORT

    with read_base():
        from ..bevdepth.bevdepth_r18_synthetic_newfmt import *    # a base config: all its names
        from .._base_.default_runtime import default_hooks as hooks  # or some of them

    model = dict(type=DORT, proposal_detector=model)   # base names are plain variables
    model.proposal_detector.num_frames = 2             # base dicts have attribute access

Semantics, as mmengine's:

* A ``.py`` file is new-format when it has a ``with read_base():`` block, a relative import, or an
  import of a module outside the standard library (``from mmengine import Config`` excepted, as
  in mmengine), and no ``_base_ =`` assignment (that makes it a classic config). A chain cannot mix the
  two formats (:class:`ConfigParsingError`).
* Each ``from <module> import ...`` inside ``read_base()`` loads that config file (``.x`` next to
  the file, ``..x`` one folder up, ``pkg.configs.x`` inside an installed package) and binds the
  names it imports (``*``: all of them); the base's values are placed before the file runs, so
  the file's own statements win whatever their position. There is no automatic merge: a file
  changes a base value by assigning into it (``model.backbone.depth = 18``), with
  :meth:`ConfigDict.merge` (``model.merge(dict(...))``, ``_delete_`` honoured) or with
  ``update``, which inside a new-format file merges nested dicts as mmengine's does (a loaded
  config's ``update`` is ``dict.update``).
* Every other import is lazy (:mod:`registry.lazy_import`): the name becomes its dotted path,
  resolved when a registry builds it. Only a plain ``import <standard library module>`` runs (so
  ``os.path.join`` works); ``from <stdlib> import x`` is lazy too, as mmengine does for imports it
  does not recognise as built in.
* Imported names (of the file and of its bases) are not config keys; neither are modules,
  functions and ``__dunder__`` names. No ``{{...}}`` substitution happens (the file is plain Python).
"""
import ast
import os
import sys
import types
from typing import Any, Dict, Set, Tuple

from .config_dict import ConfigDict, to_config_dict, to_plain
from .errors import ConfigError, ConfigFileNotFoundError, ConfigKeyError, ConfigParsingError, ConfigSyntaxError
from .lazy_import import LazyProxy, resolve_proxies
from .limits import check_size
from .packages import package_folder

READ_BASE = "read_base"
BASE_KEY = "_base_"
_PROXY = "__dort_lazy_import__"
_STDLIB = frozenset(getattr(sys, "stdlib_module_names", ())) | frozenset(sys.builtin_module_names)


def is_new_format(tree: ast.Module) -> bool:
    """Whether a parsed ``.py`` config is new-format (the rule of the module docstring)."""
    for node in ast.walk(tree):  # breadth first, like mmengine: a top-level _base_ decides early
        if _assigns_base(node):
            return False
        if isinstance(node, ast.With) and _is_read_base(node):
            return True
        if isinstance(node, ast.ImportFrom) and _is_mmengine_config_class(node):
            continue  # mmengine's own exception: a classic config may load another with it
        if isinstance(node, ast.ImportFrom) and (node.level or not _is_stdlib(node.module or "")):
            return True
        if isinstance(node, ast.Import) and any(not _is_stdlib(a.name) for a in node.names):
            return True
    return False


def load_new_format(path: str, tree: ast.Module) -> ConfigDict:
    """The content of the new-format config at ``path`` (already parsed into ``tree``).

    Raises:
        ConfigError: a base is missing, malformed, of the classic format or in a cycle, the file
            fails to run, or its data is too large (the message names the file).
    """
    namespace, imported = _run(path, tree, chain=())
    content = {k: v for k, v in namespace.items() if k not in imported}
    return ConfigDict(resolve_proxies(to_config_dict(to_plain(content))))


def _run(path: str, tree: ast.Module, chain: Tuple[str, ...]) -> Tuple[Dict[str, Any], Set[str]]:
    """Runs one file: (its config names with values, the names that came from imports)."""
    chain = (*chain, path)
    namespace: Dict[str, Any] = {}
    imported: Set[str] = set()
    body = []
    for node in tree.body:
        if _assigns_base(node):
            raise ConfigParsingError(f"{path}:{node.lineno}: a new-format config (with "
                                     f"read_base() or lazy imports) cannot set {BASE_KEY}; the two "
                                     f"config formats cannot be mixed in one chain")
        if isinstance(node, ast.With) and _is_read_base(node):
            for statement in node.body:
                imported |= _import_base(statement, path, namespace, chain)
        else:
            body.append(node)
    tree.body = body
    transformer = _LazyImports(path)
    tree = ast.fix_missing_locations(transformer.visit(tree))
    imported |= transformer.imported
    namespace.update({_PROXY: LazyProxy, "__file__": path})
    try:
        exec(compile(tree, path, "exec"), namespace)  # noqa: S102 - configs are code, as in mmengine
    except ConfigError:
        raise
    except RecursionError:
        raise ConfigError(f"{path}: the config is nested too deeply to run") from None
    except Exception as e:
        raise ConfigError(f"{path}: running the config raised {type(e).__name__}: {e}") from e
    values = {k: v for k, v in namespace.items()
              if not k.startswith("__") and not isinstance(v, (types.ModuleType, types.FunctionType))}
    check_size(values, path)
    # fresh containers (as mmengine's): a dict a base shares between two names is two dicts here
    return {k: _updating(to_plain(v)) for k, v in values.items()}, imported


def _import_base(statement: ast.stmt, path: str, namespace: Dict[str, Any],
                 chain: Tuple[str, ...]) -> Set[str]:
    """Loads the base config of one ``read_base()`` statement into ``namespace``.

    Returns the base's imported names (they stay imported names in this file).
    """
    where = f"{path}:{statement.lineno}"
    if not isinstance(statement, ast.ImportFrom) or statement.module is None:
        raise ConfigParsingError(f"{where}: only 'from <config module> import ...' statements may "
                                 f"appear in 'with {READ_BASE}():'")
    base_path = _base_file(statement, path)
    if base_path in chain:
        raise ConfigError(f"inheritance cycle in {READ_BASE}(): {' -> '.join((*chain, base_path))}")
    base_ns, base_imported = _run(base_path, parse(base_path), chain)
    for alias in statement.names:
        if alias.name == "*":
            namespace.update({k: _updating(to_plain(v)) for k, v in base_ns.items()})
        elif alias.name in base_ns:
            namespace[alias.asname or alias.name] = _updating(to_plain(base_ns[alias.name]))
        else:
            raise ConfigKeyError(f"{where}: the base config {base_path} has no name {alias.name!r} "
                                 f"(it has: {', '.join(sorted(base_ns))})")
    return base_imported


def _base_file(statement: ast.ImportFrom, path: str) -> str:
    """The file of ``from <module> import ...`` in ``read_base()``: relative, or in a package."""
    parts = statement.module.split(".")
    if statement.level:
        folder = os.path.join(os.path.dirname(path), *([".."] * (statement.level - 1)))
    else:
        if len(parts) == 1:
            raise ConfigParsingError(f"{path}:{statement.lineno}: a base config must be a module "
                                     f"inside a package, e.g. 'from {parts[0]}.configs.x import *', "
                                     f"not the package {parts[0]!r}")
        folder = package_folder(parts[0], f"{path}:{statement.lineno}")
        parts = parts[1:]
    base = os.path.normpath(os.path.join(folder, *parts) + ".py")
    if not os.path.isfile(base):
        raise ConfigFileNotFoundError(f"{path}:{statement.lineno}: base config "
                                      f"{'.' * statement.level}{statement.module} not found "
                                      f"(looked for {base})")
    return base


def parse(path: str) -> ast.Module:
    """Parses the ``.py`` file at ``path`` (a ConfigError if it cannot be read or parsed)."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read the config: {e}") from e
    return parse_text(text, path)


def parse_text(text: str, path: str) -> ast.Module:
    """Parses config source ``text`` of ``path``; a syntax error is a :class:`ConfigSyntaxError`."""
    try:
        return ast.parse(text, filename=path)
    except SyntaxError as e:
        raise ConfigSyntaxError(f"{path}:{e.lineno}: syntax error in the config: {e.msg}") from e
    except (RecursionError, MemoryError):
        raise ConfigError(f"{path}: the config is nested too deeply to parse") from None


class _UpdatingDict(ConfigDict):
    """A base's dict while a new-format file runs: ``update`` merges nested dicts (mmengine's)."""

    def __setitem__(self, key, value):
        dict.__setitem__(self, key, _updating(value))

    def update(self, *args, **kwargs) -> None:
        for key, value in dict(*args, **kwargs).items():
            if key in self and isinstance(self[key], dict) and isinstance(value, dict):
                self[key].update(value)
            else:
                self[key] = value


def _updating(value: Any) -> Any:
    """``value`` with every dict made an :class:`_UpdatingDict`."""
    if isinstance(value, dict) and not isinstance(value, _UpdatingDict):
        out = _UpdatingDict()
        for key, item in value.items():
            out[key] = item
        return out
    if isinstance(value, list):
        return [_updating(v) for v in value]
    if type(value) is tuple:
        return tuple(_updating(v) for v in value)
    return value


class _LazyImports(ast.NodeTransformer):
    """Turns imports (outside ``read_base()``) into assignments of :class:`LazyProxy` objects."""

    def __init__(self, path: str):
        self.path = path
        self.imported: Set[str] = set()

    def _assign(self, name: str, dotted: str, node: ast.stmt) -> ast.Assign:
        """``name = LazyProxy(dotted, location)``, at the place of the import ``node``."""
        self.imported.add(name)
        call = ast.Call(func=ast.Name(_PROXY, ast.Load()),
                        args=[ast.Constant(dotted), ast.Constant(f"{self.path}, line {node.lineno}")],
                        keywords=[])
        return ast.copy_location(ast.Assign(targets=[ast.Name(name, ast.Store())], value=call), node)

    def visit_ImportFrom(self, node: ast.ImportFrom):
        module = "." * node.level + (node.module or "")
        assigns = []
        for alias in node.names:
            if alias.name == "*":
                raise ConfigParsingError(f"{self.path}:{node.lineno}: 'from {module} import *' is "
                                         f"only allowed for base configs, inside 'with {READ_BASE}():'")
            assigns.append(self._assign(alias.asname or alias.name, f"{module}.{alias.name}", node))
        return assigns

    def visit_Import(self, node: ast.Import):
        kept, assigns = [], []
        for alias in node.names:
            if _is_stdlib(alias.name):
                kept.append(alias)
                self.imported.add(alias.asname or alias.name.split(".")[0])
            elif alias.asname:
                assigns.append(self._assign(alias.asname, alias.name, node))
            else:  # 'import a.b.c' binds 'a'; 'a.b.c.X' is then an attribute path of it
                top = alias.name.split(".")[0]
                assigns.append(self._assign(top, top, node))
        if kept:
            assigns.insert(0, ast.copy_location(ast.Import(names=kept), node))
        return assigns


def _is_read_base(node: ast.With) -> bool:
    if len(node.items) != 1:
        return False
    expr = node.items[0].context_expr
    return isinstance(expr, ast.Call) and isinstance(expr.func, ast.Name) and expr.func.id == READ_BASE


def _assigns_base(node: ast.AST) -> bool:
    return isinstance(node, ast.Assign) and any(
        isinstance(t, ast.Name) and t.id == BASE_KEY for t in node.targets)


def _is_mmengine_config_class(node: ast.ImportFrom) -> bool:
    return node.module == "mmengine" and [a.name for a in node.names] == ["Config"]


def _is_stdlib(module: str) -> bool:
    return module.split(".")[0] in _STDLIB
