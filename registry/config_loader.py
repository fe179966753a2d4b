"""Reading a config file (``.py``, ``.yaml``/``.yml``, ``.json``) with its ``_base_`` inheritance.

Semantics follow mmengine's, so a ``.py`` config loads the same with ``mmengine.Config``:

1. Text substitutions, in order: the predefined variables ``{{fileDirname}}``,
   ``{{fileBasename}}``, ``{{fileBasenameNoExtension}}``, ``{{fileExtname}}``; environment
   variables ``{{$NAME:default}}`` (the raw text of the value, so ``{{'$N:80'}}`` gives an int in a
   .py file); ``{{_base_.a.b}}`` becomes a placeholder replaced by the base's value after parsing.
2. ``_base_`` (a path or a list, relative to the file, or ``'pkg::path'`` inside an installed
   package, see :mod:`registry.packages`) is loaded recursively; two bases defining the same key
   is an error, as is an inheritance cycle (the message prints the chain of files). The
   outermost dicts with a ``type`` of a ``'pkg::path'`` base get ``_scope_='pkg'``, as in mmengine.
3. A ``.py`` file is executed with ``_base_`` bound to the merged bases, so it can read and modify
   ``_base_.x``; its global names (except modules, functions and ``__dunder__`` names) are the
   config.
4. The file's keys are merged into the bases (:func:`registry.merge.merge_into`), except that
   ``custom_imports`` is merged across inheritance (imports are concatenated) instead of
   replaced. A file's ``_deprecation_`` key is removed with a ``DeprecationWarning`` (its
   ``expected`` and ``reference`` entries are quoted).

A new-format ``.py`` file (``with read_base():``, lazy imports) is loaded by
:mod:`registry.new_format` instead; it cannot be the base of a classic file, nor the reverse.
Errors are ConfigErrors that are also instances of the class mmengine raises for the
same case (see :mod:`registry.errors`).
"""
import ast
import copy
import os
import re
import types
import uuid
import warnings
from typing import Any, Dict, List, Optional, Tuple

from .config_dict import ConfigDict, to_config_dict
from .errors import ConfigError, ConfigFileNotFoundError, ConfigKeyError, ConfigParsingError
from .formats import load_json, load_yaml
from .limits import check_size
from .merge import DELETE_KEY, merge_into, strip_delete
from .new_format import is_new_format, load_new_format, parse_text
from .packages import scoped_config_file

BASE_KEY = "_base_"
CUSTOM_IMPORTS_KEY = "custom_imports"
DEPRECATION_KEY = "_deprecation_"
EXTENSIONS = (".py", ".yaml", ".yml", ".json")
_PREDEFINED = re.compile(r"\{\{\s*(fileDirname|fileBasenameNoExtension|fileBasename|fileExtname)\s*\}\}")
_ENV = re.compile(r"\{\{['\"]?\s*\$(\w+)\s*:\s*(\S*?)\s*['\"]?\}\}")
_BASE_REF = re.compile(r"\{\{\s*" + BASE_KEY + r"\.([\w.]+)\s*\}\}")


class LoadOptions:
    """How a file is read, and what the reading found.

    Args:
        predefined_variables: substitute ``{{fileDirname}}`` and friends.
        environment_variables: substitute ``{{$NAME:default}}``.
        lazy_import: True reads a ``.py`` file as new-format, False as classic, None decides from
            its content (:func:`registry.new_format.is_new_format`).

    Attributes:
        env_variables: ``{name: value}`` of the environment variables substituted (filled while
            loading, as mmengine's ``Config.env_variables``).
    """

    def __init__(self, predefined_variables: bool = True, environment_variables: bool = True,
                 lazy_import: Optional[bool] = None):
        self.predefined_variables = predefined_variables
        self.environment_variables = environment_variables
        self.lazy_import = lazy_import
        self.env_variables: Dict[str, str] = {}


def load_file(filename: str, options: Optional[LoadOptions] = None) -> ConfigDict:
    """The fully merged content of the config file ``filename``.

    Raises:
        ConfigError: the file is missing, has an unsupported extension, does not parse, fails to
            execute, or its inheritance is broken (the message names the file).
    """
    path = os.path.abspath(os.path.expanduser(str(filename)))
    if not os.path.isfile(path):
        raise ConfigFileNotFoundError(f"config file not found: {filename}")
    return _load(path, options or LoadOptions(), chain=())


def load_text(text: str, file_format: str, options: Optional[LoadOptions] = None) -> ConfigDict:
    """The merged content of config ``text`` in ``file_format`` (``'py'``, ``'.yaml'``...).

    It is read as a file named ``<string>`` in the current directory: ``_base_`` paths are
    relative to it and the predefined variables describe it.
    """
    ext = file_format if file_format.startswith(".") else "." + file_format
    if ext not in EXTENSIONS:
        raise ConfigError(f"unsupported config format {file_format!r}; expected one of {EXTENSIONS}")
    filename = os.path.join(os.getcwd(), "<string>" + ext)
    return _parse(text, ext, filename, options or LoadOptions(), chain=())


def _load(path: str, options: LoadOptions, chain: Tuple[str, ...]) -> ConfigDict:
    if path in chain:
        files = " -> ".join((*chain[chain.index(path):], path))
        raise ConfigError(f"inheritance cycle in _base_: {files}")
    ext = os.path.splitext(path)[1]
    if ext not in EXTENSIONS:
        raise ConfigError(f"{path}: unsupported config extension {ext!r}; expected one of {EXTENSIONS}")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: cannot read the config: {e}") from e
    return _parse(text, ext, path, options, chain)


def _parse(text: str, ext: str, filename: str, options: LoadOptions, chain: Tuple[str, ...]) -> ConfigDict:
    """Substitutes, loads the bases, evaluates the file and merges it into the bases."""
    if ext == ".py" and options.lazy_import is not False:
        tree = _new_format_tree(text, filename, options)
        if tree is not None:
            if chain:
                raise ConfigParsingError(
                    f"{chain[-1]}: its base {filename} is a new-format config (read_base(), lazy "
                    f"imports); the two config formats cannot be mixed in one chain")
            return load_new_format(filename, tree)
    if options.predefined_variables:
        text = _substitute_predefined(text, filename)
    if options.environment_variables:
        text = _substitute_env(text, filename, options.env_variables)
    text, references = _placeholder_base_refs(text)
    if ext == ".py":
        tree = _parse_python(text, filename)
        base_files = _python_base_files(tree, filename)
    else:
        data = _load_data(text, ext, filename)
        base_files = data.pop(BASE_KEY, [])
    base = _load_bases(base_files, filename, options, (*chain, filename))
    if ext == ".py":
        data = _execute_python(tree, filename, base)
    data = _substitute_base_refs(data, references, base, filename)
    merged = _merge_file_into_bases(data, base, filename)
    if DEPRECATION_KEY in merged:
        _warn_deprecated(merged.pop(DEPRECATION_KEY), filename)
    return merged


def _new_format_tree(text: str, filename: str, options: LoadOptions) -> Optional[ast.Module]:
    """The parsed file if it is to be read as new-format, else None."""
    if options.lazy_import:
        return parse_text(text, filename)
    try:
        tree = ast.parse(text, filename=filename)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None  # not plain Python yet ({{$VAR}}...): a classic config, reported there
    return tree if is_new_format(tree) else None


def _warn_deprecated(info: Any, filename: str) -> None:
    message = f"The config file {filename} will be deprecated in the future."
    if isinstance(info, dict) and "expected" in info:
        message += f" Please use {info['expected']} instead."
    if isinstance(info, dict) and "reference" in info:
        message += f" More information can be found at {info['reference']}"
    warnings.warn(message, DeprecationWarning, stacklevel=2)


def _substitute_predefined(text: str, filename: str) -> str:
    basename = os.path.basename(filename)
    values = {"fileDirname": os.path.dirname(filename), "fileBasename": basename,
              "fileBasenameNoExtension": os.path.splitext(basename)[0],
              "fileExtname": os.path.splitext(basename)[1]}
    return _PREDEFINED.sub(lambda m: values[m.group(1)].replace("\\", "/"), text)


def _substitute_env(text: str, filename: str, found: Dict[str, str]) -> str:
    def value(match: re.Match) -> str:
        name, default = match.groups()
        result = os.environ.get(name, default)
        if not result:
            raise ConfigKeyError(f"{filename}: environment variable {name!r} is not set and "
                                 f"{match.group(0)} gives no default")
        found[name] = result
        return result
    return _ENV.sub(value, text)


def _placeholder_base_refs(text: str) -> Tuple[str, Dict[str, str]]:
    """Replaces each ``{{_base_.a.b}}`` by a quoted unique placeholder; returns the mapping."""
    references: Dict[str, str] = {}
    token = uuid.uuid4().hex[:8]

    def placeholder(match: re.Match) -> str:
        key = f"_base_ref_{token}_{len(references)}"
        references[key] = match.group(1)
        return f'"{key}"'
    return _BASE_REF.sub(placeholder, text), references


def _parse_python(text: str, filename: str) -> ast.Module:
    return parse_text(text, filename)


def _python_base_files(tree: ast.Module, filename: str) -> Any:
    for node in tree.body:
        if _assigns_base(node):
            try:
                return ast.literal_eval(node.value)
            except (ValueError, TypeError, SyntaxError) as e:
                raise ConfigError(f"{filename}:{node.lineno}: {BASE_KEY} must be a literal path or "
                                  f"list of paths") from e
    return []


def _assigns_base(node: ast.stmt) -> bool:
    return isinstance(node, ast.Assign) and len(node.targets) == 1 and \
        isinstance(node.targets[0], ast.Name) and node.targets[0].id == BASE_KEY


def _load_data(text: str, ext: str, filename: str) -> dict:
    data = load_json(text, filename) if ext == ".json" else load_yaml(text, filename)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{filename}: the top level of a config must be a mapping, "
                          f"got {type(data).__name__}")
    return data


def _load_bases(base_files: Any, filename: str, options: LoadOptions, chain: Tuple[str, ...]) -> ConfigDict:
    """Loads and combines the bases of ``filename``; a key from two bases is an error."""
    if isinstance(base_files, str):
        base_files = [base_files]
    if not isinstance(base_files, (list, tuple)) or not all(isinstance(b, str) for b in base_files):
        raise ConfigError(f"{filename}: {BASE_KEY} must be a path or a list of paths, got {base_files!r}")
    base = ConfigDict()
    defined_by: Dict[str, str] = {}
    for relative in base_files:
        scope = None
        if "::" in relative:
            path, scope = scoped_config_file(relative, filename)
        else:
            path = os.path.normpath(os.path.join(os.path.dirname(filename), os.path.expanduser(relative)))
        if not os.path.isfile(path):
            raise ConfigFileNotFoundError(f"{filename}: base config {relative!r} not found "
                                          f"(looked for {path})")
        content = _load(path, options, chain)
        if scope is not None:
            content = ConfigDict({k: _add_scope(v, scope) for k, v in content.items()})
        for key, value in content.items():
            if key == CUSTOM_IMPORTS_KEY:
                base[key] = merge_custom_imports(value, base.get(key), path)
            elif key in base:
                raise ConfigKeyError(f"{filename}: key {key!r} is defined by two of its bases: "
                                     f"{defined_by[key]} and {path}")
            else:
                base[key] = value
            defined_by[key] = path
    return base


def _add_scope(value: Any, scope: str) -> Any:
    """``value`` with ``_scope_=scope`` in its outermost dicts that have a ``type`` (mmengine)."""
    if isinstance(value, dict):
        if "type" in value:
            return value if value.get("_scope_") is not None else ConfigDict(value, _scope_=scope)
        return ConfigDict({k: _add_scope(v, scope) for k, v in value.items()})
    if isinstance(value, list):
        return [_add_scope(v, scope) for v in value]
    if type(value) is tuple:
        return tuple(_add_scope(v, scope) for v in value)
    return value


def _execute_python(tree: ast.Module, filename: str, base: ConfigDict) -> dict:
    """Runs the config's code with ``_base_`` bound to ``base``; returns its global names."""
    tree.body = [node for node in tree.body if not _assigns_base(node)]
    namespace: Dict[str, Any] = {BASE_KEY: base}
    try:
        exec(compile(tree, filename, "exec"), namespace)  # noqa: S102 - configs are code, as in mmengine
    except RecursionError:
        raise ConfigError(f"{filename}: the config is nested too deeply to run") from None
    except Exception as e:
        raise ConfigError(f"{filename}: running the config raised {type(e).__name__}: {e}") from e
    values = {key: value for key, value in namespace.items()
              if key != BASE_KEY and not key.startswith("__")
              and not isinstance(value, (types.ModuleType, types.FunctionType))}
    check_size(values, filename)
    return values


def _substitute_base_refs(value: Any, references: Dict[str, str], base: ConfigDict, filename: str) -> Any:
    """``value`` with every placeholder string replaced by (a copy of) the referenced base value."""
    if isinstance(value, str) and value in references:
        return _lookup(base, references[value], filename)
    if isinstance(value, dict):
        return {k: _substitute_base_refs(v, references, base, filename) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute_base_refs(v, references, base, filename) for v in value]
    if type(value) is tuple:
        return tuple(_substitute_base_refs(v, references, base, filename) for v in value)
    return value


def _lookup(base: ConfigDict, dotted: str, filename: str) -> Any:
    node: Any = base
    for i, part in enumerate(dotted.split(".")):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, (list, tuple)) and part.lstrip("-").isdigit() and -len(node) <= int(part) < len(node):
            node = node[int(part)]
        else:
            where = ".".join([BASE_KEY, *dotted.split(".")[:i]])
            raise ConfigKeyError(f"{filename}: {{{{{BASE_KEY}.{dotted}}}}}: {where} has no key {part!r}")
    return to_config_dict(copy.deepcopy(node))


def _merge_file_into_bases(data: dict, base: ConfigDict, filename: str) -> ConfigDict:
    data = dict(data)
    data.pop(BASE_KEY, None)
    imports = data.pop(CUSTOM_IMPORTS_KEY, None)
    try:
        merged = merge_into(data, base)
    except ConfigError as e:  # name the file; keep the class (a TypeError for mmengine's callers)
        raise type(e)(f"{filename}: {e}") from None
    if imports is not None:
        merged[CUSTOM_IMPORTS_KEY] = merge_custom_imports(imports, base.get(CUSTOM_IMPORTS_KEY), filename)
    return ConfigDict({k: v for k, v in merged.items() if not (isinstance(k, str) and k.startswith("__"))})


def merge_custom_imports(child: Any, base: Optional[dict], filename: str) -> ConfigDict:
    """``custom_imports`` of a file over its bases': the import lists are concatenated (no repeats).

    ``allow_failed_imports`` comes from the child if it sets it; ``_delete_=True`` in the child
    drops the bases' imports.
    """
    child = _check_custom_imports(child, filename)
    if base is None or child.get(DELETE_KEY, False):
        return strip_delete(child, CUSTOM_IMPORTS_KEY)
    merged = ConfigDict(base)
    merged["imports"] = list(dict.fromkeys([*base.get("imports", []), *child.get("imports", [])]))
    if "allow_failed_imports" in child:
        merged["allow_failed_imports"] = child["allow_failed_imports"]
    return merged


def _check_custom_imports(value: Any, filename: str) -> ConfigDict:
    if not isinstance(value, dict):
        raise ConfigError(f"{filename}: {CUSTOM_IMPORTS_KEY} must be a dict such as "
                          f"dict(imports=['my_pkg.module']), got {value!r}")
    value = ConfigDict(value)
    imports = value.get("imports", [])
    if isinstance(imports, str):
        imports = [imports]
    if not isinstance(imports, (list, tuple)) or not all(isinstance(m, str) for m in imports):
        raise ConfigError(f"{filename}: {CUSTOM_IMPORTS_KEY}.imports must be a list of module "
                          f"names, got {imports!r}")
    unknown = set(value) - {"imports", "allow_failed_imports", DELETE_KEY}
    if unknown:
        raise ConfigError(f"{filename}: unknown keys in {CUSTOM_IMPORTS_KEY}: {sorted(unknown)}")
    value["imports"] = list(imports)
    return value


def split_imports(spec: dict) -> Tuple[List[str], bool]:
    """(module names, allow_failed_imports) of a validated ``custom_imports`` dict."""
    return list(spec.get("imports", [])), bool(spec.get("allow_failed_imports", False))
