"""Reading and writing YAML and JSON config data (safe loaders only; tuples survive YAML).

YAML tuples are written with PyYAML's standard tag ``!!python/tuple [a, b]``, which mmengine's
loader reads; the safe loader here reads that one python tag (and no other, so a config cannot
construct arbitrary objects) as well as the ``!tuple`` of older dumps. JSON has no tuples and only
string keys: tuples are written as lists, and a dict with a non-string key is refused (mmengine's
dump would silently turn ``{1: 'a'}`` into ``{"1": "a"}``; YAML and .py keep such keys).
"""
import json
import math
from typing import Any

import yaml

from .config_dict import to_plain
from .errors import ConfigError
from .limits import check_size

_TUPLE_TAG = "tag:yaml.org,2002:python/tuple"  # '!!python/tuple', PyYAML's and mmengine's
_OLD_TUPLE_TAG = "!tuple"  # written by earlier versions of this package


class _Loader(yaml.SafeLoader):
    """The safe loader, plus the tuple tags (tuples, which plain YAML cannot express)."""


class _Dumper(yaml.SafeDumper):
    """The safe dumper, writing tuples as ``!!python/tuple [a, b]``."""


def _construct_tuple(loader, node):
    return tuple(loader.construct_sequence(node, deep=True))


_Loader.add_constructor(_TUPLE_TAG, _construct_tuple)
_Loader.add_constructor(_OLD_TUPLE_TAG, _construct_tuple)
_Dumper.add_representer(tuple, lambda dumper, data: dumper.represent_sequence(_TUPLE_TAG, data))


def load_yaml(text: str, filename: str) -> Any:
    """Parses YAML ``text`` (from ``filename``, named in errors) with the safe loader.

    Raises:
        ConfigError: invalid YAML, or data too deep or too large (:func:`registry.limits.check_size`).
    """
    try:
        data = yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader subclass
    except yaml.YAMLError as e:
        raise ConfigError(f"{filename}: invalid YAML: {e}") from e
    except RecursionError:
        raise ConfigError(f"{filename}: the YAML is nested too deeply to parse") from None
    check_size(data, filename)
    return data


def load_json(text: str, filename: str) -> Any:
    """Parses JSON ``text`` (from ``filename``, named in errors); bounded like :func:`load_yaml`."""
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{filename}: invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}") from e
    except RecursionError:
        raise ConfigError(f"{filename}: the JSON is nested too deeply to parse") from None
    check_size(data, filename)
    return data


def dump_yaml(data: dict) -> str:
    """YAML text of ``data`` (tuples tagged ``!!python/tuple``)."""
    try:
        return yaml.dump(to_plain(data), Dumper=_Dumper, sort_keys=False, allow_unicode=True)
    except yaml.YAMLError as e:
        raise ConfigError(f"cannot write the config as YAML: {e}") from e


def dump_json(data: dict) -> str:
    """JSON text of ``data``; JSON has no tuples, so they are written (and read back) as lists."""
    _check_json(data, "")
    return json.dumps(to_plain(data), indent=2, allow_nan=False) + "\n"


def _check_json(value: Any, path: str) -> None:
    """Raises a ConfigError naming the key path of the first value JSON cannot hold."""
    if isinstance(value, dict):
        for key, item in value.items():
            where = f"{path}.{key}" if path else str(key)
            if not isinstance(key, str):
                raise ConfigError(f"{where}: JSON keys must be strings, got {key!r} (mmengine would "
                                  f"write it as {str(key)!r}); dump as .py or .yaml to keep it")
            _check_json(item, where)
    elif isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_json(item, f"{path}.{i}")
    elif not (value is None or isinstance(value, (str, bool, int)) or
              (isinstance(value, float) and math.isfinite(value))):
        raise ConfigError(f"{path}: cannot write a {type(value).__name__} ({value!r}) as JSON")
