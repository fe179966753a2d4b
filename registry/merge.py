"""Merging a child config into its base: dicts recursively, everything else replaced whole."""
import re
from typing import Any

from .config_dict import ConfigDict, to_config_dict
from .errors import ConfigError, ConfigTypeError

DELETE_KEY = "_delete_"
_INDEX = re.compile(r"-?\d+")


def merge_into(child: dict, base: Any, allow_list_keys: bool = False, path: str = "") -> Any:
    """Returns ``base`` updated by ``child`` (neither is modified).

    Rules: a dict value merges into the base's dict at the same key; ``_delete_=True`` in it
    replaces the base's value instead; any other value (lists included) replaces the base's. With
    ``allow_list_keys``, an integer key such as ``'0'`` or ``'-1'`` addresses an element of a base
    list or tuple.

    Args:
        child: the overriding mapping.
        base: the mapping (or, with ``allow_list_keys``, the list/tuple) merged into.
        allow_list_keys: let integer-string keys index lists and tuples of ``base``.
        path: dotted path of ``base`` in the whole config, for messages.

    Raises:
        ConfigError: a dict meets a non-dict base value (a :class:`ConfigTypeError`), an index
            is out of range, or ``_delete_`` is not a bool.
    """
    if isinstance(base, (list, tuple)):
        return _merge_into_sequence(child, base, allow_list_keys, path)
    out = ConfigDict(base)
    for key, value in child.items():
        where = f"{path}.{key}" if path else str(key)
        if isinstance(value, dict):
            value, delete = _pop_delete(value, where)
            if key in out and not delete:
                mergeable = (dict, list, tuple) if allow_list_keys else dict
                if not isinstance(out[key], mergeable):
                    raise _dict_over_value(where, out[key])
                out[key] = merge_into(value, out[key], allow_list_keys, where)
            else:
                out[key] = strip_delete(value, where)
        else:
            out[key] = to_config_dict(value)
    return out


def merge_over(child: Any, base: Any) -> Any:
    """``child`` merged over ``base`` the way mmengine's ``ConfigDict.merge`` does (copies).

    Unlike :func:`merge_into` (the rule between config files), nothing is an error: a dict over a
    non-dict simply replaces it, and ``_delete_=True`` also works at the top level (the result is
    ``child`` alone). Keys keep the base's order, new keys follow.
    """
    if not isinstance(child, dict):
        return to_config_dict(child)
    child, delete = _pop_delete(child, "merge")
    if delete or not isinstance(base, dict):
        return strip_delete(child)
    out = ConfigDict()
    for key in [*base, *(k for k in child if k not in base)]:
        out[key] = merge_over(child[key], base.get(key)) if key in child else base[key]
    return out


def _merge_into_sequence(child: dict, base, allow_list_keys: bool, path: str):
    items = list(base)
    for key, value in child.items():
        where = f"{path}.{key}"
        if not (allow_list_keys and isinstance(key, str) and _INDEX.fullmatch(key)):
            raise ConfigError(f"{where}: {path} is a {type(base).__name__}, so only integer keys "
                              f"can address it")
        index = int(key)
        if not -len(items) <= index < len(items):
            raise ConfigError(f"{where}: index {index} is out of range for a "
                              f"{type(base).__name__} of length {len(items)}")
        if isinstance(value, dict):
            value, delete = _pop_delete(value, where)
            if delete:
                value = strip_delete(value, where)
            elif isinstance(items[index], (dict, list, tuple)):
                value = merge_into(value, items[index], allow_list_keys, where)
            else:
                raise _dict_over_value(where, items[index])
        items[index] = to_config_dict(value)
    return tuple(items) if isinstance(base, tuple) else items


def _dict_over_value(where: str, base_value: Any) -> ConfigError:
    return ConfigTypeError(f"{where}: is a dict in the child config but a {type(base_value).__name__} "
                       f"({base_value!r}) in the base; set {DELETE_KEY}=True in it to replace the "
                       f"base value")


def _pop_delete(value: dict, where: str):
    """(``value`` without its ``_delete_`` key, that key's value)."""
    delete = value.get(DELETE_KEY, False)
    if not isinstance(delete, bool):
        raise ConfigError(f"{where}.{DELETE_KEY}: must be True or False, got {delete!r}")
    return {k: v for k, v in value.items() if k != DELETE_KEY}, delete


def strip_delete(value: Any, path: str = "") -> Any:
    """``value`` as ConfigDicts with every ``_delete_`` key removed (nothing left to delete)."""
    if isinstance(value, dict):
        value, _ = _pop_delete(value, path)
        return ConfigDict({k: strip_delete(v, f"{path}.{k}") for k, v in value.items()})
    if isinstance(value, list):
        return [strip_delete(v, f"{path}.{i}") for i, v in enumerate(value)]
    if type(value) is tuple:
        return tuple(strip_delete(v, f"{path}.{i}") for i, v in enumerate(value))
    return value


def set_by_dotted_keys(options: dict) -> dict:
    """``{'a.b.0': 1}`` -> ``{'a': {'b': {'0': 1}}}`` (the form :func:`merge_into` takes).

    Raises:
        ConfigError: a key is not a string, has an empty part, or sets a value both as a leaf and
            as a parent (``a=1`` with ``a.b=2``).
    """
    nested: dict = {}
    for full_key, value in options.items():
        if not isinstance(full_key, str) or not full_key or any(not p for p in full_key.split(".")):
            raise ConfigError(f"invalid option key {full_key!r}: expected dotted names such as "
                              f"'model.backbone.depth' or 'pipeline.0.type'")
        *parents, leaf = full_key.split(".")
        node = nested
        for i, part in enumerate(parents):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"option {full_key!r} conflicts with option "
                                  f"{'.'.join(parents[:i + 1])!r}")
        if leaf in node and isinstance(node[leaf], dict) and not isinstance(value, dict):
            raise ConfigError(f"option {full_key!r} conflicts with options below it")
        node[leaf] = dict(value) if isinstance(value, dict) else value
    return nested
