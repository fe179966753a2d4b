"""Bounds on the size and depth of config data, checked before anything recurses into it.

A YAML alias bomb ("billion laughs": nine aliases of nine aliases of ...) parses instantly into
shared references, then expands to ~10^9 values when it is copied into ConfigDicts; a value nested
thousands of levels deep exhausts Python's recursion limit. Both are refused here with a
:class:`ConfigError` naming the file, by a walk that is iterative (no recursion) and visits each
shared container once (so the expanded size is computed in time linear in the parsed size).
"""
from typing import Any, Dict

from .errors import ConfigError

MAX_DEPTH = 100  # nested containers; real configs stay below 15
MAX_VALUES = 1_000_000  # values once shared references (YAML aliases) are expanded


def check_size(data: Any, where: str) -> None:
    """Raises a ConfigError if ``data`` is too deep, too large once expanded, or cyclic.

    Args:
        data: parsed config data (dicts, lists, tuples and scalars).
        where: the file it came from, for the message.

    Raises:
        ConfigError: nesting deeper than :data:`MAX_DEPTH`, more than :data:`MAX_VALUES` values
            after expanding shared references, or a container that contains itself.
    """
    expanded: Dict[int, int] = {}  # id(container) -> expanded size, once known
    on_path = set()
    stack = [(data, False)]  # (value, children already counted)
    depth = 0
    while stack:
        value, done = stack.pop()
        if not isinstance(value, (dict, list, tuple)):
            continue
        key = id(value)
        if done:
            on_path.discard(key)
            depth -= 1
            expanded[key] = 1 + sum(expanded.get(id(c), 1) for c in _children(value))
            if expanded[key] > MAX_VALUES:
                raise ConfigError(f"{where}: the config expands to more than {MAX_VALUES:,} values "
                                  f"(YAML aliases of aliases?); refusing to load it")
            continue
        if key in expanded:
            continue
        if key in on_path:
            raise ConfigError(f"{where}: the config data contains itself (a recursive YAML alias "
                              f"or a container appended to itself)")
        depth += 1
        if depth > MAX_DEPTH:
            raise ConfigError(f"{where}: the config is nested deeper than {MAX_DEPTH} levels")
        on_path.add(key)
        stack.append((value, True))
        stack.extend((child, False) for child in _children(value))


def _children(value):
    if isinstance(value, dict):
        return [*value.keys(), *value.values()]
    return list(value)
